"""The package as `pip install .` makes it: the wheel carries the FMUs and the shipped scenarios, and an installed
pendubot lists and runs them from any folder (no checkout on the path).

Reference: the checkout's fmus/ and scenarios/ (what the wheel must carry) and README's command line.
"""
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile

import pytest

from pendubot import ROOT


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel built from this checkout, installed into a folder of its own; (wheel, that folder)."""
    tmp = tmp_path_factory.mktemp("package")
    source = tmp / "source"  # setuptools writes build/ and *.egg-info into the tree it builds: a copy, not ROOT
    top_level = shutil.ignore_patterns(".git", ".venv*", "build", "results", "cross-check")
    anywhere = shutil.ignore_patterns("*.egg-info", "__pycache__", ".pytest_cache")
    shutil.copytree(ROOT, source, ignore=lambda folder, names: anywhere(folder, names) | (
        top_level(folder, names) if folder == str(ROOT) else set()))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(tmp / "wheel"), str(source)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = next((tmp / "wheel").glob("*.whl"))
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                              "--target", str(tmp / "site"), str(wheel)], capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr[-3000:]
    return wheel, tmp / "site"


def test_the_wheel_carries_the_fmus_and_the_shipped_scenarios(installed):
    names = set(zipfile.ZipFile(installed[0]).namelist())
    expected = {f"pendubot/data/{p.relative_to(ROOT).as_posix()}"
                for p in [*(ROOT / "fmus").glob("*.fmu"), *(ROOT / "scenarios").rglob("*.toml")]}
    assert expected and expected <= names, sorted(expected - names)


def _installed_pendubot(site, args, cwd):
    # -S: no site-packages, so no .pth file puts this checkout's editable install on the path; the libraries
    # come after the installed package on PYTHONPATH
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), sysconfig.get_paths()["purelib"],
                                                      sysconfig.get_paths()["platlib"]]))
    code = ("import sys, pendubot, pendubot.cli; print('from', pendubot.__file__); "
            "sys.exit(pendubot.cli.main(sys.argv[1:]))")
    return subprocess.run([sys.executable, "-S", "-c", code, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_an_installed_pendubot_lists_and_runs_the_shipped_scenarios_from_any_folder(installed, tmp_path):
    site = installed[1]
    listed = _installed_pendubot(site, ["list"], tmp_path)
    assert listed.returncode == 0, listed.stderr[-3000:]
    assert f"from {site}" in listed.stdout, listed.stdout   # the installed copy, not the checkout
    assert "scenarios/lqg.toml" in listed.stdout and "scenarios/sweeps/noise_lqr_vs_lqg.toml" in listed.stdout
    scenario = site / "pendubot" / "data" / "scenarios" / "lqr_nominal.toml"
    run = _installed_pendubot(site, ["run", str(scenario), "--out", "out"], tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "out" / "metrics.json").is_file() and (tmp_path / "out" / "timeseries.csv").is_file()


def test_an_installed_pendubot_runs_a_sweep_on_the_batch_engine(installed, tmp_path):
    """The installed package has the batch engine, and its FMUs are the ones built from its own sources (the
    engine checks the bundled package's hash), so --engine batch is accepted and verifies against the FMUs."""
    site = installed[1]
    base = site / "pendubot" / "data" / "scenarios" / "lqg.toml"
    (tmp_path / "mc.toml").write_text(f'base = "{base}"\nseed = 3\n[experiment]\nstop_s = 0.5\n'
                                      '[monte_carlo]\nruns = 4\nseeds = ["noise.seed"]\n')
    run = _installed_pendubot(site, ["sweep", "mc.toml", "--engine", "batch", "--workers", "0", "--no-plots",
                                     "--out", "out"], tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "lqg: batch engine" in run.stdout and "3 batch-engine runs rerun on the FMUs, identical" in run.stdout
