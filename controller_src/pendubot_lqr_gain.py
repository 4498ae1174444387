"""LqrGain FMU: thin FMI adapter over pendubot_lqr. tau = -K (x - x_op), saturated; direct feedthrough."""
import math

from .runtime import GuardedSlave as Fmi2Slave  # pythonfmu's loader wants the literal "(Fmi2Slave)"
from .runtime import nonfinite_inputs
from . import pendubot_lqr as lqr

INPUTS = lqr.STATE_INPUTS
GAIN_UNITS = ("N.m/rad", "N.m.s/rad", "N.m/rad", "N.m.s/rad")


class LqrGain(Fmi2Slave):
    description = ("LQR state feedback tau = -K (x - x_op) with x = [q1, qd1, q2, qd2], saturated at tau_max. "
                   "Default K: the paper's printed gain (continuous LQR, Q = diag(0.01, 0.1, 0.01, 1), R = 1).")
    author = "Pendubot LQG component set"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, unit, text in INPUTS:
            self.real(name, math.pi / 2 if name == "q1" else 0.0, "input", text, unit)
        self.real("tau", 0.0, "output", "joint-1 torque command", "N.m", getter=self._torque,
                  depends_on=[n for n, _, _ in INPUTS])
        for i, (k, unit) in enumerate(zip(lqr.PAPER_K, GAIN_UNITS), start=1):
            self.real(f"K{i}", k, "parameter", f"state-feedback gain on x{i} of x = [q1, qd1, q2, qd2]", unit)
        self.real("q1_op", math.pi / 2, "parameter", "operating point of q1 (upright: pi/2)", "rad")
        self.real("q2_op", 0.0, "parameter", "operating point of q2", "rad")
        self.real("tau_max", 1000.0, "parameter", "saturation: tau is clipped to [-tau_max, tau_max]", "N.m",
                  minimum=0.0)
        self.integer("wrap_angles", 0, "parameter", "1: q1 - q1_op and q2 - q2_op are taken into [-pi, pi) (a plant "
                     "that may have turned over, e.g. after a swing-up); 0: as they are", variability="fixed",
                     minimum=0, maximum=1)
        self.refresh_outputs()

    def _gains(self):
        return [float(getattr(self, f"K{i}")) for i in range(1, 5)]

    def _torque(self):
        x = lqr.deviation(self.q1, self.q2, self.qd1, self.qd2, self.q1_op, self.q2_op, int(self.wrap_angles) == 1)
        return lqr.lqr_torque(self._gains(), x, self.tau_max)

    def parameter_problems(self):
        values = self._gains() + [self.q1_op, self.q2_op]
        problems = [] if all(math.isfinite(v) for v in values) else ["K1..K4, q1_op and q2_op must be finite"]
        if not (self.tau_max > 0.0):
            problems.append(f"parameter tau_max = {self.tau_max} must be positive")
        if int(self.wrap_angles) not in (0, 1):
            problems.append(f"parameter wrap_angles = {self.wrap_angles}; use 0 (angles as they are) or 1 (wrapped)")
        return problems

    def input_problems(self):
        return nonfinite_inputs(self, [n for n, _, _ in INPUTS])

    def advance(self, t, h):
        pass  # static gain: the output follows the inputs
