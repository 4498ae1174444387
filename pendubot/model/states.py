"""The Pendubot's states, in the two orders in use, and the upright operating point.

The plant (dynamics and the PendubotPlant FMU) orders its state (q1, q2, qd1, qd2); the
paper's linear model, K, L and the Kalman filter order it x = [q1, qd1, q2, qd2]. Angles: q1 from the horizontal,
q2 relative to link 1; upright is q1 = pi/2, q2 = 0.
"""
import math

PLANT_ORDER = ("q1", "q2", "qd1", "qd2")     # the plant's state and output order
PAPER_ORDER = ("q1", "qd1", "q2", "qd2")     # x of the paper's A, B, K, L and of the Kalman filter
UPRIGHT = {"q1": math.pi / 2, "q2": 0.0, "qd1": 0.0, "qd2": 0.0}
MEASURED_CHANNELS = {"q1": "y1", "q2": "y2", "qd1": "y3", "qd2": "y4"}  # the NoiseSource channel of each state
BALANCE_LIMIT_RAD = math.pi / 4    # default: a run stays balanced while |q1 - pi/2| and |q2| stay below this


def to_paper_order(state):
    """(q1, q2, qd1, qd2) -> [q1, qd1, q2, qd2]."""
    q1, q2, qd1, qd2 = state
    return [q1, qd1, q2, qd2]


def to_plant_order(x):
    """[q1, qd1, q2, qd2] -> (q1, q2, qd1, qd2)."""
    q1, qd1, q2, qd2 = x
    return (q1, q2, qd1, qd2)
