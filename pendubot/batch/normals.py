"""A run's standard normals as the NoiseSource FMU draws them, made with numpy.

The FMU calls random.Random(seed).gauss(0.0, 1.0) once per channel and draw (controller_src/noise.py).
Here the same Mersenne Twister state goes into numpy's MT19937, whose random_sample gives the same doubles as
random(), and gauss's Box-Muller pair (Lib/random.py, the same on Python 3.11 to 3.13) is applied elementwise:
x = 2 pi u1, r = sqrt(-2 log(1 - u2)), then r cos x and r sin x, each as 0.0 + z * 1.0. About 4 times faster than
the generator's own loop (0.27 against about 1 ms for a 4 s run's 1604 draws). Once per process it is checked against that loop for several seeds (every bit); if they
differ (another Python's gauss, another numpy's log), the loop is used.
"""
import math
import random
from functools import lru_cache

import numpy as np

from pendubot.sources.noise import GaussianNoise

TWOPI = 2.0 * math.pi   # random.TWOPI


def standard_normals(seed, count):
    """The first `count` gauss(0.0, 1.0) numbers of random.Random(seed), as a float64 array."""
    if fast_path_agrees():
        return _numpy_normals(seed, count)
    return np.array(GaussianNoise(seed, 0).standard_normals(count), dtype=np.float64)


def _numpy_normals(seed, count):
    version, internal, gauss_next = random.Random(seed).getstate()
    generator = np.random.RandomState()
    generator.set_state(("MT19937", np.array(internal[:-1], dtype=np.uint32), internal[-1]))
    pairs = (count + 1) // 2
    u = generator.random_sample(2 * pairs)
    x2pi = u[0::2] * TWOPI
    g2rad = np.sqrt(-2.0 * np.log(1.0 - u[1::2]))
    z = np.empty(2 * pairs)
    z[0::2] = np.cos(x2pi) * g2rad
    z[1::2] = np.sin(x2pi) * g2rad
    return 0.0 + z[:count] * 1.0


@lru_cache(maxsize=1)
def fast_path_agrees():
    for seed in (0, 1, 7, 2026, 2 ** 31 - 1, 12345678901234):
        loop = np.array(GaussianNoise(seed, 0).standard_normals(4001), dtype=np.float64)
        if not np.array_equal(loop.view(np.uint64), _numpy_normals(seed, 4001).view(np.uint64)):
            return False
    return True
