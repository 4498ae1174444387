"""Stands in for the runtime the build bundles beside plant_src's adapters inside each FMU (pendubot/build/fmus.py):
there this module is a copy of fmu_runtime/guarded_slave.py; here it is that module, so that the adapters import
as they are (`from .runtime import GuardedSlave`)."""
from fmu_runtime.guarded_slave import GuardedSlave, is_number, nonfinite_inputs, number_list  # noqa: F401
