"""The NoiseSource component: y_i = u_i + v_i, v_i ~ N(0, variance_i), one new sample per step (noise)."""
from ...fmu_runtime.component import Component, integer, is_number, number_list, real
from . import noise

CHANNELS = 4
INPUTS = tuple(f"u{i}" for i in range(1, CHANNELS + 1))
VARIANCES = tuple(f"variance{i}" for i in range(1, CHANNELS + 1))


class NoiseSource(Component):
    description = ("Additive Gaussian noise on four channels: y_i = u_i + v_i with v_i ~ N(0, variance_i); one new "
                   "independent sample per communication step, held over it; seeded, reproducible.")
    VARIABLES = (
        *(real(name, 0.0, "input", f"signal of channel {i}") for i, name in enumerate(INPUTS, start=1)),
        *(real(f"y{i}", 0.0, "output", f"u{i} plus the noise sample held over the current step", depends_on=(f"u{i}",))
          for i in range(1, CHANNELS + 1)),
        *(real(name, 0.0, "parameter", f"variance of the noise on channel {i} (signal unit squared)", minimum=0.0)
          for i, name in enumerate(VARIANCES, start=1)),
        integer("seed", 1, "parameter", "seed of the random generator; the same seed gives the same samples",
                variability="fixed"),
    )

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.generator = None
        self.current = (0.0,) * CHANNELS

    def new_generator(self, seed):
        """The source of standard normals for `seed` (the batch engine gives one that holds every run's draws)."""
        return noise.GaussianNoise(int(seed), CHANNELS)

    def draw(self):
        """The next sample, held over the coming step (a tunable variance change applies from the next one on)."""
        sqrt = self.trig.sqrt
        z = self.generator.standard_normals(CHANNELS)
        self.current = tuple(zi * sqrt(v) for zi, v in zip(z, self.floats(VARIANCES)))

    def output(self, name):
        i = int(name[1:]) - 1
        return getattr(self.v, INPUTS[i]) + self.current[i]

    def problems(self):
        return noise.variance_problems(self.floats(VARIANCES))

    def start(self):
        self.generator = self.new_generator(self.v.seed)
        self.draw()   # the sample held over [t0, t0 + h]

    def advance(self, t, h):
        self.draw()
        return ()

    def save(self):
        generator = self.generator or noise.GaussianNoise(1, CHANNELS)   # before initialization: not used
        return {"rng": generator.get_state()["rng"], "current": list(self.current)}

    def load(self, state):
        # random.setstate checks the generator words but not gauss_next; check the shape before touching anything
        if not (isinstance(state, dict) and sorted(state) == ["current", "rng"] and isinstance(state["rng"], list)
                and len(state["rng"]) == 3 and isinstance(state["rng"][1], list)
                and (state["rng"][2] is None or is_number(state["rng"][2]))):
            raise ValueError(f"the noise generator state {state!r:.60} is malformed")
        current = number_list(state["current"], CHANNELS, "the held noise sample")
        generator = noise.GaussianNoise(1, CHANNELS)
        generator.set_state(state)
        self.generator, self.current = generator, tuple(current)
