"""Which controller drives the Pendubot: the swing-up controller or the balancing one. Standard library only (runs
in the Supervisor FMU).

Balancing starts when the state enters the catch region: |q1 - pi/2| <= catch_angle and |q2| <= catch_angle
(angles wrapped into [-pi, pi)) and |qd1|, |qd2| <= catch_rate. It ends, back to swinging up, when |q1 - pi/2| or
|q2| exceeds release_angle. With release_angle above catch_angle the switch has hysteresis: a state near the edge
of the catch region cannot make the modes chatter.
"""
import math

from .pendubot_lqr import wrapped

SWING_UP, BALANCE = 0, 1
MODES = (SWING_UP, BALANCE)
# the default catch region: half the offsets from which the noise-free LQR with the paper's K balances (+-0.03 rad
# in q1 and in q2 at rest, scenarios/sweeps/region_of_attraction.toml), and a rate bound with that margin
CATCH_ANGLE, CATCH_RATE = 0.015, 0.15
RELEASE_ANGLE = math.pi / 4   # the sweeps' success criterion: beyond it the arm counts as fallen


def in_catch_region(s, catch_angle, catch_rate):
    """s = (q1, q2, qd1, qd2). False for a NaN anywhere (every comparison with NaN is false)."""
    q1, q2, qd1, qd2 = s
    return (abs(wrapped(q1 - math.pi / 2)) <= catch_angle and abs(wrapped(q2)) <= catch_angle
            and abs(qd1) <= catch_rate and abs(qd2) <= catch_rate)


def released(s, release_angle):
    """True when an angle is beyond release_angle from upright (or NaN: nothing balances a NaN state)."""
    q1, q2 = s[0], s[1]
    return not (abs(wrapped(q1 - math.pi / 2)) <= release_angle and abs(wrapped(q2)) <= release_angle)


def next_mode(mode, s, catch_angle, catch_rate, release_angle):
    """The mode for the state s, coming from `mode`."""
    if mode == SWING_UP:
        return BALANCE if in_catch_region(s, catch_angle, catch_rate) else SWING_UP
    return SWING_UP if released(s, release_angle) else BALANCE


def region_problems(catch_angle, catch_rate, release_angle):
    """Messages for a catch or release region that cannot work; empty when they are valid."""
    problems = []
    for name, value in (("catch_angle", catch_angle), ("catch_rate", catch_rate), ("release_angle", release_angle)):
        if not (math.isfinite(value) and value > 0.0):
            problems.append(f"parameter {name} = {value} must be a positive number")
    if not problems and not release_angle > catch_angle:
        problems.append(f"release_angle = {release_angle} must be larger than catch_angle = {catch_angle} (the "
                        f"hysteresis that keeps the modes from chattering)")
    if not problems and release_angle >= math.pi:
        problems.append(f"release_angle = {release_angle} must be below pi (the angles are wrapped into "
                        f"[-pi, pi))")
    return problems
