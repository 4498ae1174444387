"""SSP 1.0 import: an .ssp archive (ours or another tool's, within what the runner can express) as a Scenario.

    scenario = import_ssp("lqg.ssp")            # a Scenario: run_scenario(scenario) runs it
    result = run_scenario(import_ssp("lqg.ssp"), out_dir="results/lqg_ssp")

The archive is read as checked: its paths, links and sizes first (ssp_archive.SspArchive: nothing outside the
archive, size and ratio limits), then SystemStructure.ssd and every .ssv file are validated and parsed from the
same bytes (their declared encodings honoured); only the FMUs the components name are written to disk. On any
failure nothing is left behind: the extract folder is removed when import_ssp made it.
"""
import json
import re
from pathlib import Path

from pendubot import tempdirs
from pendubot.cosim import scenario as scenario_file
from pendubot.cosim.scenario import ScenarioError, scenario_from_file
from pendubot.cosim.toml_file import TomlFile
from pendubot.errors import PendubotError, environment_fault, one_line
from pendubot.interop.ssp_archive import SspArchive
from pendubot.interop.ssp_format import (FMU_TYPE, NSMAP, PARAMETER_SET_TYPE, PB_ANNOTATION, PB_NS, SSD_NAME,
                                         osp_step, parse_xml, validate_ssd, validate_tree)

INSTANCE_NAME = re.compile(scenario_file.INSTANCE_NAME)   # what a scenario's connections take
VARIABLE_NAME = re.compile(scenario_file.VARIABLE_NAME)
COMPONENT_METRICS = ("plant", "estimate", "measured", "supervisor")   # [metrics] keys that name a component



def import_ssp(ssp_file, extract_dir=None, warn=print, limits=None, overrides=None):
    """Read an .ssp archive into a Scenario that run_scenario runs (FMUs from the archive's resources/).

    Values come from the components' parameter bindings (inline or .ssv files; in order, later bindings win, as
    SSP says; libcosim applies only the first, so more than one gives a warning); the step from the OSP
    FixedStepAlgorithm annotation; title, mode, record and metrics from our org.pendubot.scenario annotation when
    present (else: the system's name, sampled-data, every output, none).
    A component name that is not an instance name of a run (letters, digits, '_', not starting with a digit;
    SSP allows any, e.g. 'ctl.lqr' or 'my plant') runs under a legal one ('ctl_lqr', 'my_plant'), with a warning.

    Parameters
    ----------
    ssp_file : str or pathlib.Path
        The .ssp archive.
    extract_dir : str or pathlib.Path, optional
        Where the FMUs are written (default: a temporary folder removed when Python exits; a folder made here is
        removed again if the import fails).
    warn : callable
        Called with one line for each warning.
    limits : ssp_archive.ArchiveLimits, optional
        Size limits of the archive (default: 1 GiB in all, a ratio of 200 for members of 1 MiB or more).
    overrides : dict, optional
        {"inst.var": value} over the bound values, as load_scenario takes them (`--set`; inst is the instance
        name in the run).

    Returns
    -------
    Scenario
        The checked scenario, its FMUs in extract_dir.

    Raises
    ------
    ScenarioError
        Every mistake in the archive (ssp_archive.ArchiveError for its paths, links, sizes), one line naming the
        archive and the member; also what the runner cannot express: nested systems, signal dictionaries,
        connections to system connectors, transformations, parameter mappings.
    EnvironmentFault
        A fault of the machine (a full disk).
    """
    ssp_file = Path(ssp_file)
    folder = Path(extract_dir) if extract_dir is not None else None
    made = folder is None or not folder.exists()
    try:
        if folder is None:
            folder = Path(tempdirs.mkdtemp(f"ssp-{ssp_file.stem}"))
        with SspArchive(ssp_file, limits) as archive:
            scenario = _Import(archive, folder, warn).scenario(overrides)
    except BaseException as exc:
        if made and folder is not None:
            tempdirs.remove(folder)
        if isinstance(exc, OSError) and not isinstance(exc, PendubotError):
            raise environment_fault(exc, f"importing {ssp_file}") from None
        raise
    return scenario


class _Import:
    def __init__(self, archive, folder, warn):
        self.archive, self.folder, self.warn = archive, folder, warn
        self.where = f"{archive.path} ({SSD_NAME})"
        self.names = {}      # SSP component name -> instance name in the run

    def error(self, message):
        return ScenarioError(f"{self.where}: {message}")

    def scenario(self, overrides=None):
        archive = self.archive
        root = validate_ssd(archive, archive.read(archive.resolve(SSD_NAME, "the system structure")))
        system = root.find("ssd:System", NSMAP)
        components, connections = self._system(system)
        experiment = root.find("ssd:DefaultExperiment", NSMAP)
        if experiment is None or experiment.get("stopTime") is None:
            raise self.error("ssd:DefaultExperiment needs a stopTime (seconds)")
        data = {"title": system.get("name"), "components": components, "connections": connections,
                "experiment": {"start_s": float(experiment.get("startTime", 0.0)),
                               "stop_s": float(experiment.get("stopTime")), "step_s": osp_step(root)}}
        ours = root.find(f"ssd:Annotations/ssc:Annotation[@type='{PB_ANNOTATION}']/{{{PB_NS}}}Scenario", NSMAP)
        if ours is not None:
            self._our_annotation(ours, data)
        return scenario_from_file(TomlFile(archive.path, "", data, ScenarioError, lines={}), overrides)

    def _our_annotation(self, ours, data):
        data["title"] = ours.get("title", data["title"])
        data["experiment"]["mode"] = ours.get("mode", "sampled-data")
        data["record"] = [self._reference(r.get("variable")) for r in ours.iterfind(f"{{{PB_NS}}}Record")]
        metrics = ours.find(f"{{{PB_NS}}}Metrics")
        if metrics is not None and metrics.text:
            data["metrics"] = {key: self._reference(value) if key == "torque" else
                               self.names.get(value, value) if key in COMPONENT_METRICS else value
                               for key, value in json.loads(metrics.text).items()}

    def _reference(self, text):
        """"inst.var" with inst an SSP component name (the longest that fits) as the run's instance name."""
        for ssp_name in sorted(self.names, key=len, reverse=True):
            if text.startswith(ssp_name + "."):
                return f"{self.names[ssp_name]}.{text[len(ssp_name) + 1:]}"
        return text

    def _system(self, system):
        """({instance: {"fmu", "values"}}, ["inst.var -> inst.var", ...]) of the archive's one flat system."""
        for tag in ("System", "SignalDictionaryReference"):
            if system.find(f"ssd:Elements/ssd:{tag}", NSMAP) is not None:
                raise self.error(f"ssd:{tag} elements are not supported; the runner takes one flat system of FMU "
                                 "components")
        if system.find("ssd:ParameterBindings", NSMAP) is not None:
            raise self.error("system-level parameter bindings are not supported; bind values on the components")
        elements = system.findall("ssd:Elements/ssd:Component", NSMAP)
        self._name_instances([comp.get("name") for comp in elements])
        components, sources = {}, {}
        for comp in elements:
            ssp_name = comp.get("name")
            if comp.get("type", FMU_TYPE) != FMU_TYPE:
                raise self.error(f"component {ssp_name!r} has type {comp.get('type')!r}; only FMUs ({FMU_TYPE}) "
                                 "are supported")
            member = self.archive.resolve(comp.get("source", ""), f"component {ssp_name!r}: source")
            if member not in sources:
                sources[member] = self.archive.extract(member, self.folder)
            components[self.names[ssp_name]] = {"fmu": str(sources[member].resolve()),
                                                "values": self._bindings(comp, ssp_name)}
        connections = [self._connection(c) for c in system.iterfind("ssd:Connections/ssd:Connection", NSMAP)]
        return components, connections

    def _name_instances(self, ssp_names):
        """self.names: every SSP component name -> a unique legal instance name (legal names kept as they are)."""
        seen = set()
        for name in ssp_names:
            if name in seen:
                raise self.error(f"component name {name!r} is used twice; SSP requires the names of a system's "
                                 "elements to be unique")
            seen.add(name)
        taken = {name for name in ssp_names if INSTANCE_NAME.fullmatch(name)}
        for name in ssp_names:
            if INSTANCE_NAME.fullmatch(name):
                self.names[name] = name
                continue
            base = re.sub(r"\W+", "_", name)
            base = base if INSTANCE_NAME.fullmatch(base) else f"_{base}"
            legal, n = base, 1
            while legal in taken:
                n += 1
                legal = f"{base}_{n}"
            taken.add(legal)
            self.names[name] = legal
            self.warn(f"note: {self.where}: component {name!r} runs as {legal!r} (instance names in a run are "
                      "letters, digits and '_', not starting with a digit); its signals are named "
                      f"{legal}.<variable>")

    def _connection(self, c):
        ends = (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        text = f"{ends[0]}.{ends[1]} -> {ends[2]}.{ends[3]}"
        if ends[0] is None or ends[2] is None:
            raise self.error(f"connection {text!r} uses a system connector; connect components only")
        if len(c.findall("ssc:*", NSMAP)):
            raise self.error(f"connection {text!r} has a transformation; the runner has none (connect the signals "
                             "as they are)")
        for element in (ends[0], ends[2]):
            if element not in self.names:
                raise self.error(f"connection {text!r}: no component {element!r} in the system; its components: "
                                 f"{list(self.names)}")
        for element, connector in ((ends[0], ends[1]), (ends[2], ends[3])):
            if not VARIABLE_NAME.fullmatch(connector):
                raise self.error(f"connection {text!r}: connector {connector!r} of {element!r}: the runner "
                                 "connects variables whose names are letters, digits, '_', '.', '[' and ']' "
                                 "(FMI structured names)")
        return f"{self.names[ends[0]]}.{ends[1]} -> {self.names[ends[2]]}.{ends[3]}"

    def _bindings(self, comp, name):
        values = {}
        bindings = comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NSMAP)
        if len(bindings) > 1:
            self.warn(f"warning: {self.where}: component {name!r} has {len(bindings)} parameter bindings; they are "
                      "applied in order (later ones win, as SSP says), but libcosim applies only the first")
        for binding in bindings:
            if binding.get("type", PARAMETER_SET_TYPE) != PARAMETER_SET_TYPE:
                raise self.error(f"component {name!r}: parameter binding of type {binding.get('type')!r}; only "
                                 f"{PARAMETER_SET_TYPE} is supported")
            if binding.find("ssd:ParameterMapping", NSMAP) is not None:
                raise self.error(f"component {name!r}: parameter mappings are not supported")
            if binding.get("source"):
                sets = [self._parameter_file(binding.get("source"), name)]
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
                    values[pname] = self._parameter_value(param, name, pname)
        return values

    def _parameter_file(self, source, name):
        """The root of a binding's .ssv file, read from the archive (never from disk) and validated."""
        member = self.archive.resolve(source, f"component {name!r}: parameter source")
        tree = parse_xml(self.archive.read(member), f"{self.archive.path}: {member}")
        try:
            validate_tree(tree, "SystemStructureParameterValues.xsd")
        except Exception as exc:
            raise ScenarioError(f"{self.archive.path}: {member}: not a valid ssv:ParameterSet: "
                                f"{one_line(exc)}") from None
        return tree

    def _parameter_value(self, param, comp_name, pname):
        for kind, convert in (("Real", float), ("Integer", int),
                              ("Boolean", lambda s: s.strip() in ("true", "1")), ("String", str)):
            typed = param.find(f"ssv:{kind}", NSMAP)
            if typed is not None:
                return convert(typed.get("value"))
        raise self.error(f"component {comp_name!r}: parameter {pname} has a type the runner cannot set "
                         "(Enumeration or Binary)")
