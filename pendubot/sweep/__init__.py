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

    [report]                        # optional: summary table and plots (pendubot.sweep.plots)
    group_by = ["base", "noise_variance"]
    metrics = ["rms_u", "integral_u2"]
    labels = { lqg = "LQG (Kalman + LQR)" }
    [[report.plots]]
    kind = "vs_axis"                # vs_axis | region | mismatch; see pendubot/sweep/plots.py

Targets: "inst.var" (a parameter or start value of a component of the base scenario); "design.KEY" with KEY one of
lqr_Q, lqr_R, lqr_method, Qn, Rn, Ts_s (K and the Kalman parameters are recomputed with python-control for every
run); "design.plant.NAME" (the model the controller is designed for). A plant parameter varied while [design].plant
stays as it is, is a model mismatch: the controller stays designed for the nominal plant.

Runs are listed in a fixed order (bases, then grid points, then draws); each has a stable run_id, a hash of its base
scenario (path and text) and of everything the sweep sets. Seeds and parameter draws come from numpy SeedSequences
keyed by (sweep seed, draw index, target name), so they do not depend on the worker count or the backend, and
adding a target or a grid value never changes the others' draws.

Results: out/parts/*.parquet, written as runs finish (at least once a second) and never rewritten (one that cannot
be read is moved to parts/damaged/ and costs only its runs), consolidated at the end into out/results.parquet
(atomically), one row per run: run_id, index, base, base_file, draw, seed, axis.*, set.*, design.*, status ("ok" |
"failed"), outcome (pendubot.run.outcome, as the runner judges it), success (the outcome's), error_kind (timeout |
diverged | fmu_error | crash | exception), error, metric.*, steps, wall_s, cpu_s, worker, worker_peak_rss_mb,
warnings, finished_at.
Every column except wall_s, cpu_s, worker, worker_peak_rss_mb and finished_at is the same for any worker count or
backend. A failed run (an FMU error, a diverged state, a timeout, a crashed worker, any Python exception) is recorded
with its error and never stops the others. --resume skips every run_id already in parts/, except runs whose
worker died (error_kind "crash"), which it tries again.

Execution: the submitting process checks everything (also that the results folder can be written) and computes
each distinct design once (python-control); workers (a local process pool, or Dask distributed) only load the
scenario, set the values and run the master. The pool's workers never run the caller's __main__ again (a script
without an `if __name__ == "__main__":` guard works) and exit when the sweep process dies, however it dies
(pendubot.sweep.lifeline).
"""
from pendubot.sweep.cli import main
from pendubot.sweep.executors import DaskExecutor, InlineExecutor, LocalPoolExecutor, make_executor
from pendubot.sweep.expand import RunSpec, expand
from pendubot.sweep.run import SweepResult, check_runs, run_sweep
from pendubot.sweep.spec import Sweep, SweepError, load_sweep
from pendubot.sweep.store import NONDETERMINISTIC_COLUMNS, read_rows
from pendubot.sweep.worker import build_scenario, run_spec

__all__ = ["Sweep", "SweepError", "load_sweep", "RunSpec", "expand", "build_scenario", "run_spec", "DaskExecutor",
           "InlineExecutor", "LocalPoolExecutor", "make_executor", "NONDETERMINISTIC_COLUMNS", "read_rows",
           "SweepResult", "check_runs", "run_sweep", "main"]
