"""What each FMU bundles: its component (the description both engines run), its plain modules and the runtime (the
generic pythonfmu adapter and the component vocabulary), as one package named after the model and a hash of those
files (resources/<model>_<hash8>/). Standard library only, and no pythonfmu: the batch engine reads
these names in processes that run FMUs (where `import pythonfmu` could find a copy inside an FMU).

The files are read from SOURCE_ROOT: the checkout, or the copies an installed package carries (pendubot/src/), which
are the same bytes, so an installed `pendubot build` gives the same FMUs."""
import hashlib
from dataclasses import dataclass
from pathlib import Path

from pendubot import SOURCE_PACKAGE, SOURCE_ROOT


@dataclass(frozen=True)
class FmuSource:
    model: str        # model identifier, and the name of its Component class
    script: str       # the component's module, relative to SOURCE_ROOT
    modules: tuple    # plain modules bundled beside it, relative to SOURCE_ROOT

    @property
    def component_module(self):
        """The component's import name: plant_src.pendubot_plant in the checkout,
        pendubot.src.plant_src.pendubot_plant installed."""
        return SOURCE_PACKAGE + Path(self.script).with_suffix("").as_posix().replace("/", ".")


FMU_SOURCES = (
    FmuSource("PendubotPlant", "plant_src/pendubot_plant.py", ("plant_src/pendubot_dynamics.py",)),
    FmuSource("NoiseSource", "controller_src/pendubot_noise_source.py", ("controller_src/pendubot_noise.py",)),
    FmuSource("KalmanEstimator", "controller_src/pendubot_kalman_estimator.py",
              ("controller_src/pendubot_estimator_slave.py", "controller_src/pendubot_kalman.py",
               "controller_src/pendubot_kalman_defaults.py", "controller_src/pendubot_sums.py")),
    FmuSource("ExtendedKalmanEstimator", "controller_src/pendubot_ekf_estimator.py",
              ("controller_src/pendubot_estimator_slave.py", "controller_src/pendubot_ekf.py",
               "controller_src/pendubot_kalman.py", "controller_src/pendubot_kalman_defaults.py",
               "controller_src/pendubot_sums.py", "plant_src/pendubot_dynamics.py")),
    FmuSource("AdaptiveKalmanEstimator", "controller_src/pendubot_adaptive_kalman_estimator.py",
              ("controller_src/pendubot_estimator_slave.py", "controller_src/pendubot_adaptive_kalman.py",
               "controller_src/pendubot_kalman.py", "controller_src/pendubot_kalman_defaults.py",
               "controller_src/pendubot_sums.py", "plant_src/pendubot_dynamics.py")),
    FmuSource("LqrGain", "controller_src/pendubot_lqr_gain.py",
              ("controller_src/pendubot_lqr.py", "controller_src/pendubot_sums.py")),
    FmuSource("SwingUpController", "controller_src/pendubot_swing_up_controller.py",
              ("controller_src/pendubot_swing_up.py", "controller_src/pendubot_lqr.py", "controller_src/pendubot_sums.py",
               "plant_src/pendubot_dynamics.py")),
    FmuSource("Supervisor", "controller_src/pendubot_supervisor.py",
              ("controller_src/pendubot_modes.py", "controller_src/pendubot_lqr.py", "controller_src/pendubot_sums.py")),
)
SOURCES = {source.model: source for source in FMU_SOURCES}
RUNTIME_SOURCE = "fmu_runtime/guarded_slave.py"   # bundled as runtime.py in each FMU's package
COMPONENT_SOURCE = "fmu_runtime/component.py"     # bundled as component.py


def package_files(source):
    """{file name: bytes} of the package an FMU bundles: its source package's __init__.py, the component, its plain
    modules and the runtime, all as they are in the checkout (or an installed package's copy of it)."""
    folder = (SOURCE_ROOT / source.script).parent
    files = {"__init__.py": (folder / "__init__.py").read_bytes(),
             "runtime.py": (SOURCE_ROOT / RUNTIME_SOURCE).read_bytes(),
             "component.py": (SOURCE_ROOT / COMPONENT_SOURCE).read_bytes()}
    for path in (source.script, *source.modules):
        files[Path(path).name] = (SOURCE_ROOT / path).read_bytes()
    return files


def package_name(source, files=None):
    """The bundled package's name: the model in lower case and the first 8 hex digits of a hash of its files."""
    files = package_files(source) if files is None else files
    digest = hashlib.sha256(b"".join(name.encode() + b"\0" + data for name, data in sorted(files.items())))
    return f"{source.model.lower()}_{digest.hexdigest()[:8]}"
