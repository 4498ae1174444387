"""Make the stored references of the batch engine's fast test (tests/test_batch_references.py): short runs (1 s) of
five shipped scenarios (six sets of runs) on the committed FMUs (fmus/*.fmu through fmpy:
pendubot.run.runner.run_scenario, one run at a time), every output of every component at every communication
point, saved as tests/references/batch_<name>.npz.

    .venv/bin/python tools/make_batch_references.py            # writes tests/references/batch_*.npz
    .venv/bin/python tools/make_batch_references.py --check    # writes nothing; exit 1 if a stored result differs

Rerun it when a change to the FMUs (fmus/), to the scenarios or to the runs below is meant to change the results;
then commit the new files. The references come from the FMUs, not from the batch engine the test checks.

Each file holds, for one scenario and a few runs of it (numpy arrays, no pickles):
- time (points,), data (points, signals, runs), names (signals,): the FMUs' record, as 64-bit floats;
- design: the [design] block's values as JSON (the test gives the batch engine these, so that it checks the
  engine, not python-control's numbers); overrides: each run's settings, as JSON; stop_s;
- fmus: JSON {file name: sha256} of the FMUs the runs used, scenario_sha256 of the scenario file (the test names
  what changed since the reference was made).
"""
import argparse
import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

if __package__ in (None, ""):   # run as a script: the checkout's packages first
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pendubot import ROOT  # noqa: E402
from pendubot.cosim.scenario import load_scenario  # noqa: E402

REFERENCES = ROOT / "tests" / "references"
SCENARIOS = ROOT / "scenarios"
HALF_PI = 1.5707963267948966
STOP_S = 1.0   # 101 points at step_s = 0.01

# name -> (scenario file, one dict of overrides per run): per-run seeds, masses, start angles and modes, as in
# tests/test_batch.py, so that the runs of one batch differ
RUNS = {
    "lqg": ("lqg.toml", [{"noise.seed": 1, "plant.m1": 0.1}, {"noise.seed": 2, "plant.m1": 0.11},
                         {"noise.seed": 3, "kalman.M_11": 0.004}]),
    # the time-varying gain (one gain_mode per batch), with the filter's Rn differing between the runs
    "lqg_time_varying": ("lqg.toml", [{"noise.seed": s, "kalman.gain_mode": 1, "kalman.Rn_11": r}
                                      for s, r in [(1, 1e-3), (2, 3e-3)]]),
    "lqg_ekf": ("lqg_ekf.toml", [{"noise.seed": 1, "kalman.m2": 0.08}, {"noise.seed": 2, "kalman.m2": 0.09}]),
    "lqg_tuned": ("lqg_tuned.toml", [{"noise.seed": 1, "plant.m1": 0.1, "plant.m2": 0.08},
                                     {"noise.seed": 2, "plant.m1": 0.125, "plant.m2": 0.06}]),
    # near the top (the supervisor switches): caught at once; caught and released; caught and released again and
    # again (a wide catch region); starting in the balancing mode and released at once
    "swing_up_lqr": ("swing_up_lqr.toml", [{"plant.q1_0": 1.55, "supervisor.catch_level": 2.0},
                                           {"plant.q1_0": 1.45, "supervisor.catch_level": 20.0},
                                           {"plant.q1_0": 1.52, "supervisor.catch_level": 5.0},
                                           {"plant.q1_0": 0.5, "supervisor.mode_0": 1}]),
    # through the noise and the extended Kalman filter: from hanging down; swinging and then caught (at 0.86 s) and
    # released; caught and released near the top
    "swing_up_lqg": ("swing_up_lqg.toml", [{"noise.seed": 1, "plant.q1_0": -HALF_PI + 0.1},
                                           {"noise.seed": 1, "plant.q1_0": 1.3, "supervisor.catch_level": 2.0},
                                           {"noise.seed": 2, "plant.q1_0": 1.52, "supervisor.catch_level": 5.0}]),
}


def reference_path(name):
    return REFERENCES / f"batch_{name}.npz"


def sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def scenarios(name, designed):
    """The runs of `name` as Scenarios, with the designed values `designed` and STOP_S."""
    file, settings = RUNS[name]
    return [replace(load_scenario(SCENARIOS / file, s).with_designed(designed), stop_s=STOP_S) for s in settings]


def fmus_of(scenario):
    """{FMU file name: sha256} of the scenario's components."""
    return {c.fmu.name: sha256(c.fmu) for c in sorted(scenario.components.values(), key=lambda c: c.fmu.name)}


def make(name):
    """The reference of `name` from the FMUs: a dict of numpy arrays, as saved."""
    from pendubot.design.block import designed_values
    from pendubot.run.runner import run_scenario
    file, settings = RUNS[name]
    designed = designed_values(load_scenario(SCENARIOS / file))
    runs = scenarios(name, designed)
    results = [run_scenario(scenario, warn=lambda message: None) for scenario in runs]
    for result, s in zip(results, settings):
        if result.status != "ok":
            raise SystemExit(f"{name} {s}: the FMU run ended {result.status!r}: {result.error}")
    names = list(results[0].signals)
    assert all(list(r.signals) == names and np.array_equal(r.time, results[0].time) for r in results)
    data = np.stack([np.stack([r.signals[n] for n in names], axis=1) for r in results], axis=2)
    return {"time": np.asarray(results[0].time, dtype=np.float64), "data": data.astype(np.float64, copy=False),
            "names": np.array(names), "design": np.array(json.dumps(designed, sort_keys=True)),
            "overrides": np.array(json.dumps(settings)), "stop_s": np.array(STOP_S),
            "fmus": np.array(json.dumps(fmus_of(runs[0]), sort_keys=True)),
            "scenario_sha256": np.array(sha256(SCENARIOS / file))}


RESULTS = ("time", "data", "names", "design", "overrides", "stop_s")   # what the test compares or uses


def same(a, b, keys=RESULTS):
    """Two references equal in `keys`, every float as its 64 bits."""
    for key in keys:
        if (key in a) != (key in b):
            return False
        if key not in a:
            continue
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if x.dtype != y.dtype or x.shape != y.shape:
            return False
        if x.dtype == np.float64:
            if not np.array_equal(x.view(np.uint64), y.view(np.uint64)):
                return False
        elif not np.array_equal(x, y):
            return False
    return True


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="write nothing; exit 1 if a stored reference differs")
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"only these ({', '.join(RUNS)}); default: all")
    args = parser.parse_args(argv)
    unknown = [name for name in args.names if name not in RUNS]
    if unknown:
        parser.error(f"unknown {', '.join(unknown)}; the references are {', '.join(RUNS)}")
    stale = []
    for name in args.names or RUNS:
        reference, path = make(name), reference_path(name)
        if args.check:
            stored = dict(np.load(path)) if path.is_file() else None
            if stored is None or not same(reference, stored):
                stale.append(name)
                state = "stale: the FMUs give other results (or other runs); rerun without --check"
            elif not same(reference, stored, keys=("fmus", "scenario_sha256")):
                state = "up to date (the FMU or scenario files changed, their results did not)"
            else:
                state = "up to date"
            print(f"{path.relative_to(ROOT)}: {state}")
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **reference)
        runs, signals = reference["data"].shape[2], reference["data"].shape[1]
        print(f"wrote {path.relative_to(ROOT)}: {runs} runs x {signals} signals x {reference['time'].size} points, "
              f"{path.stat().st_size} bytes")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
