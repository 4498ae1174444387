"""Sums the controller-side plain modules share (pendubot_kalman, pendubot_lqr). Standard library only (bundled in
the KalmanEstimator and LqrGain FMUs)."""


def dot(a, b):
    """Sum of products, added left to right from 0.0: the same bits on every Python (sum() of floats is
    compensated since Python 3.12, so its last bits depend on the interpreter version)."""
    total = 0.0
    for x, y in zip(a, b):
        total += x * y
    return total
