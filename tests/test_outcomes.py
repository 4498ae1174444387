"""A run says what really happened: one outcome (pendubot.run.outcome) in the summary line, metrics.json and the exit
code; strict JSON; mistakes and faults of the environment as one line without a traceback, found before the run
where they can be; what was computed is kept when writing it fails. The exit codes are pendubot.errors'."""
import csv
import errno
import json
import subprocess
import sys
import warnings

import pytest

from pendubot import SCENARIO_DIR
from pendubot.cli import main
from pendubot.errors import EXIT_INPUT, EXIT_OK, EXIT_RUN_FAILED, EnvironmentFault, PendubotError
from pendubot.run import runner
from pendubot.run.outcome import Outcome, describe, judge

NOMINAL = str(SCENARIO_DIR / "lqr_nominal.toml")
SHORT = ["--set", "experiment.stop_s=0.5"]


def strict_json(path):
    """The file's JSON; NaN or Infinity in it (not JSON) fail the test."""
    def refuse(constant):
        raise AssertionError(f"{path} holds {constant}, which is not JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.fast
@pytest.mark.parametrize("status, metrics, outcome", [
    ("ok", {"balanced": True}, Outcome.BALANCED),
    ("ok", {"balanced": False, "fell_at_s": 1.5}, Outcome.FELL),
    ("ok", {"swung_up": True}, Outcome.SWUNG_UP),
    ("ok", {"swung_up": False}, Outcome.NOT_SWUNG_UP),
    ("ok", {}, Outcome.RAN),
    ("failed", {"balanced": True}, Outcome.FAILED),
    ("interrupted", {"balanced": True}, Outcome.INTERRUPTED),
])
def test_judge_gives_one_outcome_and_a_failed_run_never_succeeds(status, metrics, outcome):
    assert judge(status, metrics) is outcome
    assert outcome.success == (outcome in (Outcome.BALANCED, Outcome.SWUNG_UP, Outcome.RAN))


@pytest.mark.fast
def test_describe_says_when():
    assert describe(Outcome.FELL, {"fell_at_s": 1.25}) == "fell at t = 1.25 s"
    assert describe(Outcome.SWUNG_UP, {"time_to_balance": 28.5}) == "swung up and balanced at t = 28.5 s"
    assert describe(Outcome.FAILED, {"fell_at_s": 0.5}, "doStep refused") == "fell at t = 0.5 s, then failed: " \
                                                                             "doStep refused"
    assert describe(Outcome.FAILED, {"fell_at_s": float("nan")}, "x") == "failed: x"


@pytest.mark.fmu
def test_a_run_that_fails_at_its_start_says_failed_in_strict_json(tmp_path, capsys):
    """The issue's case: m1 = 1.7e308 makes the plant's first step non-finite. Before: `balanced 1`, exit 1 with
    "balanced": true and "rms_u": NaN in metrics.json, and numpy's empty-slice warnings."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # numpy's "Mean of empty slice" fails the test
        code, out, err = run_cli(capsys, "run", NOMINAL, "--set", "plant.m1=1.7e308", "--out", str(tmp_path))
    assert code == EXIT_RUN_FAILED
    assert out.startswith("lqr_nominal.toml: failed: FMU plant"), out
    assert "balanced" not in out
    record = strict_json(tmp_path / "metrics.json")
    assert record["outcome"] == "failed" and record["outcome_text"].startswith("failed: ")
    assert record["metrics"]["balanced"] is False and record["metrics"]["rms_u"] is None


@pytest.mark.fmu
def test_a_run_in_which_the_pendulum_falls_exits_1_and_says_when(tmp_path, capsys):
    """q1 starts 0.33 rad past upright, outside the paper's LQR's region of attraction (docs/design.md)."""
    code, out, _ = run_cli(capsys, "run", NOMINAL, "--set", "plant.q1_0=1.9", *SHORT, "--out", str(tmp_path))
    assert code == EXIT_RUN_FAILED
    assert out.startswith("lqr_nominal.toml: fell at t = "), out
    record = strict_json(tmp_path / "metrics.json")
    assert record["outcome"] == "fell" and record["metrics"]["balanced"] is False
    assert 0 < record["metrics"]["fell_at_s"] <= 0.5


@pytest.mark.fmu
def test_a_balanced_run_exits_0_and_the_experiment_is_settable(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "run", NOMINAL, *SHORT, "--set", "experiment.mode=jacobi", "--out", str(tmp_path))
    assert code == EXIT_OK and out.startswith("lqr_nominal.toml: balanced, 51 points"), out
    record = strict_json(tmp_path / "metrics.json")
    assert record["outcome"] == "balanced" and record["mode"] == "jacobi" and record["steps_recorded"] == 51


@pytest.mark.fmu
def test_a_swing_up_that_balances_reports_it(capsys):
    """Before: `balanced 0` for a run that swung up and balanced (balanced judges a run that starts upright)."""
    code, out, _ = run_cli(capsys, "run", str(SCENARIO_DIR / "swing_up_lqr.toml"))
    assert code == EXIT_OK and out.startswith("swing_up_lqr.toml: swung up and balanced at t = "), out
    assert "balanced  " not in out


@pytest.mark.fast
@pytest.mark.parametrize("argv, says", [
    (["--set", "experiment.stop=2"], "the experiment has no key 'stop'"),
    (["--set", "plant.m1=heavy"], "the value must be a number"),
    (["--set", "m1=1"], "write instance.variable=value"),
    (["--set", "experiment.step_s=1e-9", "--set", "experiment.stop_s=4"], "4,000,000,000 steps"),
])
def test_command_line_mistakes_are_one_line_before_the_run(capsys, argv, says):
    """step_s = 1e-9: before, an IndexError from the recorder after its 4e9-row allocation had failed."""
    code, out, err = run_cli(capsys, "run", NOMINAL, *argv)
    assert code == EXIT_INPUT and out == ""
    assert says in one_line(err)


@pytest.mark.fast
def test_an_output_path_that_is_a_file_is_refused_before_the_run(tmp_path, capsys):
    """Before: a FileExistsError traceback after the whole run, and the result lost."""
    blocker = tmp_path / "results"
    blocker.write_text("mine")
    for out in (blocker, blocker / "lqg"):
        code, stdout, err = run_cli(capsys, "run", NOMINAL, "--out", str(out))
        assert code == EXIT_INPUT and stdout == ""
        assert f"{blocker} is a file, not a folder" in one_line(err)
    assert blocker.read_text() == "mine"


@pytest.mark.fmu
def test_results_are_kept_elsewhere_when_writing_them_fails(tmp_path, monkeypatch, capsys):
    """A full disk while the results are written (ENOSPC from the CSV writer): the run's record is written to a new
    folder of the temporary directory, and the one-line message names both folders."""
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    out = tmp_path / "out"
    real = runner.write_csv

    def full_disk(path, time, signals):
        if path.parent == out:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, time, signals)

    monkeypatch.setattr(runner, "write_csv", full_disk)
    with pytest.raises(EnvironmentFault) as caught:
        runner.run_scenario(NOMINAL, out_dir=out, overrides={"experiment.stop_s": 0.5})
    kept = list((tmp_path / "tmp").glob("pendubot-kept-lqr_nominal-*"))
    assert len(kept) == 1 and f"the results are kept in {kept[0]}" in str(caught.value)
    assert "No space left on device" in str(caught.value) and "free space" in str(caught.value)
    with open(kept[0] / "timeseries.csv") as f:
        assert len(list(csv.reader(f))) == 52   # header and 51 points
    assert strict_json(kept[0] / "metrics.json")["outcome"] == "balanced"
    code, _, err = run_cli(capsys, "run", NOMINAL, *SHORT, "--out", str(out))
    assert code == EXIT_INPUT and "the results are kept in" in one_line(err)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    runner.run_scenario(NOMINAL, out_dir=out, overrides={"experiment.stop_s": 1.0})
    return out


@pytest.mark.fmu
def test_animate_refuses_what_is_not_a_time_series(run_folder, tmp_path, capsys):
    """Before: IndexError on a 1-point result, ValueError on a file that is not a time series."""
    with open(run_folder / "timeseries.csv") as f:
        rows = list(csv.reader(f))
    one = tmp_path / "one.csv"
    one.write_text("\n".join(",".join(r) for r in rows[:2]) + "\n")
    for target, says in ((run_folder / "metrics.json", "is not a time series"), (one, "1 point(s)")):
        code, out, err = run_cli(capsys, "animate", str(target), "-o", str(tmp_path / "a.gif"))
        assert code == EXIT_INPUT and says in one_line(err)
    code, _, err = run_cli(capsys, "animate", str(run_folder), "--speed", "0", "-o", str(tmp_path / "a.gif"))
    assert code == EXIT_INPUT and "must be positive" in one_line(err)
    assert not (tmp_path / "a.gif").exists()


@pytest.mark.fmu
def test_animate_draws_non_finite_angles_as_gaps(run_folder, tmp_path, capsys):
    """Before: `math domain error` on an infinite angle."""
    with open(run_folder / "timeseries.csv") as f:
        rows = list(csv.reader(f))
    q1 = rows[0].index("plant.q1")
    for k, row in enumerate(rows[1:]):
        row[q1] = "nan" if k % 2 else "inf"
    broken = tmp_path / "broken.csv"
    with open(broken, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    code, out, _ = run_cli(capsys, "animate", str(broken), "-o", str(tmp_path / "b.gif"))
    assert code == EXIT_OK and (tmp_path / "b.gif").stat().st_size > 0


@pytest.mark.fast
def test_every_error_the_package_reports_is_a_pendubot_error():
    from pendubot.build.native_proxy import ProxyError
    from pendubot.cosim.master import SimulationError
    from pendubot.cosim.scenario import ScenarioError
    from pendubot.interop.libcosim import LibcosimError
    from pendubot.sweep.spec import SweepError
    from pendubot.interop.ssp_archive import ArchiveError
    for error in (ProxyError, SimulationError, ScenarioError, LibcosimError, SweepError, runner.RunTimeout,
                  ArchiveError):
        assert issubclass(error, PendubotError), error
    assert SimulationError.exit_code == EXIT_RUN_FAILED and ScenarioError.exit_code == EXIT_INPUT


@pytest.mark.fmu
def test_the_command_prints_one_line_and_no_traceback_in_a_real_process(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    done = subprocess.run([sys.executable, "-m", "pendubot.cli", "run", NOMINAL, "--out", str(blocker)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == EXIT_INPUT and done.stdout == ""
    assert one_line(done.stderr).startswith("pendubot run: the output folder")


@pytest.mark.fmu
def test_the_harness_reports_mistakes_as_pendubot_errors(tmp_path):
    """FmuHarness's refusals (an unknown variable, a second step size) are PendubotErrors that still are the
    KeyError and ValueError they were, with a message that lists what there is."""
    from pendubot import FMU_DIR
    from pendubot.errors import UnknownName, UsageError
    from pendubot.fmi.harness import FmuHarness
    with FmuHarness(FMU_DIR / "LqrGain.fmu") as fmu:
        fmu.initialize()
        with pytest.raises(UnknownName) as caught:
            fmu.get("K9")
        assert isinstance(caught.value, KeyError) and str(caught.value).startswith("LqrGain.fmu has no variable 'K9'")
        assert fmu.step(0.01)
        with pytest.raises(UsageError):
            fmu.step(0.02)


@pytest.mark.fast
def test_export_ssp_refuses_a_folder_or_a_blocked_path_before_it_packs(tmp_path, capsys):
    """Before: `'<out>.tmp' '<out>': Is a directory`, naming a temporary file the user never gave."""
    (tmp_path / "file").write_text("")
    for out, says in ((tmp_path, "is a folder; name the .ssp file to write"),
                      (tmp_path / "file" / "x.ssp", "is a file, not a folder; remove it or give another -o")):
        code, stdout, err = run_cli(capsys, "export-ssp", NOMINAL, "-o", str(out))
        assert code == EXIT_INPUT and stdout == "" and says in one_line(err) and ".tmp" not in err
