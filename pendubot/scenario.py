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
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

MODES = ("sampled-data", "jacobi")
TOP_LEVEL_KEYS = {"title", "description", "assumptions", "experiment", "components", "connections", "record",
                  "design", "events", "metrics"}
DESIGN_KEYS = {"lqr_component", "kalman_component", "lqr_Q", "lqr_R", "lqr_method", "Qn", "Rn", "Ts_s", "plant"}
CONNECTION = re.compile(r"^\s*([A-Za-z_][\w]*)\.([\w.\[\]]+)\s*->\s*([A-Za-z_][\w]*)\.([\w.\[\]]+)\s*$")


class ScenarioError(ValueError):
    """A mistake in a scenario file; the message names the file, the key and what to change."""


def locate(path, text, needle):
    """'file, line N' for the first line of text containing needle (tomllib gives no positions)."""
    for number, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return f"{path}, line {number}"
    return str(path)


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

    def where(self, needle):
        return locate(self.path, self.text, needle)

    def error(self, needle, message):
        return ScenarioError(f"{self.where(needle)}: {message}")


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
        raise probe.error(key, f"unknown top-level key '{key}'; allowed: {', '.join(sorted(TOP_LEVEL_KEYS))}")
    exp = _table(probe, data, "experiment", required=True)
    start_s = _number(probe, exp, "start_s", "experiment", default=0.0)
    stop_s = _number(probe, exp, "stop_s", "experiment")
    step_s = _number(probe, exp, "step_s", "experiment")
    if not step_s > 0:
        raise probe.error("step_s", f"experiment.step_s = {step_s} must be positive (seconds)")
    if not stop_s > start_s:
        raise probe.error("stop_s", f"experiment.stop_s = {stop_s} must be greater than start_s = {start_s}")
    steps = (stop_s - start_s) / step_s
    if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
        raise probe.error("stop_s", f"stop_s - start_s = {stop_s - start_s} is not a whole number of steps of "
                                    f"{step_s} s; change stop_s or step_s")
    mode = exp.get("mode", "sampled-data")
    if mode not in MODES:
        raise probe.error("mode", f"experiment.mode = {mode!r}; use one of {MODES}")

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
    unknown = set(design) - DESIGN_KEYS
    if unknown:
        key = sorted(unknown)[0]
        raise probe.error(key, f"design.{key} is not a design setting; allowed: {', '.join(sorted(DESIGN_KEYS))}")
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
        if ("value" in ev) == ("add" in ev):
            raise probe.error("at_s", f"{where} needs exactly one of value = (set) or add = (offset on an input)")
        events.append(Event(_number(probe, ev, "at_s", where), var, ev.get("value"), ev.get("add"),
                            ev.get("until_s")))

    metrics = dict(data.get("metrics", {}))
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
    if value is None:
        raise probe.error(f"[{where}]" if where == "experiment" else key, f"{where}.{key} is missing (seconds)")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise probe.error(key, f"{where}.{key} = {value!r} must be a finite number")
    return float(value)
