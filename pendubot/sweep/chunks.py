"""A sweep's runs on the batch engine: chunks of runs that share a structure, run in lockstep (pendubot.batch); a run
the FMUs would stop is run on the FMUs instead, so its row (error text and all) is theirs; and the verification
sample: runs also run on the FMUs here, every recorded signal and every cell of the row compared bit for bit."""
import json
import time
import warnings as _warnings
from dataclasses import dataclass, replace

import numpy as np

from pendubot.run.metrics import compute_metrics
from pendubot.run.runner import Failure
from pendubot.sweep.store import NOT_COMPARED
from pendubot.sweep.worker import _RUN_LOCK, run_on_fmus, run_row, run_spec, sweep_scenario, timing

DEFAULT_CHUNK = 1000   # runs per batch: runs/s levels off near 1000 (benchmarks/batch_engine.py); memory grows with it


@dataclass
class Chunk:
    """Runs of one base, design, stop time and fixed integer settings: one task for a worker."""
    specs: list

    @property
    def timeout_s(self):
        budgets = [s.timeout_s for s in self.specs]
        return sum(budgets) if all(budgets) else None

    @property
    def base_ref(self):
        return self.specs[0].base_ref

    @property
    def run_id(self):
        return f"{self.specs[0].run_id}..{self.specs[-1].run_id}"


def make_chunks(specs, size=DEFAULT_CHUNK, per_run_keys=()):
    """specs grouped by what a batch shares (base, design, stop time, integer settings other than per_run_keys,
    e.g. the Monte Carlo seeds), in run order, in chunks of at most `size`."""
    groups = {}
    for spec in specs:
        integers = sorted((k, v) for k, v in spec.overrides.items()
                          if isinstance(v, int) and not isinstance(v, bool) and k not in per_run_keys)
        key = (spec.base, json.dumps(spec.design, sort_keys=True, default=repr), spec.stop_s, tuple(integers))
        groups.setdefault(key, []).append(spec)
    return [Chunk(group[i:i + size]) for group in groups.values() for i in range(0, len(group), size)]


def run_task(task, fmu=run_spec):
    """A worker's task: a Chunk on the batch engine (a list of rows), or one run on the FMUs (a row)."""
    return run_chunk(task) if isinstance(task, Chunk) else fmu(task)


def run_chunk(chunk):
    """The rows of a chunk's runs. Never raises, except KeyboardInterrupt: if the batch itself fails, every run of
    the chunk is run on the FMUs."""
    from pendubot.batch.master import BatchMaster, BatchRecorder
    t0, cpu0 = time.perf_counter(), time.process_time()
    try:
        with _RUN_LOCK:
            scenarios = chunk_scenarios(chunk.specs)
            master, recorder = BatchMaster(scenarios), BatchRecorder()
            master.observers.append(recorder)
            master.run()
    except (Exception, SystemExit) as exc:
        engine = f"fmu (the batch engine failed: {type(exc).__name__}: {exc})"
        return [dict(run_spec(spec), engine=engine) for spec in chunk.specs]
    share = 1.0 / len(chunk.specs)
    rows = []
    with _warnings.catch_warnings():
        _warnings.filterwarnings("ignore", category=RuntimeWarning)
        for r, (spec, scenario) in enumerate(zip(chunk.specs, scenarios)):
            if master.failed[r]:   # the FMUs would stop it: their row, with their error text
                row = run_spec(spec)
                if spec.verify:   # in the sample: the FMUs must have stopped it too
                    row["verified"] = "identical" if row["status"] == "failed" else (
                        "differs: the batch engine found a failure, the FMUs ran it to the end")
                rows.append(row)
                continue
            time_, signals = recorder.arrays(r)
            metrics = compute_metrics(scenario, time_, signals)
            series = {"time": time_.copy(), **{k: v.copy() for k, v in signals.items()}} if spec.timeseries else None
            warnings = [f"warning: {w}" for w in master.run_warnings[r]]
            row = run_row(spec, Failure.NONE, "", metrics, len(time_), warnings, series, engine="batch")
            if spec.verify:
                row["verified"] = verify(spec, scenario, row, time_, signals)
            rows.append(row)
    shared = timing(t0, cpu0, share)
    for row in rows:
        if row["engine"] == "batch":
            row.update(shared)
    return rows


def chunk_scenarios(specs):
    """sweep_scenario(spec) of each spec. The runs of a chunk share base, design and stop time: the first is built
    from its file, and a run that sets the same keys in the same order is the first with its values put in their
    places (what the file and its overrides give: overrides only replace values), the others from the file too."""
    first = sweep_scenario(specs[0])
    keys = list(specs[0].overrides)
    scenarios = [first]
    for spec in specs[1:]:
        if list(spec.overrides) != keys:
            scenarios.append(sweep_scenario(spec))
            continue
        components = dict(first.components)
        for key, value in spec.overrides.items():
            name, _, var = key.partition(".")
            if components[name] is first.components[name]:
                components[name] = replace(components[name], values=dict(components[name].values))
            components[name].values[var] = value
        scenarios.append(replace(first, components=components))
    return scenarios


def verify(spec, scenario, row, time_, signals):
    """Run the spec on the FMUs and compare: "identical", or "differs: " and the first difference."""
    with _RUN_LOCK:
        fmu_row, result = run_on_fmus(spec, scenario=scenario)
    if result is None:
        return f"differs: the FMU run raised: {fmu_row['error']}"
    if result.failure == Failure.TIMEOUT:   # a wall-time budget, not a result: nothing to compare
        return f"not compared: {result.error}"
    difference = first_difference(time_, signals, result.time, result.signals) or cell_difference(row, fmu_row)
    return f"differs: {difference}" if difference else "identical"


def first_difference(time_a, signals_a, time_b, signals_b):
    if list(signals_a) != list(signals_b):
        return f"recorded variables {list(signals_a)} vs {list(signals_b)}"
    for name, a, b in [("time", time_a, time_b)] + [(n, signals_a[n], signals_b[n]) for n in signals_a]:
        if a.shape != b.shape:
            return f"{name}: {a.shape[0]} points vs {b.shape[0]}"
        differ = np.flatnonzero(np.ascontiguousarray(a).view(np.uint64) != np.ascontiguousarray(b).view(np.uint64))
        if differ.size:
            i = differ[0]
            return f"{name} at point {i}: {a[i]!r} (batch) vs {b[i]!r} (FMUs)"
    return None


def cell_difference(row_a, row_b):
    """The first cell (other than timing and engine columns) that differs, bit for bit for floats."""
    for key in sorted(set(row_a) | set(row_b)):
        if key in NOT_COMPARED or key.startswith("_"):
            continue
        a, b = row_a.get(key), row_b.get(key)
        same = (np.float64(a).view(np.uint64) == np.float64(b).view(np.uint64)) if (
            isinstance(a, float) and isinstance(b, float)) else a == b
        if not same:
            return f"{key}: {a!r} (batch) vs {b!r} (FMUs)"
    return None
