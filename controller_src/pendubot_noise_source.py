"""NoiseSource FMU: thin FMI adapter over pendubot_noise. y_i = u_i + v_i, v_i ~ N(0, variance_i), held per step."""
from .runtime import GuardedSlave as Fmi2Slave  # pythonfmu's loader wants the literal "(Fmi2Slave)"
from .runtime import is_number, nonfinite_inputs, number_list
from . import pendubot_noise as noise

CHANNELS = 4


class NoiseSource(Fmi2Slave):
    description = ("Additive Gaussian noise on four channels: y_i = u_i + v_i with v_i ~ N(0, variance_i); one new "
                   "independent sample per communication step, held over it; seeded, reproducible.")
    author = "Pendubot LQG component set"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i in range(1, CHANNELS + 1):
            self.real(f"u{i}", 0.0, "input", f"signal of channel {i}")
        for i in range(1, CHANNELS + 1):
            self.real(f"y{i}", 0.0, "output", f"u{i} plus the noise sample held over the current step",
                      getter=self._output_getter(i - 1), depends_on=(f"u{i}",))
        for i in range(1, CHANNELS + 1):
            self.real(f"variance{i}", 0.0, "parameter", f"variance of the noise on channel {i} (signal unit squared)",
                      minimum=0.0)
        self.integer("seed", 1, "parameter", "seed of the random generator; the same seed gives the same samples",
                     variability="fixed")
        self._noise = noise.GaussianNoise(1, CHANNELS)
        self.refresh_outputs()

    def _variances(self):
        return [float(getattr(self, f"variance{i}")) for i in range(1, CHANNELS + 1)]

    def _output_getter(self, index):
        return lambda: getattr(self, f"u{index + 1}") + self._noise.current[index]

    def parameter_problems(self):
        return noise.variance_problems(self._variances())

    def initialize_state(self):
        self._noise = noise.GaussianNoise(int(self.seed), CHANNELS)
        self._noise.draw(self._variances())  # the sample held over [t0, t0 + h]

    def input_problems(self):
        return nonfinite_inputs(self, [f"u{i}" for i in range(1, CHANNELS + 1)])

    def advance(self, t, h):
        self._noise.draw(self._variances())  # a tunable variance change applies from the next sample on

    def internal_state(self):
        return self._noise.get_state()

    def restore_internal_state(self, state):
        # random.setstate checks the generator words but not gauss_next; check the shape before touching anything
        if not (isinstance(state, dict) and sorted(state) == ["current", "rng"] and isinstance(state["rng"], list)
                and len(state["rng"]) == 3 and isinstance(state["rng"][1], list)
                and (state["rng"][2] is None or is_number(state["rng"][2]))):
            raise ValueError(f"the noise generator state {state!r:.60} is malformed")
        number_list(state["current"], CHANNELS, "the held noise sample")
        self._noise.set_state(state)
