"""Stands in for the plant model the build bundles beside the ExtendedKalmanEstimator's adapter (pendubot/build/
bundle.py): there this module is a copy of plant_src/pendubot_dynamics.py; here it is that module, so that the
estimator imports it as it is (`from . import pendubot_dynamics`)."""
from plant_src.pendubot_dynamics import *  # noqa: F401,F403
