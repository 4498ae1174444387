"""Stands in for the plant model the build bundles beside the adapters that use it (the extended and adaptive
Kalman filters, the swing-up controller; pendubot/build/bundle.py): there this module is a copy of
plant_src/pendubot_dynamics.py; here it is that module, so that they import it as it is
(`from . import pendubot_dynamics`)."""
from plant_src.pendubot_dynamics import *  # noqa: F401,F403
