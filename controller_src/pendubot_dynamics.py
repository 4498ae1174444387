"""Stands in for the plant model the build bundles beside the adapters that use it (the extended and adaptive
Kalman filters, the swing-up controller; pendubot/build/bundle.py): there this module is a copy of
plant_src/pendubot_dynamics.py; here it is that module, so that they import it as it is
(`from . import pendubot_dynamics`). In the checkout plant_src is a top-level package; an installed package
carries it beside this one (pendubot.src.plant_src)."""
if "." in __package__:   # installed: pendubot.src.controller_src
    from ..plant_src.pendubot_dynamics import *  # noqa: F401,F403
else:
    from plant_src.pendubot_dynamics import *  # noqa: F401,F403
