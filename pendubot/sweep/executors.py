"""Executors: inline, a local process pool, Dask distributed. Each runs RunSpecs and yields rows as runs finish;
a run that crashes its worker or runs past its timeout becomes a failed row, the others go on."""
import os
import time
from collections import deque

from pendubot.errors import EnvironmentFault
from pendubot.run.runner import Failure
from pendubot.sweep.lifeline import GUARD_MESSAGE, needs_main, pool_context
from pendubot.sweep.spec import SweepError
from pendubot.sweep.worker import failed_row, run_spec, worker_init


class InlineExecutor:
    """workers = 0: every run in this process, one after the other (debugging; no hard timeout)."""

    def describe(self):
        return "this process (no workers)"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def run(self, specs, fn=run_spec):
        """Run every spec in this process, in order.

        Parameters
        ----------
        specs : iterable of RunSpec
            The runs (pendubot.sweep.expand).
        fn : callable
            fn(spec) -> row (a dict) for one run; default run_spec, one run on the FMUs. A function defined in the
            caller's main module needs its `if __name__ == "__main__":` guard for worker processes.

        Yields
        ------
        dict
            One row per run, as runs finish (not in the order of specs); a run that failed is a row with its error.
        """
        for spec in specs:
            yield fn(spec)


class LocalPoolExecutor:
    """A local process pool (concurrent.futures), one run per worker at a time.

    Workers start with 'forkserver' (Linux) or 'spawn': never forked from a process that has loaded an FMU.

    A worker that dies (a crash in an FMU) breaks the pool: the runs it held are rerun one at a time in a fresh pool,
    and the one that kills its worker again is recorded as failed (error_kind "crash"). A run that gives no answer
    within its timeout plus a grace period (it hangs inside an FMU call, where the in-run deadline cannot act) has
    its worker killed and is recorded as failed (error_kind "timeout"). Every recycle_after runs per worker the pool
    is drained and started afresh: loading and freeing FMUs leaks about 0.1 MB per run in the worker.

    Parameters
    ----------
    workers : int, optional
        Worker processes (default: one per core; at least 1).
    start_method : str, optional
        The multiprocessing start method (default: "forkserver" where there is one, else "spawn").
    grace_s : float, optional
        Seconds past a run's timeout before its worker is killed (default: max(10, timeout_s / 2)).
    recycle_after : int
        Runs per worker before the pool is started afresh (0: never).
    """

    def __init__(self, workers=None, start_method=None, grace_s=None, recycle_after=200):
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.recycle_after = recycle_after   # runs per worker, then fresh workers (bounds slow memory growth)
        self.started_in_pool = 0
        import multiprocessing
        methods = multiprocessing.get_all_start_methods()
        self.start_method = start_method or ("forkserver" if "forkserver" in methods else "spawn")
        self.grace_s = grace_s
        self.pool = None

    def describe(self):
        return f"a local process pool of {self.workers} worker(s) ({self.start_method})"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._stop(kill=exc[0] is not None)
        return False

    def _new_pool(self, fn=None):
        from concurrent.futures import ProcessPoolExecutor
        ctx = pool_context(self.start_method, fn)   # workers do not run the caller's __main__ again
        if self.start_method == "forkserver":   # numpy, fmpy: imported once, before any FMU loads
            ctx.set_forkserver_preload(["pendubot.run.runner", "pendubot.sweep.forkserver_preload"])
        self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=worker_init,
                                        initargs=(os.getpid(),))
        self.started_in_pool = 0

    def _stop(self, kill=False, wait_s=5.0):
        """Shut the pool down; kill: at once (SIGTERM: the workers remove their FMU folders and exit, also in a hung
        FMU call; SIGKILL after wait_s for one that does not)."""
        if self.pool is None:
            return
        if kill:
            procs = list((getattr(self.pool, "_processes", None) or {}).values())
            for proc in procs:
                try:
                    proc.terminate()
                except Exception:
                    pass
            deadline = time.perf_counter() + wait_s
            for proc in procs:
                try:
                    proc.join(max(0.0, deadline - time.perf_counter()))
                    if proc.exitcode is None:
                        proc.kill()
                except Exception:
                    pass
        self.pool.shutdown(wait=not kill, cancel_futures=True)
        self.pool = None

    def run(self, specs, fn=run_spec):
        """Run the specs on the pool, one run per worker at a time; a crash or a hang costs only its own run.

        Parameters
        ----------
        specs : iterable of RunSpec
            The runs (pendubot.sweep.expand).
        fn : callable
            fn(spec) -> row (a dict) for one run; default run_spec, one run on the FMUs. A function defined in the
            caller's main module needs its `if __name__ == "__main__":` guard for worker processes.

        Yields
        ------
        dict
            One row per run, as runs finish (not in the order of specs); a run that failed is a row with its error.

        Raises
        ------
        SweepError
            fn is defined in the caller's main module and the workers cannot start (no `if __name__ ==
            "__main__":` guard).
        """
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool
        pending, suspects, inflight = deque(specs), deque(), {}

        def fill():   # suspects of a crash run alone, one at a time; otherwise one run per worker
            if self.recycle_after and self.started_in_pool >= self.recycle_after * self.workers:
                if inflight:
                    return   # let the pool drain, then start fresh workers
                self._stop()
                self._new_pool(fn)
            isolating = bool(suspects)
            while len(inflight) < (1 if isolating else self.workers) and (suspects or (pending and not isolating)):
                self.started_in_pool += 1
                spec = suspects.popleft() if suspects else pending.popleft()
                future = self.pool.submit(fn, spec)   # may wait for a worker process to start
                inflight[future] = (spec, time.perf_counter(), isolating)

        self._new_pool(fn)
        if needs_main(fn):   # the workers run the caller's main module again: they must be able to start
            self._check_workers_start()
        while pending or suspects or inflight:
            fill()
            done, _ = wait(list(inflight), timeout=0.5, return_when=FIRST_COMPLETED)
            ready, broken = [], False
            for future in done:
                spec, _, alone = inflight.pop(future)
                try:
                    ready.append(future.result())
                except BrokenProcessPool:
                    broken = True
                    if alone:
                        ready.append(failed_row(spec, "worker process died while running this run, also when run "
                                                       "alone (a crash inside an FMU or the interpreter)", Failure.CRASH))
                    else:
                        suspects.append(spec)
                except Exception as exc:   # e.g. the spec or the row could not be pickled
                    ready.append(failed_row(spec, f"worker error: {type(exc).__name__}: {exc}", Failure.EXCEPTION))
            now = time.perf_counter()
            overdue = [f for f, (spec, t0, _) in inflight.items()
                       if spec.timeout_s and now - t0 > spec.timeout_s + self._grace(spec)]
            for future in overdue:
                spec, t0, _ = inflight.pop(future)
                ready.append(failed_row(spec, f"timeout: no answer after {now - t0:.0f} s (limit {spec.timeout_s:g} "
                                               "s); the run hung inside an FMU call and its worker was killed",
                                         Failure.TIMEOUT))
            if broken or overdue:   # the pool is gone (or must go): its other runs are run again
                for spec, _, alone in inflight.values():
                    if broken:
                        suspects.append(spec)
                    else:
                        (suspects if alone else pending).appendleft(spec)
                inflight.clear()
                self._stop(kill=True)
                self._new_pool(fn)
            else:   # refill before handing the rows on, so that no worker waits for the part writer
                fill()
            yield from ready

    def _check_workers_start(self):
        from concurrent.futures.process import BrokenProcessPool
        try:
            self.pool.submit(os.getpid).result()
        except BrokenProcessPool:
            self._stop(kill=True)
            raise SweepError(GUARD_MESSAGE) from None

    def _grace(self, spec):
        return self.grace_s if self.grace_s is not None else max(10.0, 0.5 * spec.timeout_s)


CONNECT_TIMEOUT_S = 30.0   # a Dask scheduler that does not answer within this is given up


class DaskExecutor:
    """Runs on dask.distributed: a LocalCluster on this machine, or a running scheduler.

    Used as a context manager (`with DaskExecutor(...) as executor:`), which connects. A worker that dies is retried
    by Dask on another worker; one that kills workers repeatedly comes back as KilledWorker and is recorded as
    failed. A run that hangs past its timeout plus a grace period is recorded as failed and given up.

    Parameters
    ----------
    address : str
        "local": a LocalCluster of processes with one thread each; else a running scheduler ("tcp://host:8786").
    workers : int, optional
        Worker processes of a LocalCluster (default: one per core).
    grace_s : float, optional
        Grace period in seconds (default: max(10, timeout_s / 2)): a run without an answer after twice its
        timeout plus this is given up.
    connect_timeout_s : float
        Seconds to wait for the scheduler's answer.

    Raises
    ------
    SweepError
        On entering: dask.distributed is not installed.
    EnvironmentFault
        On entering: the scheduler cannot be reached, or does not answer within connect_timeout_s.
    """

    def __init__(self, address, workers=None, grace_s=None, connect_timeout_s=CONNECT_TIMEOUT_S):
        self.address, self.workers, self.grace_s = address, workers, grace_s
        self.connect_timeout_s = float(connect_timeout_s)
        self.client = self.cluster = None

    def describe(self):
        if self.address == "local":
            return f"a Dask LocalCluster of {self.n_workers} worker process(es)"
        return f"the Dask scheduler at {self.address} ({self.n_workers} worker(s), {self.n_threads} thread(s))"

    def __enter__(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SweepError("a sweep on Dask needs dask.distributed: pip install 'pendubot-lqg[dask]'") from None
        if self.address == "local":
            n = max(1, int(self.workers or os.cpu_count() or 1))
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
            info = self.client.scheduler_info()
        else:
            self.client, info = self._connect(Client)
        self.n_workers = len(info.get("workers", {}))
        self.n_threads = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()) or 1
        return self

    def _connect(self, Client):
        """(Client, scheduler info) within connect_timeout_s, a deadline enforced here: Client's own timeout does
        not cover a peer that accepts the connection and never answers. A connection still trying after the
        deadline is left to itself (a daemon thread) and closed if it ever succeeds."""
        import threading
        box, lock = {}, threading.Lock()
        limit = self.connect_timeout_s
        fix = "start one with `dask scheduler` and workers with `dask worker ADDRESS --nthreads 1`"

        def connect():
            try:
                client = Client(self.address, timeout=limit)
                box["answer"] = (client, client.scheduler_info())
            except Exception as exc:
                box["error"] = exc
            with lock:
                late = box.setdefault("late", False)
            if late and "answer" in box:
                box["answer"][0].close()

        thread = threading.Thread(target=connect, name="pendubot-dask-connect", daemon=True)
        thread.start()
        thread.join(limit + 1.0)
        with lock:
            late = box.setdefault("late", True)
        if late:
            raise EnvironmentFault(f"Dask scheduler {self.address}: no answer within {limit:g} s (it accepts "
                                   f"connections but does not speak Dask, or is stuck); check the address, or {fix}")
        if "error" in box:
            exc = box["error"]
            reason = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
            raise EnvironmentFault(f"Dask scheduler {self.address}: cannot connect ({reason}); {fix}") from None
        return box["answer"]

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False

    def check_workers(self, specs):
        """Every worker must import the same pendubot version and find every base scenario (and its FMUs)."""
        import pendubot
        refs = sorted({spec.base_ref for spec in specs})

        def probe(refs):   # runs on each worker; serialized by value, so it works before pendubot is found
            import importlib
            from pathlib import Path as P
            try:
                pkg = importlib.import_module("pendubot")
            except Exception as exc:
                return {"error": f"cannot import pendubot ({exc!r})"}
            missing = [t for k, t in refs if not ((pkg.DATA_ROOT / t) if k == "root" else P(t)).is_file()]
            return {"version": pkg.__version__, "missing": missing}

        try:
            answers = self.client.run(probe, refs)
        except Exception as exc:
            raise SweepError(f"Dask scheduler {self.address}: could not check the workers ({type(exc).__name__}: "
                             f"{exc})") from None
        for worker, answer in answers.items():
            if "error" in answer:
                raise SweepError(f"Dask worker {worker}: {answer['error']}; install this project (pip install "
                                 "-e '.[dask]') in the Python environment of every worker machine")
            if answer["version"] != pendubot.__version__:
                raise SweepError(f"Dask worker {worker} has pendubot {answer['version']}, this machine "
                                 f"{pendubot.__version__}; install the same version everywhere")
            if answer["missing"]:
                raise SweepError(f"Dask worker {worker} does not find {answer['missing']}; give every worker the "
                                 "project's files (a checkout, or a shared file system for files outside it)")

    def run(self, specs, fn=run_spec):
        """Submit the specs to the Dask workers, a window ahead of the free threads, after checking the workers.

        Parameters
        ----------
        specs : iterable of RunSpec
            The runs (pendubot.sweep.expand).
        fn : callable
            fn(spec) -> row (a dict) for one run; default run_spec, one run on the FMUs. A function defined in the
            caller's main module needs its `if __name__ == "__main__":` guard for worker processes.

        Yields
        ------
        dict
            One row per run, as runs finish (not in the order of specs); a run that failed is a row with its error.

        Raises
        ------
        SweepError
            A worker cannot be checked, lacks this project, has another pendubot version or does not find a base
            scenario.
        """
        self.check_workers(specs)
        pending = deque(specs)
        window, looked = 2 * max(self.n_threads, 1), time.perf_counter()
        futures = {}   # key -> (spec, submitted at, future)
        while pending or futures:
            if time.perf_counter() - looked > 5.0:   # workers may join (or leave) during the sweep
                window, looked = 2 * max(sum(self.client.nthreads().values()), 1), time.perf_counter()
            while pending and len(futures) < window:
                spec = pending.popleft()
                future = self.client.submit(fn, spec, pure=False, retries=0)
                futures[future.key] = (spec, time.perf_counter(), future)
            done = [key for key, (_, _, future) in futures.items() if future.done()]
            if not done:
                time.sleep(0.01)
            ready = []
            for key in done:
                spec, _, future = futures.pop(key)
                try:
                    ready.append(future.result())
                except Exception as exc:
                    kind = Failure.CRASH if type(exc).__name__ == "KilledWorker" else Failure.EXCEPTION
                    ready.append(failed_row(spec, f"worker error: {type(exc).__name__}: {exc}", kind))
                future.release()
            now = time.perf_counter()
            for key, (spec, t0, future) in list(futures.items()):
                grace = self.grace_s if self.grace_s is not None else max(10.0, 0.5 * (spec.timeout_s or 0))
                # submitted up to `window` runs ahead: allow for the queue, then give up on it
                if spec.timeout_s and now - t0 > 2 * (spec.timeout_s + grace):
                    futures.pop(key)
                    future.cancel()
                    ready.append(failed_row(spec, f"timeout: no answer after {now - t0:.0f} s (limit "
                                                   f"{spec.timeout_s:g} s); given up (its Dask worker may stay busy)",
                                             Failure.TIMEOUT))
            yield from ready


def make_executor(workers=None, dask=None, dask_timeout_s=CONNECT_TIMEOUT_S):
    """The executor for run_sweep's workers= and dask= arguments.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (default: one per core); 0: every run in this process. With dask: the workers of a
        LocalCluster.
    dask : str, optional
        A Dask scheduler's address, or "local" for a LocalCluster; None: no Dask.
    dask_timeout_s : float
        Seconds to wait for the Dask scheduler's answer.

    Returns
    -------
    DaskExecutor, InlineExecutor or LocalPoolExecutor
        The executor, not yet entered.
    """
    if dask:
        return DaskExecutor(dask, workers, connect_timeout_s=dask_timeout_s)
    if workers is not None and int(workers) == 0:
        return InlineExecutor()
    return LocalPoolExecutor(workers)

