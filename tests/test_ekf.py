"""The extended Kalman filter (controller_src/ekf.py) and its FMU, ExtendedKalmanEstimator.

References:
- the Jacobian: central differences of dynamics.accelerations (any state), and the equilibrium
  linearization dynamics.linearize (which tests/test_design.py checks against the paper's A and B);
- the transition matrix: scipy.linalg.expm(A h), which its 4th-order series approximates to O((|A| h)^5);
- near the upright point at rest the EKF is the linear filter with the time-varying gain (both linearize there);
- consistency: NEES and NIS (Bar-Shalom, Li, Kirubarajan 2001, section 5.4) on the NONLINEAR plant with process
  noise w ~ N(0, Qn) and measurement noise v ~ N(0, Rn), swinging around the hanging position (up to 0.7 rad from
  it), far from any single linearization: the run averages lie inside their two-sided 95 percent chi-square bounds
  on most steps, and a filter told Rn/10 fails the same test;
- the FMU: the plain module, bit for bit.
"""
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.stats import chi2

from pendubot.sources import ekf as ekf
from pendubot.sources import kalman as kf
from pendubot.sources import kalman_defaults as kd
from pendubot.design import lqg as design
from pendubot.sources import dynamics as dyn

PAPER = dyn.PendubotParameters.paper()
STEP_S = 0.01
HANGING = -math.pi / 2


@pytest.mark.fast
def test_jacobian_matches_central_differences_at_any_state():
    p = dyn.PendubotParameters.paper(b1=0.01, b2=0.02)
    rng = np.random.default_rng(3)

    def f(x, tau):   # ds/dt in the order x = [q1, qd1, q2, qd2]
        qdd1, qdd2 = dyn.accelerations(p, (x[0], x[2], x[1], x[3]), tau)
        return np.array([x[1], qdd1, x[3], qdd2])

    for _ in range(5):
        x, tau = rng.normal(0.0, 1.5, 4), float(rng.normal())
        A, B = dyn.jacobian(p, (x[0], x[2], x[1], x[3]), tau)
        eps = 1e-6   # central differences: error O(eps^2 f''') ~ 1e-11, rounding ~ 1e-16 / eps ~ 1e-10
        numeric = np.array([(f(x + e, tau) - f(x - e, tau)) / (2 * eps) for e in np.eye(4) * eps]).T
        np.testing.assert_allclose(A, numeric, rtol=0, atol=1e-7)
        np.testing.assert_allclose(np.array(B)[:, 0], (f(x, tau + eps) - f(x, tau - eps)) / (2 * eps), atol=1e-7)


@pytest.mark.fast
def test_jacobian_at_the_upright_equilibrium_is_the_linearization():
    A, B = dyn.jacobian(PAPER, (math.pi / 2, 0.0, 0.0, 0.0), dyn.equilibrium_torque(PAPER, math.pi / 2, 0.0))
    A0, B0 = dyn.linearize(PAPER)
    np.testing.assert_allclose(A, A0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(B, B0, rtol=0, atol=1e-14)


@pytest.mark.fast
def test_transition_matrix_is_the_matrix_exponential_to_fifth_order():
    A, _ = dyn.jacobian(PAPER, (1.2, 0.4, 0.5, -0.3), 0.2)
    h = STEP_S
    norm = np.linalg.norm(A, 2) * h
    np.testing.assert_allclose(ekf.transition_matrix(A, h), scipy.linalg.expm(np.array(A) * h), rtol=0,
                               atol=2 * norm ** 5 / 120)


@pytest.mark.fast
def test_near_upright_at_rest_the_ekf_is_the_linear_filter_with_the_time_varying_gain():
    # tiny signals: the nonlinear model and the ZOH model differ by O(x^2), the series by O((|A| h)^5)
    rng = np.random.default_rng(5)
    P0 = np.diag([1e-4, 1e-3, 1e-4, 1e-3]).tolist()
    linear = kf.DiscreteKalmanFilter(kd.AD, kd.BD, kd.QN, kd.RN, [0.0] * 4, P0, gain_mode="time_varying")
    extended = ekf.ExtendedKalmanFilter(PAPER, kd.QN, kd.RN, [math.pi / 2, 0.0, 0.0, 0.0], P0)
    for k in range(200):
        y = rng.normal(0.0, 1e-5, 2)
        u = float(rng.normal(0.0, 1e-5))
        x_lin = linear.estimate(list(y), "filter")
        x_ext = extended.estimate([y[0] + math.pi / 2, y[1]], "filter")
        np.testing.assert_allclose(np.subtract(x_ext, [math.pi / 2, 0, 0, 0]), x_lin, rtol=0, atol=1e-9)
        np.testing.assert_allclose(extended.covariance("filter"), linear.covariance("filter"), rtol=1e-6,
                                   atol=1e-14)
        linear.step(list(y), u)
        extended.step([y[0] + math.pi / 2, y[1]], u, STEP_S)


# --- the nonlinear plant with process and measurement noise ------------------------------------------------

QN = 1e-6 * np.eye(4)
RN = np.diag([1e-3, 1e-3])
P0 = np.diag([1e-2, 1e-1, 1e-2, 1e-1])
X0 = np.array([HANGING + 0.6, 0.0, 0.3, 0.0])   # swinging around the hanging position, x = [q1, qd1, q2, qd2]
RUNS, STEPS = 40, 150
C2, C4 = design.C_Y, design.C_WITH_VELOCITIES


def torque(k):
    return 0.1 * math.sin(2.0 * k * STEP_S)


def simulate_swing(sensors, runs=RUNS, steps=STEPS, seed=11):
    """True states X (steps, runs, 4) of the nonlinear plant (10 RK4 substeps, as the plant FMU) with w ~ N(0, QN)
    added after every step; measurements Y (steps, runs, sensors) with v ~ N(0, Rn)."""
    rng = np.random.default_rng(seed)
    C = C2 if sensors == 2 else C4
    rn = RN if sensors == 2 else np.diag([1e-3, 1e-3, 1e-3, 1e-3])
    x = rng.multivariate_normal(X0, P0, size=runs)
    X, Y = np.empty((steps, runs, 4)), np.empty((steps, runs, sensors))
    for k in range(steps):
        X[k] = x
        Y[k] = x @ C.T + rng.multivariate_normal(np.zeros(sensors), rn, size=runs)
        s = dyn.integrate(PAPER, (x[:, 0], x[:, 2], x[:, 1], x[:, 3]), torque(k), STEP_S, 10, np)
        x = np.stack([s[0], s[2], s[1], s[3]], axis=1) + rng.multivariate_normal(np.zeros(4), QN, size=runs)
    return X, Y, rn


def run_ekf(X, Y, rn_told):
    """x(k|k), P(k|k), innovations and S_k of an EKF started at X0 with P0, per run and step."""
    runs, steps, m = X.shape[1], X.shape[0], Y.shape[2]
    e = np.empty((runs, steps, 4))
    nees, nis = np.empty((runs, steps)), np.empty((runs, steps))
    C = C2 if m == 2 else C4
    for r in range(runs):
        f = ekf.ExtendedKalmanFilter(PAPER, QN.tolist(), rn_told.tolist(), X0.tolist(), P0.tolist())
        for k in range(steps):
            y = Y[k, r].tolist()
            nu = Y[k, r] - C @ np.array(f.x)
            S = C @ np.array(f.P) @ C.T + rn_told
            e[r, k] = X[k, r] - np.array(f.estimate(y, "filter"))
            nees[r, k] = e[r, k] @ np.linalg.solve(f.covariance("filter"), e[r, k])
            nis[r, k] = nu @ np.linalg.solve(S, nu)
            f.step(y, torque(k), STEP_S)
    return e, nees, nis


def inside(values, dof):
    """Fraction of steps whose run average lies inside the two-sided 95 percent bounds, and the time average."""
    lo, hi = chi2.ppf([0.025, 0.975], dof * values.shape[0]) / values.shape[0]
    mean = values.mean(axis=0)
    return float(np.mean((mean >= lo) & (mean <= hi))), float(mean.mean()), (lo, hi)


@pytest.mark.fast
@pytest.mark.parametrize("sensors", [2, 4])
def test_ekf_is_consistent_on_the_swinging_nonlinear_plant(sensors):
    X, Y, rn = simulate_swing(sensors)
    assert np.ptp(X[:, :, 0]) > 1.0   # the swing covers more than 1 rad of q1: far from one linearization
    _, nees, nis = run_ekf(X, Y, rn)
    # a consistent filter has 95 percent of the steps inside; 0.85 leaves room for the correlation over steps
    nees_inside, nees_mean, nees_band = inside(nees, 4)
    nis_inside, nis_mean, nis_band = inside(nis, sensors)
    assert nees_inside >= 0.85 and nees_band[0] < nees_mean < nees_band[1], (nees_inside, nees_mean, nees_band)
    assert nis_inside >= 0.85 and nis_band[0] < nis_mean < nis_band[1], (nis_inside, nis_mean, nis_band)


@pytest.mark.fast
def test_an_ekf_told_a_tenth_of_the_measurement_noise_fails_the_same_test():
    X, Y, rn = simulate_swing(2)
    _, nees, nis = run_ekf(X, Y, rn / 10)
    for values, dof in ((nees, 4), (nis, 2)):
        share, mean, (lo, hi) = inside(values, dof)
        assert share <= 0.15 and mean > hi, (share, mean, hi)


@pytest.mark.fast
def test_far_from_upright_the_ekf_tracks_the_plant_and_the_linear_filter_does_not():
    # the same swing, the linear filter designed at the upright point (its default) told the hanging start
    X, Y, rn = simulate_swing(2, runs=5)
    e_ekf, _, _ = run_ekf(X, Y, rn)
    e_lin = np.empty_like(e_ekf)
    M = design.DiscreteKalmanDesign(np.array(kd.AD), QN, rn).M.tolist()
    for r in range(X.shape[1]):
        x0 = (X0 - [math.pi / 2, 0, 0, 0]).tolist()
        f = kf.DiscreteKalmanFilter(kd.AD, kd.BD, QN.tolist(), rn.tolist(), x0, P0.tolist(), M=M)
        for k in range(X.shape[0]):
            y = [Y[k, r, 0] - math.pi / 2, Y[k, r, 1]]
            e_lin[r, k] = X[k, r] - np.add(f.estimate(y, "filter"), [math.pi / 2, 0, 0, 0])
            f.step(y, torque(k))
    rms_ekf, rms_lin = np.sqrt(np.mean(e_ekf[:, 50:, 0] ** 2)), np.sqrt(np.mean(e_lin[:, 50:, 0] ** 2))
    assert rms_ekf < 0.02 and rms_lin > 10 * rms_ekf, (rms_ekf, rms_lin)


@pytest.mark.fmu
@pytest.mark.parametrize("sensors, form", [(2, 0), (2, 1), (4, 0)], ids=["angles-filter", "angles-predictor",
                                                                        "velocities-filter"])
def test_the_fmu_is_the_plain_module_bit_for_bit(open_fmu, sensors, form):
    # a large-angle scripted run (the model far from linear) with a changed model mass
    x0 = [HANGING + 0.5, 0.2, 0.3, -0.1]
    P = P0.tolist()
    rn = np.diag([1e-3, 2e-3, 1e-2, 2e-2])[:sensors, :sensors].tolist()
    fmu = open_fmu("ExtendedKalmanEstimator")
    fmu.initialize(sensors=sensors, form=form, m2=0.09, q1_0=x0[0], qd1_0=x0[1], q2_0=x0[2], qd2_0=x0[3],
                   Qn_11=1e-6, Qn_22=1e-5, Qn_33=1e-6, Qn_44=1e-5, Rn_11=1e-3, Rn_22=2e-3, Rn_33=1e-2, Rn_44=2e-2,
                   **{f"P0_{i + 1}{j + 1}": P[i][j] for i in range(4) for j in range(4)})
    Qn = np.diag([1e-6, 1e-5, 1e-6, 1e-5]).tolist()
    f = ekf.ExtendedKalmanFilter(dyn.PendubotParameters.paper(m2=0.09), Qn, rn, x0, P)
    names = ("q1", "qd1", "q2", "qd2")
    for k in range(100):
        t = k * STEP_S
        y = [HANGING + 0.5 * math.cos(3 * t), 0.3 * math.sin(2 * t), -1.5 * math.sin(3 * t), 0.6 * math.cos(2 * t)]
        fmu.set(**{f"y{i + 1}": v for i, v in enumerate(y)}, u=torque(k))
        assert fmu.get(*names) == f.estimate(y[:sensors], kf.FORMS[form]), k
        P_reported = f.covariance(kf.FORMS[form])
        assert fmu.get(*(f"var_{n}" for n in names)) == [P_reported[i][i] for i in range(4)], k
        f.step(y[:sensors], torque(k), STEP_S)
        assert fmu.step(STEP_S), fmu.errors()
    assert fmu.errors() == []
