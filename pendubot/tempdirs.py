"""The package's temporary folders (extracted FMUs and archives), which outlive no process, however it ends.

Each folder is `pendubot-<what>-XXXX` in the temporary directory and holds a lock file that its process keeps
locked (flock) until it exits. The code that made a folder removes it when done or at exit; a process killed by
SIGKILL cannot, but the kernel releases its lock, so the next process that makes a temporary folder removes every
folder whose lock it can take. flock works across PID namespaces, so a folder of a live process in another
container that shares the temporary directory is never taken for a dead one's.
"""
import atexit
import os
import shutil
import tempfile
from pathlib import Path

try:
    import fcntl
except ImportError:   # Windows: no flock; folders of killed processes stay there
    fcntl = None

PREFIX = "pendubot-"
LOCK = ".pendubot-owner.lock"
_held = {}           # folder -> the open lock file that keeps it ours
_reaped = set()      # the temporary directories this process has cleared of dead processes' folders


def mkdtemp(what, remove_at_exit=True):
    """A new folder pendubot-<what>-XXXX, owned by this process (removed at exit unless remove_at_exit=False)."""
    base = tempfile.gettempdir()
    if base not in _reaped:
        _reaped.add(base)
        reap(base)
    folder = tempfile.mkdtemp(prefix=f"{PREFIX}{what}-", dir=base)
    if fcntl is not None:   # locked before it gets the name reap looks for: never seen unlocked
        lock = open(os.path.join(folder, LOCK + ".new"), "w")
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.rename(lock.name, os.path.join(folder, LOCK))
        _held[folder] = lock
    if remove_at_exit:
        atexit.register(remove, folder)
    return folder


def remove(folder):
    """Remove one of this process's folders (no error if it is gone)."""
    lock = _held.pop(str(folder), None)
    shutil.rmtree(folder, ignore_errors=True)
    if lock is not None:
        lock.close()


def release(folder):
    """Give up one of this process's folders without removing it (a later process's reap removes it)."""
    lock = _held.pop(str(folder), None)
    if lock is not None:
        lock.close()


def reap(base=None):
    """Remove the folders of processes that have ended (their lock is free); returns the folders removed."""
    if fcntl is None:
        return []
    removed = []
    for folder in Path(base or tempfile.gettempdir()).glob(f"{PREFIX}*"):
        if str(folder) in _held or not (folder / LOCK).is_file():
            continue
        try:
            with open(folder / LOCK) as lock:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)   # free: its owner has ended
                shutil.rmtree(folder, ignore_errors=True)
                removed.append(folder)
        except OSError:   # locked by a live process, or not ours to read
            continue
    return removed
