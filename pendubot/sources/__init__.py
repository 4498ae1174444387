"""The FMUs' plain modules for the host side (the design, the batch engine, the metrics, the cross-check
references), under one name in the checkout and installed:

    from pendubot.sources import pendubot_kalman as kf
    from pendubot.sources.pendubot_lqr import wrapped

In the checkout they are the top-level packages plant_src/ and controller_src/ (beside fmu_runtime/), where they are
edited and from which `pendubot build` bundles them; this package hands out those very modules, so a test that
imports plant_src.pendubot_dynamics and the host code see one module. An installed package has no top-level
package but pendubot: the wheel carries the same files as pendubot.src.plant_src, pendubot.src.controller_src and
pendubot.src.fmu_runtime (pyproject.toml's package-dir), and this package hands out those.

Only the plain modules are here (standard library only, no pythonfmu); a component is imported by its name in this
checkout or installation, pendubot.build.bundle.FmuSource.component_module.
"""
import sys

from pendubot import CHECKOUT

if CHECKOUT:   # found on the path, or by pendubot's finder of the checkout's folders
    from controller_src import (pendubot_adaptive_kalman, pendubot_ekf, pendubot_kalman, pendubot_kalman_defaults,
                                pendubot_lqr, pendubot_modes, pendubot_noise, pendubot_sums, pendubot_swing_up)
    from plant_src import pendubot_dynamics
else:
    from pendubot.src.controller_src import (pendubot_adaptive_kalman, pendubot_ekf, pendubot_kalman,
                                             pendubot_kalman_defaults, pendubot_lqr, pendubot_modes, pendubot_noise,
                                             pendubot_sums, pendubot_swing_up)
    from pendubot.src.plant_src import pendubot_dynamics

PLAIN_MODULES = (pendubot_adaptive_kalman, pendubot_dynamics, pendubot_ekf, pendubot_kalman, pendubot_kalman_defaults,
                 pendubot_lqr, pendubot_modes, pendubot_noise, pendubot_sums, pendubot_swing_up)
# `from pendubot.sources.pendubot_lqr import wrapped`: each plain module is also this package's submodule (the same
# module object, registered under a second name; nothing is loaded twice)
for _module in PLAIN_MODULES:
    sys.modules[f"{__name__}.{_module.__name__.rpartition('.')[2]}"] = _module
