"""Sweeps that lose nothing and say what happened in one line: damaged and foreign part files, a results folder
that is a file or cannot be written, a disk that fills up mid-sweep, messages that name what the caller used
(the command's flags, or run_sweep's keyword arguments), the outcome column, the verification sample of a resumed
sweep. Real sweeps of shipped scenarios, in this process (workers=0) unless said otherwise."""
import errno
import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pendubot import ROOT
from pendubot import sweep as sw
from pendubot.errors import EnvironmentFault
from pendubot.run.outcome import Outcome, judge

pytestmark = pytest.mark.fmu

SMALL = f"""
title = "small"
base = ["{ROOT / 'scenarios' / 'lqr_noisy.toml'}", "{ROOT / 'scenarios' / 'lqg.toml'}"]
seed = 7
[experiment]
stop_s = 0.2
[axes.noise_variance]
values = [1e-4, 1e-3]
set = ["noise.variance1", "noise.variance2", "noise.variance3", "noise.variance4"]
[monte_carlo]
runs = 2
seeds = ["noise.seed"]
"""
QUIET = dict(workers=0, progress=False, plots=False)


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def run(path, out, messages=None, **kwargs):
    log = messages.append if messages is not None else (lambda message: None)
    return sw.run_sweep(path, out_dir=out, log=log, **{**QUIET, **kwargs})


def parts(out):
    return {p.name: p.read_bytes() for p in (out / "parts").glob("*.parquet")}


def one_line(text):
    return text.strip() and "\n" not in text.strip() and "Traceback" not in text


# --- part files -------------------------------------------------------------------------------------------------
def test_a_damaged_part_file_costs_only_its_own_runs_and_is_moved_aside(small, tmp_path):
    out = tmp_path / "out"
    run(small, out, limit=3)
    first = parts(out)
    run(small, out, limit=3, resume=True)
    later = {name: data for name, data in parts(out).items() if name not in first}
    assert first and later   # the second invocation wrote its own part file(s); the first ones are as written
    kept = {r["run_id"]: r["finished_at"] for r in sw.read_rows(out / "parts").values()}
    damaged = sorted(first)[0]
    (out / "parts" / damaged).write_bytes(first[damaged][: len(first[damaged]) // 2])   # truncated
    lost = {r["run_id"] for r in pq.read_table(pa.BufferReader(first[damaged])).to_pylist()}

    messages = []
    done = run(small, out, messages, resume=True)
    assert done.complete and done.table.num_rows == 8
    assert done.runs_done_now == 8 - 6 + len(lost)   # the 2 never run, and the damaged file's runs: no others
    after = {r["run_id"]: r["finished_at"] for r in done.table.to_pylist()}
    assert all(after[run_id] == at for run_id, at in kept.items() if run_id not in lost)   # not rerun
    aside = out / "parts" / "damaged" / damaged
    assert aside.read_bytes() == first[damaged][: len(first[damaged]) // 2]   # moved, not deleted, unchanged
    said = [m for m in messages if "cannot be read" in m]
    assert len(said) == 1 and one_line(said[0]) and f"moved to {aside}" in said[0], messages


def test_a_foreign_parquet_file_in_parts_is_moved_aside_not_read_as_runs(small, tmp_path):
    out = tmp_path / "out"
    run(small, out, limit=2)
    foreign = out / "parts" / "notes.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), foreign)
    messages = []
    done = run(small, out, messages, resume=True)
    assert (done.runs_skipped, done.runs_done_now) == (2, 6)
    assert pq.read_table(out / "parts" / "damaged" / "notes.parquet").column("x").to_pylist() == [1, 2]
    said = [m for m in messages if "notes.parquet" in m]
    assert len(said) == 1 and "no run_id column: not a part file of a sweep" in said[0] and one_line(said[0])


# --- the results folder -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["out", "parts"])
def test_a_file_where_the_results_folder_should_be_is_refused_before_any_run(small, tmp_path, capsys, where):
    out = tmp_path / "out"
    if where == "out":
        out.write_text("a file")
        blocked = out
    else:
        out.mkdir()
        blocked = out / "parts"
        blocked.write_text("a file")
    assert sw.main([str(small), "--workers", "0", "--out", str(out), "--no-plots"]) == 2
    captured = capsys.readouterr()
    assert captured.err == (f"pendubot sweep: the sweep's results folder {blocked} is a file, not a folder; "
                            "remove it or give another --out\n")
    assert "runs" not in captured.out   # refused before anything ran
    assert blocked.read_text() == "a file"
    with pytest.raises(EnvironmentFault, match=rf"{blocked} is a file, not a folder; remove it or give another "
                                               r"out_dir=$"):
        run(small, out)


def test_a_results_folder_that_cannot_be_created_is_refused_before_any_run(small, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    out = tmp_path / "file" / "out"   # its parent is a file
    assert sw.main([str(small), "--workers", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (f"pendubot sweep: the sweep's results folder {out}: {tmp_path / 'file'} is a file, not a folder; "
                   "remove it or give another --out\n")


def test_a_full_disk_mid_sweep_stops_with_one_line_that_says_where_every_run_is(small, tmp_path, capsys,
                                                                                  monkeypatch):
    # the disk fills up after the first part file: every later write to parts/ fails with ENOSPC
    out, spare = tmp_path / "out", tmp_path / "spare"
    spare.mkdir()
    monkeypatch.setenv("TMPDIR", str(spare))
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)   # read TMPDIR again
    from pendubot.sweep import store
    write, written = pq.write_table, []

    def full_disk(table, where, *args, **kwargs):
        if str(where).startswith(str(out / "parts")) and written:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(where))
        written.append(where)
        return write(table, where, *args, **kwargs)

    monkeypatch.setattr(pq, "write_table", full_disk)
    monkeypatch.setattr(store.PartWriter, "__init__", _flush_every_run(store.PartWriter.__init__))
    assert sw.main([str(small), "--workers", "0", "--out", str(out), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    err = err.strip().splitlines()[-1]   # after the progress lines
    unsaved = list(spare.glob("pendubot-sweep-out-unsaved-*.parquet"))
    assert len(unsaved) == 1
    assert err.startswith(f"pendubot sweep: writing the results: '{out / 'parts'}/part-")
    assert "No space left on device (free space on that disk or write somewhere else)" in err
    assert (f"the sweep stopped: 1 finished runs are kept in {out / 'parts'}, the 1 not written there in "
            f"{unsaved[0]} (move it into {out / 'parts'}); then run again with --resume") in err
    recorded = sw.read_rows(out / "parts")
    elsewhere = pq.read_table(unsaved[0]).to_pylist()
    assert len(recorded) == 1 and len(elsewhere) == 1 and elsewhere[0]["status"] == "ok"
    # nothing lost: moved into parts/, the resumed sweep runs only the 6 never run
    monkeypatch.undo()
    os.replace(unsaved[0], out / "parts" / unsaved[0].name)
    done = run(small, out, resume=True)
    assert (done.runs_skipped, done.runs_done_now) == (2, 6) and done.complete


class PoolThatCannotStartMoreWorkers(sw.InlineExecutor):
    """Runs the first run, then fails as a pool does whose next worker process cannot start (EMFILE)."""

    def run(self, specs, fn=sw.run_spec):
        yield fn(specs[0])
        raise OSError(errno.EMFILE, os.strerror(errno.EMFILE))


def test_an_executor_that_fails_is_not_taken_for_a_write_and_keeps_the_runs_so_far(small, tmp_path):
    with pytest.raises(EnvironmentFault) as caught:
        run(small, tmp_path / "out", executor=PoolThatCannotStartMoreWorkers())
    kept = len(sw.read_rows(tmp_path / "out" / "parts"))   # the first task's runs (a chunk may hold several)
    assert kept >= 1 and one_line(str(caught.value))
    assert str(caught.value).startswith(f"running the sweep on {PoolThatCannotStartMoreWorkers().describe()}: Too "
                                        "many open files (")
    assert str(caught.value).endswith(f"; the sweep stopped: {kept} finished runs are kept in "
                                      f"{tmp_path / 'out' / 'parts'}; then run again with resume=True")


def _flush_every_run(init):
    def flushing(self, parts_dir, flush_s=1.0, max_rows=200):
        init(self, parts_dir, flush_s=0.0, max_rows=1)
    return flushing


# --- messages name what the caller used -------------------------------------------------------------------------
def test_messages_name_the_keyword_arguments_from_python_and_the_flags_from_the_command_line(small, tmp_path,
                                                                                              capsys):
    out = tmp_path / "out"
    run(small, out, limit=1)
    with pytest.raises(sw.SweepError) as raised:
        run(small, out)
    assert "pass resume=True to continue it, or give another out_dir=" in str(raised.value)
    assert "--" not in str(raised.value)
    assert sw.main([str(small), "--workers", "0", "--out", str(out)]) == 2
    assert "pass --resume to continue it, or give another --out" in capsys.readouterr().err
    base = tmp_path / "lqr_jacobi.toml"   # the batch engine runs the sampled-data mode only
    base.write_text((ROOT / "scenarios" / "lqr_nominal.toml").read_text().replace('"../fmus/', f'"{ROOT}/fmus/')
                    .replace('mode = "sampled-data"', 'mode = "jacobi"'))
    jacobi = tmp_path / "jacobi.toml"
    jacobi.write_text(f'base = "{base}"\n')
    with pytest.raises(sw.SweepError, match=r'engine="batch" cannot run base lqr_jacobi: .*; use engine="auto" '
                                            r'or engine="fmu"$'):
        run(jacobi, tmp_path / "jacobi", engine="batch")
    assert sw.main([str(jacobi), "--workers", "0", "--out", str(tmp_path / "jacobi"), "--engine", "batch"]) == 2
    assert "; use --engine auto or --engine fmu\n" in capsys.readouterr().err


# --- outcome ----------------------------------------------------------------------------------------------------
def test_every_row_has_the_runners_outcome_next_to_its_status(small, tmp_path):
    # 0.3: the LQR on noisy states falls, or blows up (an FMU stops it)
    text = SMALL.replace("values = [1e-4, 1e-3]", "values = [1e-4, 0.3]").replace("stop_s = 0.2", "stop_s = 1.0")
    path = tmp_path / "noisy.toml"
    path.write_text(text)
    for engine in ("fmu", "batch"):
        table = run(path, tmp_path / engine, engine=engine).table
        names = table.column_names
        assert names.index("outcome") == names.index("status") + 1 == names.index("success") - 1
        rows = table.to_pylist()
        for r in rows:
            metrics = {k[len("metric."):]: v for k, v in r.items() if k.startswith("metric.") and v is not None}
            outcome = judge(r["status"], metrics)
            assert r["outcome"] == outcome.value and r["success"] is outcome.success
        outcomes = {r["outcome"] for r in rows}
        assert Outcome.BALANCED.value in outcomes and outcomes & {Outcome.FELL.value, Outcome.FAILED.value}, engine


def test_the_outcome_of_failed_and_swing_up_rows():
    from pendubot.sweep.worker import Failure, _outcome
    assert _outcome(Failure.NONE, "", {"balanced": False, "swung_up": True})["outcome"] == "swung up and balanced"
    assert _outcome(Failure.NONE, "", {"balanced": False, "swung_up": False})["outcome"] == "did not swing up"
    for fell in ({"balanced": False}, {"fell_at_s": 0.0}, {"balanced": False, "fell_at_s": 1.5}):
        failed = _outcome(Failure.FMU_ERROR, "x", fell)
        assert (failed["outcome"], failed["success"], failed["error_kind"]) == ("failed", False, "diverged")
    assert _outcome(Failure.FMU_ERROR, "x", {"balanced": True, "fell_at_s": float("nan")})["error_kind"] == "fmu_error"
    # the runner marks every run that stopped early balanced = false; one that never left the region is no divergence
    assert _outcome(Failure.FMU_ERROR, "x", {"balanced": False, "fell_at_s": float("nan")})["error_kind"] == "fmu_error"
    assert _outcome(Failure.NONE, "", {"rms_u": float("nan")})["metric.rms_u"] is None   # null, as in metrics.json


# --- verification sample ----------------------------------------------------------------------------------------
def test_a_resumed_sweep_verifies_at_least_3_runs_too(tmp_path):
    path = tmp_path / "many.toml"
    path.write_text(SMALL.replace("runs = 2", "runs = 5"))   # 20 runs on the batch engine
    out = tmp_path / "out"
    first = run(path, out, limit=12)
    verified = lambda table: [r["run_id"] for r in table.to_pylist() if r["verified"]]
    before = verified(first.table)
    assert len(before) == 3
    messages = []
    done = run(path, out, messages, resume=True)   # 8 runs now: at least 3 of them verified as well
    now = [r for r in verified(done.table) if r not in before]
    assert len(now) == 3 and set(before) <= set(verified(done.table))
    verdict = json.loads((out / "verification.json").read_text())
    assert verdict["checked"] == verdict["identical"] == 6 and sorted(verdict["sample"]) == sorted(before + now)


def test_a_real_full_disk_mid_sweep_loses_no_run(tmp_path):
    """The same on a real file system that fills up: a 48 kB tmpfs as --out, mounted in a user and mount namespace
    of its own (`unshare -rm`; skipped where that is not allowed)."""
    import shutil
    import subprocess
    import sys
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode:
        pytest.skip("unshare -rm (a user and mount namespace) is not available here")
    sweep, mnt, spare = tmp_path / "many.toml", tmp_path / "mnt", tmp_path / "spare"
    sweep.write_text(SMALL.replace("runs = 2", "runs = 75"))   # 300 runs
    mnt.mkdir()
    spare.mkdir()
    pendubot = Path(sys.executable).with_name("pendubot")
    script = (f"mount -t tmpfs -o size=48k tmpfs {mnt} && TMPDIR={spare} {pendubot} sweep {sweep} --workers 0 "
              f"--engine fmu --out {mnt}/out --no-plots; echo rc=$?; "
              f"{sys.executable} -c 'import sys; from pendubot.sweep import read_rows; "
              f"print(\"recorded\", len(read_rows(sys.argv[1])))' {mnt}/out/parts")
    done = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=600)
    assert "Traceback" not in done.stderr, done.stderr
    assert "rc=2" in done.stdout, (done.stdout, done.stderr)
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith(f"pendubot sweep: writing the results to {mnt}/out/parts: ") and "[errno 28]" in line
    recorded = int(done.stdout.split("recorded ")[1].split()[0])
    unsaved = list(spare.glob("pendubot-sweep-out-unsaved-*.parquet"))
    assert len(unsaved) == 1, line
    elsewhere = pq.read_table(unsaved[0]).num_rows
    assert (f"the sweep stopped: {recorded} finished runs are kept in {mnt}/out/parts, the {elsewhere} not written "
            f"there in {unsaved[0]}") in line
    # how many runs finish before the disk is full varies with the machine's speed: all 300 may (CI saw 171 + 129)
    assert elsewhere > 0 and recorded + elsewhere <= 300
