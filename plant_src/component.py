"""Stands in for the component vocabulary the build bundles beside the components (pendubot/build/bundle.py): there
this module is a copy of fmu_runtime/component.py; here it is that module."""
if "." in __package__:   # installed: pendubot.src.<this folder>
    from ..fmu_runtime.component import *  # noqa: F401,F403
else:
    from fmu_runtime.component import *  # noqa: F401,F403
