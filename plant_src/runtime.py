"""Stands in for the runtime the build bundles beside plant_src's adapters inside each FMU (pendubot/build/fmus.py):
there this module is a copy of fmu_runtime/guarded_slave.py; here it is that module, so that the adapters import
as they are (`from .runtime import GuardedSlave`). In the checkout fmu_runtime is a top-level package; an installed
package carries it beside this one (pendubot.src.fmu_runtime)."""
if "." in __package__:   # installed: pendubot.src.plant_src
    from ..fmu_runtime.guarded_slave import ComponentSlave, GuardedSlave, slave_class, is_number, nonfinite_inputs, number_list  # noqa: F401
else:
    from fmu_runtime.guarded_slave import ComponentSlave, GuardedSlave, slave_class, is_number, nonfinite_inputs, number_list  # noqa: F401
