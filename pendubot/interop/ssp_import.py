"""SSP 1.0 import: an .ssp archive (ours or another tool's, within what the runner can express) as a Scenario."""
import atexit
import json
import shutil
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from lxml import etree

from pendubot.cosim.scenario import ScenarioError, scenario_from_file
from pendubot.cosim.toml_file import TomlFile
from pendubot.interop.ssp_format import (FMU_TYPE, NSMAP, PARAMETER_SET_TYPE, PB_ANNOTATION, PB_NS, SSD_NAME,
                                         osp_step, validate_ssp)


_TEMP_DIRS = []


@atexit.register
def _remove_temp_dirs():
    for d in _TEMP_DIRS:
        shutil.rmtree(d, ignore_errors=True)


def import_ssp(ssp_file, extract_dir=None, warn=print):
    """Read an .ssp archive into a Scenario that run_scenario runs (FMUs from the archive's resources/).

    extract_dir: where to unpack the archive (default: a temporary folder removed when Python exits). The
    archive is validated first (validate_ssp). Values come from the components' parameter bindings (inline or
    .ssv files; in order, later bindings win, as SSP says; libcosim applies only the first, so more than one gives
    a warning); the step from the OSP FixedStepAlgorithm annotation; title, mode, record and metrics from our
    org.pendubot.scenario annotation when present (else: the system's name, sampled-data, every output, none).
    What the runner cannot express is refused with ScenarioError: nested systems, signal dictionaries,
    connections to system connectors, transformations, parameter mappings."""
    ssp_file = Path(ssp_file)
    ssd_path = _extract(ssp_file, extract_dir) / SSD_NAME
    text = ssd_path.read_text(encoding="utf-8")
    root = etree.fromstring(ssd_path.read_bytes())
    where = f"{ssp_file} ({SSD_NAME})"

    system = root.find("ssd:System", NSMAP)
    components, connections = _system(system, ssd_path, where, warn)
    experiment = root.find("ssd:DefaultExperiment", NSMAP)
    step = osp_step(root)
    if experiment is None or experiment.get("stopTime") is None:
        raise ScenarioError(f"{where}: ssd:DefaultExperiment needs a stopTime (seconds)")
    data = {"title": system.get("name"), "components": components, "connections": connections,
            "experiment": {"start_s": float(experiment.get("startTime", 0.0)),
                           "stop_s": float(experiment.get("stopTime")), "step_s": step}}
    ours = root.find(f"ssd:Annotations/ssc:Annotation[@type='{PB_ANNOTATION}']/{{{PB_NS}}}Scenario", NSMAP)
    if ours is not None:
        data["title"] = ours.get("title", data["title"])
        data["experiment"]["mode"] = ours.get("mode", "sampled-data")
        data["record"] = [r.get("variable") for r in ours.iterfind(f"{{{PB_NS}}}Record")]
        metrics = ours.find(f"{{{PB_NS}}}Metrics")
        if metrics is not None and metrics.text:
            data["metrics"] = json.loads(metrics.text)
    return scenario_from_file(TomlFile(ssd_path, text, data, ScenarioError, lines={}))


def _extract(ssp_file, extract_dir):
    """The folder the validated archive is unpacked to (members that point outside it are refused)."""
    validate_ssp(ssp_file)
    if extract_dir is None:
        extract_dir = Path(tempfile.mkdtemp(prefix=f"pendubot_ssp_{ssp_file.stem}_"))
        _TEMP_DIRS.append(extract_dir)
    base = Path(extract_dir).resolve()
    with zipfile.ZipFile(ssp_file) as zf:
        for member in zf.namelist():
            if not (base / member).resolve().is_relative_to(base):
                raise ScenarioError(f"{ssp_file}: archive member {member!r} points outside the archive")
        zf.extractall(base)
    return base


def _system(system, ssd_path, where, warn):
    """({component: {"fmu", "values"}}, ["inst.var -> inst.var", ...]) of the archive's one flat system."""
    base = ssd_path.parent
    for tag in ("System", "SignalDictionaryReference"):
        if system.find(f"ssd:Elements/ssd:{tag}", NSMAP) is not None:
            raise ScenarioError(f"{where}: ssd:{tag} elements are not supported; the runner takes one flat system "
                                "of FMU components")
    if system.find("ssd:ParameterBindings", NSMAP) is not None:
        raise ScenarioError(f"{where}: system-level parameter bindings are not supported; bind values on the "
                            "components")
    components = {}
    for comp in system.iterfind("ssd:Elements/ssd:Component", NSMAP):
        name = comp.get("name")
        if comp.get("type", FMU_TYPE) != FMU_TYPE:
            raise ScenarioError(f"{where}: component {name} has type {comp.get('type')!r}; only FMUs "
                                f"({FMU_TYPE}) are supported")
        fmu = (ssd_path.parent / PurePosixPath(comp.get("source"))).resolve()
        if not fmu.is_relative_to(base) or not fmu.is_file():
            raise ScenarioError(f"{where}: component {name}: source {comp.get('source')!r} is not a file in the "
                                "archive (give a path such as resources/X.fmu)")
        components[name] = {"fmu": str(fmu), "values": _read_bindings(comp, name, ssd_path.parent, where, warn)}

    connections = []
    for c in system.iterfind("ssd:Connections/ssd:Connection", NSMAP):
        text_c = f"{c.get('startElement')}.{c.get('startConnector')} -> {c.get('endElement')}.{c.get('endConnector')}"
        if c.get("startElement") is None or c.get("endElement") is None:
            raise ScenarioError(f"{where}: connection {text_c!r} uses a system connector; connect components only")
        if len(c.findall("ssc:*", NSMAP)):
            raise ScenarioError(f"{where}: connection {text_c!r} has a transformation; the runner has none "
                                "(connect the signals as they are)")
        connections.append(text_c)
    return components, connections


def _read_bindings(comp, name, folder, where, warn):
    values = {}
    bindings = comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NSMAP)
    if len(bindings) > 1:
        warn(f"warning: {where}: component {name} has {len(bindings)} parameter bindings; they are applied in "
             "order (later ones win, as SSP says), but libcosim applies only the first")
    for binding in bindings:
        if binding.get("type", PARAMETER_SET_TYPE) != PARAMETER_SET_TYPE:
            raise ScenarioError(f"{where}: component {name}: parameter binding of type {binding.get('type')!r}; "
                                f"only {PARAMETER_SET_TYPE} is supported")
        if binding.find("ssd:ParameterMapping", NSMAP) is not None:
            raise ScenarioError(f"{where}: component {name}: parameter mappings are not supported")
        if binding.get("source"):
            source = (folder / PurePosixPath(binding.get("source"))).resolve()
            if not source.is_file():
                raise ScenarioError(f"{where}: component {name}: parameter source {binding.get('source')!r} is "
                                    "not in the archive")
            from fmpy.ssp.ssd import validate_tree
            tree = etree.parse(str(source)).getroot()
            try:
                validate_tree(tree, "SystemStructureParameterValues.xsd")
            except Exception as exc:
                raise ScenarioError(f"{where}: {binding.get('source')}: {exc}") from None
            sets = [tree]
        else:
            sets = binding.findall("ssd:ParameterValues/ssv:ParameterSet", NSMAP)
        prefix = binding.get("prefix", "")
        for pset in sets:
            for param in pset.iterfind("ssv:Parameters/ssv:Parameter", NSMAP):
                pname = param.get("name")
                if prefix:
                    if not pname.startswith(prefix):
                        continue   # SSP: names without the binding's prefix do not apply to this component
                    pname = pname[len(prefix):]
                values[pname] = _parameter_value(param, name, pname, where)
    return values


def _parameter_value(param, comp_name, pname, where):
    for kind, convert in (("Real", float), ("Integer", int), ("Boolean", lambda s: s.strip() in ("true", "1")),
                          ("String", str)):
        typed = param.find(f"ssv:{kind}", NSMAP)
        if typed is not None:
            return convert(typed.get("value"))
    raise ScenarioError(f"{where}: component {comp_name}: parameter {pname} has a type the runner cannot set "
                        "(Enumeration or Binary)")
