"""SwingUpController FMU: thin FMI adapter over pendubot_swing_up (partial feedback linearization of link 1 with an
energy outer loop that swings link 2 up)."""
import math

from .runtime import GuardedSlave as Fmi2Slave  # pythonfmu's loader wants the literal "(Fmi2Slave)"
from .runtime import nonfinite_inputs
from . import pendubot_dynamics as dyn
from . import pendubot_swing_up as su
from .pendubot_lqr import STATE_INPUTS

INPUTS = STATE_INPUTS
GAINS = tuple(zip(su.GAIN_NAMES, su.DEFAULT_GAINS, (None, None, None, "1/s", "rad/s2"), (
    "weight of link 1's angle from upright in the Lyapunov function",
    "weight of link 2's energy error in the Lyapunov function",
    "gain from the Lyapunov function's gradient to link 1's velocity command",
    "inner loop: link 1's acceleration command per unit velocity error",
    "link 1's acceleration command is clipped to [-v_max, v_max]")))


class SwingUpController(Fmi2Slave):
    description = ("Swing-up of the Pendubot from hanging down: partial feedback linearization of link 1 (Spong) "
                   "with an energy Lyapunov outer loop that gives link 2 the energy of its upright rest while link "
                   "1 settles upright (model: paper Table 2 parameters by default). tau is clipped to tau_max; "
                   "direct feedthrough. Hand over to a balancing controller near the top (Supervisor).")
    author = "Pendubot LQG component set"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, unit, text in INPUTS:
            self.real(name, -math.pi / 2 if name == "q1" else 0.0, "input", text, unit)
        inputs = [n for n, _, _ in INPUTS]
        self.real("tau", 0.0, "output", "joint-1 torque command", "N.m", getter=self._torque, depends_on=inputs)
        self.real("energy_error", 0.0, "output", "E2_top - E2: the energy link 2 lacks for its upright rest (if link "
                  "1 stopped)", "J", getter=self._energy_error, depends_on=inputs)
        for name, start, unit, text in GAINS:
            self.real(name, start, "parameter", text, unit, minimum=0.0)
        self.real("tau_max", su.TAU_MAX, "parameter", "tau is clipped to [-tau_max, tau_max] (default: 1.76 times the "
                  "torque that holds both links horizontal)", "N.m", minimum=0.0)
        for name, unit, text in dyn.PHYSICAL + dyn.FRICTION:   # min 0: m, l, I must be > 0; g, b1, b2 >= 0
            self.real(name, dyn.PAPER_PARAMETERS.get(name, 0.0), "parameter", f"model: {text}", unit, minimum=0.0)
        self.refresh_outputs()

    def _state(self):
        return (self.q1, self.q2, self.qd1, self.qd2)

    def _gains(self):
        return tuple(float(getattr(self, name)) for name, _, _, _ in GAINS)

    def _torque(self):
        try:
            return su.swing_up_torque(dyn.parameters_of(self), self._state(), self._gains(), float(self.tau_max))
        except ArithmeticError:   # a model parameter_problems refuses (e.g. no inertia of link 2): no torque
            return math.nan

    def _energy_error(self):
        p = dyn.parameters_of(self)
        try:
            return su.upright_link2_energy(p) - su.link2_energy(p, self._state())[0]
        except ArithmeticError:
            return math.nan

    def parameter_problems(self):
        problems = dyn.parameter_problems({n: float(getattr(self, n)) for n in dyn.MODEL_PARAMETERS})
        for (name, _, _, _), value in zip(GAINS, self._gains()):
            if not (math.isfinite(value) and value >= 0.0):
                problems.append(f"parameter {name} = {value} must be a finite number >= 0")
        if not (math.isfinite(self.tau_max) and self.tau_max > 0.0):
            problems.append(f"parameter tau_max = {self.tau_max} must be a positive number")
        return problems

    def input_problems(self):
        return nonfinite_inputs(self, [n for n, _, _ in INPUTS])

    def advance(self, t, h):
        pass  # a static law: the output follows the inputs
