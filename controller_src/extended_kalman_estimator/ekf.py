"""Extended Kalman filter for the Pendubot. Standard library only (runs in the ExtendedKalmanEstimator FMU).

The nonlinear model of the plant (dynamics: the plant's own equations) predicts, and its analytic Jacobian
at each estimate linearizes. State x = [q1, qd1, q2, qd2] in absolute angles (the paper's order); y = [q1, q2] or,
with velocity sensors, [q1, q2, qd1, qd2]. At communication point k, with the step h and the torque u_k held over it:
    measurement update (uses y_k): as the linear filter (kalman) with its time-varying gain:
        M_k = P C' (C P C' + Rn)^-1,  x(k|k) = x(k|k-1) + M_k (y_k - C x(k|k-1)),  P(k|k) in Joseph form
    time update (uses u_k):  x(k+1|k) = x(k|k) carried over h by `substeps` RK4 steps of the nonlinear model,
        P(k+1|k) = F P(k|k) F' + Qn,  F = I + A h + (A h)^2/2 + (A h)^3/6 + (A h)^4/24,
    with A the Jacobian of ds/dt at (x(k|k), u_k): the transition matrix of the model linearized there, to the
    order RK4 has. Qn is the process-noise covariance per communication step, as in the linear filter.
Near the upright point, at rest, this is the linear filter with the time-varying gain (A is the paper's A there).
"""
import math

from ...plant_src import dynamics as dyn
from ..common import kalman as kf


def transition_matrix(A, h):
    """I + A h + (A h)^2/2 + (A h)^3/6 + (A h)^4/24, in Horner form."""
    Ah = [[a * h for a in row] for row in A]
    identity = kf.identity(len(A))
    F = identity
    for k in (4.0, 3.0, 2.0, 1.0):
        F = kf.matadd(identity, [[v / k for v in row] for row in kf.matmul(Ah, F)])
    return F


def plant_order(x):
    return (x[0], x[2], x[1], x[3])


class ExtendedKalmanFilter(kf.DiscreteKalmanFilter):
    """The linear filter's measurement update and bookkeeping (estimate, covariance, snapshot, state), with the
    nonlinear time update above. params: PendubotParameters of the model the filter assumes; trig: math (floats,
    in the FMU) or numpy (arrays of runs, in the batch engine)."""

    def __init__(self, params, Qn, Rn, x0, P0, substeps=2, trig=math):
        super().__init__(None, None, Qn, Rn, x0, P0, gain_mode="time_varying")
        self.params, self.substeps, self.trig = params, substeps, trig

    def set_model(self, params, Qn, Rn):
        self.params, self.Qn, self.Rn = params, Qn, Rn
        self._gain = self._posterior = None

    def step(self, y, u, h):
        """Use y_k and u_k, advance over h to x(k+1|k), P(k+1|k)."""
        x_post = self.a_posteriori(y)
        P_post = self._posterior_covariance()
        s = plant_order(x_post)
        A, _ = dyn.jacobian(self.params, s, u, self.trig)
        F = transition_matrix(A, h)
        q1, q2, qd1, qd2 = dyn.integrate(self.params, s, u, h, self.substeps, self.trig)
        self.x = [q1, qd1, q2, qd2]
        self.P = kf.matadd(kf.matmul(kf.matmul(F, P_post), kf.transpose(F)), self.Qn)
