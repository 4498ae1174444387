"""Tests of pendubot/design/lqg.py: which design formulas reproduce the paper's K and L, Riccati residuals, ZOH, DARE.

Reference values:
- "paper" = Nguyen et al., "Application of LQG Control for Pendubot System" (README.md), Section III: K =
  [-59.8531, -38.7811, -59.8290, -37.1507], L (4x2); Qn = 1e-14 I and Rn = diag(0.001, 0.001) as printed;
  Ts = 0.01 s. Transcribed independently below; docs/design.md, "The paper's numbers", says what reproduces them.
- docs/design.md: the slow closed-loop mode of the paper's K is about -0.4 1/s.
- Riccati equations: textbook continuous ARE A'P + PA - PBR^-1B'P + Q = 0 (paper eq. (10)) and the discrete filter
  DARE P = A P A' - A P C'(C P C' + Rn)^-1 C P A' + Qn, evaluated here with numpy.
"""
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg

from pendubot import ROOT
from pendubot.cosim.scenario import ScenarioError, load_scenario
from pendubot.design import lqg as design
from pendubot.design.block import designed_values
from pendubot.model import paper
from pendubot.sources import lqr
from significant_digits import assert_sig_digits

pytestmark = pytest.mark.fast

PAPER_K = np.array([[-59.8531, -38.7811, -59.8290, -37.1507]])          # paper, Section III
PAPER_L = np.array([[5.5353, -0.2079], [15.536, -0.7785], [-2.0792, 3.3808], [-10.7535, 5.9312]])  # paper, III
Q_LQR = np.diag([0.01, 0.1, 0.01, 1.0])
R_LQR = np.array([[1.0]])
QN = 1e-14 * np.eye(4)
RN_FOR_L = np.diag([0.001, 0.01])
RN_PRINTED = np.diag([0.001, 0.001])
C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model():
    A, B = design.linear_model()
    Ad, Bd = design.discretize_zoh(A, B, 0.01)
    return A, B, Ad, Bd


def test_paper_constants_transcribed():
    # reference: paper Section III (own transcription above) vs the copies used by the project
    assert np.array_equal(np.array([lqr.PAPER_K]), PAPER_K)
    assert np.array_equal(paper.PAPER_L, PAPER_L)
    assert np.array_equal(paper.PAPER_QN, QN) and np.array_equal(paper.PAPER_RN_PRINTED, RN_PRINTED)
    assert np.array_equal(paper.PAPER_LQR_Q, Q_LQR) and np.array_equal(paper.PAPER_LQR_R, R_LQR)
    assert np.array_equal(paper.PAPER_RN_FOR_L, RN_FOR_L) and paper.TS_S == 0.01


def test_continuous_lqr_reproduces_paper_K(model):
    # reference: paper Section III, K; rtol 5e-5 (achieved max relative error ~7e-7)
    A, B, _, _ = model
    K = design.lqr_gain(A, B, Q_LQR, R_LQR)
    assert K.shape == (1, 4)
    np.testing.assert_allclose(K, PAPER_K, rtol=5e-5, atol=0, err_msg="continuous LQR does not give the paper's K")
    assert_sig_digits(K, PAPER_K, what="K")


def test_discrete_lqr_does_not_reproduce_paper_K(model):
    # reference: paper Section III, K. Documents that the paper's K is the *continuous* LQR gain although the paper
    # says dlqr: dlqr on the ZOH model (Ts = 0.01 s) with the same weights is ~11.7 % smaller in every entry.
    A, B, Ad, Bd = model
    Kd = design.lqr_gain(A, B, Q_LQR, R_LQR, ts_s=0.01)
    rel = np.abs(Kd / PAPER_K - 1.0)
    assert np.all(rel > 0.05), f"dlqr unexpectedly close to the paper's K: relative differences {rel}"
    # and it is what control.dlqr gives on the discretized model
    Kd_ref, _, _ = control.dlqr(Ad, Bd, Q_LQR, R_LQR)
    np.testing.assert_allclose(Kd, Kd_ref, rtol=1e-12)


def test_lqr_riccati_residual(model):
    # reference: paper eq. (9)-(10), solved independently by scipy.linalg.solve_continuous_are
    A, B, _, _ = model
    P = scipy.linalg.solve_continuous_are(A, B, Q_LQR, R_LQR)
    residual = A.T @ P + P @ A - P @ B @ np.linalg.solve(R_LQR, B.T) @ P + Q_LQR
    assert np.max(np.abs(residual)) <= 1e-9 * np.max(np.abs(P)), f"ARE residual {np.max(np.abs(residual)):.3g}"
    assert np.min(np.linalg.eigvalsh((P + P.T) / 2)) > 0, "ARE solution not positive definite"
    K_are = np.linalg.solve(R_LQR, B.T @ P)    # eq. (9)
    np.testing.assert_allclose(design.lqr_gain(A, B, Q_LQR, R_LQR), K_are, rtol=1e-9)


def test_closed_loop_eigenvalues_and_slow_mode(model):
    # reference: docs/design.md: the paper's K has a slow closed-loop mode of about -0.4 1/s
    # (computed: -0.4011; others -1.5535 +- 0.0139j and -22.99)
    A, B, _, _ = model
    eig = np.linalg.eigvals(A - B @ PAPER_K)
    assert np.all(eig.real < 0), f"closed loop A - B K not Hurwitz: {eig}"
    slow = eig[np.argmax(eig.real)]
    assert abs(slow.imag) < 1e-9 and abs(slow.real - (-0.4)) < 0.01, f"slowest closed-loop mode {slow}"
    # open loop is unstable (two unstable poles), so the check above is not vacuous
    assert np.sum(np.linalg.eigvals(A).real > 0.1) == 2


def test_continuous_kalman_gain_reproduces_paper_L(model):
    # reference: paper Section III, L. Qn = 1e-14 I, Rn = diag(0.001, 0.01) (not the printed Rn).
    # Achieved: max relative error 1.09e-4 (entry L[0,1]: -0.207923 vs -0.2079); L[3,1] = 5.93113 vs printed 5.9312
    # is off by one in the paper's last digit (abs error 6.9e-5, rel 1.2e-5). Every entry agrees to 4 significant
    # digits; rtol 5e-5 is not met, so the brief's fallback rtol 2e-4 is used.
    A, _, _, _ = model
    L = design.continuous_kalman_gain(A, QN, RN_FOR_L)
    assert L.shape == (4, 2)
    np.testing.assert_allclose(L, PAPER_L, rtol=2e-4, atol=0, err_msg="continuous Kalman gain != paper's L")
    assert_sig_digits(L, PAPER_L, what="L")


def test_printed_Rn_does_not_reproduce_paper_L(model):
    # reference: paper Section III, L and printed Rn = diag(0.001, 0.001); neither the continuous nor the discrete
    # filter with the printed Rn gives the printed L (the continuous one is off by a factor ~6 in L[0,1]).
    A, _, Ad, _ = model
    L_cont = design.continuous_kalman_gain(A, QN, RN_PRINTED)
    assert np.max(np.abs(L_cont / PAPER_L - 1.0)) > 0.5
    L_disc = design.DiscreteKalmanDesign(Ad, QN, RN_PRINTED).L
    assert np.max(np.abs(L_disc / PAPER_L - 1.0)) > 0.5


def test_continuous_kalman_riccati_residual(model):
    # reference: the filter ARE A P + P A' - P C' Rn^-1 C P + Qn = 0 (dual of eq. (10)), L = P C' Rn^-1
    A, _, _, _ = model
    P = scipy.linalg.solve_continuous_are(A.T, C.T, QN, RN_FOR_L)
    res = A @ P + P @ A.T - P @ C.T @ np.linalg.solve(RN_FOR_L, C @ P) + QN
    assert np.max(np.abs(res)) <= 1e-9 * np.max(np.abs(P))
    np.testing.assert_allclose(design.continuous_kalman_gain(A, QN, RN_FOR_L), P @ C.T @ np.linalg.inv(RN_FOR_L),
                               rtol=1e-6, atol=1e-9)


def test_discretize_zoh_matches_control_c2d(model):
    # reference: python-control c2d(method='zoh')
    A, B, Ad, Bd = model
    sysd = control.c2d(control.ss(A, B, np.eye(4), np.zeros((4, 1))), 0.01, method="zoh")
    np.testing.assert_allclose(Ad, sysd.A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Bd, sysd.B, rtol=0, atol=1e-12)
    # a second, independent check: Ad = expm(A Ts), Bd = integral_0^Ts expm(A s) ds B (A is invertible here)
    np.testing.assert_allclose(Ad, scipy.linalg.expm(A * 0.01), rtol=0, atol=1e-12)
    np.testing.assert_allclose(Bd, np.linalg.solve(A, (Ad - np.eye(4)) @ B), rtol=0, atol=1e-10)


@pytest.mark.parametrize("Qn, Rn", [(QN, RN_FOR_L), (QN, RN_PRINTED), (1e-4 * np.eye(4), 1e-3 * np.eye(2))])
def test_discrete_kalman_design(model, Qn, Rn):
    # reference: textbook DARE (numpy below), scipy.linalg.solve_discrete_are on the dual (Ad', C')
    _, _, Ad, _ = model
    kd = design.DiscreteKalmanDesign(Ad, Qn, Rn)
    P, M, L = kd.P, kd.M, kd.L
    np.testing.assert_allclose(L, Ad @ M, rtol=0, atol=1e-12, err_msg="L != Ad M")
    np.testing.assert_allclose(M, P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn), rtol=0, atol=1e-12)
    scale = np.max(np.abs(P))
    residual = Ad @ P @ Ad.T - Ad @ P @ C.T @ np.linalg.solve(C @ P @ C.T + Rn, C @ P @ Ad.T) + Qn - P
    assert np.max(np.abs(residual)) <= 1e-10 * scale, f"DARE residual {np.max(np.abs(residual)):.3g} (|P| {scale:.3g})"
    P_scipy = scipy.linalg.solve_discrete_are(Ad.T, C.T, Qn, Rn)
    np.testing.assert_allclose(P, P_scipy, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-12 * scale)
    assert np.min(np.linalg.eigvalsh((P + P.T) / 2)) > 0
    rho = np.max(np.abs(np.linalg.eigvals(Ad - L @ C)))
    assert rho < 1.0, f"observer Ad - L C not stable, spectral radius {rho}"


def test_discrete_observer_poles_mirror_unstable_poles(model):
    # reference: with Qn -> 0 the Kalman observer places the unstable open-loop poles at their mirror images
    # (design.py docstring); open-loop unstable poles of A are +2.80 and +0.98 1/s -> |z| = exp(-p Ts)
    A, _, Ad, _ = model
    kd = design.DiscreteKalmanDesign(Ad)
    unstable = np.sort(np.linalg.eigvals(A).real)[-2:]
    assert np.all(unstable > 0)
    mags = np.sort(np.abs(np.linalg.eigvals(Ad - kd.L @ C)))
    expected = np.sort(np.concatenate([np.exp(-unstable * 0.01)] * 2))
    np.testing.assert_allclose(mags, expected, rtol=0, atol=1e-4)


def test_kalman_defaults_values():
    # reference: paper_design() and the paper's Qn, Rn-for-L; the defaults the KalmanEstimator FMU starts from.
    # Written to design.DEFAULTS_DIGITS (12) significant digits: equal to 1e-11 relative (rounding, 0.5e-11 at most).
    from pendubot.sources import kalman_defaults as kd
    d = design.paper_design()
    stale = "controller_src/common/kalman_defaults.py is stale: run `pendubot design --write-defaults`, then `pendubot build`"
    np.testing.assert_allclose(kd.AD, d["Ad"], rtol=1e-11, atol=1e-15, err_msg=stale)
    np.testing.assert_allclose(kd.BD, d["Bd"], rtol=1e-11, atol=1e-15, err_msg=stale)
    np.testing.assert_allclose(kd.M, d["M"], rtol=1e-11, atol=1e-15, err_msg=stale)
    np.testing.assert_allclose(kd.P0, (d["P"] + d["P"].T) / 2, rtol=1e-11, atol=1e-15, err_msg=stale)
    assert np.array_equal(np.array(kd.P0), np.array(kd.P0).T), "P0 not exactly symmetric"
    assert np.array_equal(kd.QN, QN) and np.array_equal(kd.RN, RN_FOR_L) and kd.TS_S == 0.01
    np.testing.assert_allclose(d["K"], PAPER_K, rtol=5e-5)


def test_committed_kalman_defaults_are_what_this_install_generates():
    # written to DEFAULTS_DIGITS significant digits, so scipy's version and the CPU do not show in the file (nor in
    # the KalmanEstimator FMU built from it): `pendubot design --write-defaults` gives the same bytes everywhere
    assert (ROOT / design.KALMAN_DEFAULTS_PATH).read_text() == design.kalman_defaults_source()


SCENARIOS = ROOT / "scenarios"


def _lqg_with_design(tmp_path, design_lines, kalman_values="form = 0"):
    text = (SCENARIOS / "lqg.toml").read_text().replace('fmu = "../fmus/', f'fmu = "{SCENARIOS.parent}/fmus/')
    text = text.replace("values = { form = 0, gain_mode = 0, y3 = 0.0, y4 = 0.0 }", "values = { %s }" % kalman_values)
    text = text.replace("Rn = [0.001, 0.01]", design_lines)
    path = tmp_path / "lqg_sensors.toml"
    path.write_text(text)
    return load_scenario(path)


def test_an_rn_for_four_sensors_designs_the_filter_for_velocity_measurements(tmp_path):
    # reference: DiscreteKalmanDesign with the four-row C (q1, q2, qd1, qd2), here and in the [design] block alike
    scenario = _lqg_with_design(tmp_path, "Rn = [0.001, 0.001, 0.002, 0.003]")
    values = designed_values(scenario)["kalman"]
    assert values["sensors"] == 4
    Ad, _ = design.discretize_zoh(*design.linear_model())
    expected = design.DiscreteKalmanDesign(Ad, paper.PAPER_QN, np.diag([1e-3, 1e-3, 2e-3, 3e-3]),
                                           design.C_WITH_VELOCITIES).M
    got = np.array([[values[f"M_{i + 1}{j + 1}"] for j in range(4)] for i in range(4)])
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert values["Rn_44"] == 3e-3 and designed_values(_lqg_with_design(tmp_path, "Rn = [0.001, 0.01]"))[
        "kalman"]["sensors"] == 2


def test_an_rn_that_disagrees_with_the_sensors_written_names_both(tmp_path):
    scenario = _lqg_with_design(tmp_path, "Rn = [0.001, 0.01]", "sensors = 4")
    with pytest.raises(ScenarioError, match=r"design.Rn is for 2 measured states but kalman.sensors = 4; give Rn 4"):
        designed_values(scenario)
    with pytest.raises(ScenarioError, match=r"design.Rn must be a list of 2 \(angles measured\) or 4"):
        designed_values(_lqg_with_design(tmp_path, "Rn = [0.001, 0.01, 0.1]"))
