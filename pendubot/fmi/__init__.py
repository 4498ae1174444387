"""Loading and driving FMUs through fmpy: one instance's lifecycle and status (instance), logger callbacks (logger),
value conversion (values), the FMU test harness (harness)."""
