"""Scenario files (TOML, data only): components, connections, experiment, recording, design, events, metrics.

    [experiment]            start_s, stop_s, step_s, mode = "sampled-data" | "jacobi"
    [components.NAME]       fmu = "path relative to this file"; [components.NAME.values] parameters/start values
    connections = ["plant.q1 -> noise.u1", ...]
    record = ["plant.q1", ...]             (default: every output of every component)
    [design]                optional: LQR weights, Qn, Rn -> K, Ad, Bd, M, P0 set on the named components
    [[events]]              at_s, optional until_s, variable = "inst.var", and value = x (set) or add = x (offset)
    [metrics]               plant = "inst", estimate = "inst", torque = "inst.var", balance_limit_rad,
                            supervisor = "inst", settle_s, settle_tolerance_rad (a swing-up's)

Every mistake raises ScenarioError naming the file, the key (and the line where it can be found) and what to do.
"""
import copy
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from pendubot.cosim import schema
from pendubot.cosim.toml_file import TomlFile
from pendubot.errors import PendubotError
from pendubot.shipped import resolve

INSTANCE_NAME = r"[A-Za-z_][\w]*"    # a component's name in a scenario
VARIABLE_NAME = r"[\w.\[\]]+"       # the variable part of "inst.variable" (FMI structured names)
CONNECTION = re.compile(rf"^\s*({INSTANCE_NAME})\.({VARIABLE_NAME})\s*->\s*({INSTANCE_NAME})\.({VARIABLE_NAME})\s*$")


class ScenarioError(PendubotError, ValueError):
    """A mistake in a scenario file; the message names the file, the key (and its line) and what to change."""


def whole_steps(start_s, stop_s, step_s):
    """True when stop_s - start_s is a whole number of steps of step_s (to 1e-9 relative)."""
    steps = (stop_s - start_s) / step_s
    return stop_s > start_s and abs(steps - round(steps)) <= 1e-9 * max(1.0, steps)


@dataclass(frozen=True)
class Component:
    name: str
    fmu: Path
    values: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    source: tuple  # (instance, variable)
    target: tuple
    text: str
    key: tuple = ()     # where it is written: ("connections", i)


@dataclass(frozen=True)
class Event:
    at_s: float
    variable: tuple
    value: float = None
    add: float = None
    until_s: float = None
    key: tuple = ()     # ("events", i)


@dataclass(frozen=True)
class Scenario:
    """A checked scenario, as load_scenario makes it.

    Not changed after it is made: `replace(scenario, mode=...)` (dataclasses) and `with_designed` return new ones.

    Attributes
    ----------
    path : pathlib.Path
        The scenario file.
    title : str
        Its title.
    start_s, stop_s, step_s : float
        The experiment's start, stop and communication step, in seconds.
    mode : str
        The co-simulation mode: "sampled-data" or "jacobi".
    components : dict
        {instance name: Component}: each one's FMU and values.
    connections : list of Connection
        The wiring, source output to target input.
    record : list
        The variables recorded ("instance.variable"); empty: every output.
    design : dict
        The [design] block as written.
    events : list of Event
        The [[events]].
    metrics : dict
        The [metrics] block: which instances the metrics read.
    file : TomlFile
        The file it was read from, for the line of a key in error messages.
    designed : dict
        {component: {parameter: value}} added from [design]; None until with_designed.
    """
    path: Path
    title: str
    start_s: float
    stop_s: float
    step_s: float
    mode: str
    components: dict
    connections: list
    record: list
    design: dict
    events: list
    metrics: dict
    file: TomlFile = None       # the file it was read from, for the line of a key in error messages
    designed: dict = None       # {component: {parameter: value}} added from [design]; None until with_designed

    @property
    def steps(self):
        return int(round((self.stop_s - self.start_s) / self.step_s))

    def with_designed(self, designed):
        """This scenario with the designed values added to its components' values (values written in the file,
        or set with --set, win over designed ones)."""
        components = {}
        for name, component in self.components.items():
            values = dict(component.values)
            for key, value in designed.get(name, {}).items():
                values.setdefault(key, value)
            components[name] = replace(component, values=values)
        return replace(self, components=components, designed=designed)

    def where(self, key_path):
        """'file, line N' of a key path such as ("experiment", "step_s") (the file alone when not written)."""
        return self.file.where(key_path) if self.file else str(self.path)

    def error(self, key_path, message):
        return ScenarioError(f"{self.where(key_path)}: {message}")


def load_scenario(path, overrides=None):
    """Parse and check a scenario file.

    Parameters
    ----------
    path : str or pathlib.Path
        The scenario file, or a shipped scenario's name (pendubot.shipped.resolve).
    overrides : dict, optional
        {"inst.var": value} applied over [components.*.values], and {"experiment.key": value} over [experiment]
        (start_s, stop_s, step_s, mode).

    Returns
    -------
    Scenario
        The checked scenario (its [design] not yet computed: Scenario.with_designed).

    Raises
    ------
    ScenarioError
        A missing file, invalid TOML, or any mistake in it (an unknown key, component or variable, a wrong
        type, a connection that does not fit), with the file, the line and what to change.
    """
    file = TomlFile.read(resolve(path), ScenarioError, "`pendubot list` shows the shipped scenarios")
    return scenario_from_file(file, overrides)


def scenario_from_file(file, overrides=None):
    """The Scenario of a TomlFile (file.data is checked against schema.SCENARIO and left unchanged)."""
    overrides = dict(overrides or {})
    experiment = {key.partition(".")[2]: overrides.pop(key) for key in list(overrides)
                  if key.startswith("experiment.")}
    if experiment:
        file = _with_experiment(file, experiment)
    schema.check(file, schema.SCENARIO)
    data = copy.deepcopy(file.data)
    start_s, stop_s, step_s = _times(file, data["experiment"])
    components = _components(file, data["components"], overrides)
    refs = _References(file, components)
    connections = [refs.connection(i, text) for i, text in enumerate(data.get("connections", []))]
    record = [refs.variable(("record", i), text, "record entry") for i, text in enumerate(data.get("record", []))]
    design = data.get("design", {})
    for key in ("lqr_component", "kalman_component", "supervisor_component"):
        if key in design:
            refs.component(("design", key), design[key], f"design.{key}")
    events = [_event(refs, i, ev, start_s, stop_s) for i, ev in enumerate(data.get("events", []))]
    metrics = data.get("metrics", {})
    for key in ("plant", "estimate", "measured", "supervisor"):
        if key in metrics:
            refs.component(("metrics", key), metrics[key], f"metrics.{key}")
    if "torque" in metrics:
        refs.variable(("metrics", "torque"), metrics["torque"], "metrics.torque")
    return Scenario(file.path, data.get("title", file.path.stem), start_s, stop_s, step_s,
                    data["experiment"].get("mode", "sampled-data"), components, connections, record, design, events,
                    metrics, file)


def _with_experiment(file, values):
    """file with values set over its [experiment] table (keys checked against the schema's, by name)."""
    unknown = sorted(set(values) - set(schema.EXPERIMENT))
    if unknown:
        raise ScenarioError(f"--set experiment.{unknown[0]}: the experiment has no key {unknown[0]!r}; its keys: "
                            f"{', '.join(schema.EXPERIMENT)}")
    data = copy.deepcopy(file.data)
    data.setdefault("experiment", {}).update(values)
    return TomlFile(file.path, file.text, data, file.error_class, lines=file.lines)


def _times(file, exp):
    start_s = float(exp.get("start_s", 0.0))
    stop_s, step_s = float(exp["stop_s"]), float(exp["step_s"])
    if not stop_s > start_s:
        raise file.error(("experiment", "stop_s"), f"experiment.stop_s = {stop_s} must be greater than start_s = "
                                                   f"{start_s}")
    if not whole_steps(start_s, stop_s, step_s):
        raise file.error(("experiment", "stop_s"), f"stop_s - start_s = {stop_s - start_s} is not a whole number of "
                                                   f"steps of {step_s} s; change stop_s or step_s")
    return start_s, stop_s, step_s


def _components(file, tables, overrides):
    components = {}
    for name, table in tables.items():
        fmu = (file.path.parent / table["fmu"]).resolve()
        if not fmu.is_file():
            raise file.error(("components", name, "fmu"), f"components.{name}.fmu: file {fmu} not found; give a path "
                                                          "relative to the scenario file (run `pendubot build` if "
                                                          "fmus/ is empty)")
        components[name] = Component(name, fmu, table.get("values", {}))
    for key, value in (overrides or {}).items():
        inst, _, var = key.partition(".")
        if inst not in components or not var:
            raise ScenarioError(f"--set {key}: unknown component '{inst}'; components: {sorted(components)}")
        components[inst].values[var] = value
    return components


class _References:
    """Checks that names in the file refer to its components; errors point at the key path given."""

    def __init__(self, file, components):
        self.file, self.components = file, components

    def component(self, key_path, name, what):
        if name not in self.components:
            raise self.file.error(key_path, f"{what} = {name!r} is not a component; components: "
                                            f"{sorted(self.components)}")
        return name

    def variable(self, key_path, text, what):
        inst, _, var = text.partition(".")
        if inst not in self.components or not var:
            raise self.file.error(key_path, f"{what} {text!r} must be \"inst.variable\" with inst one of "
                                            f"{sorted(self.components)}")
        return inst, var

    def connection(self, i, text):
        m = CONNECTION.match(text)
        if not m:
            raise self.file.error(("connections", i), f"connection {text!r} is not of the form "
                                                      "\"inst.output -> inst.input\"")
        src = self.variable(("connections", i), f"{m.group(1)}.{m.group(2)}", f"connection {text!r}: source")
        dst = self.variable(("connections", i), f"{m.group(3)}.{m.group(4)}", f"connection {text!r}: target")
        return Connection(src, dst, text, ("connections", i))


def _event(refs, i, ev, start_s, stop_s):
    where, file = f"events[{i}]", refs.file
    var = refs.variable(("events", i, "variable"), ev["variable"], f"{where}.variable")
    if ("value" in ev) == ("add" in ev):
        raise file.error(("events", i), f"{where} needs exactly one of value = (set) or add = (offset on an input)")
    at_s, until_s = float(ev["at_s"]), ev.get("until_s")
    if not start_s <= at_s < stop_s:
        raise file.error(("events", i, "at_s"), f"{where}.at_s = {at_s:g} is outside the run [{start_s:g}, "
                                                f"{stop_s:g}) s: it would never happen; move it or the experiment's "
                                                "stop_s")
    if until_s is not None and not until_s > at_s:
        raise file.error(("events", i, "until_s"), f"{where}.until_s = {until_s:g} must be after at_s = {at_s:g}")
    return Event(at_s, var, ev.get("value"), ev.get("add"), None if until_s is None else float(until_s),
                 ("events", i))
