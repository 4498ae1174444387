"""The FMUs' plain modules for the host side (the design, the batch engine, the metrics, the cross-check
references), under one name in the checkout and installed:

    from pendubot.sources import pendubot_kalman as kf
    from pendubot.sources.pendubot_lqr import wrapped

In the checkout they are the top-level packages plant_src/ and controller_src/ (beside fmu_runtime/), where they are
edited and from which `pendubot build` bundles them; this package hands out those very modules, so a test that
imports plant_src.pendubot_dynamics and the host code see one module. An installed package has no top-level
package but pendubot: the wheel carries the same files as pendubot.src.plant_src, pendubot.src.controller_src and
pendubot.src.fmu_runtime (pyproject.toml's package-dir), and this package hands out those.

Only the plain modules are here (standard library only, no pythonfmu); an adapter is imported by its name in this
checkout or installation, pendubot.build.bundle.FmuSource.adapter_module.
"""
import importlib.util
import sys

from pendubot import CHECKOUT, ROOT

SOURCE_PACKAGES = ("fmu_runtime", "plant_src", "controller_src")


def _checkout_packages():
    """The checkout's plant_src/, controller_src/ and fmu_runtime/ as top-level packages. An editable install maps
    only what the wheel has (pendubot), so outside the checkout's folder they are not on the path: each is then
    loaded from the checkout (its submodules are found through its __path__), not sys.path extended."""
    for name in SOURCE_PACKAGES:
        if name in sys.modules or importlib.util.find_spec(name) is not None:
            continue
        spec = importlib.util.spec_from_file_location(name, ROOT / name / "__init__.py",
                                                      submodule_search_locations=[str(ROOT / name)])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)


if CHECKOUT:
    _checkout_packages()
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
