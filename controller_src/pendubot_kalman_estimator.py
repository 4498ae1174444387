"""KalmanEstimator FMU: thin FMI adapter over pendubot_kalman (discrete linear Kalman filter at the upright point)."""
import math

from .runtime import GuardedSlave as Fmi2Slave  # pythonfmu's loader wants the literal "(Fmi2Slave)"
from .runtime import nonfinite_inputs, number_list
from . import pendubot_kalman as kf
from . import pendubot_kalman_defaults as defaults

STATE = (("q1", "rad", "angle of link 1"), ("qd1", "rad/s", "angular velocity of link 1"),
         ("q2", "rad", "angle of link 2 relative to link 1"), ("qd2", "rad/s", "angular velocity of link 2"))
VARIANCE_UNITS = ("rad2", "rad2/s2", "rad2", "rad2/s2")
MEASUREMENTS = (("y1", math.pi / 2, "measured q1 (angle of link 1 from the horizontal)", "rad"),
                ("y2", 0.0, "measured q2 (angle of link 2 relative to link 1)", "rad"),
                ("y3", 0.0, "measured qd1 (used with sensors = 4)", "rad/s"),
                ("y4", 0.0, "measured qd2 (used with sensors = 4)", "rad/s"))
VELOCITY_RN = 0.001   # default Rn_33, Rn_44: the noise variance of the paper's noisy states


def _matrix_names(prefix, rows, cols):
    return [[f"{prefix}_{i + 1}{j + 1}" for j in range(cols)] for i in range(rows)]


def _padded(block, rows, cols, diagonal=0.0):
    """block (the paper's design, for the two angle sensors) in the top-left of a rows x cols matrix."""
    return [[block[i][j] if i < len(block) and j < len(block[0]) else (diagonal if i == j else 0.0)
             for j in range(cols)] for i in range(rows)]


MATRICES = {  # name -> (element names, default, description)
    "Ad": (_matrix_names("Ad", 4, 4), defaults.AD, "discrete state matrix (ZOH at the communication step)"),
    "Bd": ([[f"Bd_{i + 1}"] for i in range(4)], defaults.BD, "discrete input matrix"),
    "Qn": (_matrix_names("Qn", 4, 4), defaults.QN, "process-noise covariance (symmetric, >= 0)"),
    "Rn": (_matrix_names("Rn", 4, 4), _padded(defaults.RN, 4, 4, VELOCITY_RN),
           "measurement-noise covariance of y1 .. y4 used by the filter (symmetric, > 0; the top-left 2x2 block "
           "with sensors = 2)"),
    "M": (_matrix_names("M", 4, 4), _padded(defaults.M, 4, 4),
          "steady filter gain, x(k|k) = x(k|k-1) + M (y_k - C x(k|k-1)) (columns 1, 2 with sensors = 2)"),
    "P0": (_matrix_names("P0", 4, 4), defaults.P0, "initial a-priori error covariance P(0|-1) (symmetric, > 0)"),
}


class KalmanEstimator(Fmi2Slave):
    description = ("Discrete Kalman filter for the Pendubot linearized at the upright point; measures q1, q2; "
                   "state x = [q1 - q1_op, qd1, q2 - q2_op, qd2]; sensors 4: also measures qd1, qd2 (y3, y4). "
                   "form 0: filter, outputs x(k|k) after using y_k; "
                   "form 1: predictor, outputs x(k|k-1). gain_mode 0: steady gain M; 1: time-varying gain "
                   "(paper eqs. 15-16). u is the torque applied over the coming step (used in doStep only). "
                   "var_q1, var_qd1, var_q2, var_qd2: diagonal of the error covariance of the reported estimate "
                   "under the model (Qn, Rn): P(k|k) in form 0, P(k|k-1) in form 1 (P(0|-1) = P0); they depend "
                   "on no input.")
    author = "Pendubot LQG component set"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, start, text, unit in MEASUREMENTS:
            self.real(name, start, "input", text, unit)
        self.real("u", 0.0, "input", "torque applied over the coming step", "N.m")
        for index, (name, unit, text) in enumerate(STATE):
            self.real(name, 0.0, "output", f"estimate of {text}", unit, getter=self._estimate_getter(index),
                      depends_on=tuple(m[0] for m in MEASUREMENTS))
        for key, (names, default, text) in MATRICES.items():
            for i, row in enumerate(names):
                for j, name in enumerate(row):
                    self.real(name, default[i][j], "parameter", f"{key}[{i + 1},{j + 1}]: {text}")
        for name, start, unit in (("q1_0", math.pi / 2, "rad"), ("qd1_0", 0.0, "rad/s"),
                                  ("q2_0", 0.0, "rad"), ("qd2_0", 0.0, "rad/s")):
            self.real(name, start, "parameter", f"initial estimate of {name[:-2]}", unit, variability="fixed")
        self.real("q1_op", math.pi / 2, "parameter", "operating point of q1 (linearization point)", "rad")
        self.real("q2_op", 0.0, "parameter", "operating point of q2 (linearization point)", "rad")
        self.integer("form", 0, "parameter", "output form: 0 filter x(k|k), 1 predictor x(k|k-1)", variability="fixed")
        self.integer("gain_mode", 0, "parameter", "gain: 0 steady (M), 1 time-varying from P0, Qn, Rn",
                     variability="fixed")
        self.integer("sensors", 2, "parameter", "measured states: 2 (q1, q2 in y1, y2: the paper) or 4 (also qd1, "
                     "qd2 in y3, y4)", variability="fixed")
        for index, ((name, _, _), unit) in enumerate(zip(STATE, VARIANCE_UNITS)):
            self.real(f"var_{name}", 0.0, "output",
                      f"variance of the error of the {name} estimate: diagonal of P(k|k) (form 0) or "
                      f"P(k|k-1) (form 1)", unit, getter=self._variance_getter(index))
        self._filter = None
        self._cache = (None, None)
        self._variance_cache = (None, None)
        self.refresh_outputs()

    def _matrix(self, key):
        return [[float(getattr(self, name)) for name in row] for row in MATRICES[key][0]]

    def _x0(self):
        return [self.q1_0 - self.q1_op, self.qd1_0, self.q2_0 - self.q2_op, self.qd2_0]

    def _sensors(self):
        return int(self.sensors)

    def _blocks(self):
        """Rn and M for the measured states (the FMU's parameters are 4x4)."""
        return kf.sensor_blocks(self._matrix("Rn"), self._matrix("M"), self._sensors())

    def _measurement(self):
        y = [self.y1 - self.q1_op, self.y2 - self.q2_op]
        return y + [self.y3, self.y4] if self._sensors() == 4 else y

    def _form(self):
        """The output form's name; None while the form or sensors parameter is invalid (the outputs are NaN then,
        and the problem is reported at exitInitializationMode and doStep, not on every read)."""
        form = int(self.form)
        valid = 0 <= form < len(kf.FORMS) and self._sensors() in kf.SENSOR_COUNTS
        return kf.FORMS[form] if valid else None

    def _estimate(self):
        """Absolute-angle estimate for the current inputs, computed once per (inputs, step)."""
        if self._form() is None:
            return (math.nan,) * 4
        if self._filter is None:  # before initialization: the initial estimate (not cached: q1_0 ... may change)
            x = self._x0()
            return (x[0] + self.q1_op, x[1], x[2] + self.q2_op, x[3])
        key = (self.y1, self.y2, self.y3, self.y4, self.q1_op, self.q2_op, self._next_time)
        if self._cache[0] != key:
            x = self._filter.estimate(self._measurement(), self._form())
            self._cache = (key, (x[0] + self.q1_op, x[1], x[2] + self.q2_op, x[3]))
        return self._cache[1]

    def _estimate_getter(self, index):
        return lambda: self._estimate()[index]

    def _variances(self):
        """Diagonal of the reported estimate's error covariance, computed once per step."""
        if self._form() is None:
            return [math.nan] * 4
        if self._filter is None:  # before initialization: what initialization with the current parameters gives
            P = self._new_filter().covariance(self._form())
            return [P[i][i] for i in range(4)]
        key = self._next_time
        if self._variance_cache[0] != key:
            P = self._filter.covariance(self._form())
            self._variance_cache = (key, [P[i][i] for i in range(4)])
        return self._variance_cache[1]

    def _variance_getter(self, index):
        return lambda: self._variances()[index]

    def parameter_problems(self):
        problems = []
        for key in ("Ad", "Bd", "M"):
            if not all(math.isfinite(v) for row in self._matrix(key) for v in row):
                problems.append(f"{key} has a non-finite entry; give finite numbers")
        problems += kf.covariance_problems("Qn", self._matrix("Qn"), allow_semidefinite=True)
        if self._sensors() in kf.SENSOR_COUNTS:
            problems += kf.covariance_problems("Rn", self._blocks()[0])
        else:
            problems.append(f"parameter sensors = {self.sensors}; use 2 (q1, q2 measured) or 4 (q1, q2, qd1, qd2)")
        problems += kf.covariance_problems("P0", self._matrix("P0"))
        if not all(math.isfinite(v) for v in self._x0()):
            problems.append("the initial estimate q1_0, qd1_0, q2_0, qd2_0 and q1_op, q2_op must be finite")
        if int(self.form) not in (0, 1):
            problems.append(f"parameter form = {self.form}; use 0 (filter) or 1 (predictor)")
        if int(self.gain_mode) not in (0, 1):
            problems.append(f"parameter gain_mode = {self.gain_mode}; use 0 (steady) or 1 (time-varying)")
        return problems

    def _new_filter(self):
        Rn, M = self._blocks()
        return kf.DiscreteKalmanFilter(self._matrix("Ad"), self._matrix("Bd"), self._matrix("Qn"), Rn,
                                       self._x0(), self._matrix("P0"), M=M, gain_mode=kf.GAIN_MODES[int(self.gain_mode)])

    def initialize_state(self):
        self._filter = self._new_filter()
        self._cache = self._variance_cache = (None, None)

    def apply_parameters(self):
        f = self._filter
        f.set_model(self._matrix("Ad"), self._matrix("Bd"), self._matrix("Qn"), *self._blocks())
        self._cache = self._variance_cache = (None, None)

    def input_problems(self):
        return nonfinite_inputs(self, ("y1", "y2", "y3", "y4", "u"))

    def advance(self, t, h):
        f = self._filter
        before = f.snapshot()
        f.step(self._measurement(), self.u)
        # with the steady gain the covariance is made only when read (var_* outputs, FMU state): checked then
        covariance = [p for row in f.P for p in row] if f.covariance_is_current() else []
        if not all(math.isfinite(v) for v in f.x + covariance):
            f.restore(before)  # the step is refused: keep the last good estimate and covariance
            raise ArithmeticError("the estimate or its covariance became non-finite; check Ad, Bd, Qn, M and u")
        # the caches are keyed on the communication point, which does not move when h is below the spacing of
        # doubles at t (e.g. t = 1e16): drop them whenever the filter advances
        self._cache = self._variance_cache = (None, None)

    def internal_state(self):
        return None if self._filter is None else self._filter.get_state()

    def restore_internal_state(self, state):
        if state is None:
            self._filter = None
        else:
            if not (isinstance(state, dict) and sorted(state) == ["P", "x"] and isinstance(state["P"], list)
                    and len(state["P"]) == 4):
                raise ValueError(f"the filter state {state!r:.60} is malformed")
            number_list(state["x"], 4, "the estimate x")
            for row in state["P"]:
                number_list(row, 4, "a row of the covariance P")
            self.initialize_state()
            self._filter.set_state(state)
        self._cache = self._variance_cache = (None, None)
