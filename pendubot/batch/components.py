"""The FMUs of this project as batch components: each holds one value per run (a float or int when every run
has the same, else a numpy array across runs) and runs its FMU's own plain modules on them, with numpy for the
elementwise functions. They mirror the FMU adapters (plant_src/, controller_src/): the same outputs, the same
order of operations, the same checks. Parameter checks are the adapters' own: a scalar instance of the adapter
class judges each distinct set of values (`Judge`).

A component's step returns the runs whose step the FMU would refuse (a non-finite input or result): the batch
master marks them failed and the others go on."""
from importlib import import_module

import numpy as np

from pendubot import tempdirs
from pendubot.sources import pendubot_adaptive_kalman as akf
from pendubot.sources import pendubot_ekf as ekf
from pendubot.sources import pendubot_kalman as kf
from pendubot.sources import pendubot_lqr as lqr
from pendubot.batch.normals import standard_normals
from pendubot.build.bundle import SOURCES
from pendubot.sources import pendubot_dynamics as dyn


def uniform(values):
    """One value for all runs when they are all equal (and of one type), else an array across runs (float64 for
    floats, int64 for ints)."""
    first = values[0]
    if all(v == first and type(v) is type(first) for v in values):
        return first
    return np.array(values)


def nonfinite(*values):
    """Runs where any of the values is not finite (False for all when every value is a finite scalar)."""
    bad = False
    for v in values:
        bad = bad | ~np.isfinite(v)
    return bad


class Judge:
    """The FMU adapter's parameter_problems on one run's values: a scalar instance of the adapter class, imported
    from the checkout (the FMU bundles the same files; pendubot.batch.support checks that), with the run's values
    set as the FMU's setters would set them. Results are kept per distinct set of values."""

    _resources = None

    def __init__(self, model):
        source = SOURCES[model]
        module = import_module(source.adapter_module)
        if Judge._resources is None:   # the adapters want a resources folder; they put nothing in it
            Judge._resources = tempdirs.mkdtemp("judge")
        self.slave = getattr(module, model)(instance_name=f"batch-judge-{model}", resources=Judge._resources)
        self.cache = {}

    def problems(self, values):
        key = tuple(sorted(values.items()))
        if key not in self.cache:
            for name, value in values.items():
                setattr(self.slave, name, value)
            self.cache[key] = self.slave.parameter_problems()
        return self.cache[key]


def lumped_parameters(component):
    """A component's model parameters (m1 .. b2) as the lumped constants of each run, computed on floats as the FMU
    computes them, then put side by side."""
    names = dyn.MODEL_PARAMETERS
    runs = range(component.runs) if any(isinstance(component.v[n], np.ndarray) for n in names) else [0]
    per_run = [dyn.PendubotParameters(*(values[n] for n in names)) for values in map(component.run_values, runs)]
    return _side_by_side(per_run, ("beta1", "beta2", "beta3", "beta4", "beta5", "g", "b1", "b2"))


class BatchComponent:
    """Values of one FMU's inputs and parameters across `runs` runs, and its outputs computed from them."""

    model = None

    def __init__(self, instance, runs, draws):
        self.instance, self.runs, self.draws = instance, runs, draws
        self.v = {}
        for var in instance.description.modelVariables:
            if var.causality in ("parameter", "input"):
                self.v[var.name] = int(var.start) if var.type == "Integer" else float(var.start)
        self.parameters = [n for n, var in instance.variables.items() if var.causality == "parameter"]
        self.judge = Judge(self.model)
        self.dirty = False

    def set(self, name, value):
        self.v[name] = value
        if name in self.parameters:
            self.dirty = True

    def get(self, name):
        return self.v[name] if name in self.v else self.output(name)

    def output(self, name):
        raise NotImplementedError

    def run_values(self, r):
        """Run r's parameter values as scalars, as the FMU holds them."""
        return {n: (self.v[n][r].item() if isinstance(self.v[n], np.ndarray) else self.v[n]) for n in self.parameters}

    def refused(self):
        """Runs whose parameters the FMU's parameter_problems refuses (a bool array)."""
        varying = any(isinstance(self.v[n], np.ndarray) for n in self.parameters)
        if not varying:
            return np.full(self.runs, bool(self.judge.problems(self.run_values(0))))
        return np.array([bool(self.judge.problems(self.run_values(r))) for r in range(self.runs)])

    def initialize(self):
        """exitInitializationMode: returns the runs the FMU refuses."""
        self.dirty = False
        refused = self.refused()
        self.start()
        return refused

    def step(self, t, h):
        """doStep over [t, t + h]: returns the runs the FMU would refuse."""
        refused = False
        if self.dirty:   # a tunable parameter was set (an event): checked and taken up at this doStep, as the FMU
            self.dirty = False
            refused = self.refused()
            self.retune()
        return refused | self.advance(t, h)

    def start(self):
        pass

    def retune(self):
        pass

    def advance(self, t, h):
        raise NotImplementedError

    def integer(self, name):
        value = self.v[name]
        if isinstance(value, np.ndarray):
            raise ValueError(f"{self.instance.name}.{name} differs between the runs of one batch; group runs by it")
        return int(value)


class BatchPlant(BatchComponent):
    model = "PendubotPlant"
    STATE = ("q1", "q2", "qd1", "qd2")

    def start(self):
        self.s = tuple(np.broadcast_to(np.asarray(self.v[f"{n}_0"], dtype=np.float64), (self.runs,)).copy()
                       for n in self.STATE)
        self._p = None

    def set(self, name, value):
        super().set(name, value)
        if name in dyn.MODEL_PARAMETERS:
            self._p = None   # the FMU reads its parameters whenever it computes (energy at once, motion at doStep)

    @property
    def p(self):
        if self._p is None:
            self._p = lumped_parameters(self)
        return self._p

    def output(self, name):
        if name == "energy":
            return dyn.total_energy(self.p, self.s, np)
        return self.s[self.STATE.index(name)]

    def advance(self, t, h):
        tau = self.v["tau"]
        bad = nonfinite(tau)
        self.s = dyn.integrate(self.p, self.s, dyn.clipped_torque(tau, self.v["tau_max"], np), h,
                               self.integer("substeps"), np)
        return bad | nonfinite(*self.s)


class BatchNoise(BatchComponent):
    model = "NoiseSource"
    CHANNELS = 4

    def start(self):
        seeds = self.v["seed"]
        seeds = [int(s) for s in seeds] if isinstance(seeds, np.ndarray) else [seeds] * self.runs
        by_seed = {}
        for seed in seeds:   # runs with the same seed have the same draws
            if seed not in by_seed:
                z = standard_normals(seed, self.CHANNELS * self.draws)   # as GaussianNoise(seed).draw takes them
                by_seed[seed] = z.reshape(self.draws, self.CHANNELS)
        # z[j, i, r]: the j-th draw of channel i in run r
        self.z = np.ascontiguousarray(np.stack([by_seed[s] for s in seeds], axis=-1))
        self.drawn = 0
        self.draw()

    def draw(self):
        z = self.z[self.drawn]
        self.current = [z[i] * np.sqrt(self.v[f"variance{i + 1}"]) for i in range(self.CHANNELS)]
        self.drawn += 1

    def output(self, name):
        i = int(name[1:]) - 1
        return self.v[f"u{i + 1}"] + self.current[i]

    def advance(self, t, h):
        bad = nonfinite(*(self.v[f"u{i}"] for i in range(1, self.CHANNELS + 1)))
        self.draw()
        return bad


class BatchEstimator(BatchComponent):
    """What the estimators share, as their FMUs do (pendubot_estimator_slave)."""
    STATE = ("q1", "qd1", "q2", "qd2")

    def matrix(self, key):
        rows, cols = self.MATRICES[key]
        names = [[f"{key}_{i + 1}{j + 1}" if cols > 1 else f"{key}_{i + 1}" for j in range(cols)] for i in range(rows)]
        return [[self.v[n] for n in row] for row in names]   # entries may differ between runs (arrays)

    def offsets(self):
        return 0.0, 0.0

    def measured_rn(self):
        return kf.measured_block(self.matrix("Rn"), self.sensors)

    def start(self):
        v = self.v
        q1_op, q2_op = self.offsets()
        x0 = [v["q1_0"] - q1_op, v["qd1_0"], v["q2_0"] - q2_op, v["qd2_0"]]
        self.sensors = self.integer("sensors")
        self.filter = self.new_filter(x0)
        self.form = kf.FORMS[self.integer("form")]
        self.estimate = None

    def measurement(self):
        """y as the filter takes it, as the FMU's measurement()."""
        v = self.v
        q1_op, q2_op = self.offsets()
        y = [v["y1"] - q1_op, v["y2"] - q2_op]
        return y + [v["y3"], v["y4"]] if self.sensors == 4 else y

    def set(self, name, value):
        super().set(name, value)
        self.estimate = None

    def output(self, name):
        if name.startswith("var_"):
            P = self.filter.covariance(self.form)
            return P[self.STATE.index(name[4:])][self.STATE.index(name[4:])]
        if self.estimate is None:
            q1_op, q2_op = self.offsets()
            x = self.filter.estimate(self.measurement(), self.form)
            self.estimate = (x[0] + q1_op, x[1], x[2] + q2_op, x[3], *x[4:])
        return self.estimate[self.STATE.index(name)]

    def advance(self, t, h):
        v = self.v
        bad = nonfinite(v["y1"], v["y2"], v["y3"], v["y4"], v["u"])
        with np.errstate(all="ignore"):   # a run whose estimate overflows is refused, as the FMU refuses it
            self.step_filter(self.measurement(), v["u"], h)
        self.estimate = None
        f = self.filter   # as the FMU: the covariance is checked when it is current (see its advance)
        covariance = [p for row in f.P for p in row] if f.covariance_is_current() else []
        return bad | nonfinite(*f.x, *covariance)


class BatchKalman(BatchEstimator):
    model = "KalmanEstimator"
    MATRICES = {"Ad": (4, 4), "Bd": (4, 1), "Qn": (4, 4), "Rn": (4, 4), "M": (4, 4), "P0": (4, 4)}

    def offsets(self):
        return self.v["q1_op"], self.v["q2_op"]

    def blocks(self):
        return kf.sensor_blocks(self.matrix("Rn"), self.matrix("M"), self.sensors)

    def new_filter(self, x0):
        Rn, M = self.blocks()
        return kf.DiscreteKalmanFilter(self.matrix("Ad"), self.matrix("Bd"), self.matrix("Qn"), Rn, x0,
                                       self.matrix("P0"), M=M, gain_mode=kf.GAIN_MODES[self.integer("gain_mode")])

    def retune(self):
        self.filter.set_model(self.matrix("Ad"), self.matrix("Bd"), self.matrix("Qn"), *self.blocks())
        self.estimate = None

    def step_filter(self, y, u, h):
        self.filter.step(y, u)


class BatchExtendedKalman(BatchEstimator):
    model = "ExtendedKalmanEstimator"
    MATRICES = {"Qn": (4, 4), "Rn": (4, 4), "P0": (4, 4)}

    def new_filter(self, x0):
        return ekf.ExtendedKalmanFilter(lumped_parameters(self), self.matrix("Qn"), self.measured_rn(), x0,
                                        self.matrix("P0"), self.integer("substeps"), np)

    def retune(self):
        self.filter.set_model(lumped_parameters(self), self.matrix("Qn"), self.measured_rn())
        self.estimate = None

    def step_filter(self, y, u, h):
        self.filter.step(y, u, h)


class BatchAdaptiveKalman(BatchEstimator):
    model = "AdaptiveKalmanEstimator"
    MATRICES = {"Qn": (4, 4), "Rn": (4, 4), "P0": (4, 4)}
    MASSES = ("m1_est", "m2_est")

    def offsets(self):
        return np.pi / 2, 0.0

    def model_values(self):
        return {name: self.v[name] for name in dyn.MODEL_PARAMETERS}

    def new_filter(self, x0):
        v = self.v
        return akf.AdaptiveKalmanFilter(self.model_values(), self.matrix("Qn"), self.measured_rn(), x0 + [1.0, 1.0],
                                        self.matrix("P0"), v["mass_std"], v["mass_walk"], v["mass_range"], np)

    def retune(self):
        v = self.v
        self.filter.set_model(self.model_values(), self.matrix("Qn"), self.measured_rn(), v["mass_walk"],
                              v["mass_range"])
        self.estimate = None

    def output(self, name):
        if name in self.MASSES:
            index = self.MASSES.index(name)
            self.output("q1")   # computes the estimate
            return self.v[f"m{index + 1}"] * self.estimate[4 + index]
        return super().output(name)

    def step_filter(self, y, u, h):
        self.filter.step(y, u, h)


class BatchLqr(BatchComponent):
    model = "LqrGain"

    def output(self, name):
        v = self.v
        x = lqr.deviation(v["q1"], v["q2"], v["qd1"], v["qd2"], v["q1_op"], v["q2_op"], self.integer("wrap_angles") == 1)
        return lqr.lqr_torque([v["K1"], v["K2"], v["K3"], v["K4"]], x, v["tau_max"], np)

    def advance(self, t, h):
        v = self.v
        return nonfinite(v["q1"], v["q2"], v["qd1"], v["qd2"])


COMPONENTS = {cls.model: cls for cls in (BatchPlant, BatchNoise, BatchKalman, BatchExtendedKalman,
                                         BatchAdaptiveKalman, BatchLqr)}


class _Values:
    pass


def _side_by_side(objects, names):
    """An object whose attribute n is objects[0].n when all objects agree, else an array of theirs."""
    out = _Values()
    for n in names:
        setattr(out, n, uniform([getattr(o, n) for o in objects]))
    return out
