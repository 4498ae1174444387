"""Expanding a sweep into runs: RunSpec (small, picklable), the fixed run order, stable run ids, and the seeds
and parameter draws derived from the sweep seed."""
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass
from pathlib import Path

from pendubot import DATA_ROOT
from pendubot.cosim.schema import is_kind
from pendubot.cosim.values import bound_problem
from pendubot.sweep.spec import row_value, target_info

SEED_MODULUS = 2 ** 31 - 1   # FMI Integer is 32-bit signed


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
    verify: bool = False        # in the batch engine's verification sample: also run on the FMUs and compared

    def inputs(self):
        row = {"run_id": self.run_id, "index": self.index, "base": self.base, "base_file": self.base_file,
               "draw": self.draw, "seed": self.seed}
        row.update({f"axis.{k}": v for k, v in self.axes.items()})
        row.update({f"set.{k}": v for k, v in self.overrides.items()})
        row.update({f"design.{k}": row_value(v) for k, v in self.design.items()})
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
        base_ref = base_reference(base_path)
        for point in points:
            for draw in draws:
                overrides, design, axes_row = {}, {}, {}
                for axis, i in point:
                    axes_row[axis.name] = axis.label(i)
                    for target in axis.targets:
                        info = target_info(sweep, scenario, base_name, target)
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
                        info = target_info(sweep, scenario, base_name, target, optional=True)
                        if info is not None:
                            overrides[target] = _derive_seed(sweep.seed, key, 0, target)
                    for dist in sweep.distributions:
                        info = target_info(sweep, scenario, base_name, dist.target)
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


def base_reference(path):
    try:
        return ("root", path.resolve().relative_to(DATA_ROOT).as_posix())
    except ValueError:
        return ("abs", str(path.resolve()))


def resolve_base(ref):
    kind, text = ref
    return (DATA_ROOT / text) if kind == "root" else Path(text)
