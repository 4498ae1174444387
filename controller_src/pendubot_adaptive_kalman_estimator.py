"""AdaptiveKalmanEstimator FMU: thin FMI adapter over pendubot_adaptive_kalman (Kalman filter at the upright point
that also estimates the link masses). A drop-in for KalmanEstimator: the same inputs and outputs, Qn, Rn, P0, initial
estimate, form and sensors (pendubot_estimator_slave), plus the mass estimates m1_est, m2_est; in place of Ad, Bd, M
and the operating point it has the model's physical parameters and the masses' prior."""
import math

from .pendubot_estimator_slave import EstimatorSlave as Fmi2Slave  # pythonfmu's loader wants "(Fmi2Slave)"
from .pendubot_estimator_slave import INPUTS, noise_matrices
from . import pendubot_adaptive_kalman as akf
from . import pendubot_dynamics as dyn
from . import pendubot_kalman_defaults as defaults


class AdaptiveKalmanEstimator(Fmi2Slave):
    description = ("Kalman filter for the Pendubot linearized at the upright point that also estimates the two link "
                   "masses (two more states, their ratios to m1, m2): it predicts with the upright linearization at "
                   "the estimated masses and uses the time-varying gain. Measures q1, q2 (y1, y2), with sensors 4 "
                   "also qd1, qd2 (y3, y4). Absolute angles. form 0: filter, outputs x(k|k) after using y_k; form "
                   "1: predictor, outputs x(k|k-1). u is the torque applied over the coming step (used in doStep "
                   "only). var_q1 .. var_qd2: diagonal of the error covariance of the reported estimate (P(0|-1) = "
                   "P0); m1_est, m2_est: the mass estimates. Same inputs and outputs as KalmanEstimator, and those.")
    author = "Pendubot LQG component set"
    version = "0.1.0"
    MATRICES = noise_matrices(defaults)
    CHECK = "Qn, the model's parameters, the mass prior and u"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for index, name in enumerate(("m1", "m2")):
            self.real(f"{name}_est", 0.0, "output", f"the {name} the filter's model uses now: parameter {name} times "
                      f"the estimated ratio (fitted to the motion: pairs of masses that move the arm alike near "
                      f"the top are told apart slowly)", "kg", getter=self._mass_getter(index),
                      depends_on=INPUTS[:-1])
        self.refresh_outputs()

    def declare_model(self):
        for name, unit, text in dyn.PHYSICAL + dyn.FRICTION:   # min 0: m, l, I must be > 0; g, b1, b2 >= 0
            self.real(name, dyn.PAPER_PARAMETERS.get(name, 0.0), "parameter", f"model: {text}", unit, minimum=0.0)
        self.real("mass_std", akf.MASS_STD, "parameter", "prior standard deviation of the ratios of the "
                  "plant's masses to m1, m2 (default: that of a ratio uniform within 1 -+ 0.25)", variability="fixed",
                  minimum=0.0)
        self.real("mass_walk", akf.MASS_WALK, "parameter", "random-walk variance of the mass ratios per step (how fast the "
                  "filter lets the masses change; >= 0)", minimum=0.0)
        self.real("mass_range", akf.MASS_RANGE, "parameter", "the mass ratios are kept within 1 -+ mass_range (0 to 1, "
                  "excluded)", minimum=0.0, maximum=1.0)

    def _mass_getter(self, index):
        return lambda: float(getattr(self, f"m{index + 1}")) * self._estimate()[4 + index]

    def _model(self):
        return {name: float(getattr(self, name)) for name in dyn.MODEL_PARAMETERS}

    def offsets(self):
        return math.pi / 2, 0.0

    def x0(self):
        return super().x0() + [1.0, 1.0]   # the masses start at the model's

    def model_problems(self):
        problems = dyn.parameter_problems(self._model())
        std, walk, bound = float(self.mass_std), float(self.mass_walk), float(self.mass_range)
        if not (math.isfinite(std) and std > 0.0):
            problems.append(f"parameter mass_std = {std} must be a positive number (0.144 for masses within "
                            f"-+25 percent)")
        if not (math.isfinite(walk) and walk >= 0.0):
            problems.append(f"parameter mass_walk = {walk} must be a number >= 0")
        if not 0.0 < bound < 1.0:
            problems.append(f"parameter mass_range = {bound}; use a number between 0 and 1 (excluded)")
        return problems

    def new_filter(self):
        return akf.AdaptiveKalmanFilter(self._model(), self.matrix("Qn"), self.measured_rn(), self.x0(),
                                        self.matrix("P0"), float(self.mass_std), float(self.mass_walk),
                                        float(self.mass_range))

    def apply_parameters(self):
        self._filter.set_model(self._model(), self.matrix("Qn"), self.measured_rn(), float(self.mass_walk),
                               float(self.mass_range))
        self._cache = self._variance_cache = (None, None)

    def step_filter(self, f, y, u, h):
        f.step(y, u, h)
