"""The local pool's worker processes: started without running the caller's __main__ again, and never outliving the
sweep, however it ends.

- A script that calls run_sweep at top level (no `if __name__ == "__main__":` guard), or code piped to `python -`,
  works: the workers are started without re-running the caller's main module (multiprocessing's forkserver and
  spawn would run it again in every worker, which would run the sweep again there). Only a worker function that
  lives in __main__ needs the main module; then it is re-run as usual.
- A worker exits when the sweep process dies, also by SIGKILL: a thread waits on the parent's sentinel (the pipe
  that closes when the parent dies; polling the parent's pid as a fallback), and on Linux the kernel sends SIGTERM
  when its parent dies (PR_SET_PDEATHSIG; the forkserver, the workers' parent, gets the same from the sweep
  process). SIGTERM in a worker is taken by a thread too, so that it acts also while a run hangs inside an FMU call.
  Leaving runs the process's exit handlers (the FMUs' extracted folders are removed), then exits.
"""
import os
import signal
import sys
import threading
import types
from contextlib import contextmanager

PR_SET_PDEATHSIG = 1   # linux/prctl.h


def set_parent_death_signal(signum=signal.SIGTERM):
    """Linux: ask the kernel to send signum to this process when its parent dies. False where it cannot."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def pool_context(start_method, fn=None):
    """A multiprocessing context for start_method whose processes do not run the caller's __main__ again, unless
    fn (the function the workers run) needs it (it, or a function it was built from, is defined in __main__)."""
    import multiprocessing
    base = multiprocessing.get_context(start_method)
    if start_method not in _CONTEXTS or needs_main(fn):
        return base
    return _CONTEXTS[start_method]()


def _without_main(context):
    """A subclass of a multiprocessing context (and of its Process) that starts processes with the main module
    hidden; both at module level, as the process object is pickled to the child."""
    started = context.Process

    class Process(started):
        @staticmethod
        def _Popen(process_obj):
            with _main_hidden():   # the preparation data then names no main module to re-run
                return started._Popen(process_obj)

    name = f"{started.__name__}WithoutMain"
    Process.__name__ = Process.__qualname__ = name
    Process.__module__ = __name__
    globals()[name] = Process
    cls = type(f"{context.__name__}WithoutMain", (context,), {"Process": Process, "__module__": __name__})
    globals()[cls.__name__] = cls
    return cls


def _contexts():
    from multiprocessing import context
    found = {"forkserver": "ForkServerContext", "spawn": "SpawnContext"}
    return {method: _without_main(getattr(context, name)) for method, name in found.items() if hasattr(context, name)}


GUARD_MESSAGE = ("the worker processes could not start: the worker function is defined in the main script, so "
                 "each worker runs that script again, and the script starts the sweep at its top level; put the "
                 "call under `if __name__ == \"__main__\":`, or define the function in a module")


def refuse_in_a_starting_worker():
    """In a process that multiprocessing is starting (it re-runs the parent's main module): a sweep started from
    there would start another one in every worker. Raises SystemExit with GUARD_MESSAGE."""
    import multiprocessing
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise SystemExit(GUARD_MESSAGE)


def needs_main(fn, depth=0):
    if fn is None or depth > 3:
        return False
    if getattr(fn, "__module__", None) == "__main__":
        return True
    parts = [getattr(fn, "func", None), *getattr(fn, "args", ()), *getattr(fn, "keywords", {}).values()]
    return any(callable(p) and needs_main(p, depth + 1) for p in parts)


@contextmanager
def _main_hidden():
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


_LEAVING = threading.Lock()
# The exit handlers run once: a SIGTERM thread and the pool's own exit can race, and multiprocessing's atexit
# handler runs the Finalize of stay_with_parent, which calls them again in the same thread (hence reentrant).
_HANDLERS = threading.RLock()
_handlers_ran = False


LEAVE_WAIT_S = 10.0   # how long leave waits for exit handlers another thread is running before it exits anyway


def leave(code=1):
    """Run the process's exit handlers (removing the FMUs' extracted folders), then exit at once. Exit handlers
    that another thread runs and that do not finish within LEAVE_WAIT_S (stuck on a dead parent) are left: a
    later process removes what they would have (pendubot.tempdirs)."""
    if _LEAVING.acquire(blocking=False):
        try:
            _exit_handlers(LEAVE_WAIT_S)
        finally:
            os._exit(code)


def _exit_handlers(wait_s=-1):
    """The process's exit handlers, once; a second caller waits until the first call has finished them (at most
    wait_s seconds; -1: for as long as it takes)."""
    global _handlers_ran
    import atexit
    if not _HANDLERS.acquire(timeout=wait_s):
        return
    try:
        if not _handlers_ran:
            _handlers_ran = True
            atexit._run_exitfuncs()
    finally:
        _HANDLERS.release()


def stay_with_parent(parent_pid=None, poll_s=1.0):
    """In a worker: leave when the parent process dies or SIGTERM arrives (both taken by threads); a normal exit
    (the pool shut down) runs the exit handlers too (multiprocessing's workers end with os._exit, which skips them)."""
    import multiprocessing
    from multiprocessing.util import Finalize
    Finalize(None, _exit_handlers, exitpriority=0)
    parent = multiprocessing.parent_process()
    parent_pid = parent_pid or (parent.pid if parent is not None else os.getppid())
    set_parent_death_signal(signal.SIGTERM)
    if hasattr(signal, "pthread_sigmask") and hasattr(signal, "sigwait"):
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})   # this thread and every thread started later

        def on_sigterm():
            signal.sigwait({signal.SIGTERM})
            leave(128 + signal.SIGTERM)

        threading.Thread(target=on_sigterm, name="pendubot-sigterm", daemon=True).start()
    sentinel = getattr(parent, "sentinel", None)

    def watch():
        from multiprocessing.connection import wait
        while True:
            if sentinel is not None and wait([sentinel], timeout=poll_s):
                break
            if sentinel is None:
                threading.Event().wait(poll_s)
            if not _alive(parent_pid):
                break
        leave(1)

    threading.Thread(target=watch, name="pendubot-parent-watch", daemon=True).start()
    if not _alive(parent_pid):   # the parent died before the death signal was set
        leave(1)


_CONTEXTS = _contexts()


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def forkserver_frame():
    """multiprocessing's forkserver main() frame while the forkserver imports its preload modules, else None."""
    from multiprocessing import forkserver
    frame = sys._getframe(1)
    while frame is not None:
        if frame.f_code is forkserver.main.__code__:
            return frame
        frame = frame.f_back
    return None


def forkserver_follows_parent(frame):
    """In the forkserver: SIGTERM when the sweep process dies (Linux); on SIGTERM with the parent gone, remove the
    folder of its listening socket (multiprocessing's pymp-* folder, which the dead parent can no longer remove) and
    exit. While the parent lives, SIGTERM is ignored: the kernel also sends it when the parent's thread that started
    the forkserver ends, and the parent goes on using it (and that folder)."""
    import socket
    parent = os.getppid()
    try:
        with socket.socket(fileno=os.dup(frame.f_locals["listener_fd"])) as listener:
            address = listener.getsockname()
    except (KeyError, OSError, TypeError):
        address = None
    folder = os.path.dirname(address) if isinstance(address, str) and address else None

    def on_sigterm(signum, _frame):
        if os.getppid() == parent and _alive(parent):
            return
        if folder and os.path.basename(folder).startswith("pymp-"):
            import shutil
            shutil.rmtree(folder, ignore_errors=True)
        os._exit(128 + signum)

    signal.signal(signal.SIGTERM, on_sigterm)
    # the workers it forks must not inherit on_sigterm: SIGTERM before their own handling is set up (the pool kills
    # a just-started worker) would remove the sweep process's folder, which all its later pools need
    os.register_at_fork(after_in_child=lambda: signal.signal(signal.SIGTERM, signal.SIG_DFL))
    set_parent_death_signal(signal.SIGTERM)
