"""The FMUs' plain modules for the host side (the design, the metrics, the cross-check references), under short
names:

    from pendubot.sources import kalman as kf
    from pendubot.sources.lqr import wrapped

They are the modules of pendubot.src (the checkout's plant_src/ and controller_src/, or an installed package's copy),
the very module objects the components import; each is also registered as this package's submodule (a second
name for the same module; nothing is loaded twice). Only plain modules are here (standard library only, no
pythonfmu); a component is imported by pendubot.build.bundle.FmuSource.component_module.
"""
import sys

from pendubot.src.controller_src.adaptive_kalman_estimator import adaptive_kalman
from pendubot.src.controller_src.common import estimator, kalman, kalman_defaults, lqr, sums
from pendubot.src.controller_src.extended_kalman_estimator import ekf
from pendubot.src.controller_src.noise_source import noise
from pendubot.src.controller_src.supervisor import modes
from pendubot.src.controller_src.swing_up_controller import swing_up
from pendubot.src.plant_src import dynamics

PLAIN_MODULES = (adaptive_kalman, dynamics, ekf, estimator, kalman, kalman_defaults, lqr, modes, noise, sums, swing_up)
for _module in PLAIN_MODULES:
    sys.modules[f"{__name__}.{_module.__name__.rpartition('.')[2]}"] = _module
