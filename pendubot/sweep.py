"""Scenario sweeps: a base scenario plus axes (grids, Monte Carlo), run in parallel, one Parquet row per run.

    pendubot sweep scenarios/sweeps/noise_lqr_vs_lqg.toml [--workers N] [--dask ADDRESS|local] [--out DIR] [--resume]

Sweep file (TOML, data only; paths are relative to the sweep file):

    title = "..."
    base = "../lqg.toml"            # or a list of scenarios: an axis over the scenario (column "base" = file stem)
    seed = 2026                     # sweep seed: every random input of every run is derived from it
    timeout_s = 120                 # per-run wall-time limit; a run over it is recorded as failed ("timeout")
    timeseries = false              # also keep each run's time series (timeseries/<run_id>.parquet)
    combine = "product"             # how the axes combine: product | zip | one_at_a_time

    [experiment]
    stop_s = 2.0                    # optional: every run stops here instead of at the base's stop_s

    [axes]
    "noise.seed" = [1, 2, 3]        # short form: the axis is named after its one target
    [axes.q1_offset_rad]            # long form
    values = [-0.02, 0.0, 0.02]     # or linspace = [start, stop, n], or logspace = [start_exp, stop_exp, n]
    set = "plant.q1_0"              # a target or a list of targets; each gets the same value
    op = "add"                      # set (default): target = value; add: origin + value; scale: origin * value
    origin = 1.5707963267948966     # default: the target's nominal value (the base scenario's, else the FMU start)
    labels = ["a", "b", "c"]        # optional names for the values (the axis column then holds the name)
    default = 0.0                   # one_at_a_time: the value held while another axis varies

    [monte_carlo]
    runs = 50                       # draws per grid point and base
    seeds = ["noise.seed"]          # Integer parameters that get a fresh seed per draw
    common_random_numbers = true    # draw d has the same seeds and parameter values at every grid point and base
    [monte_carlo.parameters]
    "plant.m1" = { distribution = "uniform", relative = 0.25 }     # nominal * (1 + U(-0.25, 0.25))
    "plant.I1" = { distribution = "normal", relative_std = 0.05 }  # also: low/high, mean/std, lognormal, choice

    [report]                        # optional: summary table and plots (pendubot.sweep_plots)
    group_by = ["base", "noise_variance"]
    metrics = ["rms_u", "integral_u2"]
    labels = { lqg = "LQG (Kalman + LQR)" }
    [[report.plots]]
    kind = "vs_axis"                # vs_axis | region | mismatch; see pendubot/sweep_plots.py

Targets: "inst.var" (a parameter or start value of a component of the base scenario); "design.KEY" with KEY one of
lqr_Q, lqr_R, lqr_method, Qn, Rn, Ts_s (K and the Kalman parameters are recomputed with python-control for every
run); "design.plant.NAME" (the model the controller is designed for). A plant parameter varied while [design].plant
stays as it is, is a model mismatch: the controller stays designed for the nominal plant.

Runs are listed in a fixed order (bases, then grid points, then draws); each has a stable run_id, a hash of its base
scenario (path and text) and of everything the sweep sets. Seeds and parameter draws come from numpy SeedSequences
keyed by (sweep seed, draw index, target name), so they do not depend on the worker count or the backend, and
adding a target or a grid value never changes the others' draws.

Results: out/parts/*.parquet, written as runs finish (at least once a second), consolidated at the end into
out/results.parquet (atomically), one row per run: run_id, index, base, base_file, draw, seed, axis.*, set.*,
design.*, status ("ok" | "failed"), success (ok and stayed balanced), error_kind (timeout | diverged | fmu_error |
crash | exception), error, metric.*, steps, wall_s, cpu_s, worker, worker_peak_rss_mb, warnings, finished_at.
Every column except wall_s, cpu_s, worker, worker_peak_rss_mb and finished_at is the same for any worker count or
backend. A failed run (an FMU error, a diverged state, a timeout, a crashed worker, any Python exception) is recorded
with its error and never stops the others. --resume skips every run_id already in parts/, except runs whose
worker died (error_kind "crash"), which it tries again.

Execution: the submitting process checks everything and computes each distinct design once (python-control);
workers (a local process pool, or Dask distributed) only load the scenario, set the values and run the master.
"""
import argparse
import difflib
import hashlib
import itertools
import json
import math
import os
import socket
import sys
import threading
import time
import uuid
import warnings as _warnings
import zlib
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from pendubot import DATA_ROOT
from pendubot.atomic import replacing
from pendubot.master import bound_problem
from pendubot.provenance import provenance
from pendubot import schema
from pendubot.scenario import ScenarioError, load_scenario, scenario_from_file, whole_steps
from pendubot.schema import is_kind
from pendubot.toml_file import TomlFile, key_name

DESIGN_TARGETS = set(schema.DESIGN) - {"lqr_component", "kalman_component", "plant"}
NEEDS_LQR = {"lqr_Q", "lqr_R", "lqr_method"}
NEEDS_KALMAN = {"Qn", "Rn"}
DEFAULT_TIMEOUT_S = 120.0
SEED_MODULUS = 2 ** 31 - 1   # FMI Integer is 32-bit signed
NONDETERMINISTIC_COLUMNS = ("wall_s", "cpu_s", "worker", "worker_peak_rss_mb", "finished_at")


class SweepError(ValueError):
    """A mistake in a sweep file or its use; the message names the file, the key and what to change."""


# ---------------------------------------------------------------------------------------------------------------
# the sweep file
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class Axis:
    name: str
    targets: list
    values: list
    op: str = "set"
    origin: float = None
    labels: list = None
    default: object = None

    def label(self, i):
        return self.labels[i] if self.labels else _row_value(self.values[i])


@dataclass
class Distribution:
    target: str
    kind: str
    params: dict


@dataclass
class Sweep:
    file: TomlFile
    title: str
    bases: list                 # [(text as written, resolved Path)]
    seed: int = 0
    timeout_s: float = DEFAULT_TIMEOUT_S
    timeseries: bool = False
    combine: str = "product"
    stop_s: float = None
    axes: list = field(default_factory=list)
    mc_runs: int = 0            # 0: no [monte_carlo]
    seed_targets: list = field(default_factory=list)
    distributions: list = field(default_factory=list)
    common_random_numbers: bool = True
    report: dict = field(default_factory=dict)
    scenarios: dict = field(default_factory=dict)   # base name -> loaded Scenario (for nominal values and checks)
    target_keys: dict = field(default_factory=dict)  # target -> where it is written (a key path of the file)
    duplicates: int = 0         # identical runs listed once (set by expand)

    @property
    def path(self):
        return self.file.path

    def error(self, key_path, message):
        return self.file.error(key_path, message)

    def target_error(self, target, message):
        return self.file.error(self.target_keys.get(target, ()), message)

    @property
    def base_names(self):
        return [Path(text).stem for text, _ in self.bases]

    def meta(self):
        """What sweep_plots and a later reader need to know about the sweep, JSON-friendly."""
        return {"title": self.title, "file": str(self.path), "seed": self.seed, "combine": self.combine,
                "bases": self.base_names, "monte_carlo_runs": self.mc_runs,
                "axes": [{"name": a.name, "targets": a.targets, "op": a.op, "origin": a.origin,
                          "values": [_row_value(v) for v in a.values], "labels": a.labels,
                          "default": _row_value(a.default) if a.default is not None else None} for a in self.axes],
                "parameters": [{"target": d.target, "distribution": d.kind, **d.params,
                                "nominal": {name: _target_info(self, sc, name, d.target)["nominal"]
                                            for name, sc in self.scenarios.items()}}
                               for d in self.distributions],
                "seeds": self.seed_targets, "report": self.report}


def load_sweep(path):
    """Parse and check a sweep file (and load its base scenarios). Raises SweepError naming the file and key."""
    file = TomlFile.read(path, SweepError, "the shipped sweeps are in scenarios/sweeps/")
    file.path = file.path.resolve()
    schema.check(file, schema.SWEEP)
    data = file.data
    sweep = Sweep(file=file, title=data.get("title", file.path.stem), bases=[])
    base = data["base"]
    for i, text_b in enumerate([base] if isinstance(base, str) else base):
        key = ("base",) if isinstance(base, str) else ("base", i)
        resolved = (file.path.parent / text_b).resolve()
        if not resolved.is_file():
            raise file.error(key, f"base scenario {text_b!r} not found (looked for {resolved}); give a path "
                                  "relative to the sweep file")
        try:
            scenario = load_scenario(resolved)
        except ScenarioError as exc:
            raise file.error(key, f"base scenario {text_b!r} has a mistake: {exc}") from None
        if Path(text_b).stem in sweep.scenarios:
            raise file.error(key, f"base lists two scenarios with the file name {Path(text_b).stem!r}; rename one")
        sweep.bases.append((text_b, resolved))
        sweep.scenarios[Path(text_b).stem] = scenario
    if not sweep.bases:
        raise file.error(("base",), "base = [] lists no scenario; give a scenario file or a list of them")

    sweep.seed = data.get("seed", 0)
    sweep.timeout_s = float(data.get("timeout_s", DEFAULT_TIMEOUT_S))
    sweep.timeseries = data.get("timeseries", False)
    sweep.combine = data.get("combine", "product")
    stop_s = data.get("experiment", {}).get("stop_s")
    if stop_s is not None:
        sweep.stop_s = float(stop_s)
        for name, sc in sweep.scenarios.items():
            if not whole_steps(sc.start_s, sweep.stop_s, sc.step_s):
                raise file.error(("experiment", "stop_s"), f"experiment.stop_s = {sweep.stop_s} is not a whole number "
                                                           f"of steps of {sc.step_s} s after start_s = {sc.start_s} "
                                                           f"in base {name}")

    for name, spec in data.get("axes", {}).items():
        sweep.axes.append(_parse_axis(sweep, name, spec))
    if sweep.combine == "zip" and len({len(a.values) for a in sweep.axes}) > 1:
        raise file.error(("combine",), "combine = \"zip\" needs axes of equal length; lengths: "
                                       + ", ".join(f"{a.name}: {len(a.values)}" for a in sweep.axes))
    if sweep.combine == "one_at_a_time":
        for a in sweep.axes:
            if a.default is None:
                raise file.error(("axes", a.name), f"axis {a.name}: combine = \"one_at_a_time\" needs default = (the "
                                                   "value held while another axis varies)")

    mc = data.get("monte_carlo")
    if mc is not None:
        sweep.mc_runs = mc["runs"]
        seeds = mc.get("seeds", [])
        for i, target in enumerate([seeds] if isinstance(seeds, str) else seeds):
            key = ("monte_carlo", "seeds") + (() if isinstance(seeds, str) else (i,))
            sweep.seed_targets.append(_check_target_syntax(sweep, target, key))
        sweep.common_random_numbers = mc.get("common_random_numbers", True)
        for target, spec in mc.get("parameters", {}).items():
            sweep.distributions.append(_parse_distribution(sweep, target, spec))
        if not sweep.seed_targets and not sweep.distributions:
            raise file.error(("monte_carlo",), "[monte_carlo] needs seeds = [...] or [monte_carlo.parameters]: "
                                               "otherwise every draw is the same run")

    sweep.report = data.get("report", {})
    _check_report(sweep)
    _check_targets(sweep)
    return sweep


def _parse_axis(sweep, name, spec):
    key = ("axes", name)
    if isinstance(spec, list):
        spec = {"values": spec, "set": name}
    given = [k for k in ("values", "linspace", "logspace") if k in spec]
    if len(given) != 1:
        raise sweep.error(key, f"axis {name}: give exactly one of values = [...], linspace = [start, stop, n], "
                               "logspace = [start_exp, stop_exp, n]")
    if given[0] == "values":
        values = spec["values"]
        if not values:
            raise sweep.error(key, f"axis {name}: values must be a non-empty list")
    else:
        triple = spec[given[0]]
        if (len(triple) != 3 or not all(is_kind(v, "number") for v in triple) or not is_kind(triple[2], "integer")
                or triple[2] < 1):
            raise sweep.error(key + (given[0],), f"axis {name}: {given[0]} = [start, stop, n] with numbers and an "
                                                 "integer n >= 1")
        import numpy as np
        fn = np.linspace if given[0] == "linspace" else np.logspace
        values = [float(f"{v:.12g}") for v in fn(triple[0], triple[1], triple[2])]   # 0.03, not 0.030000000000000002
    numeric = all(is_kind(v, "number") for v in values)
    if numeric and any(isinstance(v, float) for v in values):
        values = [float(v) for v in values]
    targets = spec.get("set", name)
    many = isinstance(targets, list)
    if many and not targets:
        raise sweep.error(key + ("set",), f"axis {name}: set = [] names no target; give \"inst.var\" or a list")
    targets = [_check_target_syntax(sweep, t, key + (("set", i) if many else ()))
               for i, t in enumerate(targets if many else [targets])]
    op = spec.get("op", "set")
    origin = spec.get("origin")
    if origin is not None and op == "set":
        raise sweep.error(key + ("origin",), f"axis {name}: origin needs op = \"add\" or \"scale\"")
    if op != "set" and not numeric:
        raise sweep.error(key, f"axis {name}: op = {op!r} needs numeric values")
    labels = spec.get("labels")
    if labels is not None and (len(labels) != len(values) or len(set(labels)) != len(labels)):
        raise sweep.error(key + ("labels",), f"axis {name}: labels must be {len(values)} distinct strings, one per "
                                             "value")
    default = spec.get("default")
    if default is not None and default not in values:
        raise sweep.error(key + ("default",), f"axis {name}: default = {default!r} must be one of its values")
    if len({json.dumps(v) for v in values}) != len(values):
        raise sweep.error(key, f"axis {name}: a value is listed twice; give each value once")
    return Axis(name, targets, values, op, origin, labels, default)


def _parse_distribution(sweep, target, spec):
    key = ("monte_carlo", "parameters", target)
    target = _check_target_syntax(sweep, target, key)
    where = f"monte_carlo.parameters.{target}"
    kind = spec["distribution"]
    params = {k: v for k, v in spec.items() if k != "distribution"}
    if set(params) not in schema.DISTRIBUTIONS[kind]:
        allowed = " or ".join("{" + ", ".join(sorted(s)) + "}" for s in schema.DISTRIBUTIONS[kind])
        raise sweep.error(key, f"{where}: a {kind} distribution takes {allowed}, not {sorted(params)}")
    if "values" in params and not params["values"]:
        raise sweep.error(key + ("values",), f"{where}.values must be a non-empty list")
    if kind == "uniform" and "low" in params and not params["low"] < params["high"]:
        raise sweep.error(key, f"{where}: low must be below high")
    if kind == "uniform" and "relative" in params and not params["relative"] < 1:
        raise sweep.error(key + ("relative",), f"{where}.relative = {params['relative']} must be < 1 (a fraction "
                                               "of the nominal value, e.g. 0.25 for plus or minus 25 percent)")
    return Distribution(target, kind, params)


def _check_report(sweep):
    """Plots name axes and parameters of this sweep (checked now, not after the runs)."""
    known = {"axes": [a.name for a in sweep.axes], "parameters": [d.target for d in sweep.distributions]}
    for i, plot in enumerate(sweep.report.get("plots", [])):
        named = [(("x",), plot["x"], "axes")] if "x" in plot else []
        named += [((key, j), name, key) for key in known for j, name in enumerate(plot.get(key, []))]
        for key, name, kind in named:
            if name not in known[kind]:
                raise sweep.error(("report", "plots", i) + key, f"report.plots[{i}] names {name!r}, not one of this "
                                                                f"sweep's {kind}: {known[kind]}")


def _check_target_syntax(sweep, target, key):
    where = key_name(key)
    sweep.target_keys.setdefault(target, key)
    if target.startswith("design."):
        name = target[len("design."):]
        if name.startswith("plant."):
            allowed = set(schema.DESIGN["plant"].keys)
            if name[len("plant."):] not in allowed:
                raise sweep.error(key, f"{where}: {target}: design.plant takes {sorted(allowed)}")
        elif name not in DESIGN_TARGETS:
            raise sweep.error(key, f"{where}: {target} is not a design setting a sweep can vary; use "
                                   f"design.{{{', '.join(sorted(DESIGN_TARGETS))}}} or design.plant.NAME")
        return target
    inst, _, var = target.partition(".")
    if not inst or not var:
        raise sweep.error(key, f"{where}: {target!r} must be \"inst.var\", \"design.KEY\" or \"design.plant.NAME\"")
    return target


def _check_targets(sweep):
    """Every target exists in every base scenario (seeds: in at least one) and has a usable nominal value."""
    seen = {}
    for key, target in ([(("axes", a.name), t) for a in sweep.axes for t in a.targets]
                        + [(("monte_carlo", "parameters", d.target), d.target) for d in sweep.distributions]):
        if target in seen:
            raise sweep.target_error(target, f"{key_name(key)}: {target} is already set by {key_name(seen[target])};"
                                             " set each target once")
        seen[target] = key
        for name, sc in sweep.scenarios.items():
            _target_info(sweep, sc, name, target)
    for target in sweep.seed_targets:
        if target in seen:
            raise sweep.target_error(target, f"monte_carlo.seeds: {target} is already set by "
                                             f"{key_name(seen[target])}")
        infos = [_target_info(sweep, sc, name, target, optional=True) for name, sc in sweep.scenarios.items()]
        if not any(infos):
            raise sweep.target_error(target, f"monte_carlo.seeds: no base scenario has a component "
                                             f"{target.split('.')[0]!r}")
        for info in infos:
            if info and info["type"] not in ("Integer", "Enumeration"):
                raise sweep.target_error(target, f"monte_carlo.seeds: {target} is {info['type']}, a seed must be "
                                                 "Integer")


def _target_info(sweep, scenario, base_name, target, optional=False):
    """{'type', 'nominal'} of a target in a base; None if optional and its component is missing."""
    where = key_name(sweep.target_keys.get(target, ()))
    if target.startswith("design."):
        key = target[len("design."):]
        d = scenario.design
        if key in NEEDS_LQR and "lqr_component" not in d:
            raise sweep.target_error(target, f"{where}: {target}: base {base_name} has no design.lqr_component, so "
                                             "its LQR weights are not designed; remove the base or the target")
        if key in NEEDS_KALMAN and "kalman_component" not in d:
            raise sweep.target_error(target, f"{where}: {target}: base {base_name} has no design.kalman_component; "
                                             "remove the base or the target")
        if key.startswith("plant."):
            from plant_src.pendubot_dynamics import PAPER_PARAMETERS
            if not d:
                raise sweep.target_error(target, f"{where}: {target}: base {base_name} has no [design] block")
            name = key[len("plant."):]
            return {"type": "Real", "nominal": float(d.get("plant", {}).get(name, PAPER_PARAMETERS.get(name, 0.0)))}
        from pendubot import design as design_mod
        defaults = {"lqr_Q": list(design_mod.PAPER_LQR_Q.diagonal()), "lqr_R": 1.0, "lqr_method": "continuous",
                    "Qn": list(design_mod.PAPER_QN.diagonal()), "Rn": list(design_mod.PAPER_RN_FOR_L.diagonal()),
                    "Ts_s": scenario.step_s}
        return {"type": "design", "nominal": d.get(key, defaults[key])}
    inst, _, var = target.partition(".")
    if inst not in scenario.components:
        if optional:
            return None
        raise sweep.target_error(target, f"{where}: {target}: base {base_name} has no component {inst!r}; its "
                                         f"components: {sorted(scenario.components)}")
    variables = _fmu_variables(scenario.components[inst].fmu)
    if var not in variables:
        close = [n for n in variables if n.lower() == var.lower()] or difflib.get_close_matches(var, list(variables),
                                                                                                 n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise sweep.target_error(target, f"{where}: {target}: component {inst} ({scenario.components[inst].fmu.name})"
                                         f" has no variable {var!r}{hint}")
    v = variables[var]
    if v["causality"] not in ("parameter", "input"):
        raise sweep.target_error(target, f"{where}: {target} is {v['causality']}; a sweep sets parameters and "
                                         "inputs only")
    nominal = scenario.components[inst].values.get(var, v["start"])
    return {"type": v["type"], "nominal": nominal, "variable": v["variable"]}


_FMU_VARIABLES = {}


def _fmu_variables(fmu_path):
    key = str(fmu_path)
    if key not in _FMU_VARIABLES:
        from fmpy import read_model_description
        md = read_model_description(key)
        out = {}
        for v in md.modelVariables:
            start = v.start
            if start is not None:
                start = {"Real": float, "Integer": int, "Enumeration": int,
                         "Boolean": lambda s: s in ("true", "1", True)}.get(v.type, str)(start)
            out[v.name] = {"type": v.type, "causality": v.causality, "start": start, "variable": v}
        _FMU_VARIABLES[key] = out
    return _FMU_VARIABLES[key]


# ---------------------------------------------------------------------------------------------------------------
# expanding the axes into runs
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class RunSpec:
    """One run of a sweep: everything a worker needs, small and picklable."""
    index: int
    run_id: str
    base: str                   # base scenario file stem
    base_file: str              # as written in the sweep file
    base_ref: tuple             # ("root", path inside the project) or ("abs", absolute path): resolved on the worker
    overrides: dict             # "inst.var" -> value
    design: dict                # design key ("lqr_Q", "plant.m1", ...) -> value
    axes: dict                  # axis name -> value or label (as it goes into the row)
    draw: int = None
    seed: int = None
    stop_s: float = None
    timeout_s: float = None
    timeseries: bool = False
    designed: dict = None       # {inst: {parameter: value}} from the [design] block, set by check_runs

    def inputs(self):
        row = {"run_id": self.run_id, "index": self.index, "base": self.base, "base_file": self.base_file,
               "draw": self.draw, "seed": self.seed}
        row.update({f"axis.{k}": v for k, v in self.axes.items()})
        row.update({f"set.{k}": v for k, v in self.overrides.items()})
        row.update({f"design.{k}": _row_value(v) for k, v in self.design.items()})
        return row


def expand(sweep):
    """The sweep's runs in their fixed order: for each base, each grid point, each Monte Carlo draw.
    Identical runs (same base and settings, e.g. Monte Carlo draws of a base without a seeded component) are
    listed once."""
    specs, seen = [], {}
    points = list(_grid_points(sweep))
    draws = range(sweep.mc_runs) if sweep.mc_runs else [None]
    duplicates = 0
    for (base_text, base_path), base_name in zip(sweep.bases, sweep.base_names):
        scenario = sweep.scenarios[base_name]
        base_sha = hashlib.sha256(base_path.read_bytes()).hexdigest()
        base_ref = _base_ref(base_path)
        for point in points:
            for draw in draws:
                overrides, design, axes_row = {}, {}, {}
                for axis, i in point:
                    axes_row[axis.name] = axis.label(i)
                    for target in axis.targets:
                        info = _target_info(sweep, scenario, base_name, target)
                        value = _coerce(sweep, _apply_op(sweep, axis, axis.values[i], info["nominal"], target),
                                        info, target)
                        if "variable" in info and bound_problem(info["variable"], value):
                            raise sweep.target_error(target, f"axis {axis.name}: "
                                                             f"{bound_problem(info['variable'], value)}")
                        _put(sweep, overrides, design, target, value)
                seed = None
                if draw is not None:
                    key = draw if sweep.common_random_numbers else len(specs) + duplicates
                    seed = _derive_seed(sweep.seed, key)
                    for target in sweep.seed_targets:
                        info = _target_info(sweep, scenario, base_name, target, optional=True)
                        if info is not None:
                            overrides[target] = _derive_seed(sweep.seed, key, 0, target)
                    for dist in sweep.distributions:
                        info = _target_info(sweep, scenario, base_name, dist.target)
                        value = _draw(sweep, dist, info["nominal"], _derive_rng(sweep.seed, key, 1, dist.target))
                        _put(sweep, overrides, design, dist.target, _coerce(sweep, value, info, dist.target))
                identity = {"base": base_text, "base_sha256": base_sha, "set": overrides, "design": design,
                            "stop_s": sweep.stop_s}
                run_id = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]
                if run_id in seen:
                    duplicates += 1
                    continue
                seen[run_id] = True
                specs.append(RunSpec(index=len(specs), run_id=run_id, base=base_name, base_file=base_text,
                                     base_ref=base_ref, overrides=overrides, design=design, axes=axes_row,
                                     draw=draw, seed=seed, stop_s=sweep.stop_s, timeout_s=sweep.timeout_s,
                                     timeseries=sweep.timeseries))
    sweep.duplicates = duplicates
    return specs


def _grid_points(sweep):
    """Lists of (axis, value index)."""
    axes = sweep.axes
    if not axes:
        yield []
    elif sweep.combine == "product":
        for idx in itertools.product(*[range(len(a.values)) for a in axes]):
            yield list(zip(axes, idx))
    elif sweep.combine == "zip":
        for i in range(len(axes[0].values)):
            yield [(a, i) for a in axes]
    else:  # one_at_a_time: each axis varies alone, the others at their default
        defaults = [a.values.index(a.default) for a in axes]
        emitted = set()
        for k, axis in enumerate(axes):
            for i in range(len(axis.values)):
                idx = tuple(i if j == k else defaults[j] for j in range(len(axes)))
                if idx not in emitted:
                    emitted.add(idx)
                    yield list(zip(axes, idx))


def _apply_op(sweep, axis, value, nominal, target):
    if axis.op == "set":
        return value
    origin = axis.origin if axis.origin is not None else nominal
    if origin is None or isinstance(origin, str):
        raise sweep.error(("axes", axis.name), f"axis {axis.name}: {target} has no numeric nominal value; give origin =")
    if isinstance(origin, list):  # design weights given as diagonals: elementwise
        return [o + value if axis.op == "add" else o * value for o in origin]
    return origin + value if axis.op == "add" else origin * value


def _put(sweep, overrides, design, target, value):
    if target.startswith("design."):
        design[target[len("design."):]] = value
    else:
        overrides[target] = value


def _coerce(sweep, value, info, target):
    kind = info["type"]
    if kind == "design":
        return value
    if kind == "Real":
        if not is_kind(value, "number"):
            raise sweep.target_error(target, f"{target} is Real; {value!r} is not a finite number")
        return float(value)
    if kind in ("Integer", "Enumeration"):
        if not is_kind(value, "number") or float(value) != int(value):
            raise sweep.target_error(target, f"{target} is Integer; {value!r} is not a whole number")
        return int(value)
    if kind == "Boolean":
        if not isinstance(value, bool):
            raise sweep.target_error(target, f"{target} is Boolean; give true or false, not {value!r}")
        return value
    return str(value)


def _crc(text):
    return zlib.crc32(text.encode())


def _derive_seed(sweep_seed, draw, *key):
    """A seed in [0, 2^31 - 1) from (sweep seed, draw index, tag, target name): independent of everything else."""
    import numpy as np
    spawn = (int(draw),) + tuple(_crc(k) if isinstance(k, str) else int(k) for k in key)
    state = np.random.SeedSequence(entropy=int(sweep_seed), spawn_key=spawn).generate_state(1, np.uint64)[0]
    return int(state % SEED_MODULUS)


def _derive_rng(sweep_seed, draw, *key):
    import numpy as np
    spawn = (int(draw),) + tuple(_crc(k) if isinstance(k, str) else int(k) for k in key)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy=int(sweep_seed), spawn_key=spawn)))


def _draw(sweep, dist, nominal, rng):
    p = dist.params
    needs_nominal = (dist.kind == "uniform" and "relative" in p) or "relative_std" in p or (
        dist.kind == "normal" and "mean" not in p) or (dist.kind == "lognormal" and "median" not in p)
    if needs_nominal and not is_kind(nominal, "number"):
        raise sweep.target_error(dist.target, f"monte_carlo.parameters.{dist.target}: no numeric nominal value; give "
                                       "absolute parameters (low/high, mean/std, median)")
    if dist.kind == "uniform":
        if "relative" in p:
            return float(nominal * (1.0 + rng.uniform(-p["relative"], p["relative"])))
        return float(rng.uniform(p["low"], p["high"]))
    if dist.kind == "normal":
        mean = p.get("mean", nominal)
        std = p["std"] if "std" in p else abs(nominal) * p["relative_std"]
        return float(rng.normal(mean, std))
    if dist.kind == "lognormal":
        return float(p.get("median", nominal) * math.exp(rng.normal(0.0, p["sigma"])))
    return p["values"][int(rng.integers(len(p["values"])))]


def _base_ref(path):
    try:
        return ("root", path.resolve().relative_to(DATA_ROOT).as_posix())
    except ValueError:
        return ("abs", str(path.resolve()))


def _resolve_base(ref):
    kind, text = ref
    return (DATA_ROOT / text) if kind == "root" else Path(text)


def _row_value(v):
    """Scalars as they are; lists and tables as JSON text (one Parquet column type per input)."""
    return json.dumps(v) if isinstance(v, (list, dict)) else v


def check_runs(sweep, specs):
    """Before anything runs: per base, the scenario with the first run's settings must pass the master's static
    checks (variables, causality, connections); every distinct design is computed here, once, with python-control,
    and handed to its runs (spec.designed), so that workers never compute a design (nor import python-control)."""
    from pendubot.master import Master
    from pendubot.runner import apply_design
    checked_base, designs = set(), {}
    for spec in specs:
        spec.designed = None
        if spec.base not in checked_base:
            checked_base.add(spec.base)
            try:
                Master(_build_scenario(spec, cache=False), warn=lambda message: None)
            except ScenarioError as exc:
                raise SweepError(f"{sweep.path}: base {spec.base} with this sweep's settings does not check: "
                                 f"{exc}") from None
        key = (spec.base, json.dumps(spec.design, sort_keys=True))
        if key not in designs:
            scenario = _build_scenario(spec, cache=False)
            try:
                designs[key] = apply_design(scenario) if scenario.design else {}
            except Exception as exc:
                raise SweepError(f"{sweep.path}: design {spec.design} for base {spec.base} fails: "
                                 f"{type(exc).__name__}: {exc}") from None
        spec.designed = designs[key]


# ---------------------------------------------------------------------------------------------------------------
# the worker: one run, every failure caught into the row
# ---------------------------------------------------------------------------------------------------------------
_CACHE = {"scenarios": {}, "designs": {}}
_RUN_LOCK = threading.Lock()   # one run at a time per process (FMUs share the process's Python interpreter)


def _build_scenario(spec, cache=True):
    """The base scenario with the run's settings; the parsed TOML and the computed design are kept per process."""
    path = _resolve_base(spec.base_ref)
    key = str(path)
    mtime = path.stat().st_mtime_ns
    entry = _CACHE["scenarios"].get(key)
    if entry is None or entry[0] != mtime:
        entry = (mtime, TomlFile.read(path, ScenarioError, "the sweep's base scenario is gone"))
        _CACHE["scenarios"][key] = entry
    scenario = scenario_from_file(entry[1], spec.overrides)
    if spec.stop_s is not None:
        scenario.stop_s = float(spec.stop_s)
    design = scenario.design   # a copy of its own: scenario_from_file copies the file data
    for name, value in spec.design.items():
        if name.startswith("plant."):
            design.setdefault("plant", {})[name[len("plant."):]] = value
        else:
            design[name] = value
    scenario.design = design
    if getattr(spec, "designed", None) is not None and design:   # computed by check_runs in the submitting process
        for inst, values in spec.designed.items():
            for name, value in values.items():
                scenario.components[inst].values.setdefault(name, value)
        scenario.design = {}
    elif cache and design:   # a spec that did not go through check_runs: compute once per process
        from pendubot.runner import apply_design
        dkey = json.dumps([key, mtime, design, scenario.step_s], sort_keys=True, default=repr)
        designed = _CACHE["designs"].get(dkey)
        if designed is None:
            designed = apply_design(scenario)
            if len(_CACHE["designs"]) > 512:
                _CACHE["designs"].clear()
            _CACHE["designs"][dkey] = designed
        else:
            for inst, values in designed.items():
                for name, value in values.items():
                    scenario.components[inst].values.setdefault(name, value)
        scenario.design = {}   # applied: run_scenario must not compute it again
    return scenario


def run_spec(spec):
    """Run one RunSpec and return its row (a dict). Never raises, except KeyboardInterrupt."""
    with _RUN_LOCK:
        return _run_spec(spec)


def _run_spec(spec):
    from pendubot.runner import run_scenario
    t0, cpu0 = time.perf_counter(), time.process_time()
    row = spec.inputs()
    warnings = []
    status, error, metrics, steps, series = "failed", "", {}, 0, None
    try:
        scenario = _build_scenario(spec)
        with _warnings.catch_warnings():   # numpy on a run that failed at its first step: empty means
            _warnings.filterwarnings("ignore", category=RuntimeWarning)   # and overflow in a diverged run's metrics
            result = run_scenario(scenario, warn=warnings.append, deadline_s=spec.timeout_s)
        status = "ok" if result.status == "ok" else "failed"
        error, metrics, steps = result.error, result.metrics, len(result.time)
        if spec.timeseries:
            series = {"time": result.time, **result.signals}
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001: a run's failure must never escape into the sweep
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    row.update(_outcome(status, error, metrics))
    row["steps"] = steps
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - cpu0
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["worker_peak_rss_mb"] = _peak_rss_mb()
    row["warnings"] = " | ".join(w for w in warnings if w.startswith("warning"))
    if series is not None:
        row["_timeseries"] = series
    return row


def _outcome(status, error, metrics):
    kind = _error_kind(status, error)
    if kind == "fmu_error" and metrics.get("balanced") is False:
        kind = "diverged"   # the state had left the balance region before the FMU gave up
    out = {"status": status, "success": bool(status == "ok" and metrics.get("balanced", True)),
           "error_kind": kind, "error": error}
    for name, value in metrics.items():
        out[f"metric.{name}"] = bool(value) if isinstance(value, bool) else float(value)
    return out


def _error_kind(status, error):
    if status == "ok":
        return ""
    text = error.lower()
    if text.startswith("timeout"):
        return "timeout"
    if "non-finite" in text or "not finite" in text:
        return "diverged"
    if text.startswith("worker"):
        return "crash"
    if text.startswith("fmu "):
        return "fmu_error"
    return "exception"


def _failed_row(spec, error, kind=None):
    row = spec.inputs()
    row.update(_outcome("failed", error, {}))
    if kind:
        row["error_kind"] = kind
    row.update(steps=0, wall_s=float("nan"), cpu_s=float("nan"), worker="", worker_peak_rss_mb=float("nan"),
               warnings="")
    return row


def _peak_rss_mb():
    try:
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # kB on Linux
    except (ImportError, OSError):
        return float("nan")


def _worker_init():
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C and stops the pool


# ---------------------------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------------------------
class InlineExecutor:
    """workers = 0: every run in this process, one after the other (debugging; no hard timeout)."""

    def describe(self):
        return "this process (no workers)"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def run(self, specs, fn=run_spec):
        for spec in specs:
            yield fn(spec)


class LocalPoolExecutor:
    """A local process pool (concurrent.futures), one run per worker at a time. Workers start with 'forkserver'
    (Linux) or 'spawn': never forked from a process that has loaded an FMU.

    A worker that dies (a crash in an FMU) breaks the pool: the runs it held are rerun one at a time in a fresh pool,
    and the one that kills its worker again is recorded as failed (error_kind "crash"). A run that gives no answer
    within its timeout plus a grace period (it hangs inside an FMU call, where the in-run deadline cannot act) has
    its worker killed and is recorded as failed (error_kind "timeout"). Every recycle_after runs per worker the pool
    is drained and started afresh: loading and freeing FMUs leaks about 0.1 MB per run in the worker."""

    def __init__(self, workers=None, start_method=None, grace_s=None, recycle_after=200):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.recycle_after = recycle_after   # runs per worker, then fresh workers (bounds slow memory growth)
        self.started_in_pool = 0
        import multiprocessing
        methods = multiprocessing.get_all_start_methods()
        self.start_method = start_method or ("forkserver" if "forkserver" in methods else "spawn")
        self.grace_s = grace_s
        self.pool = None

    def describe(self):
        return f"a local process pool of {self.workers} worker(s) ({self.start_method})"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._stop(kill=exc[0] is not None)
        return False

    def _new_pool(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        ctx = multiprocessing.get_context(self.start_method)
        if self.start_method == "forkserver":
            ctx.set_forkserver_preload(["pendubot.runner"])   # numpy, fmpy: imported once, before any FMU loads
        self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_worker_init)
        self.started_in_pool = 0

    def _stop(self, kill=False):
        if self.pool is None:
            return
        if kill:
            for proc in list((getattr(self.pool, "_processes", None) or {}).values()):
                try:
                    proc.kill()
                except Exception:
                    pass
        self.pool.shutdown(wait=not kill, cancel_futures=True)
        self.pool = None

    def run(self, specs, fn=run_spec):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool
        pending, suspects, inflight = deque(specs), deque(), {}

        def fill():   # suspects of a crash run alone, one at a time; otherwise one run per worker
            if self.recycle_after and self.started_in_pool >= self.recycle_after * self.workers:
                if inflight:
                    return   # let the pool drain, then start fresh workers
                self._stop()
                self._new_pool()
            isolating = bool(suspects)
            while len(inflight) < (1 if isolating else self.workers) and (suspects or (pending and not isolating)):
                self.started_in_pool += 1
                spec = suspects.popleft() if suspects else pending.popleft()
                future = self.pool.submit(fn, spec)   # may wait for a worker process to start
                inflight[future] = (spec, time.perf_counter(), isolating)

        self._new_pool()
        while pending or suspects or inflight:
            fill()
            done, _ = wait(list(inflight), timeout=0.5, return_when=FIRST_COMPLETED)
            ready, broken = [], False
            for future in done:
                spec, _, alone = inflight.pop(future)
                try:
                    ready.append(future.result())
                except BrokenProcessPool:
                    broken = True
                    if alone:
                        ready.append(_failed_row(spec, "worker process died while running this run, also when run "
                                                       "alone (a crash inside an FMU or the interpreter)", "crash"))
                    else:
                        suspects.append(spec)
                except Exception as exc:   # e.g. the spec or the row could not be pickled
                    ready.append(_failed_row(spec, f"worker error: {type(exc).__name__}: {exc}", "exception"))
            now = time.perf_counter()
            overdue = [f for f, (spec, t0, _) in inflight.items()
                       if spec.timeout_s and now - t0 > spec.timeout_s + self._grace(spec)]
            for future in overdue:
                spec, t0, _ = inflight.pop(future)
                ready.append(_failed_row(spec, f"timeout: no answer after {now - t0:.0f} s (limit {spec.timeout_s:g} "
                                               "s); the run hung inside an FMU call and its worker was killed",
                                         "timeout"))
            if broken or overdue:   # the pool is gone (or must go): its other runs are run again
                for spec, _, alone in inflight.values():
                    if broken:
                        suspects.append(spec)
                    else:
                        (suspects if alone else pending).appendleft(spec)
                inflight.clear()
                self._stop(kill=True)
                self._new_pool()
            else:   # refill before handing the rows on, so that no worker waits for the part writer
                fill()
            yield from ready

    def _grace(self, spec):
        return self.grace_s if self.grace_s is not None else max(10.0, 0.5 * spec.timeout_s)


class DaskExecutor:
    """dask.distributed: address "local" starts a LocalCluster on this machine (processes, one thread each);
    any other address is a running scheduler ("tcp://host:8786"). A worker that dies is retried by Dask on
    another worker; one that kills workers repeatedly comes back as KilledWorker and is recorded as failed.
    A run that hangs past its timeout plus a grace period is recorded as failed and given up."""

    def __init__(self, address, workers=None, grace_s=None):
        self.address, self.workers, self.grace_s = address, workers, grace_s
        self.client = self.cluster = None

    def describe(self):
        if self.address == "local":
            return f"a Dask LocalCluster of {self.n_workers} worker process(es)"
        return f"the Dask scheduler at {self.address} ({self.n_workers} worker(s), {self.n_threads} thread(s))"

    def __enter__(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SweepError("--dask needs dask.distributed: pip install 'pendubot-lqg[dask]'") from None
        if self.address == "local":
            n = max(1, int(self.workers or os.cpu_count() or 1))
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(self.address, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise SweepError(f"--dask {self.address}: cannot reach the scheduler ({exc}); start one with "
                                 "`dask scheduler` and workers with `dask worker ADDRESS --nthreads 1`") from None
        info = self.client.scheduler_info()
        self.n_workers = len(info.get("workers", {}))
        self.n_threads = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()) or 1
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False

    def check_workers(self, specs):
        """Every worker must import the same pendubot version and find every base scenario (and its FMUs)."""
        import pendubot
        refs = sorted({spec.base_ref for spec in specs})

        def probe(refs):   # runs on each worker; serialized by value, so it works before pendubot is found
            import importlib
            from pathlib import Path as P
            try:
                pkg = importlib.import_module("pendubot")
            except Exception as exc:
                return {"error": f"cannot import pendubot ({exc!r})"}
            missing = [t for k, t in refs if not ((pkg.DATA_ROOT / t) if k == "root" else P(t)).is_file()]
            return {"version": pkg.__version__, "missing": missing}

        try:
            answers = self.client.run(probe, refs)
        except Exception as exc:
            raise SweepError(f"--dask {self.address}: could not check the workers ({type(exc).__name__}: {exc})")
        for worker, answer in answers.items():
            if "error" in answer:
                raise SweepError(f"Dask worker {worker}: {answer['error']}; install this project (pip install "
                                 "-e '.[dask]') in the Python environment of every worker machine")
            if answer["version"] != pendubot.__version__:
                raise SweepError(f"Dask worker {worker} has pendubot {answer['version']}, this machine "
                                 f"{pendubot.__version__}; install the same version everywhere")
            if answer["missing"]:
                raise SweepError(f"Dask worker {worker} does not find {answer['missing']}; give every worker the "
                                 "project's files (a checkout, or a shared file system for files outside it)")

    def run(self, specs, fn=run_spec):
        self.check_workers(specs)
        pending = deque(specs)
        window, looked = 2 * max(self.n_threads, 1), time.perf_counter()
        futures = {}   # key -> (spec, submitted at, future)
        while pending or futures:
            if time.perf_counter() - looked > 5.0:   # workers may join (or leave) during the sweep
                window, looked = 2 * max(sum(self.client.nthreads().values()), 1), time.perf_counter()
            while pending and len(futures) < window:
                spec = pending.popleft()
                future = self.client.submit(fn, spec, pure=False, retries=0)
                futures[future.key] = (spec, time.perf_counter(), future)
            done = [key for key, (_, _, future) in futures.items() if future.done()]
            if not done:
                time.sleep(0.01)
            ready = []
            for key in done:
                spec, _, future = futures.pop(key)
                try:
                    ready.append(future.result())
                except Exception as exc:
                    kind = "crash" if type(exc).__name__ == "KilledWorker" else "exception"
                    ready.append(_failed_row(spec, f"worker error: {type(exc).__name__}: {exc}", kind))
                future.release()
            now = time.perf_counter()
            for key, (spec, t0, future) in list(futures.items()):
                grace = self.grace_s if self.grace_s is not None else max(10.0, 0.5 * (spec.timeout_s or 0))
                # submitted up to `window` runs ahead: allow for the queue, then give up on it
                if spec.timeout_s and now - t0 > 2 * (spec.timeout_s + grace):
                    futures.pop(key)
                    future.cancel()
                    ready.append(_failed_row(spec, f"timeout: no answer after {now - t0:.0f} s (limit "
                                                   f"{spec.timeout_s:g} s); given up (its Dask worker may stay busy)",
                                             "timeout"))
            yield from ready


def make_executor(workers=None, dask=None):
    if dask:
        return DaskExecutor(dask, workers)
    if workers is not None and int(workers) == 0:
        return InlineExecutor()
    return LocalPoolExecutor(workers)


# ---------------------------------------------------------------------------------------------------------------
# results: part files as runs finish, one consolidated table at the end
# ---------------------------------------------------------------------------------------------------------------
COLUMN_ORDER = ("run_id", "index", "base", "base_file", "draw", "seed", "axis.", "set.", "design.", "status",
                "success", "error_kind", "error", "metric.", "steps", "wall_s", "cpu_s", "worker", "worker_peak_rss_mb",
                "warnings", "finished_at")


def rows_to_table(rows, metadata=None):
    import pyarrow as pa
    names = []
    for row in rows:
        for k in row:
            if k not in names and not k.startswith("_"):
                names.append(k)

    def rank(name):
        for i, prefix in enumerate(COLUMN_ORDER):
            if name == prefix or (prefix.endswith(".") and name.startswith(prefix)):
                return i
        return len(COLUMN_ORDER)

    names.sort(key=rank)   # stable: within a prefix, first-seen order
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        try:
            columns[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            columns[name] = pa.array([None if v is None else str(v) for v in values], pa.string())
    return pa.table(columns, metadata=metadata)


def read_rows(parts_dir):
    """run_id -> row from every complete part file (a truncated one is skipped with a warning)."""
    import pyarrow.parquet as pq
    rows = {}
    parts_dir = Path(parts_dir)
    if not parts_dir.is_dir():
        return rows
    for part in sorted(parts_dir.glob("*.parquet")):
        try:
            table = pq.read_table(part)
        except Exception as exc:
            print(f"warning: skipping unreadable part file {part} ({exc})", file=sys.stderr)
            continue
        for row in table.to_pylist():
            rows[row["run_id"]] = row
    return rows


class PartWriter:
    """Buffers finished rows and writes them as out/parts/part-*.parquet, at least every flush_s seconds."""

    def __init__(self, parts_dir, flush_s=1.0, max_rows=200):
        self.dir = Path(parts_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.flush_s, self.max_rows = flush_s, max_rows
        self.buffer, self.last = [], time.perf_counter()
        self.written = 0

    def add(self, row):
        row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        self.buffer.append(row)
        if len(self.buffer) >= self.max_rows or time.perf_counter() - self.last >= self.flush_s:
            self.flush()

    def flush(self):
        if not self.buffer:
            return
        name = f"{_part_prefix()}-{os.getpid()}-{uuid.uuid4().hex[:8]}.parquet"
        _write_parquet_atomic(rows_to_table(self.buffer), self.dir / name)
        self.written += len(self.buffer)
        self.buffer, self.last = [], time.perf_counter()


def _part_prefix():
    """Part files sort by the time they were written (read_rows lets a later row of a run_id win)."""
    return f"part-{time.time_ns():020d}"


def _write_parquet_atomic(table, path):
    import pyarrow.parquet as pq
    with replacing(path) as tmp:
        pq.write_table(table, tmp)


def write_timeseries(out_dir, run_id, series):
    import pyarrow as pa
    folder = Path(out_dir) / "timeseries"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{run_id}.parquet"
    _write_parquet_atomic(pa.table({k: pa.array(v, pa.float64()) for k, v in series.items()}), path)
    return path


def consolidate(out_dir, sweep, specs):
    """Write out/results.parquet (atomically): one row per finished run of the current sweep, in run order,
    inputs taken from the current expansion. Compacts parts/ into one file. Returns the pyarrow Table."""
    out = Path(out_dir)
    rows = read_rows(out / "parts")
    ordered = []
    for spec in specs:
        row = rows.get(spec.run_id)
        if row is not None:
            row = {k: v for k, v in row.items() if not (k.startswith("axis.") or k.startswith("set.")
                                                         or k.startswith("design."))}
            row.update(spec.inputs())
            ordered.append(row)
    meta = {"pendubot.sweep": json.dumps(sweep.meta()), "pendubot.runs_total": str(len(specs)),
            "pendubot.provenance": json.dumps(provenance())}
    table = rows_to_table(ordered, metadata={k.encode(): v.encode() for k, v in meta.items()})
    _write_parquet_atomic(table, out / "results.parquet")
    parts = sorted((out / "parts").glob("*.parquet"))
    if len(parts) > 1:   # keep every row (also of runs no longer in the sweep), in one file
        # named like PartWriter's files, so that parts written later (a resumed retry) sort after it
        compact = out / "parts" / f"{_part_prefix()}-compacted-{uuid.uuid4().hex[:8]}.parquet"
        _write_parquet_atomic(rows_to_table(list(rows.values())), compact)
        for part in parts:
            part.unlink(missing_ok=True)
    return table


# ---------------------------------------------------------------------------------------------------------------
# progress and summary
# ---------------------------------------------------------------------------------------------------------------
class SweepProgress:
    """A progress bar with rate and ETA on a terminal; on a log, one line every 10 percent or 30 s."""

    def __init__(self, name, total, already=0, stream=None, enabled=True, width=28):
        self.stream = stream or sys.stderr
        self.name, self.total, self.already, self.width = name, total, already, width
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self.last_draw = self.last_line = 0.0
        self.last_decile = -1

    def update(self, row):
        self.done += 1
        self.failed += row.get("status") != "ok"
        if not self.enabled:
            return
        now = time.perf_counter()
        finished = self.already + self.done
        if self.tty:
            if now - self.last_draw >= 0.1 or finished == self.total:
                self.last_draw = now
                self.stream.write("\r" + self.line() + "   ")
                self.stream.flush()
        else:
            decile = int(10 * finished / max(self.total, 1))
            if decile != self.last_decile or now - self.last_line >= 30:
                self.last_decile, self.last_line = decile, now
                self.stream.write(self.line() + "\n")
                self.stream.flush()

    def line(self):
        finished = self.already + self.done
        fraction = finished / max(self.total, 1)
        filled = int(self.width * fraction)
        elapsed = time.perf_counter() - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - finished) / rate if rate > 0 else float("inf")
        return (f"{self.name}: [{'#' * filled}{'.' * (self.width - filled)}] {finished}/{self.total} "
                f"{100 * fraction:3.0f}%  {rate:.2f} runs/s  ETA {_duration(eta)}  failed {self.failed}")

    def close(self):
        if self.enabled and self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds):
    if not math.isfinite(seconds):
        return "--"
    seconds = int(round(seconds))
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"


DEFAULT_SUMMARY_METRICS = ("rms_u", "max_abs_q1")


def summarize(table, sweep):
    """Rows of the summary: per group (report.group_by, default base and every axis), the run count, failures,
    success rate and the median of report.metrics over the runs that finished ok."""
    import numpy as np
    rows = table.to_pylist()
    group_by = sweep.report.get("group_by") or (["base"] + [a.name for a in sweep.axes])
    columns = [g if g in ("base", "draw", "seed") else f"axis.{g}" for g in group_by]
    metrics = sweep.report.get("metrics") or [m for m in DEFAULT_SUMMARY_METRICS
                                              if any(f"metric.{m}" in r for r in rows)]
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r.get(c) for c in columns), []).append(r)
    out = []
    for key, members in groups.items():
        ok = [r for r in members if r["status"] == "ok"]
        entry = {g: k for g, k in zip(group_by, key)}
        entry.update(runs=len(members), failed=len(members) - len(ok),
                     success_rate=sum(bool(r["success"]) for r in members) / len(members))
        for m in metrics:
            values = [r.get(f"metric.{m}") for r in ok if r.get(f"metric.{m}") is not None]
            entry[f"median_{m}"] = float(np.median(values)) if values else float("nan")
        out.append(entry)
    return out


def format_summary(summary, max_rows=60):
    if not summary:
        return "(no finished runs)"
    keys = list(summary[0])
    cells = [[_fmt(e.get(k)) for k in keys] for e in summary[:max_rows]]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    lines = ["  ".join(k.rjust(w) for k, w in zip(keys, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    if len(summary) > max_rows:
        lines.append(f"... {len(summary) - max_rows} more rows in summary.csv")
    return "\n".join(lines)


def _fmt(v):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return "" if v is None else str(v)


def write_summary(out_dir, summary):
    import csv
    out = Path(out_dir)
    with replacing(out / "summary.csv") as tmp, open(tmp, "w", newline="") as f:
        if summary:
            writer = csv.DictWriter(f, fieldnames=list(summary[0]))
            writer.writeheader()
            writer.writerows(summary)
    with replacing(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return [out / "summary.csv", out / "summary.json"]


# ---------------------------------------------------------------------------------------------------------------
# the entry point
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    sweep: Sweep
    out_dir: Path
    table: object               # pyarrow.Table of results.parquet
    runs_total: int
    runs_done_now: int
    runs_skipped: int           # already finished (--resume)
    summary: list
    files: list
    wall_s: float

    @property
    def complete(self):
        return self.table.num_rows == self.runs_total


def default_out_dir(sweep_path):
    return Path("results") / "sweeps" / Path(sweep_path).stem


def run_sweep(sweep_path, out_dir=None, workers=None, dask=None, resume=False, timeseries=None, progress=True,
              plots=True, limit=None, log=print, executor=None, fn=run_spec):
    """Run a sweep file. workers: local processes (default: one per core; 0: in this process); dask: a scheduler
    address or "local"; resume: skip the runs already recorded in out_dir/parts; limit: run at most this many
    runs now (the rest later with resume=True). Returns a SweepResult; raises SweepError before anything runs."""
    t_start = time.perf_counter()
    sweep = load_sweep(sweep_path)
    if timeseries is not None:
        sweep.timeseries = bool(timeseries)
    specs = expand(sweep)
    if not specs:
        raise SweepError(f"{sweep.path}: the sweep has no runs")
    check_runs(sweep, specs)
    out = Path(out_dir) if out_dir is not None else default_out_dir(sweep.path)
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    try:
        done = read_rows(out / "parts")
        if done and not resume:
            raise SweepError(f"{out}/parts already holds {len(done)} finished run(s) of an earlier sweep; pass "
                             f"--resume to continue it, or choose another --out (or delete {out})")
        current = {s.run_id for s in specs}
        # a run whose worker died (error_kind "crash") is tried again on --resume; every other row is final
        todo = [s for s in specs if s.run_id not in done or done[s.run_id].get("error_kind") == "crash"]
        skipped = len(specs) - len(todo)
        if limit is not None:
            todo = todo[:max(0, int(limit))]
        _write_manifest(out, sweep, specs)
        executor = executor or make_executor(workers, dask)
        note = f" ({sweep.duplicates} identical runs listed once)" if sweep.duplicates else ""
        log(f"{sweep.path.name}: {len(specs)} runs{note}; {skipped} already finished, {len(todo)} to run now "
            f"-> {out}")
        writer = PartWriter(out / "parts")
        bar = SweepProgress(sweep.path.stem, len(specs), already=skipped, enabled=progress)
        interrupted = False
        try:
            if todo:
                with executor:
                    log(f"running on {executor.describe()}")
                    for row in executor.run(todo, fn):
                        series = row.pop("_timeseries", None)
                        if series is not None:
                            write_timeseries(out, row["run_id"], series)
                        writer.add(row)
                        bar.update(row)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            writer.flush()
            bar.close()
        if interrupted:
            log(f"interrupted: {skipped + writer.written} of {len(specs)} runs are recorded in {out}/parts; "
                "run the same command with --resume to finish the others")
            raise KeyboardInterrupt
        table = consolidate(out, sweep, specs)
        summary = summarize(table, sweep)
        files = [out / "results.parquet"] + write_summary(out, summary)
        if plots and table.num_rows:
            from pendubot import sweep_plots
            files += sweep_plots.make_plots(table, sweep.meta(), out, warn=log)
        stale = len(set(done) - current)
        if stale:
            log(f"note: {stale} recorded run(s) in {out}/parts are not part of this sweep any more (kept, not in "
                "results.parquet)")
    finally:
        _unlock(lock)
    result = SweepResult(sweep, out, table, len(specs), len(todo), skipped, summary, files,
                         time.perf_counter() - t_start)
    return result


def _write_manifest(out, sweep, specs):
    manifest = {"sweep_file": str(sweep.path), "sweep_sha256": hashlib.sha256(sweep.file.text.encode()).hexdigest(),
                "bases": {name: str(path) for name, (_, path) in zip(sweep.base_names, sweep.bases)},
                "runs": len(specs), "meta": sweep.meta(), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "provenance": provenance()}
    with replacing(out / "sweep.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, default=str) + "\n")


def _lock(out):
    try:
        import fcntl
    except ImportError:
        return None
    f = open(out / ".lock", "w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise SweepError(f"another sweep is writing to {out}; wait for it or choose another --out") from None
    return f


def _unlock(f):
    if f is not None:
        f.close()


# ---------------------------------------------------------------------------------------------------------------
# command line: `pendubot sweep` (pendubot/cli.py calls add_arguments and cmd_sweep)
# ---------------------------------------------------------------------------------------------------------------
def add_arguments(parser):
    parser.add_argument("sweep", help="a sweep file, e.g. scenarios/sweeps/noise_lqr_vs_lqg.toml")
    parser.add_argument("--workers", type=int, default=None,
                        help="local worker processes (default: one per core; 0: run in this process); with "
                             "--dask local: the number of Dask workers")
    parser.add_argument("--dask", metavar="ADDRESS|local", default=None,
                        help="run on Dask distributed: a scheduler address (tcp://host:8786) or 'local'")
    parser.add_argument("--out", default=None, help="results folder (default: results/sweeps/<sweep name>)")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted sweep: skip finished runs")
    parser.add_argument("--timeseries", action="store_true", help="also keep every run's time series")
    parser.add_argument("--limit", type=int, default=None, help="run at most N runs now (the rest with --resume)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    return parser


def cmd_sweep(args):
    """`pendubot sweep`: returns the exit code: 0 every run is recorded (failed runs are results too), 1 runs are
    left to do (--limit), 2 bad input, 130 interrupted (finished runs are kept: --resume)."""
    try:
        result = run_sweep(args.sweep, out_dir=args.out, workers=args.workers, dask=args.dask, resume=args.resume,
                           timeseries=args.timeseries or None, progress=True, plots=not args.no_plots,
                           limit=args.limit)
    except KeyboardInterrupt:
        return 130
    except (SweepError, ScenarioError) as exc:
        print(f"pendubot sweep: {exc}", file=sys.stderr)
        return 2
    report(result)
    return 0 if result.complete else 1


def report(result, stream=None):
    stream = stream or sys.stdout
    t = result.table
    statuses = t.column("status").to_pylist() if t.num_rows else []
    failed = sum(s != "ok" for s in statuses)
    kinds = {}
    if failed:
        for kind, status in zip(t.column("error_kind").to_pylist(), statuses):
            if status != "ok":
                kinds[kind] = kinds.get(kind, 0) + 1
    print(f"\n{result.sweep.title}", file=stream)
    kinds_text = " (" + ", ".join(f"{k}: {n}" for k, n in sorted(kinds.items())) + ")" if kinds else ""
    print(f"{t.num_rows} of {result.runs_total} runs recorded ({result.runs_done_now} now, {result.runs_skipped} "
          f"before), {failed} failed{kinds_text}; {result.wall_s:.1f} s wall", file=stream)
    print(format_summary(result.summary), file=stream)
    for f in result.files:
        print(f"wrote {f}", file=stream)
    if not result.complete:
        print(f"{result.runs_total - t.num_rows} runs still to do: run again with --resume", file=stream)


def main(argv=None):
    parser = add_arguments(argparse.ArgumentParser(prog="pendubot sweep", description=__doc__.split("\n")[0]))
    return cmd_sweep(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
