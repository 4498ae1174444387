"""Kalman filter at the upright point that also estimates the two link masses. Standard library only (runs in the
AdaptiveKalmanEstimator FMU).

The linear filter (kalman) trusts one model: with the real masses 25 percent off, its prediction is biased
and the loop balances less often than the LQR without a filter. This filter carries the masses as two more states,
their ratios to the model's: z = [x, th1, th2] with x = [q1 - pi/2, qd1, q2, qd2] (the linear filter's) and the
masses th1 m1, th2 m2 (m1, m2: the model's). At communication point k, with the step h and the torque u_k held:
    measurement update (uses y_k): the linear filter's with the time-varying gain, on z (y measures x only);
        then th1, th2 are kept within 1 -+ mass_range (a model with no mass has no meaning)
    time update (uses u_k): x(k+1|k) = Ad(th) x(k|k) + Bd(th) u_k,  th(k+1|k) = th(k|k),
        with A(th), B(th) the upright linearization (dynamics.linearize) at the masses th1 m1, th2 m2,
        Ad = I + A h + ... + (A h)^4/24 and Bd = (h + A h^2/2 + ... + A^3 h^4/24) B (the ZOH to 4th order);
        P(k+1|k) = F P(k|k) F' + diag(Qn, mass_walk, mass_walk),  F = [[Ad(th), J], [0, I]],
        J = d(Ad(th) x + Bd(th) u)/d(th1, th2), exact (analytic, `Upright`).
The prediction is linear in x on purpose: the same mass states with the nonlinear model's prediction (the EKF's)
balanced less often in the loop with the LQR (docs/design.md, "Beyond the paper").

The cost (this filter runs in every step of the recommended design, in the FMU and for every run of the batch
engine, where each operation is one on an array of runs): the upright linearization is written out with the
lumped constants of the model (`Upright`, the operations of dynamics.linearize at q = (pi/2, 0)), its
derivatives in th analytically (it is rational in the masses); J = h d(S w)/d th with w = A x + B u, since
Ad x + Bd u = x + h S w with S = I + A h/2 + (A h)^2/6 + (A h)^3/24; the products with A h use its two rows of
zeros and a one; the covariance updates use the blocks of F, the selection C and the symmetry of P.
"""
import math

from ..common import kalman as kf
from ..common.sums import bounded

MASS_STD = 0.25 / math.sqrt(3.0)   # default prior std of th1, th2: that of a ratio uniform within 1 -+ 0.25
MASS_WALK = 1e-8                   # default random-walk variance of th1, th2 per step: the masses barely drift
MASS_RANGE = 0.5                   # default bound: th1, th2 within 1 -+ 0.5, twice the uncertainty MASS_STD stands for


def _dot4(a, b):
    """a[0] b[0] + ... + a[3] b[3], added left to right (sums.dot without its leading 0.0 +)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


def _dot(a, b):
    """Sum of products of two sequences of length 2 or 4, added left to right."""
    if len(a) == 2:
        return a[0] * b[0] + a[1] * b[1]
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]


def _times2(a, b):
    """a b for 2x2 a, b."""
    return [[a[0][0] * b[0][j] + a[0][1] * b[1][j] for j in (0, 1)], [a[1][0] * b[0][j] + a[1][1] * b[1][j] for j in (0, 1)]]


def inverse(a):
    """Inverse of an innovation covariance C P C' + Rn (2x2 or 4x4): kalman.inverse for 2x2 (closed form),
    4x4 by its 2x2 blocks [[A, B], [C, D]] with the Schur complement Sc = D - C A^-1 B (A and Sc are positive
    definite for such a matrix): [[A^-1 + E Sc^-1 F, -E Sc^-1], [-Sc^-1 F, Sc^-1]], E = A^-1 B, F = C A^-1."""
    if len(a) == 2:
        return kf.inverse(a)
    A, B = [row[:2] for row in a[:2]], [row[2:] for row in a[:2]]
    C, D = [row[:2] for row in a[2:]], [row[2:] for row in a[2:]]
    Ai = kf.inverse(A)
    E, F = _times2(Ai, B), _times2(C, Ai)
    CE = _times2(C, E)
    Sci = kf.inverse([[D[i][j] - CE[i][j] for j in (0, 1)] for i in (0, 1)])
    ESci = _times2(E, Sci)
    ESciF, SciF = _times2(ESci, F), _times2(Sci, F)
    return ([[Ai[i][j] + ESciF[i][j] for j in (0, 1)] + [-ESci[i][0], -ESci[i][1]] for i in (0, 1)]
            + [[-SciF[i][0], -SciF[i][1]] + list(Sci[i]) for i in (0, 1)])


def _times_ah(r1, r3, h, m):
    """(A h) m for a 4x4 m (rows of lists), with A h = [[0, h, 0, 0], r1, [0, 0, 0, h], r3] (A's rows 0 and 2 are
    those of the ones: q1' = qd1, q2' = qd2)."""
    cols = tuple(zip(*m))
    return [[h * v for v in m[1]], [_dot4(r1, c) for c in cols], [h * v for v in m[3]], [_dot4(r3, c) for c in cols]]


class Upright:
    """The upright linearization of a model as a function of the mass ratios th1, th2, with its derivatives.
    model: {name: value} of dynamics.MODEL_PARAMETERS (floats, or arrays of runs). What depends on the model
    only is computed here, once; transition() does what depends on th (floats, arrays, or complex numbers: + - * /
    only, the same operations on each)."""

    def __init__(self, model):
        g, l1, lc1, lc2, I1, I2 = (model[k] for k in ("g", "l1", "lc1", "lc2", "I1", "I2"))
        self.m1, self.m2, self.b1, self.b2, self.g = model["m1"], model["m2"], model["b1"], model["b2"], g
        self.I1, self.I2, self.l1, self.lc2 = I1, I2, l1, lc2
        self.lc1_2, self.l1_2, self.lc2_2, self.lc1 = lc1 ** 2, l1 ** 2, lc2 ** 2, lc1
        self.c2 = math.cos(0.0)                                             # q2 = 0
        self.s1, self.s12 = math.sin(math.pi / 2), math.sin(math.pi / 2 + 0.0)   # q1 = pi/2
        # derivatives of the lumped constants (dynamics.PendubotParameters) in th1 (..._1) and th2 (..._2):
        # m1 = th1 m1_model and m2 = th2 m2_model enter linearly; beta2, beta3, beta5 do not depend on m1
        m1, m2 = self.m1, self.m2
        db1_1, db1_2 = m1 * self.lc1_2, m2 * self.l1_2        # beta1 = m1 lc1^2 + m2 l1^2 + I1
        db2_2 = m2 * self.lc2_2                                # beta2 = m2 lc2^2 + I2
        db3_2 = m2 * l1 * lc2                                  # beta3 = m2 l1 lc2
        db4_1, db4_2 = m1 * lc1, m2 * l1                       # beta4 = m1 lc1 + m2 l1
        db5_2 = m2 * lc2                                       # beta5 = m2 lc2
        # the mass matrix at q2 = 0: m11 = beta1 + beta2 + 2 beta3 c2, m12 = beta2 + beta3 c2, m22 = beta2
        self.dm11 = (db1_1, db1_2 + db2_2 + 2.0 * db3_2 * self.c2)
        self.dm12_2 = db2_2 + db3_2 * self.c2                  # d m12 / d th1 = 0
        self.dm22_2 = db2_2                                    # d m22 / d th1 = 0
        # dG/dq: dg00 = -beta4 g s1 - beta5 g s12, dg01 = dg10 = dg11 = -beta5 g s12
        self.ddg00 = (-(db4_1 * g) * self.s1, -(db4_2 * g) * self.s1 - db5_2 * g * self.s12)
        self.ddg11_2 = -(db5_2 * g) * self.s12                 # d dg01 / d th1 = 0

    def transition(self, th1, th2, h):
        """Ad, Bd (lists, 4x4 and 4x1) and what J needs: (Ah1, Ah3), the rows 1 and 3 of A h, and
        (dAh1, dAh3, dBh) per th: d(rows 1 and 3 of A h)/d th and d(h B[1], h B[3])/d th."""
        # the values: the operations of dynamics (PendubotParameters, mass_matrix, linearize) in their order
        m1, m2 = th1 * self.m1, th2 * self.m2
        beta1 = m1 * self.lc1_2 + m2 * self.l1_2 + self.I1
        beta2 = m2 * self.lc2_2 + self.I2
        beta3 = m2 * self.l1 * self.lc2
        beta4 = m1 * self.lc1 + m2 * self.l1
        beta5 = m2 * self.lc2
        m12 = beta2 + beta3 * self.c2
        m11 = beta1 + beta2 + 2.0 * beta3 * self.c2
        m22 = beta2
        det = m11 * m22 - m12 * m12
        v00, v01, v11 = m22 / det, -m12 / det, m11 / det       # M^-1 (symmetric)
        g = self.g
        dg00 = -beta4 * g * self.s1 - beta5 * g * self.s12
        dg11 = -beta5 * g * self.s12                           # = dg01 = dg10
        b1, b2 = self.b1, self.b2
        # A's rows 1 and 3: [a_q[i][0], a_qd[i][0], a_q[i][1], a_qd[i][1]], a_q = -M^-1 dG/dq, a_qd = -M^-1 diag(b)
        row1 = (-(v00 * dg00 + v01 * dg11), -v00 * b1, -(v00 * dg11 + v01 * dg11), -v01 * b2)
        row3 = (-(v01 * dg00 + v11 * dg11), -v01 * b1, -(v01 * dg11 + v11 * dg11), -v11 * b2)
        Ah1, Ah3 = [a * h for a in row1], [a * h for a in row3]
        # S = I + Ah/2 + (Ah)^2/6 + (Ah)^3/24 in Horner form (S = I + Ah/4, then S = I + (Ah S)/k for k = 3, 2),
        # then Ad = I + Ah S and Bd = h S B with B = [0, v00, 0, v01]
        S = [[(1.0 if i == j else 0.0) + a / 4.0 for j, a in enumerate(row)]
             for i, row in enumerate(([0.0, h, 0.0, 0.0], Ah1, [0.0, 0.0, 0.0, h], Ah3))]
        for k in (3.0, 2.0):
            S = [[(v / k + 1.0) if i == j else v / k for j, v in enumerate(row)]
                 for i, row in enumerate(_times_ah(Ah1, Ah3, h, S))]
        Ad = [[(v + 1.0) if i == j else v for j, v in enumerate(row)] for i, row in enumerate(_times_ah(Ah1, Ah3, h, S))]
        Bd = [[h * (row[1] * v00 + row[3] * v01)] for row in S]
        # the derivatives: d(n/det) = (dn - (n/det) d det)/det for the entries n of M^-1 det
        dm11_1, dm11_2 = self.dm11
        ddet1 = dm11_1 * m22                                   # d m12 = d m22 = 0 in th1
        ddet2 = dm11_2 * m22 + m11 * self.dm22_2 - 2.0 * m12 * self.dm12_2
        dv = (((-v00 * ddet1) / det, (-v01 * ddet1) / det, (dm11_1 - v11 * ddet1) / det),
              ((self.dm22_2 - v00 * ddet2) / det, (-self.dm12_2 - v01 * ddet2) / det,
               (dm11_2 - v11 * ddet2) / det))
        ddg = ((self.ddg00[0], 0.0), (self.ddg00[1], self.ddg11_2))
        per_th = []
        for (dv00, dv01, dv11), (ddg00, ddg11) in zip(dv, ddg):
            d1 = (-(dv00 * dg00 + v00 * ddg00 + dv01 * dg11 + v01 * ddg11), -dv00 * b1,
                  -(dv00 * dg11 + v00 * ddg11 + dv01 * dg11 + v01 * ddg11), -dv01 * b2)
            d3 = (-(dv01 * dg00 + v01 * ddg00 + dv11 * dg11 + v11 * ddg11), -dv01 * b1,
                  -(dv01 * dg11 + v01 * ddg11 + dv11 * dg11 + v11 * ddg11), -dv11 * b2)
            per_th.append(([a * h for a in d1], [a * h for a in d3], (h * dv00, h * dv01)))
        return Ad, Bd, (Ah1, Ah3, (h * v00, h * v01)), per_th


def upright_transition(model, th1, th2, h):
    """(Ad, Bd) of the model linearized at the upright point with masses th1 m1, th2 m2, to 4th order in A h.
    model: {name: value} of dynamics.MODEL_PARAMETERS."""
    Ad, Bd, _, _ = Upright(model).transition(th1, th2, h)
    return Ad, Bd


def predict(upright, x, th1, th2, u, h):
    """x(k+1|k) = Ad(th) x + Bd(th) u, Ad(th) and J = d x(k+1|k)/d(th1, th2) (4x2), from an Upright.

    J: Ad x + Bd u = x + S (Ah x + h B u) (Ad = I + Ah S, Bd = h S B, S a polynomial in Ah), and S t for
    t = w_h = Ah x + h B u by Horner: t4 = w_h, t3 = w_h + Ah t4/4, t2 = w_h + Ah t3/3, S w_h = w_h + Ah t2/2;
    so J = d(S w_h)/d th by the product rule through the same recursion (A's rows 0 and 2 do not depend on th)."""
    Ad, Bd, (Ah1, Ah3, (hB1, hB3)), per_th = upright.transition(th1, th2, h)
    x_next = [_dot4(row, x) + b[0] * u for row, b in zip(Ad, Bd)]
    x0, x1, x2, x3 = x
    w1, w3 = _dot4(Ah1, x) + hB1 * u, _dot4(Ah3, x) + hB3 * u
    wh = (x1 * h, w1, x3 * h, w3)
    t = wh
    ts = [t]
    for k in (4.0, 3.0):
        t = (wh[0] + h * t[1] / k, w1 + _dot4(Ah1, t) / k, wh[2] + h * t[3] / k, w3 + _dot4(Ah3, t) / k)
        ts.append(t)
    columns = []
    for dAh1, dAh3, (dhB1, dhB3) in per_th:
        dw1, dw3 = _dot4(dAh1, x) + dhB1 * u, _dot4(dAh3, x) + dhB3 * u   # d w_h (its rows 0 and 2: 0)
        dt = (0.0, dw1, 0.0, dw3)
        for k, t in zip((4.0, 3.0, 2.0), ts):
            dt = (h * dt[1] / k, dw1 + (_dot4(dAh1, t) + _dot4(Ah1, dt)) / k,
                  h * dt[3] / k, dw3 + (_dot4(dAh3, t) + _dot4(Ah3, dt)) / k)
        columns.append(dt)
    J = [[a, b] for a, b in zip(*columns)]
    return x_next, Ad, J


def prediction(model, x, th1, th2, u, h):
    """x(k+1|k) = Ad(th) x + Bd(th) u and the transition matrix F of z = [x, th1, th2] (its Jacobian)."""
    x_next, Ad, J = predict(Upright(model), x, th1, th2, u, h)
    F = [list(row) + list(j) for row, j in zip(Ad, J)] + [[0.0] * 4 + [1.0, 0.0], [0.0] * 5 + [1.0]]
    return x_next, F


def covariance_prediction(Ad, J, P, Qn, mass_walk):
    """F P F' + diag(Qn, mass_walk, mass_walk) with F = [[Ad, J], [0, I]] for a symmetric 6x6 P, in blocks:
    with G = [Ad J] P[:, 4:] (4x2) and H = [Ad J] P[:, :4] (4x4), F P F' = [[H Ad' + G J', G], [G', P_tt]];
    the upper triangle is computed, the lower is its mirror (the result is symmetric)."""
    rows = []
    for i in range(4):
        a, j = Ad[i], J[i]
        rows.append([a[0] * P[0][c] + a[1] * P[1][c] + a[2] * P[2][c] + a[3] * P[3][c] + j[0] * P[4][c]
                     + j[1] * P[5][c] for c in range(6)])   # row i of [Ad J] P
    out = [[None] * 6 for _ in range(6)]
    for i in range(4):
        r = rows[i]
        for c in range(i, 4):
            a, j = Ad[c], J[c]
            out[i][c] = out[c][i] = (r[0] * a[0] + r[1] * a[1] + r[2] * a[2] + r[3] * a[3] + r[4] * j[0]
                                     + r[5] * j[1] + Qn[i][c])
        out[i][4] = out[4][i] = r[4]
        out[i][5] = out[5][i] = r[5]
    out[4][4], out[5][5] = P[4][4] + mass_walk, P[5][5] + mass_walk
    out[4][5] = out[5][4] = P[4][5]
    return out


class AdaptiveKalmanFilter(kf.DiscreteKalmanFilter):
    """The linear filter's measurement update and bookkeeping on the six states z, with the time update above.
    model: the model's parameters {name: value} (dynamics.MODEL_PARAMETERS); z0: the initial estimate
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
        self.upright = Upright(model)
        self.Qx, self.mass_walk = [list(row) for row in Qn], mass_walk
        self.Qn = [list(row) + [0.0, 0.0] for row in Qn] + [[0.0] * 4 + [mass_walk, 0.0], [0.0] * 5 + [mass_walk]]
        self._gain = self._posterior = None

    def a_posteriori(self, y):
        z = super().a_posteriori(y)
        low, high = 1.0 - self.mass_range, 1.0 + self.mass_range
        return z[:4] + [bounded(th, low, high, self.num) for th in z[4:]]

    def gain(self):
        """M_k = P C' (C P C' + Rn)^-1 (6 x m): C selects the measured states, so P C' is columns of P and
        C P C' the rows of those (computed once per P)."""
        if self._gain is None:
            PCt = [[row[j] for j in self._measured()] for row in self._P]
            cols = tuple(zip(*inverse(self._innovation_covariance())))
            self._gain = [[_dot(row, c) for c in cols] for row in PCt]
        return self._gain

    def _measured(self):
        return kf.MEASURED[:self.sensors]

    def _innovation_covariance(self):
        """C P C' + Rn."""
        P = self._P
        return [[P[i][j] + r for j, r in zip(self._measured(), rn)] for i, rn in zip(self._measured(), self.Rn)]

    def _posterior_covariance(self):
        """P(k|k) = (I - M C) P (I - M C)' + M Rn M' (Joseph form: the true error covariance for any gain), computed
        once per P, in pieces that use C's selection and the symmetry of P: (I - M C) P (I - M C)' + M Rn M'
        = P - M (C P) - (P C') M' + M S M' with S = C P C' + Rn, = P - M (C P) - D M' with D = P C' - M S (zero for
        the exact optimal gain: what is left of it is the Joseph form's correction); upper triangle, mirrored."""
        if self._posterior is None:
            M, P, measured = self.gain(), self._P, self._measured()
            S_cols = tuple(zip(*self._innovation_covariance()))
            D = [[P[i][j] - _dot(M[i], c) for j, c in zip(measured, S_cols)] for i in range(len(P))]
            n = len(P)
            out = [[None] * n for _ in range(n)]
            for c in range(n):
                CP_c = [P[j][c] for j in measured]   # column c of C P
                Mc = M[c]
                for i in range(c + 1):
                    out[i][c] = out[c][i] = P[i][c] - (_dot(M[i], CP_c) + _dot(D[i], Mc))
            self._posterior = out
        return self._posterior

    def step(self, y, u, h):
        """Use y_k and u_k, advance over h to z(k+1|k), P(k+1|k)."""
        z = self.a_posteriori(y)
        P_post = self._posterior_covariance()
        x, th1, th2 = z[:4], z[4], z[5]
        x_next, Ad, J = predict(self.upright, x, th1, th2, u, h)
        self.x = x_next + [th1, th2]
        self.P = covariance_prediction(Ad, J, P_post, self.Qx, self.mass_walk)
