"""The Kalman estimator is statistically consistent on the plant it is designed for (Bar-Shalom, Li, Kirubarajan,
"Estimation with Applications to Tracking and Navigation", 2001, section 5.4: NEES and NIS tests).

Reference world: the LINEAR discrete plant x(k+1) = Ad x(k) + Bd u(k) + w(k), y(k) = C x(k) + v(k), simulated with
numpy, w ~ N(0, Qn), v ~ N(0, Rn), Qn = 1e-6 I (not the paper's 1e-14, so that the process noise matters),
Rn = diag(1e-3, 1e-3) (the paper's printed Rn), Ad, Bd the ZOH model at Ts = 0.01 s (pendubot.design.lqg), u = -K x
(the paper's K on the true state, which keeps the unstable plant bounded; u is known to the filter, so it does not
change the error statistics). Gains from pendubot.design.DiscreteKalmanDesign.

- NEES e' P(k|k)^-1 e (e = x - x(k|k), 4 dof) and NIS nu' S^-1 nu (nu = y - C x(k|k-1), S = C P(k|k-1) C' + Rn,
  2 dof), averaged over RUNS independent runs at each step, lie inside their two-sided 95 percent chi-square bounds
  chi2(dof RUNS)/RUNS for (nearly) all steps, and their time averages do too; for the steady and the time-varying
  filter. P is the filter's own covariance (DiscreteKalmanFilter.covariance).
- When the filter is told Rn/10 or 10 Rn (gain and covariance designed for it, the truth unchanged), both tests
  fail: almost no step inside the bounds, the averages on the predicted side (too confident: above; too
  cautious: below).
- The KalmanEstimator FMU's var_q1, var_qd1, var_q2, var_qd2 outputs (diagonal of P(k|k) in form 0, P(k|k-1) in
  form 1) match the variance of the estimation error over Monte Carlo runs of the same linear plant: the ratio
  (mean of e_i^2 over RUNS)/var_i lies inside chi2(RUNS)/RUNS bounds; and it does not match the other form's
  covariance (the test can tell the two forms apart). The outputs are the same in every run (P does not depend on
  y, as the declared dependencies="" say) and bit-identical to the plain module's covariance.
Seeds are fixed, so the outcome is reproducible; the bounds are the honest 95 percent ones.
"""
import math

import numpy as np
import pytest
from fmpy import extract
from scipy.stats import chi2

from pendubot.sources import kalman as kf
from pendubot.sources import kalman_defaults as kd
from pendubot.design import lqg as design
from pendubot.fmi.harness import FmuHarness
from pendubot.model import paper
from pendubot.model.states import PAPER_ORDER

QN = 1e-6 * np.eye(4)
RN = np.diag([1e-3, 1e-3])
P0_WIDE = np.diag([1e-2, 1e-1, 1e-2, 1e-1])  # initial uncertainty (0.1 rad) for the time-varying filter's transient
C = design.C_Y
RUNS, STEPS = 50, 150
CONFIDENCE = 0.95
MIN_INSIDE = 0.85    # fraction of steps inside the 95 percent bounds for a consistent filter (expected 0.95)
MAX_INSIDE = 0.15    # ... and at most this for a mis-told one (a few transient steps may cross the band)
# For one error component (1 dof) the run average drifts slowly over the steps (the error is correlated in time),
# so the fraction of steps inside scatters much more around its expected 0.95; the time average is the sharp test.
MIN_INSIDE_1DOF = 0.75
PAPER = design.paper_design()
# the simulated plant is the FMU's default model (generated from the design once and committed): recomputed here,
# another scipy would move its last bits, and the FMU's outputs are compared bit for bit with the plain module's
AD, BD, K = np.array(kd.AD), np.array(kd.BD), PAPER["K"]
STATE = PAPER_ORDER
VARIANCES = tuple(f"var_{name}" for name in STATE)
Q_OP = (math.pi / 2, 0.0)  # the estimator's default operating point (q1_op, q2_op)


def symmetric(a):
    return (a + a.T) / 2


def bounds(dof, runs, confidence=CONFIDENCE):
    """Two-sided bounds of the mean of `runs` independent chi-square(dof) variables."""
    return chi2.ppf([(1 - confidence) / 2, (1 + confidence) / 2], dof * runs) / runs


def simulate(P0, runs=RUNS, steps=STEPS, seed=1):
    """True states X (steps, runs, 4), measurements Y (steps, runs, 2), torques U (steps, runs); x0 ~ N(0, P0)."""
    rng = np.random.default_rng(seed)
    x = rng.multivariate_normal(np.zeros(4), P0, size=runs)
    X, Y, U = np.empty((steps, runs, 4)), np.empty((steps, runs, 2)), np.empty((steps, runs))
    for k in range(steps):
        X[k] = x
        Y[k] = x @ C.T + rng.multivariate_normal(np.zeros(2), RN, size=runs)
        U[k] = -(x @ K.T)[:, 0]
        x = x @ AD.T + U[k][:, None] @ BD.T + rng.multivariate_normal(np.zeros(4), QN, size=runs)
    return X, Y, U


def filter_setup(gain_mode, rn_factor):
    """(told Rn, steady gain M, P0) of a filter told rn_factor * Rn; the steady one starts at its steady P."""
    rn_told = rn_factor * RN
    told = design.DiscreteKalmanDesign(AD, QN, rn_told)
    P0 = symmetric(told.P) if gain_mode == "steady" else P0_WIDE
    return rn_told, told.M, P0


def run_filters(gain_mode, rn_factor, X, Y, U):
    """DiscreteKalmanFilter over every run: x(k|k), x(k|k-1) per run and step; P(k|k), P(k|k-1) per step."""
    rn_told, M, P0 = filter_setup(gain_mode, rn_factor)
    runs, steps = X.shape[1], X.shape[0]
    x_post, x_prior = np.empty((runs, steps, 4)), np.empty((runs, steps, 4))
    P_post, P_prior = np.empty((steps, 4, 4)), np.empty((steps, 4, 4))
    for r in range(runs):
        f = kf.DiscreteKalmanFilter(AD.tolist(), BD.tolist(), QN.tolist(), rn_told.tolist(), [0.0] * 4, P0.tolist(),
                                    M=M.tolist(), gain_mode=gain_mode)
        for k in range(steps):
            y = Y[k, r].tolist()
            if r == 0:  # the covariance does not depend on the data: one run gives it for all (checked in run 1)
                P_post[k], P_prior[k] = f.covariance("filter"), f.covariance("predictor")
            elif r == 1 and k % 10 == 0:
                assert np.array_equal(f.covariance("filter"), P_post[k])
            x_prior[r, k] = f.estimate(y, "predictor")
            x_post[r, k] = f.estimate(y, "filter")
            f.step(y, U[k, r])
    return dict(x_post=x_post, x_prior=x_prior, P_post=P_post, P_prior=P_prior, Rn=rn_told)


def nees_nis(result, X, Y):
    """Per run and step: NEES (4 dof) of x(k|k) with P(k|k), NIS (2 dof) of the innovation with S_k."""
    e = X.transpose(1, 0, 2) - result["x_post"]
    nees = np.einsum("rki,kij,rkj->rk", e, np.linalg.inv(result["P_post"]), e)
    nu = Y.transpose(1, 0, 2) - result["x_prior"][:, :, [0, 2]]
    S = C @ result["P_prior"] @ C.T + result["Rn"]
    nis = np.einsum("rki,kij,rkj->rk", nu, np.linalg.inv(S), nu)
    return nees, nis


def statistics(values, dof):
    """Run-averaged statistic per step, its 95 percent bounds and the fraction of steps inside."""
    runs = values.shape[0]
    lo, hi = bounds(dof, runs)
    mean = values.mean(axis=0)
    return dict(time_average=float(mean.mean()), lo=float(lo), hi=float(hi),
                inside=float(np.mean((mean >= lo) & (mean <= hi))), above=float(np.mean(mean > hi)),
                below=float(np.mean(mean < lo)))


def consistency(gain_mode, rn_factor, seed):
    X, Y, U = simulate(symmetric(design.DiscreteKalmanDesign(AD, QN, RN).P) if gain_mode == "steady" else P0_WIDE,
                       seed=seed)
    nees, nis = nees_nis(run_filters(gain_mode, rn_factor, X, Y, U), X, Y)
    return statistics(nees, 4), statistics(nis, 2)


def describe(name, s):
    return (f"{name}: time average {s['time_average']:.3f}, bounds [{s['lo']:.3f}, {s['hi']:.3f}], steps inside "
            f"{s['inside']:.2f} (above {s['above']:.2f}, below {s['below']:.2f})")


@pytest.mark.fast
@pytest.mark.parametrize("gain_mode", ["steady", "time_varying"])
def test_nees_and_nis_are_inside_their_chi_square_bounds(gain_mode):
    nees, nis = consistency(gain_mode, 1.0, seed=11)
    print(f"\n{gain_mode}, matching Rn: {describe('NEES', nees)}; {describe('NIS', nis)}")
    for name, s in (("NEES", nees), ("NIS", nis)):
        assert s["inside"] >= MIN_INSIDE, describe(name, s)
        assert s["lo"] <= s["time_average"] <= s["hi"], describe(name, s)


@pytest.mark.fast
@pytest.mark.parametrize("gain_mode", ["steady", "time_varying"])
@pytest.mark.parametrize("rn_factor,side", [(0.1, "above"), (10.0, "below")], ids=["told_Rn_over_10", "told_10_Rn"])
def test_a_filter_told_the_wrong_rn_fails_both_tests(gain_mode, rn_factor, side):
    """Told Rn/10 the filter is over-confident (NEES and NIS too large); told 10 Rn it is too cautious (too small)."""
    nees, nis = consistency(gain_mode, rn_factor, seed=12)
    print(f"\n{gain_mode}, told {rn_factor} Rn: {describe('NEES', nees)}; {describe('NIS', nis)}")
    for name, s in (("NEES", nees), ("NIS", nis)):
        assert s["inside"] <= MAX_INSIDE, describe(name, s)
        assert s[side] >= 1 - MAX_INSIDE, describe(name, s)  # outside on the side the mis-telling predicts
        assert (s["time_average"] > s["hi"]) if side == "above" else (s["time_average"] < s["lo"]), describe(name, s)


@pytest.mark.fast
def test_covariance_without_advancing_and_step_unchanged():
    """covariance() does not advance the filter, returns new lists, and the predictor form is P(k|k-1) itself."""
    rn_told, M, P0 = filter_setup("time_varying", 1.0)
    f = kf.DiscreteKalmanFilter(AD.tolist(), BD.tolist(), QN.tolist(), rn_told.tolist(), [0.0] * 4, P0.tolist(),
                                M=M.tolist(), gain_mode="time_varying")
    f.step([0.01, -0.02], 0.1)
    before = f.get_state()
    post, prior = f.covariance("filter"), f.covariance("predictor")
    assert f.get_state() == before
    assert prior == before["P"] and prior is not f.P
    # P(k|k) from the textbook form (I - M C) P for the optimal gain; Joseph form agrees to rounding
    P = np.array(before["P"])
    gain = P @ C.T @ np.linalg.inv(C @ P @ C.T + rn_told)
    np.testing.assert_allclose(post, (np.eye(4) - gain @ C) @ P, rtol=1e-9, atol=1e-15)


# --- the KalmanEstimator FMU's variance outputs -------------------------------------------------------------

FMU_RUNS, FMU_STEPS = 60, 60
FMU_CASES = {  # id -> (form, gain_mode)
    "filter_steady": (0, 0),
    "filter_time_varying": (0, 1),
    "predictor_time_varying": (1, 1),
}


def fmu_parameters(form, gain_mode):
    rn_told, M, P0 = filter_setup(kf.GAIN_MODES[gain_mode], 1.0)
    values = dict(form=form, gain_mode=gain_mode)
    for name, matrix in (("Qn", QN), ("Rn", rn_told), ("M", M), ("P0", P0)):
        rows, cols = matrix.shape
        values.update({f"{name}_{i + 1}{j + 1}": float(matrix[i, j]) for i in range(rows) for j in range(cols)})
    return values


@pytest.fixture(scope="module")
def kalman_dir(built_fmus, tmp_path_factory):
    """The KalmanEstimator FMU extracted once, so that every Monte Carlo run instantiates it without unzipping."""
    return extract(str(built_fmus["KalmanEstimator"]), unzipdir=str(tmp_path_factory.mktemp("kalman")))


def run_fmu(path, unzip_dir, form, gain_mode, X, Y, U):
    """Estimates and variance outputs per run and step, read at each communication point before doStep."""
    runs, steps = X.shape[1], X.shape[0]
    estimates, variances = np.empty((runs, steps, 4)), np.empty((runs, steps, 4))
    parameters = fmu_parameters(form, gain_mode)
    for r in range(runs):
        with FmuHarness(path, unzip_dir=unzip_dir) as fmu:
            fmu.initialize(**parameters)
            inputs = [fmu.variable(n).valueReference for n in ("y1", "y2", "u")]
            outputs = [fmu.variable(n).valueReference for n in STATE + VARIANCES]
            for k in range(steps):
                fmu.fmu.setReal(inputs, [Y[k, r, 0] + Q_OP[0], Y[k, r, 1] + Q_OP[1], U[k, r]])
                values = fmu.fmu.getReal(outputs)
                estimates[r, k] = values[0] - Q_OP[0], values[1], values[2] - Q_OP[1], values[3]
                variances[r, k] = values[4:]
                assert fmu.step(paper.TS_S), fmu.errors()
            assert fmu.errors() == []
    return estimates, variances


@pytest.mark.fast
def test_default_model_is_the_design_model():
    # the FMU's default Ad, Bd (kalman_defaults, generated from pendubot.design.lqg to 12 significant digits)
    # are the design's, recomputed here by the installed scipy: equal to 1e-11 relative (the rounding)
    np.testing.assert_allclose(AD, PAPER["Ad"], rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(BD, PAPER["Bd"], rtol=1e-11, atol=1e-15)


@pytest.mark.fmu
@pytest.mark.parametrize("case", FMU_CASES)
def test_fmu_variance_outputs_match_the_estimation_error_variance(built_fmus, kalman_dir, case):
    form, gain_mode = FMU_CASES[case]
    P0_truth = P0_WIDE if gain_mode == 1 else symmetric(design.DiscreteKalmanDesign(AD, QN, RN).P)
    X, Y, U = simulate(P0_truth, runs=FMU_RUNS, steps=FMU_STEPS, seed=21 + form + 2 * gain_mode)
    estimates, variances = run_fmu(built_fmus["KalmanEstimator"], kalman_dir, form, gain_mode, X, Y, U)

    # the variance outputs do not depend on the measurements: the same in every run ...
    assert np.array_equal(variances, np.broadcast_to(variances[0], variances.shape))
    # ... and they are the diagonal of the plain module's covariance for the reported form
    module = run_filters(kf.GAIN_MODES[gain_mode], 1.0, X[:, :2], Y[:, :2], U[:, :2])
    reported, other = ("P_post", "P_prior") if form == 0 else ("P_prior", "P_post")
    assert np.array_equal(variances[0], np.diagonal(module[reported], axis1=1, axis2=2))
    other_variances = np.diagonal(module[other], axis1=1, axis2=2)

    # empirical variance of the estimation error over the runs (the error has zero mean) against the outputs
    squared_error = (X.transpose(1, 0, 2) - estimates) ** 2          # (runs, steps, 4)
    ratio = squared_error.mean(axis=0) / variances[0]                 # (steps, 4): chi2(runs)/runs if consistent
    lo, hi = bounds(1, FMU_RUNS)
    inside = np.mean((ratio >= lo) & (ratio <= hi), axis=0)
    time_average = ratio.mean(axis=0)
    report = {name: (round(float(a), 3), round(float(i), 2)) for name, a, i in zip(VARIANCES, time_average, inside)}
    print(f"\n{case}: (mean squared error / variance output, time average, steps inside [{lo:.3f}, {hi:.3f}]): "
          f"{report}")
    assert np.all(inside >= MIN_INSIDE_1DOF), report
    assert np.all((time_average >= lo) & (time_average <= hi)), report

    # sensitivity: where P(k|k) and P(k|k-1) differ (the time-varying filter's first update, when y_0 cuts the wide
    # P0 down by a factor of about 11), the measured angles' error variance does not fit the other form's covariance.
    # Afterwards they differ by little at these noise levels (Rn is large against Qn), in steady state by < 20
    # percent, so no Monte Carlo test of this size could tell them apart there.
    angles = [0, 2]
    distinct = (np.maximum(variances[0], other_variances) / np.minimum(variances[0], other_variances))[:, angles]
    if gain_mode == 0:
        assert distinct.max() < 1.2, distinct.max()
        return
    assert distinct[0].min() > 3.0, distinct[:3]
    wrong = squared_error.mean(axis=0)[0, angles] / other_variances[0, angles]
    assert np.all((wrong < lo) | (wrong > hi)), f"the test cannot tell P(0|0) from P(0|-1): {wrong}"
    print(f"{case}: at step 0 against the other form's variance {wrong.round(3).tolist()}, reported "
          f"{ratio[0, angles].round(3).tolist()}")
