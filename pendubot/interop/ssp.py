"""SSP 1.0 export and import of a scenario: an .ssp archive with SystemStructure.ssd at its root and the FMUs
under resources/.

    export_ssp("scenarios/lqg.toml", "lqg.ssp")   # design applied, every value bound and checked, validated
    scenario = import_ssp("lqg.ssp")              # a Scenario that pendubot.runner.run_scenario runs
    validate_ssp("lqg.ssp")                       # SSP 1.0 schema (fmpy.ssp.ssd.read_ssd) + inline values

The file is written for libcosim's SSP reader (docs/interop.md) as well as for the standard:
- the literal prefixes ssd:, ssc:, ssv:, osp: (libcosim matches prefixes, not namespaces);
- a type child on every connector (ssc:Real with its unit, ssc:Integer, ...), units declared in ssd:Units;
- the communication step in the OSP FixedStepAlgorithm annotation of ssd:DefaultExperiment (libcosim fails
  without one unless a step size is passed), in seconds, a whole number of nanoseconds (libcosim's time unit);
- all of a component's values (with the designed K, Ad, Bd, Qn, Rn, M, P0) in ONE ParameterBinding
  with an inline ssv:ParameterSet (libcosim applies only the first binding of a component);
- every value name checked against the FMU's modelDescription before writing (libcosim ignores a misspelt
  parameter with only a warning), and only parameters and inputs bound (libcosim applies nothing else).
What SSP has no place for (title, mode, record list, metrics) is kept in an annotation of type
org.pendubot.cosim.scenario, which other tools ignore; SSP has no timed events, so a scenario with [[events]] is refused.

Schema validation: fmpy's read_ssd validates SystemStructure.ssd against SystemStructureDescription.xsd, but
that schema admits the content of ssd:ParameterValues as lax xs:any (XML Schema 1.0 cannot say more), so the
inline ssv:ParameterSet would go unchecked; validate_ssp also validates each of them against
SystemStructureParameterValues.xsd.
"""
import atexit
import difflib
import json
import math
import shutil
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from lxml import etree

from pendubot.atomic import replacing
from pendubot.cosim.scenario import Scenario, ScenarioError, load_scenario, scenario_from_file
from pendubot.cosim.toml_file import TomlFile, key_name

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
PB_NS = "urn:pendubot-lqg:ssp-scenario:1"
NSMAP = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS}
OSP_ANNOTATION = "com.opensimulationplatform"
PB_ANNOTATION = "org.pendubot.cosim.scenario"
SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
SETTABLE = ("parameter", "input")         # what libcosim's SSP loader applies (it warns about and skips the rest)
CONNECTOR_KINDS = ("input", "output", "parameter", "calculatedParameter")
CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String")   # libcosim aborts on Enumeration connectors


def _q(prefix, tag):
    return f"{{{NSMAP.get(prefix, PB_NS if prefix == 'pb' else prefix)}}}{tag}"


# --- export ------------------------------------------------------------------------------------------------------
def export_ssp(scenario_path, out_file, overrides=None, warn=print):
    """Write scenario_path (a scenario file or a loaded Scenario) as an SSP 1.0 archive out_file; return its Path.

    The scenario's [design] is resolved first (pendubot.design.block), so the designed K, Ad, Bd, Qn, Rn,
    M, P0 are bound like any other value. Every mistake (a misspelt or non-settable value, a type mismatch, a
    step that is not a whole number of nanoseconds, [[events]]) raises ScenarioError naming the file, the
    component, the variable and what to change; the archive is validated (validate_ssp) before it replaces
    out_file."""
    from pendubot.cosim.master import Master
    from pendubot.design.block import designed_values
    from fmpy import read_model_description

    scenario = scenario_path if isinstance(scenario_path, Scenario) else load_scenario(scenario_path, overrides)
    if scenario.events:
        raise scenario.error(("events",), "SSP 1.0 has no timed events and libcosim would not apply them; export "
                                           "a scenario without [[events]] (use libcosim's scenario files for them)")
    _check_time(scenario)
    if scenario.designed is None:
        scenario = scenario.with_designed(designed_values(scenario))

    descriptions = {}
    for name, comp in scenario.components.items():
        try:
            descriptions[name] = read_model_description(str(comp.fmu))
        except Exception as exc:
            raise scenario.error(("components", name), f"component {name}: {comp.fmu} is not a valid FMU "
                                                        f"({exc})") from None
    connected = {c.target for c in scenario.connections}
    for name, comp in scenario.components.items():
        _check_values(scenario, name, comp, descriptions[name], connected)
    Master(scenario, warn=warn)   # the runner's own checks: connections, causalities, types, loops, step size

    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=NSMAP,
                         attrib={"name": _xml_name(scenario.title or scenario.path.stem), "version": "1.0"})
    system = etree.SubElement(root, _q("ssd", "System"), name=scenario.path.stem)
    elements = etree.SubElement(system, _q("ssd", "Elements"))
    resources = _resource_names(scenario)
    units = {}
    for name, comp in scenario.components.items():
        md = descriptions[name]
        _collect_units(scenario, name, md, units)
        element = etree.SubElement(elements, _q("ssd", "Component"), name=name, type=FMU_TYPE,
                                   source=resources[comp.fmu])
        used = {c.source[1] for c in scenario.connections if c.source[0] == name} | {
            c.target[1] for c in scenario.connections if c.target[0] == name}
        _write_connectors(scenario, name, element, md, used)
        if comp.values:
            _write_binding(element, name, comp.values, {v.name: v for v in md.modelVariables})
    connections = etree.SubElement(system, _q("ssd", "Connections"))
    for c in scenario.connections:
        etree.SubElement(connections, _q("ssd", "Connection"), startElement=c.source[0], startConnector=c.source[1],
                         endElement=c.target[0], endConnector=c.target[1])
    if units:
        _write_units(root, units)
    experiment = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_real(scenario.start_s),
                                  stopTime=_real(scenario.stop_s))
    annotation = etree.SubElement(etree.SubElement(experiment, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                                  type=OSP_ANNOTATION)
    algorithm = etree.SubElement(annotation, _q("osp", "Algorithm"))
    etree.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=_real(scenario.step_s))
    _write_pendubot_annotation(root, scenario)

    out = Path(out_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    with replacing(out) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(SSD_NAME, etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True))
            for fmu, arcname in resources.items():
                zf.write(fmu, arcname)
        validate_ssp(tmp)
    return out


def _check_time(scenario):
    """libcosim counts time in int64 nanoseconds, converting seconds by truncating s * 1e9."""
    for key, value in (("start_s", scenario.start_s), ("step_s", scenario.step_s), ("stop_s", scenario.stop_s)):
        ns = value * 1e9
        if ns != math.floor(ns):
            raise scenario.error(("experiment", key), f"experiment.{key} = {value!r} s is not a whole number of nanoseconds "
                                      f"({ns!r} ns); libcosim's clock counts whole nanoseconds and would truncate it")


def _check_values(scenario, comp_name, comp, md, connected):
    """Every value must name a settable variable of the FMU (libcosim would only warn about and skip a misspelt
    or non-settable one), must not be a connected input, and must have the variable's type."""
    variables = {v.name: v for v in md.modelVariables}
    settable = [v.name for v in md.modelVariables if v.causality in SETTABLE and v.variability != "constant"]
    fmu = comp.fmu.name
    for var_name, value in comp.values.items():
        where, key = f"components.{comp_name}.values.{var_name}", ("components", comp_name, "values", var_name)
        var = variables.get(var_name)
        if var is None:
            close = difflib.get_close_matches(var_name, settable, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise scenario.error(key, f"{where}: {fmu} has no variable {var_name!r}; {hint}libcosim would "
                                           f"only warn and ignore it. Its parameters and inputs: {settable}")
        if var.causality not in SETTABLE or var.variability == "constant":
            raise scenario.error(key, f"{where}: {var_name} is {var.variability} {var.causality}; an SSP "
                                           "parameter binding (as libcosim applies it) sets parameters and inputs only")
        if (comp_name, var_name) in connected:
            raise scenario.error(key, f"{where}: this input is connected; its value comes from the connection")
        _typed(scenario, key, var, value)


def _typed(scenario, key, var, value):
    """The value as the FMU variable's type, or ScenarioError."""
    kind = var.type
    ok = {"Real": isinstance(value, (int, float)) and not isinstance(value, bool),
          "Integer": isinstance(value, int) and not isinstance(value, bool) or (
              isinstance(value, float) and value.is_integer()),
          "Enumeration": False,
          "Boolean": isinstance(value, bool),
          "String": isinstance(value, str)}.get(kind, False)
    if not ok:
        what = "Enumeration variables cannot be bound for libcosim" if kind == "Enumeration" else (
            f"{var.name} is {kind}, the value must be {'an integer' if kind == 'Integer' else 'a ' + kind.lower()}")
        raise scenario.error(key, f"{key_name(key)} = {value!r}: {what}")
    return {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind](value)


def _resource_names(scenario):
    """FMU path -> name in the archive (resources/X.fmu; one file for components sharing an FMU)."""
    names, taken = {}, set()
    for comp in scenario.components.values():
        if comp.fmu in names:
            continue
        stem, n = comp.fmu.stem, 1
        arcname = f"resources/{comp.fmu.name}"
        while arcname in taken:
            n += 1
            arcname = f"resources/{stem}_{n}.fmu"
        names[comp.fmu] = arcname
        taken.add(arcname)
    return names


def _collect_units(scenario, comp_name, md, units):
    for unit in md.unitDefinitions:
        b = unit.baseUnit
        definition = tuple((k, getattr(b, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor",
                                                        "offset")) if b is not None else ()
        if unit.name in units and units[unit.name] != definition:
            raise scenario.error(("components", comp_name), f"component {comp_name}: unit {unit.name!r} is defined "
                                                            "differently by another component's FMU")
        units[unit.name] = definition


def _write_connectors(scenario, comp_name, element, md, used):
    connectors = etree.SubElement(element, _q("ssd", "Connectors"))
    for var in md.modelVariables:
        if var.causality not in CONNECTOR_KINDS:
            continue
        if var.type not in CONNECTOR_TYPES:
            if var.name in used:
                raise scenario.error(("components", comp_name), f"{comp_name}.{var.name} is {var.type}: libcosim cannot connect it")
            continue
        connector = etree.SubElement(connectors, _q("ssd", "Connector"), name=var.name, kind=var.causality)
        typed = etree.SubElement(connector, _q("ssc", var.type))
        if var.type == "Real" and var.unit:
            typed.set("unit", var.unit)


def _write_binding(element, comp_name, values, variables):
    bindings = etree.SubElement(element, _q("ssd", "ParameterBindings"))
    binding = etree.SubElement(bindings, _q("ssd", "ParameterBinding"), type=PARAMETER_SET_TYPE)
    pvalues = etree.SubElement(binding, _q("ssd", "ParameterValues"))
    pset = etree.SubElement(pvalues, _q("ssv", "ParameterSet"), version="1.0", name=f"{comp_name}_values")
    params = etree.SubElement(pset, _q("ssv", "Parameters"))
    for var_name, value in values.items():
        var = variables[var_name]
        param = etree.SubElement(params, _q("ssv", "Parameter"), name=var_name)
        typed = etree.SubElement(param, _q("ssv", var.type))
        if var.type == "Real":
            typed.set("value", _real(value))
            if var.unit:
                typed.set("unit", var.unit)
        elif var.type == "Integer":
            typed.set("value", str(int(value)))
        elif var.type == "Boolean":
            typed.set("value", "true" if value else "false")
        else:
            typed.set("value", str(value))


def _write_units(root, units):
    # ssd:Units comes after ssd:System (and ssd:Enumerations) in the SSD schema's sequence
    container = etree.Element(_q("ssd", "Units"))
    for name, definition in sorted(units.items()):
        unit = etree.SubElement(container, _q("ssc", "Unit"), name=name)
        base = etree.SubElement(unit, _q("ssc", "BaseUnit"))
        for key, value in definition:
            default = 1.0 if key == "factor" else 0
            if value != default:
                base.set(key, _real(value) if key in ("factor", "offset") else str(int(value)))
    root.append(container)


def _write_pendubot_annotation(root, scenario):
    annotations = etree.SubElement(root, _q("ssd", "Annotations"))
    annotation = etree.SubElement(annotations, _q("ssc", "Annotation"), type=PB_ANNOTATION)
    pb = etree.SubElement(annotation, _q("pb", "Scenario"), nsmap={"pb": PB_NS}, title=scenario.title,
                          mode=scenario.mode, source=scenario.path.name)
    for inst, var in scenario.record:
        etree.SubElement(pb, _q("pb", "Record"), variable=f"{inst}.{var}")
    if scenario.metrics:
        etree.SubElement(pb, _q("pb", "Metrics")).text = json.dumps(scenario.metrics, sort_keys=True)


def _real(value):
    value = float(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "INF" if value > 0 else "-INF"
    return repr(value)   # shortest text that reads back as the same double


def _xml_name(text):
    return " ".join(str(text).split()) or "scenario"


# --- validation --------------------------------------------------------------------------------------------------
def validate_ssp(ssp_file):
    """Validate an .ssp archive: SystemStructure.ssd against the SSP 1.0 schema (fmpy.ssp.ssd.read_ssd, which
    raises on the first invalid document), and every inline ssv:ParameterSet against
    SystemStructureParameterValues.xsd (read_ssd does not: the SSD schema admits them as lax xs:any). Also checks
    what libcosim needs beyond the schema: the OSP FixedStepAlgorithm annotation and a type on every connector.
    Raises ScenarioError; returns fmpy's SystemStructureDescription."""
    from fmpy.ssp.ssd import read_ssd, validate_tree
    try:
        ssd = read_ssd(str(ssp_file), validate=True)
    except Exception as exc:
        raise ScenarioError(f"{ssp_file}: not a valid SSP 1.0 archive: {exc}") from None
    root = _read_ssd_tree(ssp_file)
    for i, pset in enumerate(root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", NSMAP)):
        try:
            validate_tree(etree.fromstring(etree.tostring(pset)), "SystemStructureParameterValues.xsd")
        except Exception as exc:
            raise ScenarioError(f"{ssp_file}: inline parameter set {pset.get('name')!r} is not a valid "
                                f"ssv:ParameterSet: {exc}") from None
    for connector in root.iterfind(".//ssd:Connector", NSMAP):
        if not any(connector.find(f"ssc:{t}", NSMAP) is not None for t in CONNECTOR_TYPES + ("Enumeration",)):
            raise ScenarioError(f"{ssp_file}: connector {connector.get('name')!r} has no type element "
                                "(ssc:Real, ssc:Integer, ...); libcosim requires one")
    if _osp_step(root) is None:
        raise ScenarioError(f"{ssp_file}: no OSP FixedStepAlgorithm annotation (ssd:DefaultExperiment/"
                            "ssd:Annotations/ssc:Annotation type=\"com.opensimulationplatform\"); libcosim needs it")
    return ssd


def _read_ssd_tree(ssp_file):
    with zipfile.ZipFile(ssp_file) as zf:
        return etree.fromstring(zf.read(SSD_NAME))


def _osp_step(root):
    for ann in root.iterfind("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation", NSMAP):
        if ann.get("type") == OSP_ANNOTATION:
            algo = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", NSMAP)
            if algo is not None and algo.get("baseStepSize") is not None:
                return float(algo.get("baseStepSize"))
    return None


# --- import ------------------------------------------------------------------------------------------------------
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
    org.pendubot.cosim.scenario annotation when present (else: the system's name, sampled-data, every output, none).
    What the runner cannot express is refused with ScenarioError: nested systems, signal dictionaries,
    connections to system connectors, transformations, parameter mappings."""
    ssp_file = Path(ssp_file)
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
    ssd_path = base / SSD_NAME
    text = ssd_path.read_text(encoding="utf-8")
    root = etree.fromstring(ssd_path.read_bytes())
    where = f"{ssp_file} ({SSD_NAME})"

    system = root.find("ssd:System", NSMAP)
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

    experiment = root.find("ssd:DefaultExperiment", NSMAP)
    step = _osp_step(root)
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
