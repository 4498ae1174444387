"""The mass-adaptive Kalman filter (controller_src/adaptive_kalman.py) and its FMU, AdaptiveKalmanEstimator.

References:
- the transition: the ZOH of dynamics.linearize by scipy.linalg.expm of the augmented matrix
  [[A h, B h], [0, 0]], which the 4th-order series approximates to O((|A| h)^5); th scales the masses (the
  transition at th1 = 1.1 is the paper plant's with m1 = 0.11);
- with the masses' prior tiny and no random walk the filter is the linear filter (kalman) with the
  time-varying gain and Ad, Bd = upright_transition at th = (1, 1);
- the mass columns J of the Jacobian F used by step (analytic derivatives, adaptive_kalman.Upright and
  predict): read back from P(k+1|k) = F P F' + Qn with P the identity on the mass states and 0 elsewhere, against
  complex-step derivatives of the prediction (exact to rounding: no difference is taken, Squire and Trapp 1998);
  and J, Ad and x(k+1|k) of akf.prediction against the filter's earlier implementation, forward-mode dual numbers
  through dynamics.linearize (`Dual` below, as it was in the module), and against Richardson-extrapolated
  central differences;
- learning: on the LINEAR upright model at the true masses (th = (1.2, 0.8)), stabilized by the paper's LQR and
  excited by a known sum of sines, the ratios are learned: a linear plant is exactly the filter's model family, so
  the masses are identifiable from its motion (in the loop, on the nonlinear plant and with the scenario's Qn,
  the masses are not learned: see the loop test);
- the FMU: the plain module, bit for bit; its outputs m1_est, m2_est are m1 th1, m2 th2;
- in the loop: scenarios/lqg_tuned.toml on the repo's runner with the plant's masses off the model's.
"""
import math

import numpy as np
import pytest
import scipy.linalg
from fmpy import read_model_description

from pendubot.sources import adaptive_kalman as akf
from pendubot.sources import kalman as kf
from pendubot.sources import kalman_defaults as kd
from pendubot.sources import lqr as lqr
from pendubot.sources.estimator import VELOCITY_RN, padded
from pendubot import ROOT
from pendubot.cosim.scenario import load_scenario
from pendubot.run.runner import run_scenario
from pendubot.sources import dynamics as dyn
from test_fmu_bad_input import assert_refused, close_cleanly

PAPER = dyn.PendubotParameters.paper()
MODEL = {name: float(getattr(PAPER, name)) for name in dyn.MODEL_PARAMETERS}   # m1 .. g, b1 = b2 = 0
STEP_S = 0.01
UPRIGHT = math.pi / 2


def zoh(params, h):
    """Ad, Bd of the plant linearized at the upright point, exactly (to rounding): expm([[A h, B h], [0, 0]])."""
    A, B = (np.array(a) for a in dyn.linearize(params))
    augmented = np.zeros((5, 5))
    augmented[:4, :4], augmented[:4, 4:] = A * h, B * h
    E = scipy.linalg.expm(augmented)
    return E[:4, :4], E[:4, 4:], A, B


@pytest.mark.fast
def test_upright_transition_is_the_zoh_of_the_linearization_to_fifth_order():
    h = STEP_S
    Ad, Bd = (np.array(a) for a in akf.upright_transition(MODEL, 1.0, 1.0, h))
    Ad_exact, Bd_exact, A, B = zoh(PAPER, h)
    n = np.linalg.norm(A * h, 2)   # 0.0998 at the paper's parameters
    # the series stops after (A h)^4/4!: the tail sum_{k>=5} (A h)^k/k! is at most n^5/5! e^n < 2 n^5/5! for Ad
    # (8.2e-8), and h sum_{k>=4} (A h)^k/(k+1)! B is at most 2 h n^4/5! |B| for Bd (2.4e-7)
    np.testing.assert_allclose(Ad, Ad_exact, rtol=0, atol=2 * n ** 5 / 120)
    np.testing.assert_allclose(Bd, Bd_exact, rtol=0, atol=2 * h * n ** 4 / 120 * np.linalg.norm(B))
    # and what is left is that first omitted term, to within the next one (so the series is the 4th-order one)
    Ah = A * h
    np.testing.assert_allclose(Ad_exact - Ad, np.linalg.matrix_power(Ah, 5) / 120, rtol=0, atol=2 * n ** 6 / 720)
    np.testing.assert_allclose(Bd_exact - Bd, h * np.linalg.matrix_power(Ah, 4) @ B / 120, rtol=0,
                               atol=2 * h * n ** 5 / 720 * np.linalg.norm(B))


@pytest.mark.fast
@pytest.mark.parametrize("th1, th2, masses", [(1.1, 1.0, dict(m1=0.11)), (1.0, 0.8, dict(m2=0.064)),
                                              (1.25, 0.75, dict(m1=0.125, m2=0.06))])
def test_the_ratios_scale_the_models_masses(th1, th2, masses):
    h = STEP_S
    Ad, Bd = (np.array(a) for a in akf.upright_transition(MODEL, th1, th2, h))
    other = dyn.PendubotParameters.paper(**masses)
    Ad_other, Bd_other = (np.array(a) for a in akf.upright_transition({**MODEL, **masses}, 1.0, 1.0, h))
    # 0.1 * 1.1 is 0.11 to 1 ulp: the two differ by rounding only (entries of Ad are about 1, of Bd 0.2)
    np.testing.assert_allclose(Ad, Ad_other, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(Bd, Bd_other, rtol=1e-14, atol=1e-16)
    # and that is the ZOH of the plant with those masses (to the series' 5th-order term, as above)
    Ad_exact, Bd_exact, A, B = zoh(other, h)
    n = np.linalg.norm(A * h, 2)
    np.testing.assert_allclose(Ad, Ad_exact, rtol=0, atol=2 * n ** 5 / 120)
    np.testing.assert_allclose(Bd, Bd_exact, rtol=0, atol=2 * h * n ** 4 / 120 * np.linalg.norm(B))
    # the masses change the transition far beyond those tolerances (the test can tell them apart)
    assert np.max(np.abs(Ad - np.array(akf.upright_transition(MODEL, 1.0, 1.0, h)[0]))) > 1e-4


@pytest.mark.fast
@pytest.mark.parametrize("sensors", [2, 4])
def test_with_the_masses_known_it_is_the_linear_filter_with_the_time_varying_gain(sensors):
    # mass_std 1e-9, mass_walk 0: the mass ratios' variance is 1e-18, so the gain moves them by ~1e-18 (below an
    # ulp of 1) and their cross-covariance with x adds ~|J|^2 1e-18 to P (below an ulp of P's entries): measured,
    # the two filters agree to 1.5e-14 relative here (they agreed to the bit before the covariance updates were
    # written in blocks, issue 22: the sums are now in another order). The tolerance, 1e-12 relative, leaves room
    # for rounding in the 6-state sums; with mass_std = 1e-4 the estimates differ by 5e-7 relative and the test fails
    rng = np.random.default_rng(21)
    Qn = np.diag([1e-6, 1e-5, 1e-6, 1e-5]).tolist()
    Rn = np.diag([1e-3, 2e-3, 1e-2, 2e-2])[:sensors, :sensors].tolist()
    P0 = np.diag([1e-3, 1e-2, 1e-3, 1e-2]).tolist()
    x0 = [0.02, -0.1, 0.01, 0.05]
    Ad, Bd = akf.upright_transition(MODEL, 1.0, 1.0, STEP_S)
    linear = kf.DiscreteKalmanFilter(Ad, Bd, Qn, Rn, x0, P0, gain_mode="time_varying")
    adaptive = akf.AdaptiveKalmanFilter(MODEL, Qn, Rn, x0 + [1.0, 1.0], P0, 1e-9, 0.0, akf.MASS_RANGE)
    largest = 0.0
    for k in range(200):
        y = list(rng.normal(0.0, 0.05, sensors))
        u = float(rng.normal(0.0, 0.2))
        for form in kf.FORMS:
            z, x = adaptive.estimate(y, form), linear.estimate(y, form)
            np.testing.assert_allclose(z[:4], x, rtol=1e-12, atol=1e-12 * np.max(np.abs(x)), err_msg=f"{form} {k}")
            assert abs(z[4] - 1.0) < 1e-12 and abs(z[5] - 1.0) < 1e-12, (k, z[4:])
            Pz, P = np.array(adaptive.covariance(form)), np.array(linear.covariance(form))
            np.testing.assert_allclose(Pz[:4, :4], P, rtol=1e-12, atol=1e-12 * np.max(np.abs(P)), err_msg=f"{k}")
        largest = max(largest, np.max(np.abs(x)))
        adaptive.step(y, u, STEP_S)
        linear.step(y, u)
    assert 1e-2 < largest < 10.0   # non-trivial estimates: the comparison is meaningful


def jacobian_columns_used_by_step(model, x, th1, th2, u, h):
    """J = d(Ad(th) x + Bd(th) u)/d(th1, th2) as step computes it: with P(k|k-1) the identity on the mass states
    and 0 on x, the gain is 0 (nothing measured is uncertain), P(k|k) = P(k|k-1) and P(k+1|k) = F P F' + Qn has
    F's mass columns in rows 0..3 of its columns 4 and 5 (Qn's are 0 there): read, not recomputed."""
    f = akf.AdaptiveKalmanFilter(model, np.diag([1e-6] * 4).tolist(), np.diag([1e-3] * 4).tolist(),
                                 [0.0] * 6, np.diag([1e-3] * 4).tolist(), 0.1, 0.0, 0.9)
    f.set_state({"x": list(x) + [th1, th2], "P": np.diag([0.0] * 4 + [1.0, 1.0]).tolist()})
    f.step([x[0], x[2], x[1], x[3]], u, h)
    P = np.array(f.P)
    return P[:4, 4:]


def complex_step(model, x, th1, th2, u, h, which):
    """d(Ad(th) x + Bd(th) u)/d th_which by the complex step: Im f(th + i e) / e, no cancellation (e = 1e-30)."""
    e = 1e-30
    th = [complex(th1), complex(th2)]
    th[which] += 1j * e
    Ad, Bd = akf.upright_transition(model, th[0], th[1], h)
    return np.array([sum(a * xi for a, xi in zip(row, x)) + b[0] * u for row, b in zip(Ad, Bd)]).imag / e


@pytest.mark.fast
@pytest.mark.parametrize("th1, th2", [(1.0, 1.0), (1.3, 0.7), (0.6, 1.4)])
def test_the_mass_columns_of_the_jacobian_are_the_derivatives_of_the_prediction(th1, th2):
    rng = np.random.default_rng(8)
    model = {**MODEL, "b1": 0.01, "b2": 0.02}
    for _ in range(3):
        x, u = rng.normal(0.0, 0.3, 4).tolist(), float(rng.normal(0.0, 0.5))
        J = jacobian_columns_used_by_step(model, x, th1, th2, u, STEP_S)
        exact = np.stack([complex_step(model, x, th1, th2, u, STEP_S, i) for i in (0, 1)], axis=1)
        # step differentiates exactly (forward mode): the two agree to rounding. Measured at most 2.2e-15 of a
        # column's largest entry over 60 draws; 1e-13 allowed. Central differences with a step of 1e-6 (rounding
        # ~1e-16 |f| / 1e-6) are ~1e-9 off and would fail
        np.testing.assert_allclose(J, exact, rtol=0, atol=1e-13 * np.max(np.abs(exact)))
        assert np.all(np.max(np.abs(exact), axis=0) > 1e-4)   # both masses move the prediction


class Dual:
    """A value and its derivatives in (th1, th2): forward-mode differentiation. This is how the module computed J
    before the analytic derivatives (adaptive_kalman until issue 22), kept here as the reference."""
    __slots__ = ("v", "d1", "d2")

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


def dual_prediction(model, x, th1, th2, u, h):
    """(x(k+1|k), Ad, J) as the module computed them before issue 22: dynamics.linearize on Duals, the
    4th-order series in Horner form with generic 4x4 products, x(k+1|k) = Ad x + Bd u differentiated forward."""
    def parts(a):
        return (a.v, a.d1, a.d2) if isinstance(a, Dual) else (a, 0.0, 0.0)

    p = dyn.PendubotParameters(**{**model, "m1": Dual(th1, 1.0, 0.0) * model["m1"],
                                  "m2": Dual(th2, 0.0, 1.0) * model["m2"]})
    A, B = dyn.linearize(p)
    Ah = [[a * h for a in row] for row in A]
    identity = kf.identity(4)
    S = identity
    for k in (4.0, 3.0, 2.0):
        S = kf.matadd(identity, [[v / k for v in row] for row in kf.matmul(Ah, S)])
    Ad = kf.matadd(identity, kf.matmul(Ah, S))
    Bd = [[h * kf.dot(row, [b[0] for b in B])] for row in S]
    x_next = [parts(kf.dot(row, x) + b[0] * u) for row, b in zip(Ad, Bd)]
    return ([xn[0] for xn in x_next], [[parts(a)[0] for a in row] for row in Ad],
            [[xn[1], xn[2]] for xn in x_next])


def richardson(model, x, th1, th2, u, h, e=3e-3):
    """d x(k+1|k)/d(th1, th2) by central differences with steps e and e/2, Richardson-extrapolated (error
    O(e^4) plus rounding ~1e-16 |x(k+1|k)| / e)."""
    def f(t1, t2):
        return np.array(akf.prediction(model, x, t1, t2, u, h)[0])

    columns = []
    for d in ((1.0, 0.0), (0.0, 1.0)):
        def central(s):
            return (f(th1 + s * d[0], th2 + s * d[1]) - f(th1 - s * d[0], th2 - s * d[1])) / (2 * s)
        columns.append((4 * central(e / 2) - central(e)) / 3)
    return np.stack(columns, axis=1)


@pytest.mark.fast
@pytest.mark.parametrize("th1, th2", [(1.0, 1.0), (1.3, 0.7), (0.6, 1.4), (0.5, 1.5)])
def test_the_analytic_jacobian_is_the_dual_number_one(th1, th2):
    rng = np.random.default_rng(22)
    model = {**MODEL, "m2": 0.09, "b1": 0.01, "b2": 0.02}
    for _ in range(5):
        x, u = rng.normal(0.0, 0.3, 4).tolist(), float(rng.normal(0.0, 0.5))
        x_next, F = akf.prediction(model, x, th1, th2, u, STEP_S)
        F = np.array(F)
        Ad, J = F[:4, :4], F[:4, 4:]
        x_ref, Ad_ref, J_ref = (np.array(a) for a in dual_prediction(model, x, th1, th2, u, STEP_S))
        # the values are the same operations in the same order as before (dynamics.linearize, the Horner
        # series): the same bits
        np.testing.assert_array_equal(Ad, Ad_ref)
        np.testing.assert_array_equal(x_next, x_ref)
        # J: the same derivative computed another way (d(S w)/d th, not d(Ad x + Bd u)/d th through the matrices):
        # rounding only. Measured at most 1.7e-14 of a column's largest entry (over 100 draws); 1e-12 allowed
        scale = np.max(np.abs(J_ref), axis=0)
        np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-12 * scale.max())
        assert np.all(np.abs(J - J_ref) <= 1e-12 * scale), (J, J_ref)
        # and the finite differences: measured at most 3e-11 of a column's largest entry; 1e-9 allowed (central
        # differences without the extrapolation, error O(e^2) ~ 1e-7, would fail)
        fd = richardson(model, x, th1, th2, u, STEP_S)
        assert np.all(np.abs(J - fd) <= 1e-9 * scale), (J, fd)
        assert np.all(scale > 1e-4)   # both masses move the prediction
        np.testing.assert_array_equal(F[4:], [[0.0] * 4 + [1.0, 0.0], [0.0] * 5 + [1.0]])


@pytest.mark.fast
def test_the_covariance_prediction_is_f_p_f_transposed_plus_the_noise():
    # the block form against the full product F P F' + diag(Qn, walk, walk) with numpy, on a random symmetric
    # positive-definite P and a full Qn; rounding only (measured ~1e-16 of the largest entry; 1e-14 allowed)
    rng = np.random.default_rng(3)
    x_next, F = akf.prediction({**MODEL, "b1": 0.01}, [0.1, -0.2, 0.05, 0.3], 1.2, 0.9, 0.4, STEP_S)
    F = np.array(F)
    L = rng.normal(0.0, 1.0, (6, 6))
    P = L @ L.T
    Q = rng.normal(0.0, 1e-3, (4, 4))
    Qn = Q @ Q.T
    walk = 1e-6
    out = np.array(akf.covariance_prediction(F[:4, :4].tolist(), F[:4, 4:].tolist(), P.tolist(), Qn.tolist(), walk))
    full = F @ P @ F.T
    full[:4, :4] += Qn
    full[4, 4] += walk
    full[5, 5] += walk
    np.testing.assert_allclose(out, full, rtol=0, atol=1e-14 * np.max(np.abs(full)))
    np.testing.assert_array_equal(out, out.T)


# --- learning the masses on the linear plant -----------------------------------------------------------------

TRUE_RATIOS = (1.2, 0.8)   # the plant's masses: 1.2 m1 and 0.8 m2 of the model's


def excitation(k):
    """A known persistent torque: three sines (periods 3 s, 1.2 s, 0.54 s), 0.05 N.m each."""
    t = k * STEP_S
    return 0.05 * (math.sin(2.1 * t) + math.sin(5.3 * t) + math.sin(11.7 * t))


@pytest.mark.fast
def test_on_the_linear_plant_the_mass_ratios_converge_to_the_true_ones():
    # the plant: the LINEAR upright model at the true masses (so the filter's model family holds it exactly and
    # the masses are identifiable), held by the paper's LQR on its true state, plus the excitation; 4 sensors
    # with noise variance 1e-6, seed 7; the filter starts at th = (1, 1) with the default prior and random walk
    Ad, Bd = (np.array(a) for a in akf.upright_transition(MODEL, *TRUE_RATIOS, STEP_S))
    K = np.array(lqr.PAPER_K)
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K[None, :]))) < 1.0   # the LQR holds the true plant
    rng = np.random.default_rng(7)
    rv = 1e-6
    f = akf.AdaptiveKalmanFilter(MODEL, np.diag([1e-10] * 4).tolist(), np.diag([rv] * 4).tolist(),
                                 [0.0] * 4 + [1.0, 1.0], np.diag([1e-4] * 4).tolist(), akf.MASS_STD, akf.MASS_WALK,
                                 akf.MASS_RANGE)
    x = np.array([0.01, 0.0, 0.0, 0.0])
    for k in range(300):   # 3 s
        y = x[list(kf.MEASURED)] + rng.normal(0.0, math.sqrt(rv), 4)
        u = -float(K @ x) + excitation(k)
        f.step(y.tolist(), u, STEP_S)
        x = Ad @ x + Bd[:, 0] * u
    th = np.array(f.x[4:])
    std = np.sqrt(np.diag(f.P)[4:])
    # measured: th = (1.1955, 0.8018) with posterior std (0.0103, 0.0073), from a start 0.2 off (seeds 1 .. 5:
    # errors up to 0.015). The tolerance 0.03 is 3 posterior std of th1 (about 4 of th2); the std itself has
    # shrunk from 0.144 to below 0.015
    np.testing.assert_allclose(th, TRUE_RATIOS, rtol=0, atol=0.03)
    assert np.all(std < 0.015), std
    assert np.all(np.abs(th - TRUE_RATIOS) < 3 * std + 1e-3), (th, std)


@pytest.mark.fast
def test_the_bound_keeps_a_nan_a_nan():
    # the clipping of the ratios must not turn a NaN into a bound (which the FMU's non-finite check would miss)
    assert math.isnan(akf.bounded(math.nan, 0.5, 1.5))
    assert [akf.bounded(v, 0.5, 1.5) for v in (0.2, 1.7, 1.1)] == [0.5, 1.5, 1.1]
    out = akf.bounded(np.array([math.nan, 0.2, 1.7, 1.1]), 0.5, 1.5, np)
    assert math.isnan(out[0]) and out[1:].tolist() == [0.5, 1.5, 1.1]
    # through the filter: a NaN measurement gives NaN ratios (after a step, x and th are correlated)
    f = akf.AdaptiveKalmanFilter(MODEL, kd.QN, kd.RN, [0.0] * 4 + [1.0, 1.0], kd.P0, akf.MASS_STD, akf.MASS_WALK,
                                 akf.MASS_RANGE)
    f.step([0.01, -0.01], 0.1, STEP_S)
    z = f.estimate([math.nan, 0.0], "filter")
    assert all(math.isnan(v) for v in z), z


@pytest.mark.fast
def test_the_ratios_are_kept_within_the_range():
    # large measurements the model cannot explain (0.3 rad, jumping every step) push the ratios; a wide prior and a
    # fast random walk let them move far; they stop at 1 -+ mass_range
    f = akf.AdaptiveKalmanFilter(MODEL, kd.QN, np.diag([1e-6, 1e-6]).tolist(), [0.0] * 4 + [1.0, 1.0], kd.P0,
                                 1.0, 1e-2, 0.3)
    seen = []
    for k in range(100):
        f.step([0.3 * math.sin(0.5 * k), -0.3 * math.cos(0.7 * k)], 0.5, STEP_S)
        seen += f.x[4:]
    assert min(seen) >= 0.7 and max(seen) <= 1.3
    assert min(seen) == 0.7 or max(seen) == 1.3   # the bound was reached


# --- the FMU -------------------------------------------------------------------------------------------------

def scripted(k):
    """Measurements near upright whose motion the model at the nominal masses does not quite explain."""
    t = k * STEP_S
    y = [UPRIGHT + 0.05 * math.sin(3 * t), -0.04 * math.sin(2 * t) + 0.01, 0.15 * math.cos(3 * t),
         -0.08 * math.cos(2 * t)]
    return y, 0.2 * math.sin(1.3 * t) + 0.05


@pytest.mark.fmu
@pytest.mark.parametrize("sensors, form", [(2, 0), (2, 1), (4, 0)], ids=["angles-filter", "angles-predictor",
                                                                        "velocities-filter"])
def test_the_fmu_is_the_plain_module_bit_for_bit(open_fmu, sensors, form):
    x0 = [UPRIGHT + 0.02, 0.1, -0.01, 0.0]
    P = np.diag([1e-3, 1e-2, 1e-3, 1e-2]).tolist()
    P[0][2] = P[2][0] = 1e-4
    Qn = np.diag([1e-6, 1e-5, 1e-6, 1e-5]).tolist()
    rn = np.diag([1e-3, 2e-3, 1e-2, 2e-2])[:sensors, :sensors].tolist()
    mass = dict(mass_std=0.2, mass_walk=1e-6, mass_range=0.4)
    fmu = open_fmu("AdaptiveKalmanEstimator")
    assert fmu.initialize(sensors=sensors, form=form, m2=0.09, b1=0.01, q1_0=x0[0], qd1_0=x0[1], q2_0=x0[2],
                          qd2_0=x0[3], Qn_11=1e-6, Qn_22=1e-5, Qn_33=1e-6, Qn_44=1e-5, Rn_11=1e-3, Rn_22=2e-3,
                          Rn_33=1e-2, Rn_44=2e-2, **mass,
                          **{f"P0_{i + 1}{j + 1}": P[i][j] for i in range(4) for j in range(4)}) == 0, fmu.errors()
    model = {**MODEL, "m2": 0.09, "b1": 0.01}
    # the deviations from upright as the FMU takes them (q1 - pi/2), so that the bits agree
    f = akf.AdaptiveKalmanFilter(model, Qn, rn, [x0[0] - UPRIGHT] + x0[1:] + [1.0, 1.0], P, **mass)
    names = ("q1", "qd1", "q2", "qd2")
    ratios = []
    for k in range(100):
        y, u = scripted(k)
        fmu.set(**{f"y{i + 1}": v for i, v in enumerate(y)}, u=u)
        y_dev = [y[0] - UPRIGHT, y[1]] + y[2:sensors]
        z = f.estimate(y_dev, kf.FORMS[form])
        assert fmu.get(*names) == [z[0] + UPRIGHT, z[1], z[2], z[3]], k
        assert fmu.get("m1_est", "m2_est") == [0.1 * z[4], 0.09 * z[5]], k
        P_reported = f.covariance(kf.FORMS[form])
        assert fmu.get(*(f"var_{n}" for n in names)) == [P_reported[i][i] for i in range(4)], k
        ratios.append(z[4:])
        f.step(y_dev, u, STEP_S)
        assert fmu.step(STEP_S), fmu.errors()
    assert fmu.errors() == []
    assert np.ptp(np.array(ratios), axis=0).min() > 1e-3   # the masses were estimated, not left at the model's


@pytest.mark.fmu
def test_the_default_parameters(open_fmu, built_fmus):
    md = read_model_description(str(built_fmus["AdaptiveKalmanEstimator"]))
    start = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert {name: start[name] for name in dyn.MODEL_PARAMETERS} == {**dyn.PAPER_PARAMETERS, "b1": 0.0, "b2": 0.0}
    assert (start["mass_std"], start["mass_walk"], start["mass_range"]) == (0.25 / math.sqrt(3.0), 1e-8, 0.5)
    assert (start["q1_0"], start["qd1_0"], start["q2_0"], start["qd2_0"]) == (UPRIGHT, 0.0, 0.0, 0.0)
    assert (start["form"], start["sensors"]) == (0, 2)
    for key, default in (("Qn", kd.QN), ("Rn", padded(kd.RN, 4, 4, VELOCITY_RN)), ("P0", kd.P0)):
        assert [[start[f"{key}_{i + 1}{j + 1}"] for j in range(4)] for i in range(4)] == default, key
    assert not any(name.startswith(("Ad_", "Bd_", "M_")) or name in ("q1_op", "q2_op", "gain_mode")
                   for name in start)   # the model's physics in place of the linear filter's matrices
    # default initialization: the paper's filter at the upright point, the masses the model's
    fmu = open_fmu("AdaptiveKalmanEstimator")
    assert fmu.initialize() == 0
    assert fmu.get("q1", "qd1", "q2", "qd2", "m1_est", "m2_est") == [UPRIGHT, 0.0, 0.0, 0.0, 0.1, 0.08]
    assert fmu.get("var_q1", "var_qd1", "var_q2", "var_qd2") == [P[i] for i, P in enumerate(
        akf.AdaptiveKalmanFilter(MODEL, kd.QN, kd.RN, [0.0] * 4 + [1.0, 1.0], kd.P0, akf.MASS_STD, akf.MASS_WALK,
                                 akf.MASS_RANGE).covariance("filter")[:4])]


@pytest.mark.fmu
@pytest.mark.parametrize("parameters, keywords", [
    (dict(mass_std=0.0), ["parameter mass_std = 0.0", "must be a positive number"]),
    (dict(mass_range=1.5), ["parameter mass_range = 1.5", "between 0 and 1 (excluded)"]),
    (dict(mass_walk=-1.0), ["parameter mass_walk = -1.0", "must be a number >= 0"]),
], ids=["mass_std=0", "mass_range=1.5", "mass_walk=-1"])
def test_bad_mass_parameters_are_refused_with_a_clear_message(open_fmu, parameters, keywords):
    # as tests/test_fmu_bad_input.py: fmi2Error at initialization and at every step, a message with the key words
    fmu = open_fmu("AdaptiveKalmanEstimator")
    assert_refused(fmu, fmu.initialize(**parameters), 0, *keywords)
    mark = len(fmu.messages)
    fmu.set(y1=UPRIGHT + 0.01, u=0.05)
    assert_refused(fmu, fmu.do_step(0.0, STEP_S), mark, *keywords)
    close_cleanly(fmu)


# --- in the loop -----------------------------------------------------------------------------------------------

MISMATCH = {"plant.m1": 0.125, "plant.m2": 0.06, **{f"noise.variance{i}": 1e-5 for i in range(1, 5)}}


@pytest.mark.fmu
def test_in_the_loop_with_the_masses_off_it_balances_and_estimates_better_than_the_linear_filter():
    # the plant's masses 1.25 m1 and 0.75 m2 of the model's (the design's), the sensors 100 times less noisy than
    # the filters are told (1e-5): what is left of the estimation error is the model's
    runs = {name: run_scenario(load_scenario(ROOT / "scenarios" / f"{name}.toml", MISMATCH), warn=lambda m: None)
            for name in ("lqg_tuned", "lqg_tuned_linear")}
    adaptive, linear = runs["lqg_tuned"], runs["lqg_tuned_linear"]
    assert adaptive.status == "ok" and adaptive.metrics["balanced"] == 1, (adaptive.status, adaptive.error)
    # measured (seed 1, 4 s): rms_estimation_error 0.00267 (adaptive) and 0.0112 (linear); both balance, q1
    # within 0.37 and 0.33 rad of upright. Not asserted: the mass estimates end at m1_est 0.098, m2_est 0.073 (the
    # plant's: 0.125, 0.06; m1_est moved away from it), the filter told Qn = 1e-5 I and Rn = 1e-3 I
    assert adaptive.metrics["rms_estimation_error"] < linear.metrics["rms_estimation_error"], (
        adaptive.metrics["rms_estimation_error"], linear.metrics["rms_estimation_error"])
