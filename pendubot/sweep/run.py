"""run_sweep: check, expand, compute each design once, run on an executor, store, summarize, plot."""
import hashlib
import json
import random
import time
from functools import partial
from dataclasses import dataclass
from pathlib import Path

from pendubot.atomic import replacing
from pendubot.cosim.scenario import ScenarioError
from pendubot.errors import EnvironmentFault, PendubotError, describe_os_error
from pendubot.provenance import provenance
from pendubot.run.runner import Failure
from pendubot.sweep.chunks import DEFAULT_CHUNK, make_chunks, run_task
from pendubot.sweep.executors import CONNECT_TIMEOUT_S, make_executor
from pendubot.sweep.lifeline import refuse_in_a_starting_worker
from pendubot.sweep.expand import expand
from pendubot.sweep.spec import Sweep, SweepError, load_sweep
from pendubot.sweep.store import PartWriter, check_out_dir, consolidate, read_rows, save_elsewhere, write_timeseries
from pendubot.sweep.summary import SweepProgress, summarize, write_summary
from pendubot.sweep.worker import build_scenario, run_spec, scenario_for


def check_runs(sweep, specs):
    """Before anything runs: per base, the scenario with the first run's settings must pass the master's static
    checks (variables, causality, connections); every distinct design is computed here, once, with python-control,
    and handed to its runs (spec.designed), so that workers never compute a design (nor import python-control)."""
    from pendubot.cosim.master import Master
    from pendubot.design.block import designed_values
    checked_base, designs = set(), {}
    for spec in specs:
        key = (spec.base, json.dumps(spec.design, sort_keys=True))
        if key not in designs:
            try:
                designs[key] = designed_values(scenario_for(spec))
            except Exception as exc:
                raise SweepError(f"{sweep.path}: design {spec.design} for base {spec.base} fails: "
                                 f"{type(exc).__name__}: {exc}") from None
        spec.designed = designs[key]
        if spec.base not in checked_base:
            checked_base.add(spec.base)
            try:
                Master(build_scenario(spec), warn=lambda message: None)
            except ScenarioError as exc:
                raise SweepError(f"{sweep.path}: base {spec.base} with this sweep's settings does not check: "
                                 f"{exc}") from None


@dataclass
class SweepResult:
    """What run_sweep gives: the results table, the summary, the files and the counts of runs.

    Attributes
    ----------
    sweep : Sweep
        The loaded sweep file.
    out_dir : pathlib.Path
        The results folder.
    table : pyarrow.Table
        results.parquet: one row per run finished so far (this call and earlier ones).
    runs_total : int
        The runs the sweep lists.
    runs_done_now : int
        The runs run by this call.
    runs_skipped : int
        The runs already finished before it (resume=True).
    summary : list
        The summary rows (summary.csv, summary.json).
    files : list of pathlib.Path
        The files written: results.parquet, the summaries, the plots.
    wall_s : float
        Wall time of the call, in seconds.
    """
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


ENGINES = ("auto", "batch", "fmu")

# how the messages name run_sweep's arguments: from Python its keyword arguments; the command line passes its flags
PYTHON_ARGUMENTS = {"resume": "resume=True", "out_dir": "out_dir=", "engine": 'engine="{}"', "limit": "limit="}


def naming(flags=None):
    """say(name, value=None): how the caller gives argument name (with value), e.g. "resume=True" or "--resume"."""
    names = {**PYTHON_ARGUMENTS, **(flags or {})}

    def say(name, value=None):
        return names[name].format(value) if "{}" in names[name] else names[name]
    return say


def choose_engines(sweep, specs, engine, say=naming()):
    """{base: (engine, why)}: "batch" where the batch engine runs the base exactly as the FMUs would (engine auto or
    batch), else "fmu"; engine "batch" on a base it cannot run is a SweepError."""
    from pendubot.batch.support import unsupported
    if engine not in ENGINES:
        raise SweepError(f"engine {engine!r} is not known; use one of {', '.join(ENGINES)}")
    chosen = {}
    for spec in specs:
        if spec.base in chosen:
            continue
        if engine == "fmu":
            chosen[spec.base] = ("fmu", say("engine", "fmu"))
            continue
        why = unsupported(build_scenario(spec))
        if why and engine == "batch":
            raise SweepError(f"{sweep.path}: {say('engine', 'batch')} cannot run base {spec.base}: {why}; use "
                             f"{say('engine', 'auto')} or {say('engine', 'fmu')}")
        chosen[spec.base] = ("fmu", why) if why else ("batch", "built only from this project's FMUs")
    return chosen


def mark_verification_sample(sweep, specs, todo, engines, done=None):
    """At least 3 (about 1 percent) of the batch engine's runs run now, drawn with the sweep's seed, are also run on
    the FMUs and compared bit for bit: in every invocation, a resumed one too (fewer only if it runs fewer on the
    batch engine). Returns the run_ids of the sample: these and the runs of earlier invocations that were checked."""
    batch = [s for s in todo if engines[s.base][0] == "batch"]
    count = min(len(batch), max(3, round(0.01 * len(batch))))
    sample = random.Random(f"verify-{sweep.seed}").sample(batch, count)
    for spec in sample:
        spec.verify = True
    current = {s.run_id for s in specs}
    earlier = {run_id for run_id, row in (done or {}).items() if row.get("verified") and run_id in current}
    return sorted(earlier | {s.run_id for s in sample})


def run_sweep(sweep_path, out_dir=None, workers=None, dask=None, resume=False, timeseries=None, progress=True,
              plots=True, limit=None, log=print, executor=None, fn=run_spec, engine="auto", chunk_size=None,
              flags=None, dask_timeout_s=CONNECT_TIMEOUT_S):
    """Run a sweep file: every run, one Parquet row each, then the summary, the verification and the plots.

    A run that fails is a row with its error, not an exception. Ctrl-C stops the sweep and keeps every finished
    run (KeyboardInterrupt is raised again); resume=True then runs the rest.

    Parameters
    ----------
    sweep_path : str or pathlib.Path
        The sweep file, or a shipped sweep's name (pendubot.shipped.resolve).
    out_dir : str or pathlib.Path, optional
        The results folder (default: results/sweeps/<name>/).
    workers : int, optional
        Local worker processes (default: one per core; 0: in this process); with dask="local", its workers.
    dask : str, optional
        A Dask scheduler's address ("tcp://host:8786") or "local" for a LocalCluster; None: a local pool.
    resume : bool
        Skip the runs already recorded in out_dir/parts (without it, a folder that holds results is refused).
    timeseries : bool, optional
        Also keep each run's time series (timeseries/<run_id>.parquet); None: as the sweep file says.
    progress : bool
        Show a progress bar on stderr.
    plots : bool
        Write the plots of the file's [[report.plots]].
    limit : int, optional
        Run at most this many runs now (the rest later with resume=True).
    log : callable
        Called with each line of the sweep's report.
    executor : object, optional
        An executor (pendubot.sweep.executors) used instead of the one workers and dask make.
    fn : callable
        fn(spec) -> row for one run on the FMUs (default: run_spec); one defined in the caller's main module
        needs its `if __name__ == "__main__":` guard.
    engine : str
        "auto" (the batch engine where it runs the scenario exactly, else the FMUs), "batch" or "fmu".
    chunk_size : int, optional
        Runs per batch-engine task (default: 1000).
    flags : dict, optional
        How messages name the arguments (pendubot.sweep.cli passes the command's flags; default: these keyword
        arguments).
    dask_timeout_s : float
        How long to wait for the Dask scheduler's answer, in seconds.

    Returns
    -------
    SweepResult
        The results table, the summary, the files written and the counts of runs.

    Raises
    ------
    SweepError
        Before anything runs: a mistake in the sweep file or its bases, no runs, an unknown engine or one that
        cannot run a base, results in out_dir without resume=True, another sweep writing there, Dask workers
        that do not fit. After the sweep: the verification sample found a difference between the batch engine
        and the FMUs (the results stay written).
    EnvironmentFault
        The results folder cannot be written (before any run), writing fails during the sweep (naming where the
        computed runs are), or the Dask scheduler cannot be reached.
    KeyboardInterrupt
        Ctrl-C or SIGTERM; every finished run is kept.
    """
    say = naming(flags)
    refuse_in_a_starting_worker()
    t_start = time.perf_counter()
    sweep = load_sweep(sweep_path)
    if timeseries is not None:
        sweep.timeseries = bool(timeseries)
    specs = expand(sweep)
    if not specs:
        raise SweepError(f"{sweep.path}: the sweep has no runs")
    check_runs(sweep, specs)
    engines = choose_engines(sweep, specs, engine, say)
    out = Path(out_dir) if out_dir is not None else default_out_dir(sweep.path)
    check_out_dir(out, sweep.timeseries, say("out_dir"))
    lock = _lock(out, say)
    try:
        done = read_rows(out / "parts", log)
        if done and not resume:
            raise SweepError(f"{out}/parts already holds {len(done)} finished run(s) of an earlier sweep; pass "
                             f"{say('resume')} to continue it, or give another {say('out_dir')} (or delete {out})")
        current = {s.run_id for s in specs}
        # a run whose worker died (error_kind "crash") is tried again on --resume; every other row is final
        todo = [s for s in specs if s.run_id not in done or done[s.run_id].get("error_kind") == Failure.CRASH.value]
        skipped = len(specs) - len(todo)
        if limit is not None:
            todo = todo[:max(0, int(limit))]
        sample = mark_verification_sample(sweep, specs, todo, engines, done)
        _write_manifest(out, sweep, specs, engines)
        executor = executor or make_executor(workers, dask, dask_timeout_s)
        note = f" ({sweep.duplicates} identical runs listed once)" if sweep.duplicates else ""
        log(f"{sweep.path.name}: {len(specs)} runs{note}; {skipped} already finished, {len(todo)} to run now "
            f"-> {out}")
        for base, (name, why) in engines.items():
            log(f"  {base}: {'batch engine' if name == 'batch' else 'FMUs'} ({why})")
        batch = [s for s in todo if engines[s.base][0] == "batch"]
        tasks = make_chunks(batch, chunk_size or DEFAULT_CHUNK, set(sweep.seed_targets)) + [
            s for s in todo if engines[s.base][0] == "fmu"]
        bar = SweepProgress(sweep.path.stem, len(specs), already=skipped, enabled=progress)
        started = time.perf_counter()
        _execute(executor, tasks, partial(run_task, fmu=fn), out, bar, log, skipped, say)
        if todo:
            took = time.perf_counter() - started
            log(f"ran {len(todo)} runs in {took:.1f} s ({len(todo) / took:.3g} runs/s)")
        try:
            table = consolidate(out, sweep, specs, log)
            verdict = _write_verification(out, table, sample)
            summary = summarize(table, sweep)
            files = [out / "results.parquet"] + write_summary(out, summary)
            if plots and table.num_rows:
                from pendubot.sweep.plots import make_plots
                files += make_plots(table, sweep.meta(), out, warn=log)
        except OSError as exc:
            raise EnvironmentFault(f"{describe_os_error(exc, 'writing the results')}; every run computed is kept in "
                                   f"{out / 'parts'}: run again with {say('resume')} to write them") from None
        stale = len(set(done) - current)
        if stale:
            log(f"note: {stale} recorded run(s) in {out}/parts are not part of this sweep any more (kept, not in "
                "results.parquet)")
    finally:
        _unlock(lock)
    result = SweepResult(sweep, out, table, len(specs), len(todo), skipped, summary, files,
                         time.perf_counter() - t_start)
    if verdict["differs"]:
        raise SweepError(f"the batch engine's results differ from the FMUs' in {len(verdict['differs'])} of the "
                         f"{verdict['checked']} runs of the verification sample ({out / 'verification.json'}): "
                         f"{verdict['differs'][0]}; rerun with {say('engine', 'fmu')}, and report it")
    if verdict["identical"]:
        log(f"verification: {verdict['identical']} batch-engine runs rerun on the FMUs, identical bit for bit"
            + (f" ({len(verdict['not_compared'])} not compared)" if verdict["not_compared"] else ""))
    return result


def _write_verification(out, table, sample):
    """verification.json: the sample and, per run checked so far, its verdict."""
    verdicts = dict(zip(table.column("run_id").to_pylist(), table.column("verified").to_pylist())) \
        if "verified" in table.column_names else {}
    checked = {run_id: verdicts[run_id] for run_id in sample if verdicts.get(run_id)}
    verdict = {"sample": sample, "checked": len(checked),
               "identical": sum(v == "identical" for v in checked.values()),
               "differs": [f"{run_id}: {v}" for run_id, v in checked.items() if v.startswith("differs")],
               "not_compared": [f"{run_id}: {v}" for run_id, v in checked.items() if v.startswith("not compared")]}
    with replacing(out / "verification.json") as tmp:
        tmp.write_text(json.dumps(verdict, indent=2) + "\n")
    return verdict


def _execute(executor, todo, fn, out, bar, log, recorded_before, say=naming()):
    """Run todo on the executor, writing each row (and its time series) to out/parts as it comes. On Ctrl-C the
    rows so far are kept and KeyboardInterrupt is raised again. When writing fails (a full disk), the sweep stops:
    the rows not written go to a file in the temporary folder, and EnvironmentFault says where everything is. An
    OSError of the executor itself (its worker processes cannot start) is an EnvironmentFault naming the executor."""
    writer = PartWriter(out / "parts")
    interrupted, failed, stopped, writing = False, None, None, out / "parts"
    try:
        if todo:
            with executor:
                log(f"running on {executor.describe()}")
                for rows in executor.run(todo, fn):
                    for row in rows if isinstance(rows, list) else [rows]:   # a chunk gives a list
                        series = row.pop("_timeseries", None)
                        try:
                            if series is not None:
                                writing = out / "timeseries"
                                write_timeseries(out, row["run_id"], series)
                        except OSError as exc:
                            writer.add(row, flush=False)   # the row is kept all the same
                            raise _WriteFailed() from exc
                        writing = out / "parts"
                        try:
                            writer.add(row)   # in its buffer also when the flush fails
                        except OSError as exc:
                            raise _WriteFailed() from exc
                        bar.update(row)
    except KeyboardInterrupt:
        interrupted = True
    except _WriteFailed as exc:
        failed = exc.__cause__
    except PendubotError:   # e.g. a scheduler that does not answer (an EnvironmentFault, an OSError too)
        raise
    except OSError as exc:   # the executor's own (e.g. a worker process that cannot start)
        stopped = exc
    finally:
        try:
            writer.flush()
        except OSError as exc:
            failed, writing = (failed, writing) if failed else (exc, out / "parts")
        bar.close()
    if failed is not None:
        raise _unsaved(failed, writing, writer, out, recorded_before, say)
    if stopped is not None:
        raise EnvironmentFault(f"{describe_os_error(stopped, 'running the sweep on ' + executor.describe())}; the "
                               f"sweep stopped: {recorded_before + writer.written} finished runs are kept in "
                               f"{out / 'parts'}; then run again with {say('resume')}")
    if interrupted:
        log(f"interrupted: {recorded_before + writer.written} of {bar.total} runs are recorded in {out}/parts; "
            f"run the same command with {say('resume')} to finish the others")
        raise KeyboardInterrupt


class _WriteFailed(Exception):
    """Writing a row or its time series failed (the OSError is its __cause__)."""


def _unsaved(exc, writing, writer, out, recorded_before, say):
    """The one-line EnvironmentFault of a write to folder `writing` that failed mid-sweep, after saving the rows
    not written."""
    kept = f"{recorded_before + writer.written} finished runs are kept in {out / 'parts'}"
    if writer.buffer:
        elsewhere = save_elsewhere(writer.buffer, out.name)
        kept += (f", the {len(writer.buffer)} not written there in {elsewhere} (move it into {out / 'parts'})"
                 if elsewhere else f"; the last {len(writer.buffer)} computed runs could not be written anywhere")
    doing = "writing the results" if exc.filename else f"writing the results to {writing}"   # pyarrow names none
    return EnvironmentFault(f"{describe_os_error(exc, doing)}; the sweep stopped: {kept}; then run again with "
                            f"{say('resume')}")


def _write_manifest(out, sweep, specs, engines):
    manifest = {"sweep_file": str(sweep.path), "sweep_sha256": hashlib.sha256(sweep.file.text.encode()).hexdigest(),
                "bases": {name: str(path) for name, (_, path) in zip(sweep.base_names, sweep.bases)},
                "engines": {base: {"engine": name, "why": why} for base, (name, why) in engines.items()},
                "runs": len(specs), "meta": sweep.meta(), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "provenance": provenance()}
    with replacing(out / "sweep.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=2, default=str) + "\n")


def _lock(out, say=naming()):
    try:
        import fcntl
    except ImportError:
        return None
    f = open(out / ".lock", "w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise SweepError(f"another sweep is writing to {out}; wait for it or give another {say('out_dir')}") from None
    return f


def _unlock(f):
    if f is not None:
        f.close()

