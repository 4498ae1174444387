"""A run's one outcome, the same everywhere it is reported: the command's summary line and exit code,
metrics.json ("outcome", "outcome_text"), a sweep's row ("outcome", "success").

    balanced                 a balancing run: both angles within the balance limit of upright for the whole run
    fell                     a balancing run whose angles left the limit (outcome_text says when)
    swung up and balanced    a swing-up run (a supervisor in [metrics]) that ends balanced (metric swung_up)
    did not swing up         a swing-up run that does not
    ran                      a run with no plant in [metrics]: nothing to judge; it ran to its stop time
    failed                   the run stopped early: an FMU error, a timeout, an exception (outcome_text says why)
    interrupted              Ctrl-C or SIGTERM

A run succeeds when its outcome is balanced, swung up and balanced, or ran.
"""
import math
from enum import Enum


class Outcome(str, Enum):
    """A run's one outcome; its value is the word reports use ("balanced", "fell", ...; the module's text).

    Its `success` is True for balanced, swung up and balanced, and ran.
    """
    BALANCED = "balanced"
    FELL = "fell"
    SWUNG_UP = "swung up and balanced"
    NOT_SWUNG_UP = "did not swing up"
    RAN = "ran"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def success(self):
        return self in (Outcome.BALANCED, Outcome.SWUNG_UP, Outcome.RAN)


def judge(status, metrics):
    """The Outcome of a run from its status and its metrics.

    Parameters
    ----------
    status : str
        The run's status: "ok", "failed" or "interrupted".
    metrics : dict
        Its metrics; "swung_up" (a swing-up run) or "balanced" (a balancing run) decide, else it ran.

    Returns
    -------
    Outcome
    """
    if status == "interrupted":
        return Outcome.INTERRUPTED
    if status != "ok":
        return Outcome.FAILED
    if "swung_up" in metrics:
        return Outcome.SWUNG_UP if metrics["swung_up"] else Outcome.NOT_SWUNG_UP
    if "balanced" in metrics:
        return Outcome.BALANCED if metrics["balanced"] else Outcome.FELL
    return Outcome.RAN


def describe(outcome, metrics, error=""):
    """The outcome in words, e.g. "fell at t = 1.23 s", "failed: <why>"."""
    if outcome in (Outcome.FAILED, Outcome.INTERRUPTED):
        fell = metrics.get("fell_at_s")
        before = f"fell at t = {fell:.6g} s, then " if fell is not None and math.isfinite(fell) else ""
        return before + (f"{outcome.value}: {error}" if error else outcome.value)
    at = metrics.get("fell_at_s" if outcome == Outcome.FELL else "time_to_balance")
    if outcome in (Outcome.FELL, Outcome.SWUNG_UP) and at is not None and math.isfinite(at):
        return f"{outcome.value} at t = {at:.6g} s"
    return outcome.value
