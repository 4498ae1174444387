"""A `pendubot sweep` leaves no process and no temporary folder behind however it ends (kill -9, kill), and gives up
on a Dask scheduler that never answers within the time it states. Real subprocesses of the `pendubot` command,
a real local pool (forkserver, 2 workers) on a shipped scenario; a private TMPDIR shows what is left."""
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pendubot import ROOT

pytestmark = [pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the process tree from /proc"),
              pytest.mark.fmu]

PENDUBOT = Path(sys.executable).with_name("pendubot")
LONG = f"""
title = "long runs"
base = "{ROOT / 'scenarios' / 'lqg.toml'}"
seed = 3
[experiment]
stop_s = 20.0
[monte_carlo]
runs = 200
seeds = ["noise.seed"]
"""


def children(pid):
    """Every descendant of pid (from /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def alive(pid):
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_until(condition, limit_s):
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.2)
    return condition()


def start_sweep(tmp_path):
    sweep, tmp = tmp_path / "long.toml", tmp_path / "tmp"
    sweep.write_text(LONG)
    tmp.mkdir()
    proc = subprocess.Popen([str(PENDUBOT), "sweep", str(sweep), "--workers", "2", "--engine", "fmu", "--out",
                             str(tmp_path / "out"), "--no-plots"], env=dict(os.environ, TMPDIR=str(tmp)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # running, and some runs are recorded (part files are written at least once a second)
    parts = tmp_path / "out" / "parts"
    started = wait_until(lambda: proc.poll() is None and parts.is_dir() and any(parts.glob("*.parquet")), 180)
    if not started:
        proc.kill()
        pytest.fail(f"the sweep did not record a run: {proc.communicate()}")
    kids = children(proc.pid)
    assert len(kids) >= 4, kids   # the resource tracker, the forkserver and 2 workers
    return proc, kids, tmp


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["kill -9", "kill"])
def test_a_killed_sweep_leaves_no_process_and_no_temporary_folder(tmp_path, how):
    proc, kids, tmp = start_sweep(tmp_path)
    os.kill(proc.pid, how)
    out, err = proc.communicate(timeout=60)
    left = lambda: [k for k in kids if alive(k)]
    try:
        assert wait_until(lambda: not left(), 30), f"still running: {left()}"
    finally:
        for pid in left():
            os.kill(pid, signal.SIGKILL)
    assert wait_until(lambda: not os.listdir(tmp), 10), os.listdir(tmp)
    from pendubot.sweep import read_rows
    messages = []
    recorded = read_rows(tmp_path / "out" / "parts", log=messages.append)
    assert recorded and not messages   # every part file written is whole
    if how == signal.SIGTERM:   # as Ctrl-C: stopped, finished runs kept, exit status 130, no traceback
        assert proc.returncode == 130, err
        assert "Traceback" not in err, err
        assert f"interrupted: {len(recorded)} of 200 runs are recorded in {tmp_path / 'out'}/parts" in out, out
    else:
        assert proc.returncode == -signal.SIGKILL


def test_a_dask_scheduler_that_never_answers_fails_within_the_stated_time(tmp_path):
    pytest.importorskip("distributed")
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted = []

    def accept():   # accepts every connection and never says a word
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    sweep = tmp_path / "s.toml"
    sweep.write_text(LONG)
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    try:
        done = subprocess.run([str(PENDUBOT), "sweep", str(sweep), "--dask", address, "--dask-timeout", "2",
                               "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    finally:
        server.close()
        for conn in accepted:
            conn.close()
    assert accepted, "the sweep never connected"
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines[-1] == (f"pendubot sweep: Dask scheduler {address}: no answer within 2 s (it accepts connections "
                         "but does not speak Dask, or is stuck); check the address, or start one with `dask "
                         "scheduler` and workers with `dask worker ADDRESS --nthreads 1`"), done.stderr
    assert "Traceback" not in done.stderr
    assert not list((tmp_path / "out" / "parts").glob("*.parquet"))
