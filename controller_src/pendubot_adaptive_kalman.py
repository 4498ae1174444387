"""Kalman filter at the upright point that also estimates the two link masses. Standard library only (runs in the
AdaptiveKalmanEstimator FMU).

The linear filter (pendubot_kalman) trusts one model: with the real masses 25 percent off, its prediction is biased
and the loop balances less often than the LQR without a filter. This filter carries the masses as two more states,
their ratios to the model's: z = [x, th1, th2] with x = [q1 - pi/2, qd1, q2, qd2] (the linear filter's) and the
masses th1 m1, th2 m2 (m1, m2: the model's). At communication point k, with the step h and the torque u_k held:
    measurement update (uses y_k): the linear filter's with the time-varying gain, on z (y measures x only);
        then th1, th2 are kept within 1 -+ mass_range (a model with no mass has no meaning)
    time update (uses u_k): x(k+1|k) = Ad(th) x(k|k) + Bd(th) u_k,  th(k+1|k) = th(k|k),
        with A(th), B(th) the upright linearization (pendubot_dynamics.linearize) at the masses th1 m1, th2 m2,
        Ad = I + A h + ... + (A h)^4/24 and Bd = (h + A h^2/2 + ... + A^3 h^4/24) B (the ZOH to 4th order);
        P(k+1|k) = F P(k|k) F' + diag(Qn, mass_walk, mass_walk),  F = [[Ad(th), J], [0, I]],
        J = d(Ad(th) x + Bd(th) u)/d(th1, th2), exact (forward-mode differentiation, `Dual`).
The prediction is linear in x on purpose: the same mass states with the nonlinear model's prediction (the EKF's)
balanced less often in the loop with the LQR (docs/design.md, "Beyond the paper").
"""
import math

from . import pendubot_dynamics as dyn
from . import pendubot_kalman as kf
from .pendubot_sums import bounded, dot

MASS_STD = 0.25 / math.sqrt(3.0)   # default prior std of th1, th2: that of a ratio uniform within 1 -+ 0.25
MASS_WALK = 1e-8                   # default random-walk variance of th1, th2 per step: the masses barely drift
MASS_RANGE = 0.5                   # default bound: th1, th2 within 1 -+ 0.5, twice the uncertainty MASS_STD stands for


class Dual:
    """A value and its derivatives in (th1, th2): forward-mode differentiation, so J is exact (finite differences
    would put their rounding, about 1e-10 here, into every gain). The upright linearization is rational in the
    masses: + - * / are all it needs. v and the derivatives are floats, or arrays of runs in the batch engine;
    each operation is the same float operations on both, so both give the same bits."""
    __slots__ = ("v", "d1", "d2")
    __array_ufunc__ = None   # array (op) Dual: numpy defers to the Dual's reflected operation

    def __init__(self, v, d1=0.0, d2=0.0):
        self.v, self.d1, self.d2 = v, d1, d2

    def __add__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v + o.v, self.d1 + o.d1, self.d2 + o.d2)
        return Dual(self.v + o, self.d1, self.d2)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v - o.v, self.d1 - o.d1, self.d2 - o.d2)
        return Dual(self.v - o, self.d1, self.d2)

    def __rsub__(self, o):
        return Dual(o - self.v, -self.d1, -self.d2)

    def __neg__(self):
        return Dual(-self.v, -self.d1, -self.d2)

    def __mul__(self, o):
        if isinstance(o, Dual):
            return Dual(self.v * o.v, self.d1 * o.v + self.v * o.d1, self.d2 * o.v + self.v * o.d2)
        return Dual(self.v * o, self.d1 * o, self.d2 * o)

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, Dual):
            q = self.v / o.v
            return Dual(q, (self.d1 - q * o.d1) / o.v, (self.d2 - q * o.d2) / o.v)
        return Dual(self.v / o, self.d1 / o, self.d2 / o)

    def __rtruediv__(self, o):
        q = o / self.v
        return Dual(q, -q * self.d1 / self.v, -q * self.d2 / self.v)


def parts(a):
    """(value, d/dth1, d/dth2) of a Dual or of a constant."""
    return (a.v, a.d1, a.d2) if isinstance(a, Dual) else (a, 0.0, 0.0)


def upright_transition(model, th1, th2, h):
    """(Ad, Bd) of the model linearized at the upright point with masses th1 m1, th2 m2, to 4th order in A h.
    model: {name: value} of pendubot_dynamics.MODEL_PARAMETERS. th1, th2 may be Duals (then so are Ad, Bd)."""
    p = dyn.PendubotParameters(**{**model, "m1": th1 * model["m1"], "m2": th2 * model["m2"]})
    A, B = dyn.linearize(p)
    Ah = [[a * h for a in row] for row in A]
    identity = kf.identity(4)
    S = identity   # S = I + Ah/2 + (Ah)^2/6 + (Ah)^3/24 in Horner form, then Ad = I + Ah S and Bd = h S B
    for k in (4.0, 3.0, 2.0):
        S = kf.matadd(identity, [[v / k for v in row] for row in kf.matmul(Ah, S)])
    Ad = kf.matadd(identity, kf.matmul(Ah, S))
    Bd = [[h * dot(row, [b[0] for b in B])] for row in S]
    return Ad, Bd


def prediction(model, x, th1, th2, u, h):
    """x(k+1|k) = Ad(th) x + Bd(th) u and the transition matrix F of z = [x, th1, th2] (its Jacobian)."""
    Ad, Bd = upright_transition(model, Dual(th1, 1.0, 0.0), Dual(th2, 0.0, 1.0), h)
    x_next = [parts(dot(row, x) + b[0] * u) for row, b in zip(Ad, Bd)]
    F = [[parts(a)[0] for a in row] + [xn[1], xn[2]] for row, xn in zip(Ad, x_next)]
    F += [[0.0] * 4 + [1.0, 0.0], [0.0] * 5 + [1.0]]
    return [xn[0] for xn in x_next], F


class AdaptiveKalmanFilter(kf.DiscreteKalmanFilter):
    """The linear filter's measurement update and bookkeeping on the six states z, with the time update above.
    model: the model's parameters {name: value} (pendubot_dynamics.MODEL_PARAMETERS); z0: the initial estimate
    [x0, th1_0, th2_0]; Qn, P0: 4x4 for x; mass_std: prior standard deviation of th1, th2; mass_walk: their
    random-walk variance per step; mass_range: th1, th2 are kept within 1 -+ mass_range;
    num: None (floats, in the FMU) or numpy (arrays of runs, in the batch engine)."""

    def __init__(self, model, Qn, Rn, z0, P0, mass_std, mass_walk, mass_range, num=None):
        P0z = [list(row) + [0.0, 0.0] for row in P0] + [[0.0] * 4 + [mass_std ** 2, 0.0], [0.0] * 5 + [mass_std ** 2]]
        super().__init__(None, None, None, Rn, z0, P0z, gain_mode="time_varying")
        self.num = num
        self.set_model(model, Qn, Rn, mass_walk, mass_range)

    def set_model(self, model, Qn, Rn, mass_walk, mass_range):
        self.model, self.Rn, self.mass_range = model, Rn, mass_range
        self.Qn = [list(row) + [0.0, 0.0] for row in Qn] + [[0.0] * 4 + [mass_walk, 0.0], [0.0] * 5 + [mass_walk]]
        self._gain = self._posterior = None

    def a_posteriori(self, y):
        z = super().a_posteriori(y)
        low, high = 1.0 - self.mass_range, 1.0 + self.mass_range
        return z[:4] + [bounded(th, low, high, self.num) for th in z[4:]]

    def step(self, y, u, h):
        """Use y_k and u_k, advance over h to z(k+1|k), P(k+1|k)."""
        z = self.a_posteriori(y)
        P_post = self._posterior_covariance()
        x, th1, th2 = z[:4], z[4], z[5]
        x_next, F = prediction(self.model, x, th1, th2, u, h)
        self.x = x_next + [th1, th2]
        self.P = kf.matadd(kf.matmul(kf.matmul(F, P_post), kf.transpose(F)), self.Qn)
