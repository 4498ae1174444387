"""`pendubot sweep` (pendubot/cli.py calls add_arguments and cmd_sweep)."""
import argparse
import signal
import sys
import threading
from contextlib import contextmanager

from pendubot.errors import EXIT_INTERRUPTED, PendubotError, describe_os_error
from pendubot.sweep.chunks import DEFAULT_CHUNK
from pendubot.sweep.executors import CONNECT_TIMEOUT_S
from pendubot.sweep.run import ENGINES, run_sweep
from pendubot.sweep.summary import format_summary


def add_arguments(parser):
    parser.add_argument("sweep", help="a sweep file, e.g. scenarios/sweeps/noise_lqr_vs_lqg.toml")
    parser.add_argument("--workers", type=int, default=None,
                        help="local worker processes (default: one per core; 0: run in this process); with "
                             "--dask local: the number of Dask workers")
    parser.add_argument("--dask", metavar="ADDRESS|local", default=None,
                        help="run on Dask distributed: a scheduler address (tcp://host:8786) or 'local'")
    parser.add_argument("--dask-timeout", type=float, default=CONNECT_TIMEOUT_S, metavar="S",
                        help=f"give up on a Dask scheduler that has not answered within S seconds (default "
                             f"{CONNECT_TIMEOUT_S:g})")
    parser.add_argument("--out", default=None, help="results folder (default: results/sweeps/<sweep name>)")
    parser.add_argument("--resume", action="store_true", help="continue an interrupted sweep: skip finished runs")
    parser.add_argument("--timeseries", action="store_true", help="also keep every run's time series")
    parser.add_argument("--limit", type=int, default=None, help="run at most N runs now (the rest with --resume)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument("--engine", choices=ENGINES, default="auto",
                        help="auto (default): the batch engine (many runs in lockstep on numpy, a sample of them "
                             "rerun on the FMUs and compared bit for bit) where it runs the scenario exactly, else "
                             "the FMUs; batch: refuse a base it cannot run; fmu: every run on the FMUs")
    parser.add_argument("--chunk-size", type=int, default=None,
                        help=f"runs per batch-engine task (default {DEFAULT_CHUNK})")
    return parser


def cmd_sweep(args):
    """`pendubot sweep`: returns the exit code: 0 every run is recorded (failed runs are results too), 1 runs are
    left to do (--limit), 2 bad input, 130 interrupted (finished runs are kept: --resume)."""
    try:
        with sigterm_as_interrupt():
            result = run_sweep(args.sweep, out_dir=args.out, workers=args.workers, dask=args.dask,
                               resume=args.resume, timeseries=args.timeseries or None, progress=True,
                               plots=not args.no_plots, limit=args.limit, engine=args.engine,
                               chunk_size=args.chunk_size, flags=CLI_FLAGS, dask_timeout_s=args.dask_timeout)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except PendubotError as exc:
        print(f"pendubot sweep: {exc}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:   # a fault of the environment not met where it happens (those name what is kept)
        print(f"pendubot sweep: {describe_os_error(exc)}", file=sys.stderr)
        return 2
    report(result)
    return 0 if result.complete else 1


# what run_sweep's messages call its arguments, from the command line (from Python: the keyword arguments)
CLI_FLAGS = {"resume": "--resume", "out_dir": "--out", "engine": "--engine {}", "limit": "--limit"}


@contextmanager
def sigterm_as_interrupt():
    """SIGTERM (`kill PID`) stops the sweep as Ctrl-C does: the finished runs are kept, exit status 130."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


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
    if "outcome" in t.column_names:   # pendubot.run.outcome, as the runner reports it
        counts = {}
        for outcome in t.column("outcome").to_pylist():
            outcome = outcome or "not judged (recorded before outcomes)"
            counts[outcome] = counts.get(outcome, 0) + 1
        print("outcomes: " + ", ".join(f"{k} {n}" for k, n in sorted(counts.items(), key=lambda kv: -kv[1])),
              file=stream)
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
