"""Guarded base class for our pythonfmu slaves. Bundled into every FMU under an FMU-unique module name.

Runtime code: standard library and the pythonfmu copy inside the FMU only.

pythonfmu 0.7 turns any escaping Python exception into fmi2Fatal and drops the Python instance, after which a
host call can crash the process. So every method the FMI wrapper calls is guarded here: problems are logged
through the FMI logger and reported as a failed doStep (fmi2Discard, the only non-fatal error status pythonfmu
can return). Invalid parameters or inputs are reported at exitInitializationMode (logged) and on every doStep.
Subclasses declare variables with `real`/`integer` (description, unit, dependencies) and implement
`parameter_problems`, `initialize_state`, `input_problems`, `advance`, `internal_state`/`restore_internal_state`.
"""
import math

from pythonfmu import Fmi2Slave as _PythonFmuSlave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Integer, Real
from pythonfmu.default_experiment import DefaultExperiment

DEFAULT_EXPERIMENT = DefaultExperiment(start_time=0.0, stop_time=4.0, step_size=0.01)
TIME_TOLERANCE = 1e-9  # relative, for matching the communication point


def _clean(message):
    # the FMI logger treats messages as printf formats
    return str(message).replace("%", " percent")


class GuardedSlave(_PythonFmuSlave):
    default_experiment = DEFAULT_EXPERIMENT

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.units = {}          # variable name -> unit (read by the build to complete modelDescription.xml)
        self.dependencies = {}   # output name -> input names it depends on directly
        self._phase = "instantiated"
        self._problems = []      # parameter problems found at initialization or after a tunable change
        self._parameters_dirty = False
        self._state_ready = False  # initialize_state has run (it is deferred while the parameters are invalid)
        self._next_time = None

    # --- declaring variables -------------------------------------------------------------------------------
    def real(self, name, value, causality, description, unit=None, variability=None, getter=None, depends_on=()):
        self._declare(Real, name, value, causality, description, unit, variability, getter, depends_on)

    def integer(self, name, value, causality, description, variability=None):
        self._declare(Integer, name, value, causality, description, None, variability, None, ())

    def _declare(self, kind, name, value, causality, description, unit, variability, getter, depends_on):
        setattr(self, name, value)  # the start value pythonfmu writes comes from the attribute at build time
        causality = getattr(Fmi2Causality, causality)
        if causality == Fmi2Causality.output:
            self.dependencies[name] = list(depends_on)
            compute = getter
            var = kind(name, causality=causality, description=description, initial=Fmi2Initial.exact,
                       variability=Fmi2Variability.continuous if kind is Real else Fmi2Variability.discrete,
                       getter=lambda: self._read_output(name, compute))
        elif causality == Fmi2Causality.parameter:
            var = kind(name, causality=causality, description=description, initial=Fmi2Initial.exact,
                       variability=getattr(Fmi2Variability, variability or "tunable"),
                       setter=lambda v: self._set_parameter(name, v))
        else:
            var = kind(name, causality=causality, description=description,
                       variability=Fmi2Variability.continuous if kind is Real else Fmi2Variability.discrete)
        if unit:
            self.units[name] = unit
        self.register_variable(var)

    def refresh_outputs(self):
        """Evaluate every output once; call it at the end of __init__. The build writes an output's start value
        from its attribute, so this makes the declared start (initial="exact") the value the output really has
        after initialization with the default parameters."""
        for var in self.vars.values():
            if var.causality == Fmi2Causality.output:
                var.getter()

    def _set_parameter(self, name, value):
        setattr(self, name, value)
        self._parameters_dirty = True

    def _read_output(self, name, compute):
        if compute is None:
            return getattr(self, name)
        try:
            value = compute()
        except Exception as exc:  # never let a getter raise: that would be fmi2Fatal
            self.error(f"computing output {name} failed: {exc!r}")
            return math.nan
        setattr(self, name, value)
        return value

    # --- logging -------------------------------------------------------------------------------------------
    def error(self, message):
        self.log(_clean(f"{self.instance_name}: {message}"), Fmi2Status.error)

    def warning(self, message):
        self.log(_clean(f"{self.instance_name}: {message}"), Fmi2Status.warning)

    # --- FMI calls -----------------------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    def enter_initialization_mode(self):
        if self._phase != "instantiated":
            self.error(f"enterInitializationMode called in phase '{self._phase}'; call it once, after instantiate")
            return
        self._phase = "initialization"

    def exit_initialization_mode(self):
        if self._phase != "initialization":
            self.error(f"exitInitializationMode called in phase '{self._phase}'; call enterInitializationMode first")
            return
        self._phase = "stepping"
        self._next_time = getattr(self, "_start_time", 0.0)
        self._check_parameters()
        self._initialize_if_valid()
        for problem in self._problems:
            self.error(problem)

    def _initialize_if_valid(self):
        if not self._problems:
            try:
                self.initialize_state()
                self._state_ready = True
            except Exception as exc:
                self._problems = [f"initialization failed: {exc!r}"]

    def do_step(self, current_time, step_size):
        try:
            return self._guarded_step(current_time, step_size)
        except Exception as exc:
            self.error(f"doStep at t = {current_time} failed: {exc!r}")
            return False

    def _guarded_step(self, t, h):
        if self._phase != "stepping":
            self.error(f"doStep called in phase '{self._phase}'; call exitInitializationMode before stepping")
            return False
        if not (math.isfinite(h) and h > 0.0):
            self.error(f"doStep with step size {h}; the communication step must be a positive finite number")
            return False
        if not math.isfinite(t) or abs(t - self._next_time) > TIME_TOLERANCE * max(1.0, abs(t)):
            self.error(f"doStep at t = {t!r}, but the current communication point is t = {self._next_time!r}; "
                       "step from where the last step ended")
            return False
        if self._parameters_dirty:  # a tunable parameter was set during the run
            self._check_parameters()
            if not self._problems:
                if self._state_ready:
                    self.apply_parameters()
                else:  # initialization was refused; the parameters are valid now, so initialize from them
                    self._initialize_if_valid()
        problems = self._problems + self.input_problems()
        if problems:
            for problem in problems:
                self.error(problem)
            return False
        self.advance(t, h)
        self._next_time = t + h
        return True

    def _check_parameters(self):
        self._parameters_dirty = False
        try:
            self._problems = self.parameter_problems()
        except Exception as exc:
            self._problems = [f"checking parameters failed: {exc!r}"]

    def terminate(self):
        self._phase = "terminated"

    # --- FMU state: registered variables plus the internal state a subclass reports ------------------------
    def _get_fmu_state(self):
        try:
            values = {v.name: getattr(self, v.name) for v in self.vars.values()}
            return {"variables": values, "phase": self._phase, "next_time": self._next_time,
                    "problems": list(self._problems), "dirty": self._parameters_dirty,
                    "ready": self._state_ready, "internal": self.internal_state()}
        except Exception as exc:
            self.error(f"getFMUstate failed: {exc!r}")
            return {}

    def _set_fmu_state(self, state):
        try:
            for name, value in state["variables"].items():
                setattr(self, name, value)
            self._phase, self._next_time = state["phase"], state["next_time"]
            self._problems = list(state["problems"])
            self._parameters_dirty, self._state_ready = state["dirty"], state["ready"]
            self.restore_internal_state(state["internal"])
        except Exception as exc:
            self.error(f"setFMUstate with an invalid state ({exc!r}); pass a state this FMU saved")

    # --- to implement --------------------------------------------------------------------------------------
    def parameter_problems(self):
        return []

    def input_problems(self):
        return []

    def initialize_state(self):
        pass

    def apply_parameters(self):
        """Take up tunable parameters changed during the run (after they passed parameter_problems)."""

    def advance(self, t, h):
        raise NotImplementedError

    def internal_state(self):
        return None

    def restore_internal_state(self, state):
        pass


def nonfinite_inputs(slave, names):
    return [f"input {n} = {getattr(slave, n)} is not finite; connect a finite signal"
            for n in names if not math.isfinite(getattr(slave, n))]
