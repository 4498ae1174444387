"""Tests of plant_src/dynamics.py against the paper's printed matrices and independent numerics.

Reference values:
- "paper" = Nguyen et al., "Application of LQG Control for Pendubot System" (README.md), Section II.B ("Analysis
  of System Controllability" and "Analysis of System Observability"): A, B, controllability matrix (5),
  observability matrix O. The matrices are transcribed here independently (PAPER_* below) and checked against the
  copies in pendubot/design/lqg.py; docs/design.md, "The paper's numbers", lists them with the paper's errata.
- "finite differences" / "solve_ivp" / "kinematics" = independent numpy/scipy computations written in this file.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pendubot.sources import dynamics as dyn
from pendubot.design import lqg as design
from pendubot.model import paper
from significant_digits import assert_sig_digits

pytestmark = pytest.mark.fast

# Own transcription of the paper, Section II.B (eq. (3) A and B, eq. (5), and O printed below eq. (6)).
PAPER_A = np.array([[0, 1, 0, 0], [7.8312, 0, -0.2631, 0], [0, 0, 0, 1], [-5.8583, 0, 2.8783, 0]])
PAPER_B = np.array([[0], [20.1247], [0], [-21.7213]])
PAPER_CTRB = np.array([[0, 20.1247, 0, 163.3154], [20.1247, 0, 163.3154, 0],
                       [0, -21.7213, 0, -180.4169], [-21.7213, 0, -180.4169, 0]])
PAPER_O = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 1],
                    [7.8312, 0, -0.2631, 0], [-5.8583, 0, 2.8783, 0],
                    [0, 7.8312, 0, -0.2631], [0, -5.8583, 0, 2.8783]])
# Table 2 of the paper (docs/design.md)
TABLE2 = dict(m1=0.1, m2=0.08, l1=0.3, l2=0.4, lc1=0.17, lc2=0.21, I1=0.04, I2=0.06)


def paper_params(**kw):
    return dyn.PendubotParameters.paper(**kw)


def x_rhs(p, x, u, q1_eq, q2_eq, tau_eq):
    """rhs() in the linear-model ordering x = [q1 - q1_eq, qd1, q2 - q2_eq, qd2], input u = tau - tau_eq."""
    s = (x[0] + q1_eq, x[2] + q2_eq, x[1], x[3])
    ds = dyn.rhs(p, s, tau_eq + u)
    return np.array([ds[0], ds[2], ds[1], ds[3]])


def fd_jacobian(p, q1_eq, q2_eq, tau_eq, h=1e-6):
    """Central finite-difference A (4x4) and B (4x1) of rhs() about the equilibrium (independent of linearize())."""
    x0 = np.zeros(4)
    A = np.zeros((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        A[:, j] = (x_rhs(p, x0 + e, 0.0, q1_eq, q2_eq, tau_eq) - x_rhs(p, x0 - e, 0.0, q1_eq, q2_eq, tau_eq)) / (2 * h)
    B = ((x_rhs(p, x0, h, q1_eq, q2_eq, tau_eq) - x_rhs(p, x0, -h, q1_eq, q2_eq, tau_eq)) / (2 * h)).reshape(4, 1)
    return A, B


def test_paper_constants_in_design_match_own_transcription():
    # reference: paper Section II.B (own transcription above) vs pendubot/design/lqg.py's copies; exact equality
    assert np.array_equal(paper.PAPER_A, PAPER_A), "paper.PAPER_A differs from the paper's A"
    assert np.array_equal(paper.PAPER_B, PAPER_B), "paper.PAPER_B differs from the paper's B"
    assert np.array_equal(paper.PAPER_CONTROLLABILITY, PAPER_CTRB), "paper.PAPER_CONTROLLABILITY differs from (5)"
    for k, v in TABLE2.items():
        assert dyn.PAPER_PARAMETERS[k] == v, f"PAPER_PARAMETERS[{k!r}] = {dyn.PAPER_PARAMETERS[k]} != Table 2 {v}"
    assert dyn.PAPER_PARAMETERS["g"] == 9.81  # docs/design.md: g = 9.81 reproduces A and B


def test_linearize_top_reproduces_paper_A_B():
    # reference: paper Section II.B, A and B of eq. (3), printed with 4 decimals
    A, B = dyn.linearize(paper_params())
    A, B = np.array(A), np.array(B)
    assert_sig_digits(A, PAPER_A, what="A")
    assert_sig_digits(B, PAPER_B, what="B")
    # the paper prints 4 decimals everywhere in A and B: also within half a unit of the 4th decimal
    np.testing.assert_allclose(A, PAPER_A, rtol=0, atol=5e-5, err_msg="A not within 0.5e-4 of the paper's decimals")
    np.testing.assert_allclose(B, PAPER_B, rtol=0, atol=5e-5, err_msg="B not within 0.5e-4 of the paper's decimals")
    # B has large entries: the brief's rtol 5e-5 holds there too (max rel err ~6e-7)
    nz = PAPER_B != 0
    np.testing.assert_allclose(B[nz], PAPER_B[nz], rtol=5e-5)


@pytest.mark.parametrize("q1_eq, q2_eq, b1, b2", [
    (math.pi / 2, 0.0, 0.0, 0.0),             # the paper's top
    (math.pi / 2, 0.0, 0.02, 0.005),          # top with viscous friction
    (math.pi / 2 + 0.3, -0.3, 0.0, 0.0),      # another equilibrium (cos(q1 + q2) = 0)
    (math.pi / 2 + 0.3, -0.3, 0.02, 0.005),   # ... with friction
    (-math.pi / 2, 0.0, 0.01, 0.01),          # hanging down
])
def test_linearize_matches_finite_difference_jacobian(q1_eq, q2_eq, b1, b2):
    # reference: central finite differences of rhs() (fd_jacobian above), h = 1e-6: truncation ~1e-12, roundoff ~1e-9
    p = paper_params(b1=b1, b2=b2)
    tau_eq = dyn.equilibrium_torque(p, q1_eq, q2_eq)
    # it is an equilibrium: rhs vanishes there (to rounding)
    np.testing.assert_allclose(dyn.rhs(p, (q1_eq, q2_eq, 0.0, 0.0), tau_eq), 0.0, atol=1e-12,
                               err_msg="equilibrium_torque does not hold the arm still")
    A, B = dyn.linearize(p, q1_eq, q2_eq)
    A_fd, B_fd = fd_jacobian(p, q1_eq, q2_eq, tau_eq)
    np.testing.assert_allclose(np.array(A), A_fd, rtol=1e-7, atol=1e-6, err_msg="analytic A != finite-difference A")
    np.testing.assert_allclose(np.array(B), B_fd, rtol=1e-7, atol=1e-6, err_msg="analytic B != finite-difference B")
    if b1 or b2:
        # friction must actually appear in the velocity columns (guards against a test that cannot fail)
        assert abs(A[1][1]) > 1e-3 and abs(A[3][3]) > 1e-4


def test_controllability_matrix_matches_paper_eq5():
    # reference: paper eq. (5), printed with 4 decimals
    A, B = design.linear_model()
    ctrb = design.controllability_matrix(A, B)
    assert_sig_digits(ctrb, PAPER_CTRB, zero_atol=1e-9, what="ctrb")
    nz = PAPER_CTRB != 0
    np.testing.assert_allclose(ctrb[nz], PAPER_CTRB[nz], rtol=5e-5)   # achieved max rel err ~8.5e-6
    # independent construction [B, AB, A^2B, A^3B]
    own = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(4)])
    np.testing.assert_allclose(ctrb, own, rtol=1e-14, atol=1e-12)


def test_observability_matrix_matches_paper_O():
    # reference: paper Section II.B.2, the matrix O printed below (6) (eq. (6) itself is a copy of (5), a misprint).
    # The paper's row order is [C; CA; CA^2; CA^3] with C's two rows kept together, which is also control.obsv's.
    A, _ = design.linear_model()
    obsv = design.observability_matrix(A)
    assert obsv.shape == (8, 4)
    assert_sig_digits(obsv, PAPER_O, zero_atol=1e-9, what="O")
    own = np.vstack([design.C_Y @ np.linalg.matrix_power(A, k) for k in range(4)])
    np.testing.assert_allclose(obsv, own, rtol=1e-14, atol=1e-12)


def test_controllability_and_observability_rank_4():
    # reference: paper Section II.B ("the system is controllable", "the system is observable")
    A, B = design.linear_model()
    assert np.linalg.matrix_rank(design.controllability_matrix(A, B)) == 4
    assert np.linalg.matrix_rank(design.observability_matrix(A)) == 4
    # and the paper's printed matrices too
    assert np.linalg.matrix_rank(PAPER_CTRB) == 4 and np.linalg.matrix_rank(PAPER_O) == 4


def test_energy_conserved_without_torque_and_friction():
    # reference: mechanics (no input, no friction => total energy constant); scipy DOP853, rtol = atol = 1e-12
    p = paper_params()
    s0 = (math.pi / 2 + 0.3, 0.0, 0.0, 0.0)
    sol = solve_ivp(lambda t, s: dyn.rhs(p, s, 0.0), (0.0, 4.0), s0, method="DOP853",
                    rtol=1e-12, atol=1e-12, dense_output=False, t_eval=np.linspace(0, 4, 81))
    assert sol.success
    e0 = dyn.total_energy(p, s0)
    energies = np.array([dyn.total_energy(p, s) for s in sol.y.T])
    assert np.max(np.abs(energies - e0)) <= 1e-8 * abs(e0), f"energy drift {np.max(np.abs(energies - e0)) / abs(e0):.3g}"
    # it really was a large swing (so the check exercises the nonlinear terms, including Coriolis)
    assert np.ptp(sol.y[0]) > 1.0 and np.ptp(sol.y[1]) > 1.0


def test_friction_dissipates_energy():
    # reference: mechanics, dE/dt = -b1 qd1^2 - b2 qd2^2 <= 0 with tau = 0
    p = paper_params(b1=0.01, b2=0.005)
    s0 = (math.pi / 2 + 0.3, 0.0, 0.0, 0.0)
    sol = solve_ivp(lambda t, s: dyn.rhs(p, s, 0.0), (0.0, 2.0), s0, method="DOP853",
                    rtol=1e-11, atol=1e-11, t_eval=np.linspace(0, 2, 201))
    energies = np.array([dyn.total_energy(p, s) for s in sol.y.T])
    assert np.all(np.diff(energies) <= 1e-10), "energy increased with friction and no torque"
    assert energies[-1] < energies[0] - 1e-4, "friction dissipated (almost) nothing"


def test_rk4_integrate_matches_solve_ivp():
    # reference: scipy DOP853 at rtol = atol = 1e-12; RK4 with 10 substeps of 1 ms has error ~1e-12 over 10 ms
    p = paper_params(b1=0.01, b2=0.002)
    s0 = (math.pi / 2 + 0.2, -0.1, 0.5, -1.0)
    s1 = dyn.integrate(p, s0, 0.3, 0.01, 10)
    ref = solve_ivp(lambda t, s: dyn.rhs(p, s, 0.3), (0.0, 0.01), s0, method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s1, ref.y[:, -1], rtol=0, atol=1e-9)


def kinematic_mass_matrix(q2):
    """Independent M(q) from the kinetic energy of the two links (planar, point-mass centres plus inertias I1, I2
    about the centres of mass; Spong's convention): M = sum_i m_i Jv_i' Jv_i + I_i Jw_i' Jw_i. Does not use beta1..5."""
    m1, m2, l1, lc1, lc2, I1, I2 = (TABLE2[k] for k in ("m1", "m2", "l1", "lc1", "lc2", "I1", "I2"))
    q1 = 0.37  # M does not depend on q1; any value
    Jv1 = np.array([[-lc1 * math.sin(q1), 0.0], [lc1 * math.cos(q1), 0.0]])
    Jv2 = np.array([[-l1 * math.sin(q1) - lc2 * math.sin(q1 + q2), -lc2 * math.sin(q1 + q2)],
                    [l1 * math.cos(q1) + lc2 * math.cos(q1 + q2), lc2 * math.cos(q1 + q2)]])
    Jw1, Jw2 = np.array([[1.0, 0.0]]), np.array([[1.0, 1.0]])
    return m1 * Jv1.T @ Jv1 + m2 * Jv2.T @ Jv2 + I1 * Jw1.T @ Jw1 + I2 * Jw2.T @ Jw2


def test_mass_matrix_symmetric_positive_definite_and_matches_kinematics():
    # reference: kinematic_mass_matrix above (independent); SPD by numpy eigvalsh
    p = paper_params()
    for q2 in np.linspace(-math.pi, math.pi, 73):
        M = np.array(dyn.mass_matrix(p, q2))
        assert M[0, 1] == M[1, 0], f"M not symmetric at q2 = {q2}"
        assert np.min(np.linalg.eigvalsh(M)) > 1e-3, f"M not positive definite at q2 = {q2}"
        np.testing.assert_allclose(M, kinematic_mass_matrix(q2), rtol=1e-12, atol=1e-15)


def test_gravity_is_gradient_of_potential():
    # reference: central finite differences of the potential part of total_energy (qd = 0), h = 1e-6
    p = paper_params()
    rng = np.random.default_rng(3)
    h = 1e-6
    for q1, q2 in rng.uniform(-math.pi, math.pi, size=(10, 2)):
        V = lambda a, b: dyn.total_energy(p, (a, b, 0.0, 0.0))
        grad = ((V(q1 + h, q2) - V(q1 - h, q2)) / (2 * h), (V(q1, q2 + h) - V(q1, q2 - h)) / (2 * h))
        np.testing.assert_allclose(dyn.gravity_vector(p, q1, q2), grad, rtol=0, atol=1e-8)


def test_parameter_problems():
    # reference: physical validity rules stated in the module (masses/lengths/inertias > 0, friction and g >= 0)
    assert dyn.parameter_problems(dict(dyn.PAPER_PARAMETERS, b1=0.0, b2=0.1)) == []
    assert len(dyn.parameter_problems({"m1": 0.0})) == 1
    assert len(dyn.parameter_problems({"I2": -1.0})) == 1
    assert len(dyn.parameter_problems({"b1": -0.1})) == 1
    assert len(dyn.parameter_problems({"l1": float("nan")})) == 1
    assert len(dyn.parameter_problems({"g": float("inf")})) == 1
