"""What runs inside every FMU besides its own component and modules: the component vocabulary (component.py) and
the guarded pythonfmu slave with the one adapter made from a component (guarded_slave.py). Standard library, and
pythonfmu in guarded_slave.py only. The build bundles both, unchanged, into each FMU's package."""
