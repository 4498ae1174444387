"""LQR state feedback about an operating point, with torque saturation. Standard library only (runs in the LqrGain FMU).

tau = -K (x - x_op), x = [q1, qd1, q2, qd2], x_op = [q1_op, 0, q2_op, 0], then clipped to [-tau_max, tau_max].
With wrap, the angle deviations are taken into [-pi, pi): for a plant that may have turned over (a swing-up).
"""
import math

from .sums import bounded, dot

# The paper's printed gain (Section III); control law u = -K x.
PAPER_K = (-59.8531, -38.7811, -59.8290, -37.1507)


TWO_PI = 2.0 * math.pi


def wrapped(angle):
    """angle taken into [-pi, pi) (a float, or an array of runs: % is the same floored remainder in numpy, bit for
    bit); NaN and inf give NaN."""
    return (angle + math.pi) % TWO_PI - math.pi


def deviation(q1, q2, qd1, qd2, q1_op=math.pi / 2, q2_op=0.0, wrap=False):
    """State deviation in the paper's ordering [q1 - q1_op, qd1, q2 - q2_op, qd2], the angles wrapped if asked."""
    if wrap:
        return (wrapped(q1 - q1_op), qd1, wrapped(q2 - q2_op), qd2)
    return (q1 - q1_op, qd1, q2 - q2_op, qd2)


# (name, unit, text) of the state a state-feedback component takes: the FMU adapters' inputs
STATE_INPUTS = (("q1", "rad", "angle of link 1 from the horizontal (measured or estimated)"),
                ("q2", "rad", "angle of link 2 relative to link 1"),
                ("qd1", "rad/s", "angular velocity of link 1"),
                ("qd2", "rad/s", "angular velocity of link 2 relative to link 1"))


def saturate(value, limit, num=None):
    """value clipped to [-limit, limit], NaN kept; num=numpy clips an array of runs elementwise (the batch engine)."""
    return bounded(value, -limit, limit, num)


def lqr_torque(K, x_dev, tau_max, num=None):
    """K and x_dev: floats, or arrays across runs (then num=numpy)."""
    return saturate(-dot(K, x_dev), tau_max, num)
