"""What runs inside every FMU besides its own modules: the guarded pythonfmu slave base (guarded_slave.py).
Standard library and pythonfmu only. The build bundles guarded_slave.py into each FMU's package as runtime.py;
plant_src/runtime.py and controller_src/runtime.py stand in for that copy when the adapters are imported here."""
