"""Sums the controller-side plain modules share (kalman, lqr, the supervisor's modes, adaptive_kalman): the dot
product, a Cholesky test and a bound that keeps NaN. Standard library only (bundled in the FMUs whose modules use
them)."""
import math


def dot(a, b):
    """Sum of products, added left to right from 0.0: the same bits on every Python (sum() of floats is
    compensated since Python 3.12, so its last bits depend on the interpreter version)."""
    total = 0.0
    for x, y in zip(a, b):
        total += x * y
    return total


def is_positive_definite(a):
    """Cholesky test; a must be symmetric."""
    n = len(a)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = a[i][j] - dot(low[i][:j], low[j][:j])
            if i == j:
                if not s > 0.0:
                    return False
                low[i][i] = math.sqrt(s)
            else:
                low[i][j] = s / low[j][j]
    return True


def bounded(v, low, high, num=None):
    """v kept within [low, high]; num=numpy for an array of runs. A NaN stays NaN: a bad value must not come out as
    a bound (a full torque, an edge of a range)."""
    if num is None:
        return low if v < low else high if v > high else v
    return num.maximum(low, num.minimum(high, v))
