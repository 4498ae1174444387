"""The runner's observers of the master (pendubot.cosim.observers.Observer): the record, the progress bar, the
wall-time budget and Ctrl-C. run_scenario (pendubot.run.runner) gives every run a Recorder and an Interrupt, a
Progress on a terminal and a Deadline when it has a budget; pendubot.run.runner still offers these names."""
import signal
import sys
import threading
import time as _time

import numpy as np

from pendubot.cosim.master import SimulationError
from pendubot.cosim.observers import Observer


class RunTimeout(SimulationError):
    """The run took longer than its wall-time budget."""


class Recorder(Observer):
    """Observer that keeps every recorded variable at every communication point, in one float64 array allocated at
    the start (8 bytes per value and point: a 400 s run at 0.01 s with 30 variables needs 10 MB)."""

    def __init__(self):
        self.names, self.count = [], 0
        self.time, self.data = np.empty(0), np.empty((0, 0))

    def on_start(self, master):
        self.names = [f"{inst.name}.{var.name}" for inst, var in master.record]
        points = master.scenario.steps + 1
        self.time, self.data, self.count = np.empty(points), np.empty((points, len(self.names))), 0

    def on_step(self, master, k, t):
        self.time[self.count] = t
        self.data[self.count] = [master.value(inst, var) for inst, var in master.record]
        self.count += 1

    def arrays(self):
        n = self.count
        return self.time[:n], {name: self.data[:n, i] for i, name in enumerate(self.names)}


class Progress(Observer):
    """Observer that draws a one-line progress bar on a terminal."""

    def __init__(self, stream=sys.stderr, width=30):
        self.stream, self.width, self.last = stream, width, -1

    def on_start(self, master):
        self.steps, self.t0 = max(master.scenario.steps, 1), _time.perf_counter()

    def on_step(self, master, k, t):
        percent = int(100 * k / self.steps)
        if percent != self.last:
            self.last = percent
            filled = self.width * percent // 100
            self.stream.write(f"\r{master.scenario.path.name}: [{'#' * filled}{'.' * (self.width - filled)}] "
                              f"{percent:3d} percent  t = {t:.2f} s")
            self.stream.flush()

    def on_end(self, master):
        self.stream.write(f"  ({_time.perf_counter() - self.t0:.2f} s wall)\n")


class Deadline(Observer):
    """Observer that stops a run once it has taken more than deadline_s seconds of wall time since `started`."""

    def __init__(self, deadline_s, started=None):
        self.deadline_s = float(deadline_s)
        self.started = _time.perf_counter() if started is None else started

    def on_start(self, master):
        self.on_step(master, 0, master.time)

    def on_step(self, master, k, t):
        if _time.perf_counter() - self.started > self.deadline_s:
            raise RunTimeout(f"timeout: the run took more than {self.deadline_s:g} s of wall time; "
                             f"stopped at t = {t:.6g} s")


class Interrupt(Observer):
    """Observer that turns Ctrl-C into a stop at the next communication point. While installed (`with`), SIGINT
    only records the request: the default handler raises KeyboardInterrupt wherever the signal lands, often in a
    pythonfmu FMU's Python code, which turns it into fmi2Fatal and loses the instance. The KeyboardInterrupt is
    raised here instead, between FMU calls, so the run ends "interrupted" with what it recorded. Installed only in
    the main thread and over Python's default handler: a SIGINT that is ignored (sweep workers) or handled by
    someone else stays so, and off the main thread (where no handler can be set) nothing changes."""

    def __init__(self):
        self.requests, self.previous = 0, None

    def __enter__(self):
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self.previous = signal.signal(signal.SIGINT, self._request)
        return self

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
            self.previous = None
        return False

    def _request(self, signum, frame):
        self.requests += 1   # a second Ctrl-C changes nothing: the run stops at the next point anyway

    def on_start(self, master):
        self.on_step(master, 0, master.time)

    def on_step(self, master, k, t):
        if self.requests:
            raise KeyboardInterrupt
