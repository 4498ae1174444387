"""The README's run_sweep example as a user runs it: saved as a script without an `if __name__ == "__main__":` guard
and run with `python script.py`, or piped to `python -`. Real subprocesses, a real local pool of 2 workers
(forkserver), a small sweep of shipped scenarios; nothing may be left in the private temporary folder."""
import os
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from pendubot import ROOT

pytestmark = pytest.mark.fmu

SWEEP = f"""
title = "script"
base = ["{ROOT / 'scenarios' / 'lqr_noisy.toml'}", "{ROOT / 'scenarios' / 'lqg.toml'}"]
seed = 5
[experiment]
stop_s = 0.2
[monte_carlo]
runs = 2
seeds = ["noise.seed"]
"""

SCRIPT = """import os
from pendubot.sweep import run_sweep
print("script pid", os.getpid())
sweep = run_sweep("{sweep}", workers=2, out_dir="{out}", engine="{engine}", plots=False)   # one Parquet row per run
print(sweep.summary[:3])
"""


@pytest.mark.parametrize("how", ["python script.py", "python -"])
@pytest.mark.parametrize("engine", ["fmu", "batch"])
def test_the_readme_sweep_example_runs_as_an_unguarded_script(tmp_path, how, engine):
    sweep, out, tmp = tmp_path / "s.toml", tmp_path / "out", tmp_path / "tmp"
    sweep.write_text(SWEEP)
    tmp.mkdir()
    script = tmp_path / "script.py"
    script.write_text(SCRIPT.format(sweep=sweep, out=out, engine=engine))
    env = dict(os.environ, TMPDIR=str(tmp))
    if how == "python -":
        done = subprocess.run([sys.executable, "-"], input=script.read_text(), cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)
    else:
        done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == 4
    assert [r["error"] for r in rows if r["status"] != "ok"] == []
    script_pid = done.stdout.split("script pid ")[1].split()[0]
    assert script_pid not in {r["worker"].split(":")[1] for r in rows}   # ran in the pool's workers
    assert sorted(os.listdir(tmp)) == []   # the workers removed their FMU folders, the forkserver its socket's


OWN_FN = """from pendubot.sweep import run_sweep, run_spec


def my_run(spec):   # a worker function of the script's own: the workers must import the script again
    return dict(run_spec(spec), mine=True)


{call}
"""
CALL = 'sweep = run_sweep("{sweep}", workers=2, out_dir="{out}", engine="fmu", plots=False, fn=my_run)'


@pytest.mark.parametrize("guarded", [False, True])
def test_a_worker_function_in_an_unguarded_script_stops_before_any_run_naming_the_guard(tmp_path, guarded):
    sweep, out, tmp = tmp_path / "s.toml", tmp_path / "out", tmp_path / "tmp"
    sweep.write_text(SWEEP)
    tmp.mkdir()
    call = CALL.format(sweep=sweep, out=out)
    script = tmp_path / "script.py"
    script.write_text(OWN_FN.format(call=f'if __name__ == "__main__":\n    {call}' if guarded else call))
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=dict(os.environ, TMPDIR=str(tmp)),
                          capture_output=True, text=True, timeout=300)
    if guarded:
        assert done.returncode == 0, done.stderr[-2000:]
        rows = pq.read_table(out / "results.parquet").to_pylist()
        assert len(rows) == 4 and all(r["mine"] and r["status"] == "ok" for r in rows)
    else:
        assert done.returncode == 1
        assert done.stderr.strip().splitlines()[-1] == (
            "pendubot.sweep.spec.SweepError: the worker processes could not start: the worker function is defined "
            "in the main script, so each worker runs that script again, and the script starts the sweep at its top "
            'level; put the call under `if __name__ == "__main__":`, or define the function in a module')
        assert not list((out / "parts").glob("*.parquet"))   # stopped before any run
    assert sorted(os.listdir(tmp)) == []
