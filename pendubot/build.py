"""Build fmus/*.fmu from plant_src/ and controller_src/ with pythonfmu, then complete modelDescription.xml.

pythonfmu writes neither units nor ModelStructure dependencies; this adds UnitDefinitions (rad shown in deg),
unit attributes, output dependencies, and makes the archive reproducible: a GUID derived from the contents,
no generation date, fixed zip timestamps. The same sources therefore give byte-identical FMUs, which is how
tests/test_fmus_in_sync.py proves that the committed fmus/ match the sources.

Every bundled module gets an FMU-unique name: pythonfmu FMUs share one interpreter, and two FMUs bundling a
module of the same name would silently run each other's copy. The shared guard class is staged per FMU as
<model>_fmi_base.py and the script's import is rewritten to it.
"""
import hashlib
import importlib.util
import shutil
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

# Imported here, at module load: once a pythonfmu FMU runs in this process, `import pythonfmu` would find the
# copy bundled in that FMU's resources (no binaries in it) instead of the installed package.
from pythonfmu import FmuBuilder

from pendubot import FMU_DIR, ROOT
from pendubot.atomic import replacing
from pendubot.native_proxy import wrap_binaries


@dataclass(frozen=True)
class FmuSource:
    model: str        # model identifier and class name
    script: str       # path relative to ROOT
    modules: tuple    # plain modules bundled beside the script, relative to ROOT


FMU_SOURCES = (
    FmuSource("PendubotPlant", "plant_src/pendubot_plant.py", ("plant_src/pendubot_dynamics.py",)),
    FmuSource("NoiseSource", "controller_src/pendubot_noise_source.py", ("controller_src/pendubot_noise.py",)),
    FmuSource("KalmanEstimator", "controller_src/pendubot_kalman_estimator.py",
              ("controller_src/pendubot_kalman.py", "controller_src/pendubot_kalman_defaults.py")),
    FmuSource("LqrGain", "controller_src/pendubot_lqr_gain.py", ("controller_src/pendubot_lqr.py",)),
)
BASE_MODULE = "pendubot_fmi_base"
BASE_SOURCE = ROOT / "pendubot" / "fmi_base.py"

# unit -> (SI base-unit exponents, display units as (name, factor))
UNITS = {
    "rad": (dict(rad=1), [("deg", 57.29577951308232)]),
    "rad/s": (dict(rad=1, s=-1), [("deg/s", 57.29577951308232)]),
    "rad2": (dict(rad=2), [("deg2", 57.29577951308232 ** 2)]),
    "rad2/s2": (dict(rad=2, s=-2), [("deg2/s2", 57.29577951308232 ** 2)]),
    "N.m": (dict(kg=1, m=2, s=-2), []),
    "J": (dict(kg=1, m=2, s=-2), []),
    "N.m/rad": (dict(kg=1, m=2, s=-2, rad=-1), []),
    "N.m.s/rad": (dict(kg=1, m=2, s=-1, rad=-1), []),
    "kg": (dict(kg=1), []),
    "m": (dict(m=1), []),
    "kg.m2": (dict(kg=1, m=2), []),
    "m/s2": (dict(m=1, s=-2), []),
}
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


CROSS_CHECK_DIR = ROOT / "cross-check"


def build_all(dest=FMU_DIR, log=print, cross_check_dir=None):
    """Build the four FMUs into dest; with cross_check_dir, also write their FMI Cross-Check folders."""
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    paths = [build_fmu(source, dest) for source in FMU_SOURCES]
    for path in paths:
        log(f"built {path}")
    if cross_check_dir is not None:
        from pendubot import crosscheck
        for folder in crosscheck.write_artifacts(cross_check_dir, {p.stem: p for p in paths}):
            log(f"cross-check artifacts in {folder}")
    return paths


def build_fmu(source, dest):
    if not FmuBuilder.has_binary():
        raise RuntimeError(f"pythonfmu was imported from {FmuBuilder.__module__} without its binaries (probably the "
                           "copy inside a loaded FMU); build in a fresh process")
    with tempfile.TemporaryDirectory(prefix=f"pendubot_build_{source.model}_") as tmp:
        stage = Path(tmp) / "stage"
        stage.mkdir()
        base_name = f"{source.model.lower()}_fmi_base"
        script = stage / Path(source.script).name
        text = (ROOT / source.script).read_text()
        if f"from {BASE_MODULE} import" not in text:
            raise RuntimeError(f"{source.script} must import its base class from {BASE_MODULE}")
        script.write_text(text.replace(f"from {BASE_MODULE} import", f"from {base_name} import"))
        shutil.copy2(BASE_SOURCE, stage / f"{base_name}.py")
        for module in source.modules:
            shutil.copy2(ROOT / module, stage)
        project_files = [p for p in stage.iterdir() if p != script]
        raw = FmuBuilder.build_FMU(script, dest=Path(tmp) / "raw", project_files=project_files,
                                   canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        slave = _instantiate(script, source.model, stage)
        target = Path(dest) / f"{source.model}.fmu"
        _rewrite_archive(Path(raw), target, slave)
        _forget_modules(stage)
    return target


def _instantiate(script, class_name, stage):
    """An instance of the staged model class, to read its units and dependencies."""
    sys.path.insert(0, str(stage))
    try:
        spec = importlib.util.spec_from_file_location(f"_build_{script.stem}", script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return getattr(module, class_name)(instance_name="build", resources=str(stage))
    finally:
        sys.path.remove(str(stage))


def _forget_modules(stage):
    # the builder imported the staged modules; drop them so a later build reads fresh sources
    for name, module in list(sys.modules.items()):
        if str(stage) in str(getattr(module, "__file__", "") or ""):
            del sys.modules[name]


def _rewrite_archive(raw, target, slave):
    with zipfile.ZipFile(raw) as zin:
        members = {info.filename: zin.read(info.filename) for info in zin.infolist() if not info.is_dir()}
    model_identifier = ET.fromstring(members["modelDescription.xml"]).find("CoSimulation").get("modelIdentifier")
    wrap_binaries(members, model_identifier)  # loads in hosts without Python (native/README.md)
    members["modelDescription.xml"] = complete_model_description(members["modelDescription.xml"], slave, members)
    write_reproducible_zip(target, members)


def write_reproducible_zip(target, members):
    """Sorted members, fixed timestamps and modes, written beside target and renamed into place."""
    with replacing(target) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in sorted(members):
            info = zipfile.ZipInfo(name, ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zout.writestr(info, members[name])


def set_content_guid(root, members):
    """GUID from the description (without its GUID) and every other member: same contents, same GUID."""
    root.set("guid", "")
    digest = hashlib.sha256(ET.tostring(root))
    for name in sorted(members):
        if name != "modelDescription.xml":
            digest.update(name.encode() + members[name])
    root.set("guid", "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, digest.hexdigest()))


def serialize_description(root):
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def complete_model_description(xml_bytes, slave, members):
    root = ET.fromstring(xml_bytes)
    root.attrib.pop("generationDateAndTime", None)
    root.set("generationTool", f"{root.get('generationTool')} + pendubot.build")
    variables = root.find("ModelVariables")
    index_of = {sv.get("name"): i + 1 for i, sv in enumerate(variables)}
    used = set()
    for sv in variables:
        real = sv.find("Real")
        if real is not None and real.get("start") is not None:
            real.set("start", repr(float(getattr(slave, sv.get("name")))))  # pythonfmu's %.16g does not round-trip
        unit = slave.units.get(sv.get("name"))
        if unit:
            real.set("unit", unit)
            if UNITS[unit][1]:
                real.set("displayUnit", UNITS[unit][1][0][0])
            used.add(unit)
    if used:
        units = ET.Element("UnitDefinitions")
        for name in sorted(used):
            unit = ET.SubElement(units, "Unit", name=name)
            ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name][0].items()})
            for display, factor in UNITS[name][1]:
                ET.SubElement(unit, "DisplayUnit", name=display, factor=repr(factor))
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
    for unknown in root.find("ModelStructure").find("Outputs"):
        name = variables[int(unknown.get("index")) - 1].get("name")
        unknown.set("dependencies", " ".join(str(index_of[d]) for d in slave.dependencies[name]))
    set_content_guid(root, members)
    return serialize_description(root)