"""Why the paper's LQG balances less often than the LQR on noisy states: the linear picture (docs/design.md).

    .venv/bin/python tools/linear_lqg_analysis.py [--variance 0.001]

On the paper's plant linearized at the top (ZOH at 0.01 s), with white measurement noise of the given variance on
each measured state, prints
- the open-loop modes and how strongly the torque reaches each (left eigenvector . B, eigenvectors of unit length);
- for the LQR on four noisy states and for LQGs (the Kalman filter on two angles, or on all four states), the
  stationary standard deviation of q1 and q2, their correlation, the RMS torque and the closed-loop poles;
- the smallest stationary std of q1 any LQR weighting reaches with the filter on the two angles (cheap control on
  the angles: Q = diag(w, 0, w, 0) + 1e-6 I, R = 1, w from 0.01 up to 1e6, as long as the sampled loop is stable).
Stationary covariances come from the discrete Lyapunov equation of the closed loop (state and a-priori estimate).
"""
import argparse

import numpy as np
import scipy.linalg

from pendubot.design import lqg as design
from pendubot.model import paper


def lqr_noisy(Ad, Bd, K, variance):
    """Closed loop x+ = (Ad - Bd K) x - Bd K v, v ~ N(0, variance I4): (state covariance, torque variance)."""
    F, G = Ad - Bd @ K, -Bd @ K
    S = scipy.linalg.solve_discrete_lyapunov(F, variance * G @ G.T)
    return S, (K @ (S + variance * np.eye(4)) @ K.T).item(), F


def lqg(Ad, Bd, K, M, C, variance):
    """Closed loop of the plant and the filter (state z = [x, x(k|k-1)]), u = -K x(k|k): (x covariance, torque
    variance, closed-loop matrix)."""
    m = C.shape[0]
    post_x, post_p = M @ C, np.eye(4) - M @ C      # x(k|k) = M C x + (I - M C) x(k|k-1) + M v
    F = np.block([[Ad - Bd @ K @ post_x, -Bd @ K @ post_p], [(Ad - Bd @ K) @ post_x, (Ad - Bd @ K) @ post_p]])
    G = np.vstack([-Bd @ K @ M, (Ad - Bd @ K) @ M])
    S = scipy.linalg.solve_discrete_lyapunov(F, variance * G @ G.T)
    H = -K @ np.hstack([post_x, post_p])
    torque = (H @ S @ H.T + variance * (K @ M) @ (K @ M).T).item()
    return S[:4, :4], torque, F


def steady_gain(Ad, C, Qn, Rn):
    return design.DiscreteKalmanDesign(Ad, Qn, Rn, C).M


def describe(name, S, torque, F, ts):
    sd = np.sqrt(np.diag(S))
    poles = np.sort_complex(np.log(np.linalg.eigvals(F).astype(complex)) / ts)
    slow = poles[np.argsort(-poles.real)][:3]
    print(f"{name:48s} std q1 {sd[0]:.3f} rad, q2 {sd[2]:.3f} rad, corr(q1, q2) {S[0, 2] / (sd[0] * sd[2]):+.4f}, "
          f"RMS torque {np.sqrt(torque):.3f} N.m; slowest poles {np.round(slow, 3)}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variance", type=float, default=1e-3)
    args = parser.parse_args(argv)
    v, ts = args.variance, paper.TS_S
    A, B = design.linear_model()
    Ad, Bd = design.discretize_zoh(A, B, ts)
    lam, left = np.linalg.eig(A.T)
    print("open-loop modes (1/s) and the torque's reach |w' B| (w: unit left eigenvector):")
    for i in np.argsort(lam.real):
        print(f"  {lam[i].real:+.4f}: {abs(left[:, i] @ B[:, 0]):.3f}")
    K_paper = design.lqr_gain(A, B)
    K_tuned = design.lqr_gain(A, B, np.diag([0.3, 0.1, 0.3, 1.0]), np.array([[1.0]]))
    C2, C4 = design.C_Y, design.C_WITH_VELOCITIES
    M_paper = steady_gain(Ad, C2, paper.PAPER_QN, paper.PAPER_RN_FOR_L)
    print(f"\nstationary, measurement noise variance {v:g} per measured state:")
    describe("LQR on four noisy states, paper's K", *lqr_noisy(Ad, Bd, K_paper, v), ts)
    describe("LQG, two angles, paper's K and filter", *lqg(Ad, Bd, K_paper, M_paper, C2, v), ts)
    M4 = steady_gain(Ad, C4, paper.PAPER_QN, 1e-3 * np.eye(4))
    describe("LQG, four states, paper's K and Qn", *lqg(Ad, Bd, K_paper, M4, C4, v), ts)
    M_tuned = steady_gain(Ad, C4, 1e-5 * np.eye(4), 1e-3 * np.eye(4))
    describe("LQG, four states, tuned (lqg_tuned_linear.toml)", *lqg(Ad, Bd, K_tuned, M_tuned, C4, v), ts)
    best = None
    for w in 10.0 ** np.arange(-2, 7):
        K = design.lqr_gain(A, B, np.diag([w, 0, w, 0]) + 1e-6 * np.eye(4), np.array([[1.0]]))
        S, torque, F = lqg(Ad, Bd, K, M_paper, C2, v)
        if max(abs(np.linalg.eigvals(F))) >= 1.0:   # so high a gain that the sampled loop is unstable
            continue
        if best is None or S[0, 0] < best[1][0, 0]:
            best = (w, S, torque, F)
    describe(f"LQG, two angles, paper's filter, Q angles {best[0]:g}", *best[1:], ts)


if __name__ == "__main__":
    main()
