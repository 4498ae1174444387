"""Scenario files (TOML, data only): components, connections, experiment, recording, design, events, metrics.

    [experiment]            start_s, stop_s, step_s, mode = "sampled-data" | "jacobi"
    [components.NAME]       fmu = "path relative to this file"; [components.NAME.values] parameters/start values
    connections = ["plant.q1 -> noise.u1", ...]
    record = ["plant.q1", ...]             (default: every output of every component)
    [design]                optional: LQR weights, Qn, Rn -> K, Ad, Bd, M, P0 set on the named components
    [[events]]              at_s, optional until_s, variable = "inst.var", and value = x (set) or add = x (offset)
    [metrics]               plant = "inst", estimate = "inst", torque = "inst.var", balance_limit_rad

Every mistake raises ScenarioError naming the file, the key (and the line where it can be found) and what to do.
"""
import difflib
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

MODES = ("sampled-data", "jacobi")
TOP_LEVEL_KEYS = {"title", "description", "assumptions", "experiment", "components", "connections", "record",
                  "design", "events", "metrics"}
DESIGN_KEYS = {"lqr_component", "kalman_component", "lqr_Q", "lqr_R", "lqr_method", "Qn", "Rn", "Ts_s", "plant"}
EXPERIMENT_KEYS = {"start_s", "stop_s", "step_s", "mode"}
EVENT_KEYS = {"at_s", "until_s", "variable", "value", "add"}
METRICS_KEYS = {"plant", "estimate", "measured", "torque", "balance_limit_rad"}
CONNECTION = re.compile(r"^\s*([A-Za-z_][\w]*)\.([\w.\[\]]+)\s*->\s*([A-Za-z_][\w]*)\.([\w.\[\]]+)\s*$")


class ScenarioError(ValueError):
    """A mistake in a scenario file; the message names the file, the key and what to change."""


def locate(path, text, needle, section=None):
    """'file, line N' for the first line containing needle (tomllib gives no positions): within the [section]
    table when one is given (where a key of that name belongs), else anywhere."""
    lines = text.splitlines()
    start = 0
    if section:
        header = re.compile(rf"^\s*\[\[?\s*{re.escape(section)}\s*\]\]?\s*(#.*)?$")
        start = next((i for i, line in enumerate(lines) if header.match(line)), 0)
    for number, line in enumerate(lines[start:], start=start + 1):
        if needle in line:
            return f"{path}, line {number}"
    return str(path)


def unknown_key_message(where, key, allowed):
    """'<where>.<key> is unknown (did you mean ...?); allowed: ...'."""
    close = difflib.get_close_matches(key, sorted(allowed), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"{where}.{key} is unknown{hint}; allowed: {', '.join(sorted(allowed))}"


@dataclass
class Component:
    name: str
    fmu: Path
    values: dict = field(default_factory=dict)


@dataclass
class Connection:
    source: tuple  # (instance, variable)
    target: tuple
    text: str


@dataclass
class Event:
    at_s: float
    variable: tuple
    value: float = None
    add: float = None
    until_s: float = None


@dataclass
class Scenario:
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
    text: str = ""

    @property
    def steps(self):
        return int(round((self.stop_s - self.start_s) / self.step_s))

    def where(self, needle, section=None):
        return locate(self.path, self.text, needle, section)

    def error(self, needle, message, section=None):
        return ScenarioError(f"{self.where(needle, section)}: {message}")


def load_scenario(path, overrides=None):
    """Parse and check a scenario file. overrides: {"inst.var": value} applied over [components.*.values]."""
    path = Path(path)
    data, text = read_toml(path, ScenarioError, "`pendubot list` shows the shipped scenarios")
    return scenario_from_dict(data, path, text, overrides)


def read_toml(path, error, hint):
    """(data, text) of a TOML file; a missing file or a syntax error raises `error` naming the file."""
    if not path.is_file():
        raise error(f"file {path} not found; {hint}")
    text = path.read_text()
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML ({exc})") from None


def scenario_from_dict(data, path, text="", overrides=None):
    path = Path(path)
    probe = Scenario(path, "", 0, 0, 0, "", {}, [], [], {}, [], {}, text)
    unknown = set(data) - TOP_LEVEL_KEYS
    if unknown:
        key = sorted(unknown)[0]
        raise probe.error(key, "top-level key " + unknown_key_message("", key, TOP_LEVEL_KEYS)[1:])
    exp = _table(probe, data, "experiment", required=True)
    for key in sorted(set(exp) - EXPERIMENT_KEYS):
        raise probe.error(key, unknown_key_message("experiment", key, EXPERIMENT_KEYS), "experiment")
    start_s = _number(probe, exp, "start_s", "experiment", default=0.0)
    stop_s = _number(probe, exp, "stop_s", "experiment")
    step_s = _number(probe, exp, "step_s", "experiment")
    if not step_s > 0:
        raise probe.error("step_s", f"experiment.step_s = {step_s} must be positive (seconds)", "experiment")
    if not stop_s > start_s:
        raise probe.error("stop_s", f"experiment.stop_s = {stop_s} must be greater than start_s = {start_s}",
                          "experiment")
    steps = (stop_s - start_s) / step_s
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise probe.error("stop_s", f"stop_s - start_s = {stop_s - start_s} is not a whole number of steps of "
                                    f"{step_s} s; change stop_s or step_s", "experiment")
    mode = exp.get("mode", "sampled-data")
    if mode not in MODES:
        raise probe.error("mode", f"experiment.mode = {mode!r}; use one of {MODES}", "experiment")

    components = {}
    for name, table in _table(probe, data, "components", required=True).items():
        if not isinstance(table, dict) or "fmu" not in table:
            raise probe.error(f"components.{name}", f"[components.{name}] needs fmu = \"path/to/file.fmu\"")
        extra = set(table) - {"fmu", "values"}
        if extra:
            hint = (" (top-level keys such as connections must come before the first [table] header)"
                    if extra & TOP_LEVEL_KEYS else "")
            raise probe.error(f"components.{name}", f"[components.{name}] has unknown key(s) {sorted(extra)}; "
                                                     f"use fmu and values{hint}")
        fmu = (path.parent / table["fmu"]).resolve()
        if not fmu.is_file():
            raise probe.error(table["fmu"], f"components.{name}.fmu: file {fmu} not found; give a path relative "
                                            f"to the scenario file (run `pendubot build` if fmus/ is empty)")
        values = dict(table.get("values", {}))
        components[name] = Component(name, fmu, values)

    for key, value in (overrides or {}).items():
        inst, _, var = key.partition(".")
        if inst not in components or not var:
            raise ScenarioError(f"--set {key}: unknown component '{inst}'; components: {sorted(components)}")
        components[inst].values[var] = value

    connections = []
    for text_c in data.get("connections", []):
        m = CONNECTION.match(str(text_c))
        if not m:
            raise probe.error(str(text_c), f"connection {text_c!r} is not of the form \"inst.output -> inst.input\"")
        src, dst = (m.group(1), m.group(2)), (m.group(3), m.group(4))
        for inst in (src[0], dst[0]):
            if inst not in components:
                raise probe.error(str(text_c), f"connection {text_c!r}: unknown component '{inst}'; "
                                               f"components: {sorted(components)}")
        connections.append(Connection(src, dst, str(text_c)))

    record = [tuple(r.split(".", 1)) for r in data.get("record", [])]
    for r in record:
        if len(r) != 2 or r[0] not in components:
            raise probe.error(".".join(r), f"record entry {'.'.join(r)!r} must be \"inst.variable\" with inst one of "
                                           f"{sorted(components)}")

    design = dict(data.get("design", {}))
    for key in sorted(set(design) - DESIGN_KEYS):
        raise probe.error(key, unknown_key_message("design", key, DESIGN_KEYS), "design")
    for key in ("lqr_component", "kalman_component"):
        if key in design and design[key] not in components:
            raise probe.error(key, f"design.{key} = {design[key]!r} is not a component")

    events = []
    for i, ev in enumerate(data.get("events", [])):
        where = f"events[{i}]"
        var = tuple(str(ev.get("variable", "")).split(".", 1))
        if len(var) != 2 or var[0] not in components:
            raise probe.error("variable", f"{where}.variable must be \"inst.variable\" with inst one of "
                                          f"{sorted(components)}")
        for key in sorted(set(ev) - EVENT_KEYS):
            raise probe.error(key, unknown_key_message(where, key, EVENT_KEYS), "events")
        if ("value" in ev) == ("add" in ev):
            raise probe.error("at_s", f"{where} needs exactly one of value = (set) or add = (offset on an input)")
        at_s = _number(probe, ev, "at_s", where)
        until_s = None if ev.get("until_s") is None else _number(probe, ev, "until_s", where)
        if not start_s <= at_s < stop_s:
            raise probe.error("at_s", f"{where}.at_s = {at_s:g} is outside the run [{start_s:g}, {stop_s:g}) s: it "
                                      "would never happen; move it or the experiment's stop_s", "events")
        if until_s is not None and not until_s > at_s:
            raise probe.error("until_s", f"{where}.until_s = {until_s:g} must be after at_s = {at_s:g}", "events")
        events.append(Event(at_s, var, ev.get("value"), ev.get("add"), until_s))

    metrics = dict(data.get("metrics", {}))
    for key in sorted(set(metrics) - METRICS_KEYS):
        raise probe.error(key, unknown_key_message("metrics", key, METRICS_KEYS), "metrics")
    for key in ("plant", "estimate"):
        if key in metrics and metrics[key] not in components:
            raise probe.error(key, f"metrics.{key} = {metrics[key]!r} is not a component")

    return Scenario(path, data.get("title", path.stem), start_s, stop_s, step_s, mode, components, connections,
                    record, design, events, metrics, text)


def _table(probe, data, key, required=False):
    value = data.get(key)
    if value is None:
        if required:
            raise ScenarioError(f"{probe.path}: missing [{key}] table")
        return {}
    if not isinstance(value, dict):
        raise probe.error(key, f"'{key}' must be a table ([{key}])")
    return value


def _number(probe, table, key, where, default=None):
    value = table.get(key, default)
    section = "experiment" if where == "experiment" else None
    if value is None:
        raise probe.error(f"[{where}]" if where == "experiment" else key, f"{where}.{key} is missing (seconds)")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise probe.error(key, f"{where}.{key} = {value!r} must be a finite number", section)
    return float(value)
