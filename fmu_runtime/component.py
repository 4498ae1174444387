"""What one FMU is, written once for both engines: its variables and its behaviour.

A component class declares its variables (VARIABLES: name, causality, start, unit, range, dependencies, text, in
the order of the model description) and implements its behaviour on the values of its parameters and inputs, read
as attributes of `self.v`:

- in the FMU, the generic pythonfmu adapter (ComponentSlave, guarded_slave.py) passes itself: the values are
  floats and ints, and `num` is None (the plain modules then use math);
- in the batch engine (pendubot.batch.components) the values are numpy arrays with one value per run (or one
  float or int shared by all runs), and `num` is numpy.

Each operation is the same IEEE float64 operation on both, so both give the same bits (the sweeps' verification
samples check it). Nothing in a component branches on a value that may differ between runs; integers that select
code (a form, a number of substeps) are read with `integer`, which refuses one that differs between the runs of a
batch.

Standard library only: this module runs inside every FMU (bundled as fmu_runtime/component.py).
"""
import math


class Variable:
    """One variable of the model description. kind: "Real" or "Integer"; causality: "input", "output" or
    "parameter"; variability (parameters only): "tunable" (default) or "fixed"; depends_on (outputs only): the
    inputs the output depends on directly."""
    __slots__ = ("name", "kind", "start", "causality", "text", "unit", "variability", "minimum", "maximum",
                 "depends_on")

    def __init__(self, name, kind, start, causality, text, unit=None, variability=None, minimum=None, maximum=None,
                 depends_on=()):
        self.name, self.kind, self.start, self.causality, self.text = name, kind, start, causality, text
        self.unit, self.variability, self.minimum, self.maximum = unit, variability, minimum, maximum
        self.depends_on = tuple(depends_on)


def real(name, start, causality, text, unit=None, variability=None, depends_on=(), minimum=None, maximum=None):
    return Variable(name, "Real", float(start), causality, text, unit, variability, minimum, maximum, depends_on)


def integer(name, start, causality, text, variability=None, minimum=None, maximum=None, depends_on=()):
    return Variable(name, "Integer", int(start), causality, text, None, variability, minimum, maximum, depends_on)


def select(condition, if_true, if_false, num=None):
    """if_true where condition holds, else if_false: a conditional expression on floats (num None), numpy.where on
    arrays of runs."""
    if num is None:
        return if_true if condition else if_false
    return num.where(condition, if_true, if_false)


class Component:
    """The behaviour of one FMU. A subclass sets description and VARIABLES and overrides what it needs of:

    problems()          messages for invalid parameters (on floats only: the batch engine asks per run)
    start()             initialize the internal state from the parameters (exitInitializationMode)
    retune()            take up tunable parameters changed during the run (after problems() found none)
    output(name)        the value of an output now (also before start(): what the start values give)
    advance(t, h)       one communication step over [t, t + h]; returns the values that must come out finite
                        (else the step is refused: the FMU keeps its state, the batch engine fails the run)
    changed()           a parameter or input was set (drop outputs computed from the old values)
    snapshot(), restore(snapshot)   what advance changes, to undo a refused step (the FMU)
    save(), load(state)             the internal state as JSON values, for the FMU state (the FMU)
    """
    description = ""
    author = "Pendubot LQG component set"
    version = "0.1.0"
    VARIABLES = ()
    NONFINITE = "the state became non-finite; check the parameters and inputs"   # advance's refusal, in words

    def __init__(self, values, num=None, clock=None, runs=None):
        """values: an object whose attributes are the parameters and inputs; num: None (floats) or numpy (arrays of
        runs, `runs` of them); clock: a function giving the current communication point (None before
        initialization)."""
        self.v, self.num, self.runs = values, num, runs
        self.trig = math if num is None else num
        self.clock = clock or (lambda: None)
        self.started = False

    @classmethod
    def names(cls, causality):
        return tuple(var.name for var in cls.VARIABLES if var.causality == causality)

    def integer(self, name):
        """An integer parameter as a Python int (one that differs between the runs of a batch is refused)."""
        value = getattr(self.v, name)
        if self.num is not None and isinstance(value, self.num.ndarray):
            raise ValueError(f"{name} differs between the runs of one batch; group runs by it")
        return int(value)

    def floats(self, names):
        return [getattr(self.v, name) for name in names]

    def begin(self):
        """Initialization with valid parameters."""
        self.start()
        self.started = True

    # --- what a subclass provides ------------------------------------------------------------------------------
    def problems(self):
        return []

    def start(self):
        pass

    def retune(self):
        self.changed()

    def changed(self):
        pass

    def output(self, name):
        raise NotImplementedError

    def advance(self, t, h):
        return ()

    def snapshot(self):
        return None

    def restore(self, snapshot):
        pass

    def save(self):
        return None

    def load(self, state):
        """Take the internal part of a saved FMU state; ValueError if it is malformed (nothing is then kept)."""
        if state is not None:
            raise ValueError(f"internal state {state!r:.40}, but this model keeps none")


def is_number(value):
    """A JSON/Python number that converts to a float (bool is not a number here)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        float(value)
    except OverflowError:
        return False
    return True


def number_list(value, length, what):
    """`value` as a list of `length` floats, or ValueError saying what is wrong (for restoring internal state)."""
    if not (isinstance(value, list) and len(value) == length and all(is_number(v) for v in value)):
        raise ValueError(f"{what} must be a list of {length} numbers, not {value!r:.80}")
    return [float(v) for v in value]


def nonfinite_values(values):
    """True when any of the floats is not finite (the FMU's check of advance's result)."""
    return not all(math.isfinite(v) for v in values)
