"""Ctrl-C on `pendubot run` keeps the data, every time: a real SIGINT sent from outside while the FMUs step.

The signal lands at a random point of the run, often while Python code inside a pythonfmu FMU runs; it must
never become a KeyboardInterrupt there (pythonfmu would answer fmi2Fatal and the instance would be lost).
The in-process tests check the mechanism: the handler only records the request, the run stops at the next
communication point, and the previous handler is back afterwards (also after a failure), is left alone when SIGINT
is ignored (sweep workers), and nothing is installed off the main thread.
Reference: what the runner promises (docs/scenarios.md, "The runner never loses results"): exit code 130, metrics.json with
status "interrupted", the recorded points in timeseries.csv, and no fatal error or traceback.
"""
import json
import os
import random
import re
import select
import signal
import subprocess
import sys
import threading
import time
import tomllib

import pytest

from pendubot import ROOT
from pendubot.cosim.scenario import load_scenario
from pendubot.design.block import designed_values

from observers import AtStep, run_with_observer

pytestmark = pytest.mark.fmu

LQG = ROOT / "scenarios" / "lqg.toml"
TRIES = 20
STOP_S = 300.0                      # 30000 steps: a run that is not interrupted takes far longer than a try
READY = re.compile(r"(\d+) percent  t = ")
QUIET_NOISE = {"noise": {"variance1": 1e-6, "variance2": 1e-6}}   # balanced for all of STOP_S (long_lqg)


def _toml(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(_toml(v) for v in value) + "]"


def long_lqg(tmp_path):
    """lqg.toml with stop_s = STOP_S, absolute FMU paths and the design done once here: its K, Ad, M, ... are
    written as component values and [design] is dropped, so no try imports python-control (cheap tries). The noise
    variance is 1e-6, not the paper's 1e-3: with it the paper's LQG falls at t = 7.35 s and its plant diverges at
    17.96 s, so a SIGINT that comes later (a loaded machine) would meet a run that had already failed."""
    designed = designed_values(load_scenario(LQG))
    data = tomllib.loads(LQG.read_text())
    data.pop("design")
    data["experiment"]["stop_s"] = STOP_S
    lines = [f"{key} = {_toml(data[key])}" for key in ("title", "connections")]
    lines += ["[experiment]"] + [f"{k} = {_toml(v)}" for k, v in data["experiment"].items()]
    for name, comp in data["components"].items():
        values = {**comp.get("values", {}), **designed.get(name, {}), **QUIET_NOISE.get(name, {})}
        lines += [f"[components.{name}]", f"fmu = {_toml(str((LQG.parent / comp['fmu']).resolve()))}",
                  f"[components.{name}.values]"] + [f"{k} = {_toml(v)}" for k, v in values.items()]
    lines += ["[metrics]"] + [f"{k} = {_toml(v)}" for k, v in data["metrics"].items()]
    path = tmp_path / "long_lqg.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(autouse=True)
def _sigint(sigint_as_in_a_terminal):
    """Every test here starts from Python's own SIGINT handler, whatever the test run inherited."""
    return sigint_as_in_a_terminal


def interrupt_once(scenario, out, delay_s, preexec_fn, timeout_s=60.0):
    """Start `pendubot run` on a pseudo-terminal (so that it draws its progress line), wait for a progress line
    of at least 1 percent (the master is stepping), wait delay_s more, send SIGINT; return (exit code, output)."""
    import pty
    master_fd, slave_fd = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "pendubot.cli", "run", str(scenario), "--out", str(out)],
                            stdin=subprocess.DEVNULL, stdout=slave_fd, stderr=slave_fd, cwd=ROOT,
                            preexec_fn=preexec_fn)
    os.close(slave_fd)
    chunks, sent, ready_at = [], False, None
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            if ready_at is not None and not sent and time.monotonic() >= ready_at + delay_s:
                proc.send_signal(signal.SIGINT)
                sent = True
            readable, _, _ = select.select([master_fd], [], [], 0.005)
            if readable:
                try:
                    chunk = os.read(master_fd, 65536)
                except OSError:   # EIO: the child has exited and closed the terminal
                    break
                if not chunk:
                    break
                chunks.append(chunk.decode(errors="replace"))
                if ready_at is None and any(int(p) >= 1 for p in READY.findall("".join(chunks))):
                    ready_at = time.monotonic()
            elif proc.poll() is not None and ready_at is None:
                break
        else:
            proc.kill()
        code = proc.wait(timeout=30)
    finally:
        os.close(master_fd)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    output = "".join(chunks)
    if not sent:
        return None, f"never sent SIGINT (no progress line of at least 1 percent)\n{output}"
    return code, output


def check(out, code, output):
    """'' if the try kept its promise, else what went wrong."""
    problems = []
    if code != 130:
        problems.append(f"exit code {code}")
    for word in ("Fatal", "Traceback"):
        if word in output:
            problems.append(f"{word!r} in the output")
    try:
        saved = json.loads((out / "metrics.json").read_text())
        if saved["status"] != "interrupted":
            problems.append(f"metrics.json status {saved['status']!r}")
    except (OSError, ValueError, KeyError) as exc:
        problems.append(f"no readable metrics.json ({exc})")
    try:
        rows = (out / "timeseries.csv").read_text().splitlines()[1:]
        if not rows:
            problems.append("timeseries.csv has no data row")
    except OSError as exc:
        problems.append(f"no timeseries.csv ({exc})")
    return "; ".join(problems) + (f"\n--- output ---\n{output.strip()[-1500:]}" if problems else "")


@pytest.mark.skipif(os.name != "posix", reason="needs POSIX signals and a pseudo-terminal")
def test_sigint_from_outside_keeps_the_data_every_time(tmp_path, _sigint):
    scenario = long_lqg(tmp_path)
    failures = []
    for i in range(TRIES):
        out = tmp_path / f"try{i:02d}"
        code, output = interrupt_once(scenario, out, random.uniform(0.0, 0.3), _sigint)
        problem = check(out, code, output)
        if problem:
            failures.append(f"try {i}: {problem}")
    assert not failures, f"{len(failures)} of {TRIES} tries failed:\n" + "\n\n".join(failures)


# --- the mechanism, in this process ---------------------------------------------------------------------------
def test_sigint_only_asks_and_the_run_stops_at_the_next_point(tmp_path):
    probe = AtStep(50)
    with pytest.raises(KeyboardInterrupt, match="interrupted"):
        run_with_observer(probe, out_dir=tmp_path)
    assert probe.handler is not signal.default_int_handler   # during the run: the recording handler
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler   # afterwards: the previous one
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["status"] == "interrupted" and saved["steps_recorded"] == 52   # points 0..50, then 51


def test_previous_handler_is_back_after_a_failure():
    result = run_with_observer(AtStep(20, then=RuntimeError("observer bug")))
    assert result.status == "failed"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ignored_sigint_stays_ignored():
    """Sweep workers ignore SIGINT (the parent stops the pool); the runner must not take it over."""
    probe = AtStep(20, then=None)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert run_with_observer(probe).status == "ok"
        assert probe.handler is signal.SIG_IGN and signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_run_off_the_main_thread_installs_nothing():
    """Signal handlers can only be set in the main thread: a run in another thread keeps today's behaviour."""
    probe, results = AtStep(20, then=None), []
    thread = threading.Thread(target=lambda: results.append(run_with_observer(probe)))
    thread.start()
    thread.join(timeout=120)
    assert results and results[0].status == "ok"
    assert probe.handler is signal.default_int_handler
