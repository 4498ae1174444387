"""Discrete linear Kalman filter about an operating point. Standard library only (runs in the KalmanEstimator FMU).

Model (11) of the paper:  x(k+1) = Ad x(k) + Bd u(k) + w(k),  y(k) = C x(k) + v(k),  E[w w'] = Qn, E[v v'] = Rn,
with x = [q1 - q1_op, qd1, q2 - q2_op, qd2]. The sensors: y = [q1 - q1_op, q2 - q2_op] (the paper: C selects x1 and
x3), or with velocity sensors y = [q1 - q1_op, q2 - q2_op, qd1, qd2] (C selects x1, x3, x2, x4). Rn is m x m and the
steady gain M is 4 x m for m measured states; m = len(Rn).

The filter holds the a-priori estimate x(k|k-1) and covariance P(k|k-1). At communication point k:
    measurement update (uses y_k):  M_k = P C' (C P C' + Rn)^-1,  x(k|k) = x(k|k-1) + M_k (y_k - C x(k|k-1))
    time update (uses u_k):         x(k+1|k) = Ad x(k|k) + Bd u_k,  P(k+1|k) = Ad P(k|k) Ad' + Qn
with P(k|k) in Joseph form, valid for any gain. Gain modes: "steady" uses a fixed M (designed offline, e.g. from
python-control's dlqe), "time_varying" uses M_k from the recursion above, which is the paper's (15)-(16) with the
misprint in (16) corrected (R^-1 there must be (C P C' + R)^-1). The paper's predictor gain is L_k = Ad M_k.
Output forms: "filter" gives x(k|k) (depends on y_k); "predictor" gives x(k|k-1) (depends on no current input).
covariance(form) gives the error covariance of that estimate: P(k|k) or P(k|k-1).
"""
import math

from .sums import dot, is_positive_definite  # noqa: F401 (is_positive_definite: also for users)

MEASURED = (0, 2, 1, 3)   # the state index of y1 .. y4: q1, q2 (the paper's two sensors), then qd1, qd2
SENSOR_COUNTS = (2, 4)    # angles only, or angles and velocities
FORMS = ("filter", "predictor")
GAIN_MODES = ("steady", "time_varying")


def matmul(a, b):
    bt = tuple(zip(*b))
    return [[dot(row, col) for col in bt] for row in a]


def transpose(a):
    return [list(col) for col in zip(*a)]


def matadd(a, b):
    return [[x + y for x, y in zip(ra, rb)] for ra, rb in zip(a, b)]


def inverse(a):
    """Inverse of a small symmetric positive-definite matrix (an innovation covariance C P C' + Rn): closed form for
    2x2, else Gauss-Jordan elimination, which needs no pivoting for such a matrix. Entries may be numpy arrays (one
    value per run in the batch engine): nothing here branches on a value."""
    n = len(a)
    if n == 2:
        det = a[0][0] * a[1][1] - a[0][1] * a[1][0]
        return [[a[1][1] / det, -a[0][1] / det], [-a[1][0] / det, a[0][0] / det]]
    work = [list(row) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(a)]
    for col in range(n):
        scale = work[col][col]
        work[col] = [v / scale for v in work[col]]
        for r in range(n):
            if r != col:
                f = work[r][col]
                work[r] = [v - f * w for v, w in zip(work[r], work[col])]
    return [row[n:] for row in work]


def selection(sensors, states=4):
    """C for `sensors` measured states (2: q1, q2; 4: q1, q2, qd1, qd2), rows in the order of y; columns beyond
    the four of x (a filter's extra states) are not measured."""
    return [[1.0 if j == MEASURED[i] else 0.0 for j in range(states)] for i in range(sensors)]


def measured_block(Rn, sensors):
    """The part of a 4x4 Rn (the FMU's parameters) that `sensors` measured states use."""
    return [list(row[:sensors]) for row in Rn[:sensors]]


def sensor_blocks(Rn, M, sensors):
    """The parts of a 4x4 Rn and a 4x4 M (the FMU's parameters) that `sensors` measured states use."""
    return measured_block(Rn, sensors), [list(row[:sensors]) for row in M]


def identity(n):
    return [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]


def covariance_problems(name, a, allow_semidefinite=False):
    """Messages if `a` is not a finite symmetric positive-definite (or, if allowed, semidefinite) matrix."""
    n = len(a)
    flat = [x for row in a for x in row]
    if not all(math.isfinite(x) for x in flat):
        return [f"{name} has a non-finite entry; give finite numbers"]
    scale = max(abs(x) for x in flat)
    for i in range(n):
        for j in range(i):
            if abs(a[i][j] - a[j][i]) > 1e-12 * scale:
                return [f"{name} is not symmetric: {name}_{i + 1}{j + 1} = {a[i][j]} but "
                        f"{name}_{j + 1}{i + 1} = {a[j][i]}; set both to the same value"]
    # a semidefinite matrix passes the Cholesky test after a tiny diagonal shift
    shift = (1e-12 * max(abs(x) for x in flat) or 1e-300) if allow_semidefinite else 0.0
    if is_positive_definite([[a[i][j] + (shift if i == j else 0.0) for j in range(n)] for i in range(n)]):
        return []
    kind = "positive semidefinite" if allow_semidefinite else "positive definite"
    return [f"{name} is not {kind}; give a valid covariance matrix (for example a diagonal with positive entries)"]


class DiscreteKalmanFilter:
    def __init__(self, Ad, Bd, Qn, Rn, x0, P0, M=None, gain_mode="steady"):
        if gain_mode not in GAIN_MODES:
            raise ValueError(f"gain_mode must be one of {GAIN_MODES}, not {gain_mode!r}")
        if gain_mode == "steady" and M is None:
            raise ValueError("the steady gain mode needs the gain M (4x2)")
        self.Ad, self.Bd, self.Qn, self.Rn = Ad, Bd, Qn, Rn
        self.sensors = len(Rn)
        if self.sensors not in SENSOR_COUNTS:
            raise ValueError(f"Rn must be 2x2 (angles measured) or 4x4 (angles and velocities); it has {self.sensors} rows")
        self.C = selection(self.sensors, len(x0))
        if M is not None and any(len(row) != self.sensors for row in M):
            raise ValueError(f"the steady gain M must be 4x{self.sensors} for {self.sensors} measured states")
        self.M_steady = M
        self.gain_mode = gain_mode
        self.x = list(x0)   # x(k|k-1): floats, or arrays across runs in the batch engine (the rest stays floats)
        self._pending = 0   # time updates of P not yet made (steady gain: P is computed only when asked for)
        self.P = [list(r) for r in P0]  # P(k|k-1)

    def gain(self):
        """M_k for the current a-priori covariance (4x2)."""
        if self.gain_mode == "steady":
            return self.M_steady
        if self._gain is None:  # computed once per P
            PCt = matmul(self._P, transpose(self.C))
            S = matadd(matmul(self.C, PCt), self.Rn)
            self._gain = matmul(PCt, inverse(S))
        return self._gain

    def innovation(self, y):
        return [yi - self.x[i] for yi, i in zip(y, MEASURED)]

    def a_posteriori(self, y):
        """x(k|k) from the current a-priori estimate and measurement y = [y1, y2] or [y1 .. y4] (deviation
        coordinates for the angles)."""
        M, e = self.gain(), self.innovation(y)
        if self.sensors == 2:   # the paper's filter, written out (the hot path)
            return [xi + mi[0] * e[0] + mi[1] * e[1] for xi, mi in zip(self.x, M)]
        out = []
        for xi, mi in zip(self.x, M):
            for mij, ej in zip(mi, e):
                xi = xi + mij * ej
            out.append(xi)
        return out

    def estimate(self, y, form):
        return self.a_posteriori(y) if form == "filter" else list(self.x)

    @property
    def P(self):
        """P(k|k-1). With the steady gain the estimate never needs P, so step() only counts the time updates and
        they are made here, when P is asked for (the same operations in the same order: the same bits)."""
        while self._pending:
            self._pending -= 1
            self._time_update()
        return self._P

    @P.setter
    def P(self, value):
        self._P = value
        self._pending = 0
        self._gain = self._posterior = None  # both follow from P (and the model)

    def _time_update(self):
        """P(k+1|k) = Ad P(k|k) Ad' + Qn."""
        P_post = self._posterior_covariance()
        self._P = matadd(matmul(matmul(self.Ad, P_post), transpose(self.Ad)), self.Qn)
        self._gain = self._posterior = None

    def set_model(self, Ad, Bd, Qn, Rn, M):
        """Take up changed model matrices, noise covariances or steady gain (tunable during a run)."""
        self.P   # the time updates so far were made with the model until now
        self.Ad, self.Bd, self.Qn, self.Rn, self.M_steady = Ad, Bd, Qn, Rn, M
        self._gain = self._posterior = None

    def _posterior_covariance(self):
        """P(k|k) = (I - M C) P(k|k-1) (I - M C)' + M Rn M' (Joseph form: the true error covariance for any gain),
        computed once per P."""
        if self._posterior is None:
            M = self.gain()
            I_MC = matadd(identity(len(self._P)), [[-v for v in row] for row in matmul(M, self.C)])
            self._posterior = matadd(matmul(matmul(I_MC, self._P), transpose(I_MC)),
                                     matmul(matmul(M, self.Rn), transpose(M)))
        return self._posterior

    def covariance(self, form):
        """Error covariance of what estimate(y, form) returns, without advancing (4x4, a new list).

        "filter": P(k|k) of x(k|k), for the gain this step uses (steady M or M_k); "predictor": P(k|k-1) of x(k|k-1).
        Neither depends on the measurement y_k: the covariance recursion is driven by Qn, Rn and the gains only.
        With the steady gain it is the covariance under the model (Qn, Rn), not a re-designed optimum.
        """
        P = self.P   # makes the pending time updates
        return [list(r) for r in (self._posterior_covariance() if form == "filter" else P)]

    def step(self, y, u):
        """Use y_k and u_k, advance to x(k+1|k), P(k+1|k)."""
        x_post = self.a_posteriori(y)
        self.x = [dot(row, x_post) + b[0] * u for row, b in zip(self.Ad, self.Bd)]
        if self.gain_mode == "steady":
            self._pending += 1   # P is not needed for the estimate: made when asked for (property P)
        else:
            self._time_update()

    def snapshot(self):
        """What step() changes, to undo it (restore); cheaper than get_state: nothing is copied or computed."""
        return self.x, self._P, self._pending, self._gain, self._posterior

    def restore(self, snapshot):
        self.x, self._P, self._pending, self._gain, self._posterior = snapshot

    def covariance_is_current(self):
        """False while time updates of P are pending (steady gain, P not asked for since)."""
        return self._pending == 0

    def get_state(self):
        return {"x": list(self.x), "P": [list(r) for r in self.P]}

    def set_state(self, state):
        self.x = [float(v) for v in state["x"]]
        self.P = [[float(v) for v in r] for r in state["P"]]
