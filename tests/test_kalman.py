"""Tests of controller_src/kalman.py (DiscreteKalmanFilter, covariance_problems).

Reference: an independent numpy Kalman filter written below from the textbook equations (Simon, "Optimal State
Estimation", ch. 5; paper eqs. (11), (15)-(16) with (16) read as M = P C'(C P C' + R)^-1):
    innovation covariance S = C P C' + Rn; gain M = P C' S^-1 (or a fixed gain)
    x(k|k) = x(k|k-1) + M (y - C x(k|k-1))
    P(k|k) = P - M C P - P C' M' + M S M'            (valid for any gain; equals (I - M C) P for the optimal one)
    x(k+1|k) = Ad x(k|k) + Bd u,  P(k+1|k) = Ad P(k|k) Ad' + Qn
Steady-state gain reference: pendubot.design.DiscreteKalmanDesign (python-control dlqe / DARE).
"""
import json
import math

import numpy as np
import pytest

from pendubot.sources import kalman as kf
from pendubot.sources import kalman_defaults as defaults
from pendubot.sources import lqr as lqr
from pendubot.design import lqg as design

pytestmark = pytest.mark.fast

C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
C_WITH_VELOCITIES = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])   # y = q1, q2, qd1, qd2
AD, BD = np.array(defaults.AD), np.array(defaults.BD)


class NumpyKalman:
    """Independent reference implementation (see module docstring)."""

    def __init__(self, Ad, Bd, Qn, Rn, x0, P0, M=None):
        self.Ad, self.Bd, self.Qn, self.Rn = (np.array(a, float) for a in (Ad, Bd, Qn, Rn))
        self.x, self.P = np.array(x0, float), np.array(P0, float)
        self.M_fixed = None if M is None else np.array(M, float)
        self.C = C if len(self.Rn) == 2 else C_WITH_VELOCITIES

    def gain(self):
        C = self.C
        if self.M_fixed is not None:
            return self.M_fixed
        S = C @ self.P @ C.T + self.Rn
        return np.linalg.solve(S.T, (self.P @ C.T).T).T   # P C' S^-1

    def posterior(self, y):
        M = self.gain()
        return self.x + M @ (np.asarray(y) - self.C @ self.x)

    def step(self, y, u):
        C = self.C
        M = self.gain()
        S = C @ self.P @ C.T + self.Rn
        x_post = self.posterior(y)
        P_post = self.P - M @ C @ self.P - self.P @ C.T @ M.T + M @ S @ M.T
        self.x = self.Ad @ x_post + self.Bd[:, 0] * u
        self.P = self.Ad @ P_post @ self.Ad.T + self.Qn


def tolist(a):
    return [list(map(float, r)) for r in np.atleast_2d(a)]


def make_pair(mode, Qn, Rn, x0, P0, M=None):
    mod = kf.DiscreteKalmanFilter(tolist(AD), tolist(BD), tolist(Qn), tolist(Rn), list(x0), tolist(P0),
                                  M=None if M is None else tolist(M), gain_mode=mode)
    ref = NumpyKalman(AD, BD, Qn, Rn, x0, P0, M=M if mode == "steady" else None)
    return mod, ref


CASES = {
    # steady gain: the shipped defaults (paper's Qn, Rn-for-L, its M and steady P0)
    "steady_default": dict(mode="steady", Qn=defaults.QN, Rn=defaults.RN, P0=defaults.P0, M=defaults.M),
    # steady gain with P0 far from steady: M is then not the optimal gain for P, so P needs the Joseph-type update
    "steady_large_P0": dict(mode="steady", Qn=defaults.QN, Rn=defaults.RN, P0=np.diag([1e-2] * 4), M=defaults.M),
    # time-varying gain from a large initial covariance
    "time_varying": dict(mode="time_varying", Qn=defaults.QN, Rn=defaults.RN, P0=np.diag([1e-2] * 4), M=None),
    "time_varying_noisy": dict(mode="time_varying", Qn=1e-4 * np.eye(4), Rn=np.diag([1e-3, 2e-3]),
                               P0=np.diag([1e-2, 1e-1, 1e-2, 1e-1]), M=None),
    # velocity sensors too (y = q1, q2, qd1, qd2): a steady gain designed for them, and the time-varying gain
    "steady_velocity_sensors": dict(mode="steady", Qn=1e-6 * np.eye(4), Rn=np.diag([1e-3, 1e-3, 2e-3, 3e-3]),
                                    P0=np.diag([1e-2] * 4), M=design.DiscreteKalmanDesign(
                                        AD, 1e-6 * np.eye(4), np.diag([1e-3, 1e-3, 2e-3, 3e-3]),
                                        design.C_WITH_VELOCITIES).M),
    "time_varying_velocity_sensors": dict(mode="time_varying", Qn=1e-4 * np.eye(4),
                                          Rn=np.array([[1e-3, 1e-4, 0, 0], [1e-4, 2e-3, 0, 0], [0, 0, 1e-2, 1e-3],
                                                       [0, 0, 1e-3, 3e-2]]), P0=np.diag([1e-2, 1e-1, 1e-2, 1e-1]),
                                          M=None),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_filter_matches_numpy_reference(case):
    # reference: NumpyKalman above; 200 steps with seeded random y, u; absolute tolerance 1e-12
    c = CASES[case]
    rng = np.random.default_rng(12345)
    x0 = rng.normal(0.0, 0.02, 4)
    mod, ref = make_pair(c["mode"], c["Qn"], c["Rn"], x0, c["P0"], c["M"])
    max_abs_x = 0.0
    for k in range(200):
        y = rng.normal(0.0, 0.05, len(c["Rn"]))
        u = float(rng.normal(0.0, 0.5))
        filt = mod.estimate(list(y), "filter")
        pred = mod.estimate(list(y), "predictor")
        np.testing.assert_allclose(pred, ref.x, rtol=0, atol=1e-12, err_msg=f"x(k|k-1) differs at k={k}")
        np.testing.assert_allclose(filt, ref.posterior(y), rtol=0, atol=1e-12, err_msg=f"x(k|k) differs at k={k}")
        np.testing.assert_allclose(mod.gain(), ref.gain(), rtol=0, atol=1e-12, err_msg=f"M_k differs at k={k}")
        np.testing.assert_allclose(mod.P, ref.P, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(ref.P))),
                                   err_msg=f"P(k|k-1) differs at k={k}")
        # the filter form uses y_k, the predictor form does not
        if k > 0:
            assert np.max(np.abs(np.array(filt) - np.array(pred))) > 1e-8
        mod.step(list(y), u)
        ref.step(y, u)
        max_abs_x = max(max_abs_x, np.max(np.abs(ref.x)))
    # the run produced non-trivial estimates (so 1e-12 absolute is a meaningful comparison)
    assert 1e-3 < max_abs_x < 10.0


def test_predictor_does_not_depend_on_current_measurement():
    # reference: definition of x(k|k-1): a function of y_0..y_{k-1} only
    mod, _ = make_pair("steady", defaults.QN, defaults.RN, np.zeros(4), defaults.P0, defaults.M)
    mod.step([0.01, -0.02], 0.1)
    assert mod.estimate([0.5, 0.5], "predictor") == mod.estimate([-0.3, 0.1], "predictor")
    assert mod.estimate([0.5, 0.5], "filter") != mod.estimate([-0.3, 0.1], "filter")


def test_time_varying_gain_converges_to_steady_gain():
    # reference: pendubot.design.DiscreteKalmanDesign(Ad, Qn, Rn).M (python-control dlqe, DARE); tolerance 1e-8
    Qn, Rn = 1e-4 * np.eye(4), np.diag([1e-3, 1e-3])
    mod, _ = make_pair("time_varying", Qn, Rn, np.zeros(4), np.diag([1e-2] * 4))
    M0 = np.array(mod.gain())
    for _ in range(2000):
        mod.step([0.0, 0.0], 0.0)
    steady = design.DiscreteKalmanDesign(AD, Qn, Rn)
    np.testing.assert_allclose(mod.gain(), steady.M, rtol=0, atol=1e-8, err_msg="M_k did not converge to steady M")
    np.testing.assert_allclose(mod.P, steady.P, rtol=1e-6, atol=0)
    assert np.max(np.abs(M0 - steady.M)) > 1e-2   # it started far from the steady gain


def test_steady_mode_gain_is_fixed():
    # reference: definition of the steady mode (fixed M, independent of P)
    mod, _ = make_pair("steady", defaults.QN, defaults.RN, np.zeros(4), np.diag([1.0] * 4), defaults.M)
    assert mod.gain() == defaults.M
    mod.step([0.1, 0.1], 1.0)
    assert mod.gain() == defaults.M


def test_get_state_set_state_round_trip():
    # reference: a filter restored from a (JSON round-tripped) snapshot continues bit-identically
    rng = np.random.default_rng(7)
    inputs = [(list(rng.normal(0, 0.05, 2)), float(rng.normal(0, 0.5))) for _ in range(100)]
    for mode, M in (("steady", defaults.M), ("time_varying", None)):
        a, _ = make_pair(mode, defaults.QN, defaults.RN, np.zeros(4), np.diag([1e-2] * 4), M)
        for y, u in inputs[:50]:
            a.step(y, u)
        snap = json.loads(json.dumps(a.get_state()))
        cont_a = []
        for y, u in inputs[50:]:
            cont_a.append((a.estimate(y, "filter"), a.estimate(y, "predictor")))
            a.step(y, u)
        b, _ = make_pair(mode, defaults.QN, defaults.RN, np.ones(4), np.eye(4), M)
        b.set_state(snap)
        cont_b = []
        for y, u in inputs[50:]:
            cont_b.append((b.estimate(y, "filter"), b.estimate(y, "predictor")))
            b.step(y, u)
        assert cont_a == cont_b, f"{mode}: restored filter does not continue identically"
        assert a.get_state() == b.get_state()
        # get_state is a copy: stepping after get_state does not change the snapshot
        snap2 = a.get_state()
        a.step([0.3, 0.3], 1.0)
        assert snap2 != a.get_state()


def test_constructor_rejects_bad_modes():
    # reference: module contract (gain_mode must be known; steady needs M)
    with pytest.raises(ValueError):
        kf.DiscreteKalmanFilter(tolist(AD), tolist(BD), defaults.QN, defaults.RN, [0] * 4, defaults.P0, None, "steady")
    with pytest.raises(ValueError):
        kf.DiscreteKalmanFilter(tolist(AD), tolist(BD), defaults.QN, defaults.RN, [0] * 4, defaults.P0,
                                defaults.M, "bogus")


def test_is_positive_definite_agrees_with_numpy():
    # reference: numpy eigvalsh on random symmetric matrices (seeded), clear margins only
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        a = rng.normal(size=(4, 4))
        a = (a + a.T) / 2 + rng.uniform(-1, 3) * np.eye(4)
        lam = np.min(np.linalg.eigvalsh(a))
        if abs(lam) < 1e-6:
            continue
        assert kf.is_positive_definite(tolist(a)) == (lam > 0), f"min eigenvalue {lam}"
        checked += 1
    assert checked > 150


def test_covariance_problems():
    # reference: definitions (finite, symmetric, positive (semi)definite), checked on hand-made matrices
    pd = [[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 1e-14, 0], [0, 0, 0, 3.0]]
    assert kf.covariance_problems("P0", pd) == []
    assert kf.covariance_problems("Qn", defaults.QN) == []          # 1e-14 I is positive definite
    assert kf.covariance_problems("P0", defaults.P0) == []
    assert kf.covariance_problems("Rn", defaults.RN) == []

    nonsym = [row[:] for row in pd]
    nonsym[0][1] = 0.6
    msg = kf.covariance_problems("P0", nonsym)
    assert len(msg) == 1 and "not symmetric" in msg[0] and "P0" in msg[0]

    indefinite = [[1.0, 2.0], [2.0, 1.0]]     # eigenvalues 3, -1
    msg = kf.covariance_problems("Rn", indefinite)
    assert len(msg) == 1 and "not positive definite" in msg[0]
    assert len(kf.covariance_problems("Rn", [[1.0, 0.0], [0.0, -1e-6]])) == 1
    assert len(kf.covariance_problems("Rn", [[0.0, 0.0], [0.0, 1.0]])) == 1   # PSD but not PD

    for bad in (float("nan"), float("inf")):
        m = [row[:] for row in pd]
        m[2][2] = bad
        msg = kf.covariance_problems("P0", m)
        assert len(msg) == 1 and "non-finite" in msg[0]


def test_covariance_problems_semidefinite():
    # reference: PSD matrices built as G G' with rank-deficient G (numpy), and the zero matrix
    rng = np.random.default_rng(1)
    g = rng.normal(size=(4, 2))
    psd = g @ g.T
    psd = (psd + psd.T) / 2
    assert np.linalg.matrix_rank(psd) == 2
    assert kf.covariance_problems("Qn", tolist(psd), allow_semidefinite=True) == []
    assert len(kf.covariance_problems("Qn", tolist(psd))) == 1        # not PD
    assert kf.covariance_problems("Qn", [[0.0] * 4 for _ in range(4)], allow_semidefinite=True) == []
    assert kf.covariance_problems("Qn", tolist(np.diag([1e-14, 0, 0, 0])), allow_semidefinite=True) == []
    # clearly indefinite is still rejected when semidefinite is allowed
    msg = kf.covariance_problems("Qn", tolist(np.diag([1.0, 1.0, 1.0, -1e-6])), allow_semidefinite=True)
    assert len(msg) == 1 and "positive semidefinite" in msg[0]
    msg = kf.covariance_problems("Qn", tolist(psd - 1e-6 * np.eye(4)), allow_semidefinite=True)
    assert len(msg) == 1


@pytest.mark.parametrize("dot", [kf.dot, lqr.dot], ids=["kalman", "lqr"])
def test_products_are_added_left_to_right_on_every_python(dot):
    # Python 3.12 made sum() of floats compensated (sum([1e16, 1.0, -1e16]) is 1.0 there, 0.0 before), which moved
    # the last bits of the filter and the LQR torque with the host's Python. The FMUs' modules add left to right
    # from 0.0, as Python 3.11's sum() did, so every host gives the same bits (and the FMUs build byte-identical).
    assert dot([1e16, 1.0, -1e16], [1.0, 1.0, 1.0]) == 0.0
    assert math.copysign(1.0, dot([-0.0, -0.0], [1.0, 1.0])) == 1.0  # 0.0 + -0.0 + -0.0, as 3.11's sum()


def test_inverse_of_a_4x4_covariance_matches_numpy():
    # reference: numpy.linalg.inv, on innovation covariances C P C' + Rn of the velocity sensors
    rng = np.random.default_rng(7)
    for _ in range(5):
        a = rng.normal(size=(4, 4))
        m = a @ a.T + np.diag(rng.uniform(1e-4, 1e-1, 4))
        np.testing.assert_allclose(kf.inverse(m.tolist()), np.linalg.inv(m), rtol=1e-9, atol=1e-9)


def test_the_gain_must_fit_the_sensors():
    with pytest.raises(ValueError, match="M must be 4x4 for 4 measured states"):
        kf.DiscreteKalmanFilter(tolist(AD), tolist(BD), defaults.QN, np.eye(4).tolist(), [0] * 4, defaults.P0,
                                defaults.M, "steady")
    with pytest.raises(ValueError, match="Rn must be 2x2"):
        kf.DiscreteKalmanFilter(tolist(AD), tolist(BD), defaults.QN, np.eye(3).tolist(), [0] * 4, defaults.P0,
                                None, "time_varying")
