"""PendubotPlant FMU: thin FMI adapter over pendubot_dynamics (nonlinear model, RK4 substeps, ZOH torque)."""
import math

from .runtime import GuardedSlave as Fmi2Slave  # pythonfmu's loader wants the literal "(Fmi2Slave)"
from .runtime import nonfinite_inputs, number_list
from . import pendubot_dynamics as dyn

STATE_NAMES = ("q1", "q2", "qd1", "qd2")
MAX_SUBSTEPS = 1000  # a bound, so that a huge value cannot make one doStep run for hours



class PendubotPlant(Fmi2Slave):
    description = ("Nonlinear two-link Pendubot (Spong/Block model, paper Table 2 parameters); torque on joint 1 "
                   "held over each step; fixed RK4 substeps. States are outputs with no direct feedthrough.")
    author = "Pendubot LQG component set"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.real("tau", 0.0, "input", "torque applied at joint 1, held over the step", "N.m")
        for name, unit, text in (("q1", "rad", "angle of link 1 from the horizontal"),
                                 ("q2", "rad", "angle of link 2 relative to link 1"),
                                 ("qd1", "rad/s", "angular velocity of link 1"),
                                 ("qd2", "rad/s", "angular velocity of link 2 relative to link 1")):
            self.real(name, 0.0, "output", text, unit, getter=self._state_getter(name))
        self.real("energy", 0.0, "output", "total mechanical energy, zero with both links horizontal at rest", "J",
                  getter=lambda: dyn.total_energy(self._params(), self._current_state()))
        for name, unit, text in dyn.PHYSICAL + dyn.FRICTION:   # min 0: m, l, I must be > 0; g, b1, b2 >= 0
            self.real(name, dyn.PAPER_PARAMETERS.get(name, 0.0), "parameter", text, unit, minimum=0.0)
        self.real("tau_max", 1000.0, "parameter", "torque limit: tau is clipped to [-tau_max, tau_max]", "N.m",
                  minimum=0.0)
        for name, start, unit in (("q1_0", math.pi / 2, "rad"), ("q2_0", 0.0, "rad"),
                                  ("qd1_0", 0.0, "rad/s"), ("qd2_0", 0.0, "rad/s")):
            self.real(name, start, "parameter", f"initial value of {name[:-2]}", unit, variability="fixed")
        self.integer("substeps", 10, "parameter", f"RK4 substeps per communication step (1 to {MAX_SUBSTEPS})",
                     variability="fixed", minimum=1, maximum=MAX_SUBSTEPS)
        self._s = self._initial_state()
        self.refresh_outputs()

    def _state_getter(self, name):
        index = STATE_NAMES.index(name)
        return lambda: self._current_state()[index]

    def _current_state(self):
        # until the state is initialized (exitInitializationMode with valid parameters) the outputs follow the
        # initial-state parameters
        return self._s if self._state_ready else self._initial_state()

    def _initial_state(self):
        return (float(self.q1_0), float(self.q2_0), float(self.qd1_0), float(self.qd2_0))

    def _params(self):
        return dyn.parameters_of(self)

    def parameter_problems(self):
        names = dyn.MODEL_PARAMETERS + ("q1_0", "q2_0", "qd1_0", "qd2_0")
        problems = dyn.parameter_problems({n: float(getattr(self, n)) for n in names})
        if not (self.tau_max > 0.0):
            problems.append(f"parameter tau_max = {self.tau_max} must be positive")
        if int(self.substeps) < 1:
            problems.append(f"parameter substeps = {self.substeps} must be at least 1")
        elif int(self.substeps) > MAX_SUBSTEPS:
            problems.append(f"parameter substeps = {self.substeps} must be at most {MAX_SUBSTEPS}; for more accuracy "
                            "use a smaller communication step")
        return problems

    def initialize_state(self):
        self._s = self._initial_state()

    def input_problems(self):
        return nonfinite_inputs(self, ("tau",))

    def advance(self, t, h):
        tau = dyn.clipped_torque(self.tau, self.tau_max)
        try:
            s = dyn.integrate(self._params(), self._s, tau, h, int(self.substeps))
        except (ArithmeticError, ValueError):  # e.g. cos(inf) in an RK4 stage that already overflowed
            s = (math.nan,)
        if not all(math.isfinite(v) for v in s):
            raise ArithmeticError("the state became non-finite; reduce the step or check the parameters")
        self._s = s

    def internal_state(self):
        return list(self._s)

    def restore_internal_state(self, state):
        self._s = tuple(number_list(state, 4, "the plant state (q1, q2, qd1, qd2)"))
