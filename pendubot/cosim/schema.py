"""The keys of scenario and sweep files, in one declarative table: which keys each table takes, their types and
simple bounds. `check` applies it before a file is interpreted: an unknown key is an error with "did you mean",
a value of the wrong type names its key, its line and the type wanted. What needs more than one key (a step that
divides the horizon, an event inside the run, a variable the FMU has) is checked by the readers afterwards.
"""
import difflib
import math
from dataclasses import dataclass

from pendubot.cosim.algorithms import ALGORITHMS
from pendubot.cosim.toml_file import key_name
from pendubot.sources.dynamics import PAPER_PARAMETERS, POSITIVE_PARAMETERS

MODES = tuple(ALGORITHMS)   # experiment.mode: the names of the co-simulation algorithms
COMBINE = ("product", "zip", "one_at_a_time")
OPS = ("set", "add", "scale")
PLOT_KINDS = ("vs_axis", "region", "mismatch", "pareto")
DISTRIBUTIONS = {  # name -> allowed parameter sets (one of them)
    "uniform": ({"low", "high"}, {"relative"}),
    "normal": ({"mean", "std"}, {"std"}, {"relative_std"}, {"mean", "relative_std"}),
    "lognormal": ({"sigma"}, {"median", "sigma"}),
    "choice": ({"values"},),
}
KINDS = {"number": "a finite number", "integer": "an integer", "boolean": "true or false", "string": "a string",
         "table": "a table", "list": "a list", "any": "a value"}


@dataclass(frozen=True)
class Key:
    """One key: its kind (or a tuple of kinds it may have), and what a table or list holds."""
    kind: object
    required: bool = False
    choices: tuple = ()
    minimum: float = None       # number or integer: value >= minimum
    positive: bool = False      # number: value > 0
    unit: str = ""
    keys: dict = None           # a table with fixed keys: {name: Key}
    each: "Key" = None          # the entries of a list, or the values of a table whose keys the user names

    def kinds(self):
        return self.kind if isinstance(self.kind, tuple) else (self.kind,)


def _strings():
    return Key("list", each=Key("string"))


def _string_or_strings(**kw):
    return Key(("string", "list"), each=Key("string"), **kw)


SECONDS = {"unit": "s"}
EXPERIMENT = {"start_s": Key("number", **SECONDS), "stop_s": Key("number", required=True, **SECONDS),
              "step_s": Key("number", required=True, positive=True, **SECONDS), "mode": Key("string", choices=MODES)}
COMPONENT = {"fmu": Key("string", required=True), "values": Key("table", each=Key("any"))}
WEIGHTS = Key(("number", "list"))    # a scalar, a diagonal or a matrix; the design checks the shape
DESIGN = {"lqr_component": Key("string"), "kalman_component": Key("string"), "supervisor_component": Key("string"),
          "lqr_Q": WEIGHTS, "lqr_R": WEIGHTS,
          "lqr_method": Key("string", choices=("continuous", "discrete")), "Qn": WEIGHTS, "Rn": WEIGHTS,
          "Ts_s": Key("number", positive=True, **SECONDS),
          "plant": Key("table", keys={name: Key("number", positive=name in POSITIVE_PARAMETERS)
                                      for name in (*PAPER_PARAMETERS, "b1", "b2")})}
EVENT = {"at_s": Key("number", required=True, **SECONDS), "until_s": Key("number", **SECONDS),
         "variable": Key("string", required=True), "value": Key(("number", "boolean")), "add": Key("number")}
METRICS = {"plant": Key("string"), "estimate": Key("string"), "measured": Key("string"), "torque": Key("string"),
           "balance_limit_rad": Key("number", positive=True), "supervisor": Key("string"),
           "settle_s": Key("number", positive=True), "settle_tolerance_rad": Key("number", positive=True)}
SCENARIO = {"title": Key("string"), "description": Key("string"), "assumptions": _string_or_strings(),
            "experiment": Key("table", required=True, keys=EXPERIMENT),
            "components": Key("table", required=True, each=Key("table", keys=COMPONENT)),
            "connections": _strings(), "record": _strings(), "design": Key("table", keys=DESIGN),
            "events": Key("list", each=Key("table", keys=EVENT)), "metrics": Key("table", keys=METRICS)}

AXIS = {"values": Key("list"), "linspace": Key("list"), "logspace": Key("list"), "set": _string_or_strings(),
        "op": Key("string", choices=OPS), "origin": Key("number"), "labels": _strings(), "default": Key("any")}
DISTRIBUTION = {"distribution": Key("string", required=True, choices=tuple(sorted(DISTRIBUTIONS))),
                **{p: Key("number") for p in ("low", "high", "mean", "median")},
                **{p: Key("number", minimum=0) for p in ("relative", "std", "relative_std", "sigma")},
                "values": Key("list")}
MONTE_CARLO = {"runs": Key("integer", required=True, minimum=1), "seeds": _string_or_strings(),
               "parameters": Key("table", each=Key("table", keys=DISTRIBUTION)),
               "common_random_numbers": Key("boolean")}
PLOT = {"kind": Key("string", choices=PLOT_KINDS), "x": Key("string"), "axes": _strings(),
        "parameters": _strings(), "metrics": _strings(), "log_x": Key("boolean"), "log_y": Key("boolean"),
        "bin_width": Key("number", positive=True), "title": Key("string"), "file": Key("string")}
REPORT = {"group_by": _strings(), "metrics": _strings(), "labels": Key("table", each=Key("string")),
          "plots": Key("list", each=Key("table", keys=PLOT))}
SWEEP = {"title": Key("string"), "description": Key("string"), "base": _string_or_strings(required=True),
         "seed": Key("integer", minimum=0), "timeout_s": Key("number", positive=True, **SECONDS),
         "timeseries": Key("boolean"), "combine": Key("string", choices=COMBINE),
         "experiment": Key("table", keys={"stop_s": Key("number", positive=True, **SECONDS)}),
         "axes": Key("table", each=Key(("list", "table"), keys=AXIS)),
         "monte_carlo": Key("table", keys=MONTE_CARLO), "report": Key("table", keys=REPORT)}


def unknown_key_message(where, key, allowed):
    """'<where>.<key> is unknown (did you mean ...?); allowed: ...'."""
    close = difflib.get_close_matches(key, sorted(allowed), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    name = f"{where}.{key}" if where else f"top-level key {key}"
    return f"{name} is unknown{hint}; allowed: {', '.join(sorted(allowed))}"


def check(file, keys):
    """Check file.data (a TomlFile's) against a top-level table of keys; raises file.error at the first problem."""
    _check_table(file, (), file.data, keys, top=keys)


def _check_table(file, path, table, keys, top):
    where = key_name(path)
    for key in table:
        if key not in keys:
            hint = (f" (top-level keys such as {key} must come before the first [table] header)"
                    if path and key in top else "")
            raise file.error(path + (key,), unknown_key_message(where, key, keys) + hint)
    for key, spec in keys.items():
        if key in table:
            _check_value(file, path + (key,), table[key], spec, top)
        elif spec.required:
            raise file.error(path, f"{key_name(path + (key,))} is missing{_unit(spec)}"
                             + (f"; give a [{key}] table" if spec.kinds() == ("table",) else ""))


def _check_value(file, path, value, spec, top):
    name = key_name(path)
    kind = next((k for k in spec.kinds() if is_kind(value, k)), None)
    if kind is None:
        wanted = " or ".join(KINDS[k] for k in spec.kinds())
        raise file.error(path, f"{name} = {_short(value)} must be {wanted}{_unit(spec)}")
    if spec.choices and value not in spec.choices:
        raise file.error(path, f"{name} = {value!r} is not known; use one of {', '.join(map(repr, spec.choices))}")
    if spec.positive and not value > 0:
        raise file.error(path, f"{name} = {value!r} must be positive{_unit(spec)}")
    if spec.minimum is not None and not value >= spec.minimum:
        raise file.error(path, f"{name} = {value!r} must be >= {spec.minimum:g}")
    if kind == "table" and spec.keys is not None:
        _check_table(file, path, value, spec.keys, top)
    elif kind == "table" and spec.each is not None:
        for key, inner in value.items():
            _check_value(file, path + (key,), inner, spec.each, top)
    elif kind == "list" and spec.each is not None:
        for index, inner in enumerate(value):
            _check_value(file, path + (index,), inner, spec.each, top)


def is_kind(value, kind):
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, {"boolean": bool, "string": str, "table": dict, "list": list}.get(kind, object))


def _unit(spec):
    return f" ({spec.unit})" if spec.unit else ""


def _short(value):
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
