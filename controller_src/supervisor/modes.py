"""Which controller drives the Pendubot: the swing-up controller or the balancing one. Standard library only (runs
in the Supervisor FMU).

Balancing starts when the state enters the catch region, a level set of the balancing LQR's cost-to-go:
V(x) = x' P x <= catch_level, with x = [q1 - pi/2, qd1, q2, qd2] (angles wrapped into [-pi, pi)) and P the
Riccati solution of that LQR's design (continuous LQR: V decreases along the linear closed loop). It ends, back to
swinging up, when |q1 - pi/2| or |q2| exceeds release_angle. The two regions are far apart: the modes cannot
chatter on the edge of either.
"""
import math

from ..common.lqr import deviation
from ..common.sums import dot, is_positive_definite

SWING_UP, BALANCE = 0, 1
MODES = (SWING_UP, BALANCE)
# P of the paper's LQR (continuous, Q = diag(0.01, 0.1, 0.01, 1), R = 1, Table 2 plant at the top), by python-control
# (tests/test_swing_up.py checks it against a fresh solution)
PAPER_LQR_P = ((1164.5687467369098, 751.9378792601317, 1148.0344789501257, 699.4231841587855),
               (751.9378792601317, 485.5535313975451, 741.322509157325, 451.6489578443077),
               (1148.0344789501257, 741.322509157325, 1132.1953439301647, 689.5869714985297),
               (699.4231841587855, 451.6489578443077, 689.5869714985297, 420.16143355432166))
# the default catch level: half the largest level from which that LQR (torque limited to 1 N.m) balanced from
# every one of the sampled states on it (scenarios/sweeps/catch_region.toml; docs/design.md, "Swing-up")
CATCH_LEVEL = 0.16
RELEASE_ANGLE = math.pi / 4   # the sweeps' success criterion: beyond it the arm counts as fallen


def cost_to_go(s, P):
    """V = x' P x for the plant state s = (q1, q2, qd1, qd2); NaN for a NaN state."""
    q1, q2, qd1, qd2 = s
    x = deviation(q1, q2, qd1, qd2, wrap=True)
    return dot(x, [dot(row, x) for row in P])


def released(s, release_angle, num=None):
    """True when an angle is beyond release_angle from upright (or NaN: nothing balances a NaN state); num=numpy for
    arrays of runs."""
    dq1, _, dq2, _ = deviation(*s, wrap=True)   # in the paper's order [q1 - pi/2, qd1, q2, qd2]
    if num is None:
        return not (abs(dq1) <= release_angle and abs(dq2) <= release_angle)
    return ~((abs(dq1) <= release_angle) & (abs(dq2) <= release_angle))


def next_mode(mode, s, P, catch_level, release_angle, num=None):
    """The mode for the state s, coming from `mode` (every comparison with NaN is false: no catch); num=numpy for
    arrays of runs (each run's mode from its own)."""
    if num is None:
        if mode == SWING_UP:
            return BALANCE if cost_to_go(s, P) <= catch_level else SWING_UP
        return SWING_UP if released(s, release_angle) else BALANCE
    caught = num.where(cost_to_go(s, P) <= catch_level, BALANCE, SWING_UP)
    return num.where(mode == SWING_UP, caught, num.where(released(s, release_angle, num), SWING_UP, BALANCE))


def region_problems(P, catch_level, release_angle):
    """Messages for a catch or release region that cannot work; empty when they are valid."""
    problems = []
    flat = [v for row in P for v in row]
    if not all(math.isfinite(v) for v in flat):
        problems.append("P has a non-finite entry; give the Riccati solution of the balancing LQR's design")
    elif any(P[i][j] != P[j][i] for i in range(4) for j in range(i)):
        problems.append("P is not symmetric; give the Riccati solution of the balancing LQR's design")
    elif not is_positive_definite(P):
        problems.append("P is not positive definite; give the Riccati solution of the balancing LQR's design (it is)")
    for name, value in (("catch_level", catch_level), ("release_angle", release_angle)):
        if not (math.isfinite(value) and value > 0.0):
            problems.append(f"parameter {name} = {value} must be a positive number")
    if not problems and release_angle >= math.pi:
        problems.append(f"release_angle = {release_angle} must be below pi (the angles are wrapped into "
                        f"[-pi, pi))")
    return problems
