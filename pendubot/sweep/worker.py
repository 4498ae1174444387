"""The worker: one run of a sweep, every failure caught into its row (also the functions a process pool or a
Dask worker calls)."""
import json
import math
import os
import socket
import threading
import time
import warnings as _warnings
from dataclasses import replace

from pendubot.cosim.instances import reusing
from pendubot.cosim.scenario import ScenarioError, scenario_from_file
from pendubot.cosim.toml_file import TomlFile
from pendubot.run.metrics import metric_variables
from pendubot.run.outcome import judge
from pendubot.run.runner import Failure, run_scenario, with_metric_record
from pendubot.sweep.expand import resolve_base

_CACHE = {"scenarios": {}, "designs": {}}
_RUN_LOCK = threading.Lock()   # one run at a time per process (FMUs share the process's Python interpreter)


def scenario_for(spec):
    """The base scenario with the run's settings (values, stop time, design settings); its design not resolved.
    The parsed base file is kept per process."""
    path = resolve_base(spec.base_ref)
    mtime = path.stat().st_mtime_ns
    entry = _CACHE["scenarios"].get(str(path))
    if entry is None or entry[0] != mtime:
        entry = (mtime, TomlFile.read(path, ScenarioError, "the sweep's base scenario is gone"))
        _CACHE["scenarios"][str(path)] = entry
    scenario = scenario_from_file(entry[1], spec.overrides)
    design = dict(scenario.design)
    for name, value in spec.design.items():
        if name.startswith("plant."):
            design["plant"] = {**design.get("plant", {}), name[len("plant."):]: value}
        else:
            design[name] = value
    return replace(scenario, design=design, stop_s=scenario.stop_s if spec.stop_s is None else float(spec.stop_s))


def build_scenario(spec):
    """scenario_for(spec) with its design resolved: the values check_runs computed (spec.designed), else computed
    here once per process and design."""
    scenario = scenario_for(spec)
    designed = spec.designed
    if designed is None:
        key = json.dumps([str(resolve_base(spec.base_ref)), scenario.design, scenario.step_s], sort_keys=True,
                         default=repr)
        designed = _CACHE["designs"].get(key)
        if designed is None:
            from pendubot.design.block import designed_values   # python-control, only on this path
            designed = designed_values(scenario)
            if len(_CACHE["designs"]) > 512:
                _CACHE["designs"].clear()
            _CACHE["designs"][key] = designed
    return scenario.with_designed(designed)


def run_spec(spec, observers=()):
    """Run one RunSpec and return its row (a dict). Never raises, except KeyboardInterrupt. observers: more master
    observers of the run (on_start, on_step, on_end)."""
    with _RUN_LOCK:
        return _run_spec(spec, observers)


def sweep_scenario(spec):
    """The scenario a run of the sweep runs: build_scenario(spec), recording only what the metrics need unless the
    sweep keeps time series or the scenario names its record."""
    scenario = build_scenario(spec)
    if not spec.timeseries and not scenario.record:   # the metrics need these only: read no other output
        scenario = replace(scenario, record=metric_variables(scenario))
    return with_metric_record(scenario)


def _run_spec(spec, observers):
    t0, cpu0 = time.perf_counter(), time.process_time()
    row, _ = run_on_fmus(spec, observers)
    row.update(timing(t0, cpu0))
    return row


def run_on_fmus(spec, observers=(), scenario=None):
    """(row, RunResult or None): the run on the FMUs, without its timing columns."""
    warnings, result = [], None
    failure, error, metrics, steps, series = Failure.EXCEPTION, "", {}, 0, None
    try:
        scenario = sweep_scenario(spec) if scenario is None else scenario
        with _warnings.catch_warnings():   # numpy on a run that failed at its first step: empty means
            _warnings.filterwarnings("ignore", category=RuntimeWarning)   # and overflow in a diverged run's metrics
            with reusing():   # the FMU instances of the last run, reset, instead of new ones
                result = run_scenario(scenario, warn=warnings.append, deadline_s=spec.timeout_s,
                                      observers=observers)
        failure, error, metrics, steps = result.failure, result.error, result.metrics, len(result.time)
        if spec.timeseries:
            series = {"time": result.time, **result.signals}
    except (Exception, SystemExit) as exc:   # a run's failure must never escape into the sweep (Ctrl-C does)
        error = f"{type(exc).__name__}: {exc}"
    return run_row(spec, failure, error, metrics, steps, warnings, series, engine="fmu"), result


def run_row(spec, failure, error, metrics, steps, warnings, series, engine):
    """A run's row without its timing columns. warnings: what the run printed (the lines starting "warning")."""
    row = spec.inputs()
    row.update(_outcome(failure, error, metrics))
    row["steps"] = steps
    row["warnings"] = " | ".join(w for w in warnings if w.startswith("warning"))
    row["engine"] = engine
    row["verified"] = ""
    if series is not None:
        row["_timeseries"] = series
    return row


def timing(t0, cpu0, share=1.0):
    """The timing columns of a row, from perf_counter and process_time at its start (share: this run's part)."""
    return {"wall_s": (time.perf_counter() - t0) * share, "cpu_s": (time.process_time() - cpu0) * share,
            "worker": f"{socket.gethostname()}:{os.getpid()}", "worker_peak_rss_mb": _peak_rss_mb()}


def _outcome(failure, error, metrics):
    """status, outcome (pendubot.run.outcome, as the runner judges it), success (the outcome's), error_kind, error
    and the metric.* columns."""
    # fell_at_s says whether the state had left the balance region (a failed run has balanced false whatever it
    # did); metrics without it (rows of older sweeps) have only balanced to tell
    fell_at = metrics.get("fell_at_s")
    fell = (fell_at is not None and math.isfinite(fell_at)) if "fell_at_s" in metrics else \
        metrics.get("balanced") is False
    if failure == Failure.FMU_ERROR and fell:
        failure = Failure.DIVERGED   # the state had left the balance region before the FMU gave up
    status = "ok" if failure == Failure.NONE else "failed"
    # a swing-up succeeds when it ends balanced (swung_up); any other run when it stays balanced throughout
    outcome = judge(status, metrics)
    out = {"status": status, "outcome": outcome.value, "success": outcome.success,
           "error_kind": Failure(failure).value, "error": error}
    for name, value in metrics.items():   # NaN (e.g. fell_at_s of a run that never fell) is null, as in metrics.json
        value = value if value is None or isinstance(value, bool) else float(value)
        out[f"metric.{name}"] = None if isinstance(value, float) and math.isnan(value) else value
    return out


def failed_row(spec, error, failure):
    """The row of a run that gave no result (its worker died, timed out or raised), with its Failure; for a chunk of
    runs (pendubot.sweep.chunks), the list of its runs' rows."""
    if hasattr(spec, "specs"):
        return [failed_row(s, error, failure) for s in spec.specs]
    row = run_row(spec, failure, error, {}, 0, [], None, engine="")
    row.update(wall_s=float("nan"), cpu_s=float("nan"), worker="", worker_peak_rss_mb=float("nan"))
    return row


def _peak_rss_mb():
    try:
        import resource
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # kB on Linux
    except (ImportError, OSError):
        return float("nan")


def worker_init(parent_pid=None):
    """A local pool worker's start: Ctrl-C is the parent's to handle; leave when the parent dies or on SIGTERM."""
    import signal
    from pendubot.sweep.lifeline import stay_with_parent
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C and stops the pool
    stay_with_parent(parent_pid)

