"""Observers for tests of the runner: at a given step, look, send SIGINT or raise."""
import signal

from pendubot import ROOT
from pendubot.run.runner import run_scenario

LQG = ROOT / "scenarios" / "lqg.toml"


class AtStep:
    """Observer: at step k, note the SIGINT handler, then do `then`: "sigint" (send SIGINT twice to this
    process), an exception to raise, or None (only look)."""

    def __init__(self, step, then="sigint"):
        self.step, self.then, self.handler = step, then, None

    def on_start(self, master):
        pass

    def on_step(self, master, k, t):
        if k != self.step:
            return
        self.handler = signal.getsignal(signal.SIGINT)
        if self.then == "sigint":
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGINT)   # a second Ctrl-C: still one stop, at the next point
        elif self.then is not None:
            raise self.then

    def on_end(self, master):
        pass


def run_with_observer(observer, scenario=LQG, **kw):
    """run_scenario of the LQG scenario (by default), quietly, with one more observer."""
    return run_scenario(scenario, warn=lambda m: None, observers=[observer], **kw)
