"""Loading and driving FMUs through fmpy: logger callbacks, value conversion, the test harness."""
