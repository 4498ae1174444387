"""Temporary folders outlive no process (pendubot.tempdirs): a `pendubot run` killed with SIGKILL leaves its FMU
folders behind (no exit handler runs), and the next process that makes a temporary folder removes them; folders of
live processes are never touched. Each test has a temporary directory of its own (TMPDIR)."""
import os
import signal
import subprocess
import sys
import time

import pytest

from pendubot import SCENARIO_DIR, tempdirs

pytestmark = pytest.mark.skipif(tempdirs.fcntl is None, reason="flock (fcntl) is POSIX only")

HOLD = """
import sys, time
from pendubot import tempdirs
print(tempdirs.mkdtemp("held"), flush=True)
time.sleep(600)
"""


def start(code_or_argv, tmp):
    argv = code_or_argv if isinstance(code_or_argv, list) else [sys.executable, "-c", code_or_argv]
    return subprocess.Popen(argv, env={**os.environ, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE, text=True)


def folders(tmp):
    return sorted(p.name for p in tmp.iterdir())


def reap_in(tmp):
    """What a new process removes as it makes (and, exiting, removes) a temporary folder of its own."""
    subprocess.run([sys.executable, "-c", "from pendubot import tempdirs; tempdirs.mkdtemp('new')"], check=True,
                   env={**os.environ, "TMPDIR": str(tmp)}, timeout=120)


@pytest.mark.fast
def test_a_killed_process_s_folder_goes_and_a_live_one_s_stays(tmp_path):
    killed, alive = start(HOLD, tmp_path), start(HOLD, tmp_path)
    try:
        killed_folder, alive_folder = killed.stdout.readline().strip(), alive.stdout.readline().strip()
        assert os.path.isdir(killed_folder) and os.path.isdir(alive_folder)
        killed.send_signal(signal.SIGKILL)
        killed.wait(timeout=60)
        assert os.path.isdir(killed_folder)   # nothing of the killed process removed it
        reap_in(tmp_path)
        assert not os.path.exists(killed_folder) and os.path.isdir(alive_folder)
    finally:
        for p in (killed, alive):
            p.kill()
            p.wait(timeout=60)
    reap_in(tmp_path)
    assert folders(tmp_path) == []


@pytest.mark.fmu
def test_a_pendubot_run_killed_mid_run_leaves_nothing_once_the_next_one_starts(tmp_path):
    """Before: the extracted FMUs of a `pendubot run` killed with kill -9 stayed in the temporary directory for
    good (about 1 MB per FMU)."""
    run = start([sys.executable, "-m", "pendubot.cli", "run", str(SCENARIO_DIR / "lqg.toml"),
                 "--set", "experiment.stop_s=600"], tmp_path)
    try:
        deadline = time.monotonic() + 120
        while len(folders(tmp_path)) < 4 and time.monotonic() < deadline:   # its four FMUs extracted
            time.sleep(0.1)
        assert len(folders(tmp_path)) == 4, folders(tmp_path)
    finally:
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=60)
    assert len(folders(tmp_path)) == 4
    done = subprocess.run([sys.executable, "-m", "pendubot.cli", "run", str(SCENARIO_DIR / "lqr_nominal.toml"),
                           "--set", "experiment.stop_s=0.1"], env={**os.environ, "TMPDIR": str(tmp_path)},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert folders(tmp_path) == []


@pytest.mark.fast
def test_release_leaves_the_folder_to_a_later_process(tmp_path, monkeypatch):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    folder = tempdirs.mkdtemp("released", remove_at_exit=False)
    assert tempdirs.reap(tmp_path) == []          # ours, and locked
    tempdirs.release(folder)
    assert [str(p) for p in tempdirs.reap(tmp_path)] == [folder]
