"""Gaussian measurement noise: one independent draw per channel and communication step, from a seeded generator.

Standard library only (runs in the NoiseSource FMU). random.Random (Mersenne Twister, seeded from an integer)
gives the same sequence for the same seed on every machine and process.
"""
import math
import random


class GaussianNoise:
    """Zero-mean Gaussian samples; `draw(variances)` makes the next sample vector (one per channel) current.

    Every channel consumes one generator draw per step, also at zero variance, so changing one channel's
    variance never shifts the others' sequences.
    """

    def __init__(self, seed, channels):
        self._rng = random.Random(seed)
        self.current = tuple(0.0 for _ in range(channels))

    def draw(self, variances):
        self.current = tuple(z * math.sqrt(v) for z, v in zip(self.standard_normals(len(variances)), variances))
        return self.current

    def standard_normals(self, count):
        """The next `count` standard-normal numbers of the generator, in the order draw() uses them (channel by
        channel, draw by draw); the batch engine takes a whole run's draws at once and scales them the same way."""
        gauss = self._rng.gauss
        return [gauss(0.0, 1.0) for _ in range(count)]

    def get_state(self):
        """JSON-friendly snapshot: the generator state and the held sample."""
        version, internal, gauss_next = self._rng.getstate()
        return {"rng": [version, list(internal), gauss_next], "current": list(self.current)}

    def set_state(self, state):
        version, internal, gauss_next = state["rng"]
        self._rng.setstate((version, tuple(internal), gauss_next))
        self.current = tuple(state["current"])


def variance_problems(variances):
    return [f"variance{i + 1} = {v} must be a finite number >= 0" for i, v in enumerate(variances)
            if not (math.isfinite(v) and v >= 0.0)]
