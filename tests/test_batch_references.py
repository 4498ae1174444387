"""The batch engine against stored references (fast tier): short runs (1 s) of five shipped scenarios (lqg with the
steady and with the time-varying gain, lqg_ekf, lqg_tuned, swing_up_lqr started near the top so that the supervisor
switches, swing_up_lqg), a few runs of each as one batch on pendubot.batch.master.BatchMaster, every recorded
signal of every run compared as 64-bit patterns with tests/references/batch_<name>.npz.

Where the references come from: tools/make_batch_references.py ran the same runs (its RUNS: scenario files and
per-run overrides) one at a time on the committed FMUs (fmus/*.fmu through fmpy: pendubot.run.runner.run_scenario)
and saved what they recorded, with the [design] values they used, the sha256 of each FMU and of the scenario file.
So the reference comes from the FMUs, not from the engine under test; the test gives the engine the stored design
values (it checks the engine, not python-control's numbers). Regenerate them, when a change to the FMUs or the
scenarios is meant to change the results, with

    .venv/bin/python tools/make_batch_references.py

and commit tests/references/. The FMU tier (tests/test_batch.py) keeps comparing the engine with live FMU runs.
"""
import json

import numpy as np
import pytest

from pendubot import ROOT
from pendubot.batch.master import BatchMaster, BatchRecorder
from pendubot.batch.support import unsupported
from tools.make_batch_references import RUNS, SCENARIOS, fmus_of, reference_path, scenarios, sha256

pytestmark = pytest.mark.fast

REGENERATE = ".venv/bin/python tools/make_batch_references.py"


def shown(path):
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def load(name):
    path = reference_path(name)
    assert path.is_file(), f"{shown(path)} is missing: make it with `{REGENERATE} {name}`"
    with np.load(path) as stored:   # no pickles: plain arrays and strings
        return {key: stored[key] for key in stored.files}


def what_changed(name, reference, runs):
    """Why the stored reference may be out of date: the FMUs or the scenario file changed since it was made."""
    made, now = json.loads(str(reference["fmus"])), fmus_of(runs[0])
    changed = sorted(f for f in set(made) | set(now) if made.get(f) != now.get(f))
    file = RUNS[name][0]
    if str(reference["scenario_sha256"]) != sha256(SCENARIOS / file):
        changed.append(f"scenarios/{file}")
    since = (f"these files differ from the ones the reference was made with: {', '.join(changed)}" if changed else
             "the FMUs and the scenario file are the ones the reference was made with, so the batch engine (or "
             "what it runs: the components' classes) changed")
    return (f"{since}. Whether the FMUs still give the stored results: `{REGENERATE} --check`. If a change is meant "
            f"to change the results, regenerate the references from the FMUs with `{REGENERATE}` (and commit "
            "tests/references/); tests/test_batch.py compares the engine with the FMUs themselves")


@pytest.mark.parametrize("name", list(RUNS))
def test_every_signal_of_every_run_is_the_stored_fmu_reference_to_the_bit(name):
    reference = load(name)
    settings = RUNS[name][1]
    assert json.loads(str(reference["overrides"])) == settings, \
        f"{name}: the reference was made for other runs than tools/make_batch_references.py's RUNS; regenerate it " \
        f"with `{REGENERATE} {name}`"
    runs = scenarios(name, json.loads(str(reference["design"])))
    assert unsupported(runs[0]) is None
    master, recorder = BatchMaster(runs), BatchRecorder()
    master.observers.append(recorder)
    master.run()
    assert not master.failed.any()
    names = [str(n) for n in reference["names"]]
    problems = []
    if recorder.names != names:
        problems.append(f"recorded variables {recorder.names}, the reference has {names}")
    elif recorder.count != reference["time"].size:
        problems.append(f"{recorder.count} points, the reference has {reference['time'].size}")
    else:
        time = recorder.time[:recorder.count]
        if not np.array_equal(time.view(np.uint64), reference["time"].view(np.uint64)):
            problems.append("the communication points differ")
        for r, s in enumerate(settings):
            got, want = recorder.data[:recorder.count, :, r], reference["data"][:, :, r]
            differ = np.argwhere(np.ascontiguousarray(got).view(np.uint64) != want.view(np.uint64))
            if differ.size:
                point, j = differ[0]
                problems.append(f"run {r} {s}: {names[j]} at t = {time[point]:.2f} s (point {point}): "
                                f"{float(got[point, j])!r} (batch) vs {float(want[point, j])!r} (FMUs, stored); "
                                f"{len(differ)} values differ")
    assert not problems, f"{name}: the batch engine differs from the stored FMU reference " \
                         f"({shown(reference_path(name))}):\n  " + "\n  ".join(problems) + \
                         "\n" + what_changed(name, reference, runs)
    # the runs really differ (a batch that repeated run 0 would pass for run 0 only)
    finals = reference["data"][-1, names.index("plant.q1"), :]
    assert len(set(finals.tolist())) == len(settings)


def test_the_swing_up_references_hold_switches_of_the_supervisor():
    """The near-top starts do what RUNS says: the supervisor switches in them (else the references would not test
    the engine's per-run modes)."""
    for name in ("swing_up_lqr", "swing_up_lqg"):
        reference = load(name)
        names = [str(n) for n in reference["names"]]
        switches = reference["data"][-1, names.index("supervisor.switches"), :]
        assert (switches > 0).sum() >= 2, (name, switches)
