"""Run a scenario: resolve its design block, run the master with the recorder, write CSV + metrics JSON (+ plots).

    result = run_scenario("scenarios/lqg.toml", out_dir="results/lqg", plot=True)
    result.metrics["total_variation_u"], result.status, result.signals["plant.q1"]
"""
import os
import signal
import sys
import tempfile
import threading
import time as _time
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path

import numpy as np

from pendubot.atomic import replacing, writable_folder, write_json
from pendubot.cosim.events import TimedEvents
from pendubot.cosim.master import Master, SimulationError
from pendubot.cosim.scenario import Scenario, load_scenario
from pendubot.design.block import designed_values
from pendubot.errors import EnvironmentFault, PendubotError, environment_fault
from pendubot.provenance import provenance
from pendubot.run.metrics import compute_metrics, metric_variables
from pendubot.run.outcome import Outcome, describe, judge


class Failure(str, Enum):
    """Why a run did not finish ("" when it did). The sweep's error_kind column holds these values."""
    NONE = ""
    TIMEOUT = "timeout"          # longer than its wall-time budget (Deadline)
    FMU_ERROR = "fmu_error"      # an FMU call returned fmi2Error or fmi2Fatal
    DIVERGED = "diverged"        # an FMU error after the state had left the balance region (sweeps)
    CRASH = "crash"              # the worker process died (sweeps)
    EXCEPTION = "exception"      # anything else: an observer, a manipulator, the set-up
    INTERRUPTED = "interrupted"  # Ctrl-C


class RunTimeout(SimulationError):
    """The run took longer than its wall-time budget."""


@dataclass
class RunResult:
    scenario: Scenario
    time: np.ndarray
    signals: dict
    metrics: dict = field(default_factory=dict)
    status: str = "ok"
    error: str = ""
    failure: Failure = Failure.NONE
    wall_s: float = 0.0
    files: list = field(default_factory=list)
    outcome: Outcome = Outcome.RAN
    outcome_text: str = ""   # e.g. "fell at t = 1.23 s", "failed: <why>"


class Recorder:
    """Observer that keeps every recorded variable at every communication point, in one float64 array allocated at
    the start (8 bytes per value and point: a 400 s run at 0.01 s with 30 variables needs 10 MB)."""

    def __init__(self):
        self.names, self.count = [], 0
        self.time, self.data = np.empty(0), np.empty((0, 0))

    def on_start(self, master):
        self.names = [f"{inst.name}.{var.name}" for inst, var in master.record]
        points = master.scenario.steps + 1
        self.time, self.data, self.count = np.empty(points), np.empty((points, len(self.names))), 0

    def on_step(self, master, k, t):
        self.time[self.count] = t
        self.data[self.count] = [master.value(inst, var) for inst, var in master.record]
        self.count += 1

    def on_end(self, master):
        pass

    def arrays(self):
        n = self.count
        return self.time[:n], {name: self.data[:n, i] for i, name in enumerate(self.names)}


class Progress:
    """Observer that draws a one-line progress bar on a terminal."""

    def __init__(self, stream=sys.stderr, width=30):
        self.stream, self.width, self.last = stream, width, -1

    def on_start(self, master):
        self.steps, self.t0 = max(master.scenario.steps, 1), _time.perf_counter()

    def on_step(self, master, k, t):
        percent = int(100 * k / self.steps)
        if percent != self.last:
            self.last = percent
            filled = self.width * percent // 100
            self.stream.write(f"\r{master.scenario.path.name}: [{'#' * filled}{'.' * (self.width - filled)}] "
                              f"{percent:3d} percent  t = {t:.2f} s")
            self.stream.flush()

    def on_end(self, master):
        self.stream.write(f"  ({_time.perf_counter() - self.t0:.2f} s wall)\n")


class Deadline:
    """Observer that stops a run once it has taken more than deadline_s seconds of wall time since `started`."""

    def __init__(self, deadline_s, started=None):
        self.deadline_s = float(deadline_s)
        self.started = _time.perf_counter() if started is None else started

    def on_start(self, master):
        self.on_step(master, 0, master.time)

    def on_step(self, master, k, t):
        if _time.perf_counter() - self.started > self.deadline_s:
            raise RunTimeout(f"timeout: the run took more than {self.deadline_s:g} s of wall time; "
                                  f"stopped at t = {t:.6g} s")

    def on_end(self, master):
        pass


class Interrupt:
    """Observer that turns Ctrl-C into a stop at the next communication point. While installed (`with`), SIGINT
    only records the request: the default handler raises KeyboardInterrupt wherever the signal lands, often in a
    pythonfmu FMU's Python code, which turns it into fmi2Fatal and loses the instance. The KeyboardInterrupt is
    raised here instead, between FMU calls, so the run ends "interrupted" with what it recorded. Installed only in
    the main thread and over Python's default handler: a SIGINT that is ignored (sweep workers) or handled by
    someone else stays so, and off the main thread (where no handler can be set) nothing changes."""

    def __init__(self):
        self.requests, self.previous = 0, None

    def __enter__(self):
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.previous = signal.signal(signal.SIGINT, self._request)
        return self

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
            self.previous = None
        return False

    def _request(self, signum, frame):
        self.requests += 1   # a second Ctrl-C changes nothing: the run stops at the next point anyway

    def on_start(self, master):
        self.on_step(master, 0, master.time)

    def on_step(self, master, k, t):
        if self.requests:
            raise KeyboardInterrupt

    def on_end(self, master):
        pass


def write_csv(path, time, signals):
    """fmpy-compatible CSV: quoted header names, time first, full precision."""
    names = list(signals)
    data = np.column_stack([time] + [signals[n] for n in names]) if len(time) else np.zeros((0, len(names) + 1))
    with replacing(path) as tmp, open(tmp, "w") as f:
        _csv_rows(f, names, data)


def _csv_rows(f, names, data):
    f.write(",".join(f'"{n}"' for n in ["time"] + names) + "\n")
    for row in data:
        f.write(",".join(repr(float(v)) for v in row) + "\n")


MEMORY_SHARE = 0.5   # a run's recorder may take at most this share of the memory available when it starts


def available_memory_bytes():
    """MemAvailable of /proc/meminfo (Linux), else the free physical pages; None when neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_record_fits(scenario, variables):
    """Refuse, before anything runs, a run whose record would not fit in memory (its steps times its recorded
    variables, 8 bytes each), naming the numbers and what to change."""
    points = scenario.steps + 1
    need = points * (variables + 1) * 8
    available = available_memory_bytes()
    if available is not None and need > MEMORY_SHARE * available:
        raise PendubotError(
            f"{scenario.path.name}: {scenario.steps:,} steps of {scenario.step_s:g} s with {variables} recorded "
            f"variables need {need / 2**20:,.0f} MB for the record, more than half of the {available / 2**20:,.0f} "
            f"MB available; raise experiment.step_s, lower experiment.stop_s (--set experiment.stop_s=...) or "
            f"record fewer variables ([record])")


def write_result(out, result, scenario):
    """timeseries.csv and metrics.json of result into folder out (atomically); returns the files."""
    write_csv(out / "timeseries.csv", result.time, result.signals)
    write_json(out / "metrics.json", {"scenario": str(scenario.path), "title": scenario.title, "mode": scenario.mode,
                                      "status": result.status, "error": result.error,
                                      "outcome": result.outcome.value, "outcome_text": result.outcome_text,
                                      "steps_recorded": len(result.time), "wall_s": result.wall_s,
                                      "metrics": result.metrics, "provenance": provenance()})
    return [out / "timeseries.csv", out / "metrics.json"]


def keep_result(out, result, scenario):
    """Write result into out; when that fails (a full disk, a lost permission), write it into a new folder of the
    temporary directory instead and raise an EnvironmentFault that names both. Returns the files written."""
    try:
        return write_result(out, result, scenario)
    except OSError as exc:
        failed = environment_fault(exc, f"writing the results to {out} failed")
        try:
            kept = Path(tempfile.mkdtemp(prefix=f"pendubot-kept-{scenario.path.stem}-"))
            write_result(kept, result, scenario)
        except OSError:
            raise EnvironmentFault(f"{failed}; they could not be kept elsewhere either (the run's outcome: "
                                   f"{result.outcome_text})") from None
        raise EnvironmentFault(f"{failed}; the results are kept in {kept} instead") from None


def with_metric_record(scenario):
    """The scenario recording what it records plus what its metrics need (an empty record stays empty: the master
    records every output then)."""
    record = scenario.record and scenario.record + [v for v in metric_variables(scenario) if v not in scenario.record]
    return replace(scenario, record=record)


def run_scenario(scenario, out_dir=None, overrides=None, plot=False, progress=False, mode=None, warn=print,
                 deadline_s=None, observers=()):
    """deadline_s: optional wall-time budget in seconds, counted from this call; a run still going then stops
    at the next communication point with status "failed" and an error starting with "timeout".
    observers: more observers of the master (on_start, on_step, on_end), called after the runner's own."""
    started = _time.perf_counter()
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    if scenario.designed is None:
        scenario = scenario.with_designed(designed_values(scenario))
    scenario = replace(with_metric_record(scenario), mode=mode or scenario.mode)
    recorder = Recorder()
    own = [recorder] + ([Progress()] if progress else [])
    if deadline_s is not None:
        own.append(Deadline(deadline_s, started))
    interrupt = Interrupt()
    own.append(interrupt)
    out = None if out_dir is None else writable_folder(out_dir)
    master = Master(scenario, observers=own + list(observers), warn=warn)
    check_record_fits(scenario, len(master.record))
    if scenario.events:
        master.manipulators.append(TimedEvents(scenario, master.instances))
    status, error, failure = "ok", "", Failure.NONE
    t0 = _time.perf_counter()
    with interrupt:   # until the record is written, Ctrl-C only asks the run to stop (see Interrupt)
        try:
            master.run()
        except RunTimeout as exc:
            status, error, failure = "failed", str(exc), Failure.TIMEOUT
        except SimulationError as exc:
            status, error, failure = "failed", str(exc), Failure.FMU_ERROR
        except KeyboardInterrupt:
            status, error = "interrupted", f"interrupted (SIGINT) at t = {master.time:.6g} s"
            failure = Failure.INTERRUPTED
        except Exception as exc:  # an observer or a manipulator raised: keep what was recorded
            status, error = "failed", f"{type(exc).__name__} in the run at t = {master.time:.6g} s: {exc}"
            failure = Failure.EXCEPTION
        wall = _time.perf_counter() - t0
        time, signals = recorder.arrays()
        result = RunResult(scenario, time, signals, status=status, error=error, failure=failure, wall_s=wall)
        if len(time):
            result.metrics = compute_metrics(scenario, time, signals)
        if status != "ok":   # balanced and swung_up judge a whole run: a run that stopped early did neither
            result.metrics.update({key: False for key in ("balanced", "swung_up") if key in result.metrics})
        result.outcome = judge(status, result.metrics)
        result.outcome_text = describe(result.outcome, result.metrics, error)
        if out is not None:
            result.files = keep_result(out, result, scenario)
    late = interrupt.requests and status != "interrupted"   # Ctrl-C once no point was left: the run ended alone
    if plot and out_dir is not None and len(time) and not late:
        from pendubot.run import plots
        result.files += plots.scenario_figures(result, out)
    if status != "ok":
        kept = f"; wrote the {len(time)} points recorded before it to {out_dir}" if out_dir is not None else ""
        warn(f"{scenario.path.name}: run {status}: {error}{kept}")
    if status == "interrupted":
        raise KeyboardInterrupt(error)
    if late:
        raise KeyboardInterrupt(f"interrupted (SIGINT) as the run ended; it is kept with status {status!r}")
    return result
