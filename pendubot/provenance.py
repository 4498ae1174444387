"""What made a result: the pendubot version, the git commit of the checkout (when there is one), Python, the
libraries that compute or read results, and the platform. Recorded in every metrics.json, metrics_table.json,
sweep.json and in the Parquet metadata of a sweep.
"""
import functools
import platform
import subprocess
from importlib import metadata

from pendubot import ROOT, __version__

LIBRARIES = ("numpy", "scipy", "control", "fmpy", "pythonfmu", "pyarrow", "matplotlib")


def _library_version(name):
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _git(*args):
    try:
        done = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.lru_cache(maxsize=None)
def provenance():
    """A dict, the same for the whole process. git_commit is None outside a checkout (an installed package);
    git_dirty says whether the checkout had uncommitted changes."""
    commit = _git("rev-parse", "HEAD") if (ROOT / ".git").exists() else None
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"pendubot": __version__, "git_commit": commit, "git_dirty": bool(status) if commit else None,
            "python": platform.python_version(), "libraries": {n: _library_version(n) for n in LIBRARIES},
            "platform": platform.platform(), "machine": platform.machine()}
