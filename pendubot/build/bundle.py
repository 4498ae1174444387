"""What each FMU bundles: its component (the description both engines run), the modules it imports and the runtime
(the generic pythonfmu adapter and the component vocabulary), in the folders they have in the checkout, under one
package named after the model and a hash of those files (resources/<model>_<hash8>/). Standard library only, and no
pythonfmu: the batch engine reads these names in processes that run FMUs (where `import pythonfmu` could find a
copy inside an FMU).

An FMU's folder (plant_src/pendubot_plant/, controller_src/lqr_gain/, ...) holds its component.py and the plain
modules only it uses; what several FMUs share is in plant_src/ and controller_src/common/. The files bundled are
found from the component's relative imports, so nothing here lists them.

The files are read from SOURCE_ROOT: the checkout, or the copies an installed package carries (pendubot/src/), which
are the same bytes, so an installed `pendubot build` gives the same FMUs."""
import ast
import hashlib
from dataclasses import dataclass
from pathlib import PurePosixPath

from pendubot import SOURCE_PACKAGE, SOURCE_ROOT

RUNTIME = ("fmu_runtime/guarded_slave.py", "fmu_runtime/component.py")   # in every FMU: the adapter, the vocabulary
PACKAGE_INIT = b'"""The sources of one FMU, in the folders they have in the pendubot checkout."""\n'


@dataclass(frozen=True)
class FmuSource:
    model: str        # model identifier, and the name of its Component class
    folder: str       # the FMU's folder, relative to SOURCE_ROOT; its component is component.py there

    @property
    def component(self):
        return f"{self.folder}/component.py"

    @property
    def component_module(self):
        """The component's import name: pendubot.src.controller_src.lqr_gain.component (checkout and installed)."""
        return SOURCE_PACKAGE + module_name(self.component)


FMU_SOURCES = (
    FmuSource("PendubotPlant", "plant_src/pendubot_plant"),
    FmuSource("NoiseSource", "controller_src/noise_source"),
    FmuSource("KalmanEstimator", "controller_src/kalman_estimator"),
    FmuSource("ExtendedKalmanEstimator", "controller_src/extended_kalman_estimator"),
    FmuSource("AdaptiveKalmanEstimator", "controller_src/adaptive_kalman_estimator"),
    FmuSource("LqrGain", "controller_src/lqr_gain"),
    FmuSource("SwingUpController", "controller_src/swing_up_controller"),
    FmuSource("Supervisor", "controller_src/supervisor"),
)
SOURCES = {source.model: source for source in FMU_SOURCES}


def module_name(path):
    return str(PurePosixPath(path).with_suffix("")).replace("/", ".")


def imported_files(path):
    """The source files a module imports relatively (`from .. import dynamics`, `from ..common.lqr import x`),
    relative to SOURCE_ROOT."""
    folder = PurePosixPath(path).parent
    found = []
    for node in ast.walk(ast.parse((SOURCE_ROOT / path).read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = folder
            for _ in range(node.level - 1):
                base = base.parent
            target = base.joinpath(*(node.module or "").split(".")) if node.module else base
            if (SOURCE_ROOT / f"{target}.py").is_file():
                found.append(f"{target}.py")
            else:   # `from package import module, ...`
                found += [f"{target}/{alias.name}.py" for alias in node.names
                          if (SOURCE_ROOT / f"{target}/{alias.name}.py").is_file()]
    return found


def bundled_files(source):
    """The paths of the files an FMU bundles: its component, everything that imports, the runtime, and the
    __init__.py of every folder on their way (all relative to SOURCE_ROOT, sorted)."""
    todo, files = [source.component, *RUNTIME], set()
    while todo:
        path = todo.pop()
        if path not in files:
            files.add(path)
            todo += imported_files(path)
    for path in list(files):
        for folder in PurePosixPath(path).parents:
            if str(folder) != ".":
                files.add(f"{folder}/__init__.py")
    return sorted(files)


def package_files(source):
    """{path in the package: bytes}: the bundled files as they are in the checkout (or an installed package's copy
    of it), and the package's own __init__.py."""
    files = {path: (SOURCE_ROOT / path).read_bytes() for path in bundled_files(source)}
    files["__init__.py"] = PACKAGE_INIT
    return files


def package_name(source, files=None):
    """The bundled package's name: the model in lower case and the first 8 hex digits of a hash of its files."""
    files = package_files(source) if files is None else files
    digest = hashlib.sha256(b"".join(name.encode() + b"\0" + data for name, data in sorted(files.items())))
    return f"{source.model.lower()}_{digest.hexdigest()[:8]}"
