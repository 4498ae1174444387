"""BatchMaster: many runs of one scenario in lockstep, with the master's sampled-data semantics (its algorithm is
pendubot.cosim.algorithms.SampledData, the only one it takes).

It is pendubot.cosim.master.Master (the same static checks, evaluation order, exchange plan and exchange code, the
same TimedEvents), with each FMU replaced by the component class it runs (pendubot.batch.components), on values
that are arrays of runs. The runs differ in their components' values (a sweep's settings, seeds, Monte Carlo
draws); structure, design and stop time are shared. A run the FMUs would refuse (a value outside its range, parameters the component
rejects, a step that fails) is marked failed and the others go on; the caller runs those on the FMUs.
"""
import numpy as np

from pendubot.batch.components import BatchComponent, uniform
from pendubot.cosim.algorithms import SampledData
from pendubot.cosim.events import TimedEvents
from pendubot.cosim.master import Master
from pendubot.cosim.values import implausible, value_problem
from pendubot.errors import UsageError
from pendubot.fmi import values as fmi_values


class BatchMaster(Master):
    """The master over arrays of runs: many runs of one scenario in lockstep on the FMUs' component classes.

    The module's text says what it shares with Master and how a run the FMUs would refuse is marked failed.

    Parameters
    ----------
    scenarios : list of Scenario
        One per run, all of the first one's structure (checked by Master on the first), in the sampled-data mode.

    Raises
    ------
    ScenarioError
        The first scenario does not fit its FMUs (as for Master).
    UsageError
        The scenario's mode is not sampled-data (the batch engine runs that mode only).
    """

    def __init__(self, scenarios):
        super().__init__(scenarios[0], warn=lambda message: None)
        if not isinstance(self.algorithm, SampledData):   # as pendubot.batch.support.unsupported says
            raise UsageError(f"mode {self.scenario.mode!r}: the batch engine runs the sampled-data mode only")
        self.scenarios, self.runs = scenarios, len(scenarios)
        draws = self.scenario.steps + 1   # the noise draws at initialization and after every step
        self.components = {name: BatchComponent(inst, self.runs, draws) for name, inst in self.instances.items()}
        self.failed = np.zeros(self.runs, dtype=bool)
        self.run_warnings = [list(self.warnings)] * self.runs
        self._set_columns()
        if self.scenario.events:
            self.manipulators.append(TimedEvents(self.scenario, self.instances))

    def _set_columns(self):
        """Each component value, one per run (the start value where a run sets none); the values that differ
        between runs are checked per run as Master checks the first."""
        inputs = self.warnings[:self.input_warnings]
        varying = False
        for name in self.scenario.components:
            inst, comp = self.instances[name], self.components[name]
            keys = dict.fromkeys(k for s in self.scenarios for k in s.components[name].values)
            for key in keys:
                var = inst.variables[key]
                cast = fmi_values.cast(var)
                column = [cast(s.components[name].values.get(key, getattr(comp.values, key))) for s in self.scenarios]
                setattr(comp.values, key, uniform(column))
                varying = varying or isinstance(getattr(comp.values, key), np.ndarray)
        if not varying:
            return
        for r, s in enumerate(self.scenarios):
            warnings = list(inputs)
            for name, comp in s.components.items():
                for key, value in comp.values.items():
                    var = self.instances[name].variables[key]
                    if value_problem(var, value):
                        self.failed[r] = True   # the FMU path refuses it before anything runs
                    warning = implausible(var, value)
                    if warning:
                        warnings.append(f"components.{name}.values.{warning}")
            self.run_warnings[r] = warnings

    def get_values(self, inst, variables):
        component = self.components[inst.name]
        return [component.get(v.name) for v in variables]

    def set_values(self, inst, variables, values):
        component = self.components[inst.name]
        for v, value in zip(variables, values):
            component.set(v.name, value)

    def run(self):
        """All runs over the whole experiment; self.failed marks those an FMU would have stopped."""
        sc = self.scenario
        with np.errstate(all="ignore"):   # a failed run's values may overflow; it is marked, the others go on
            # no algorithm.initialize: the components start from the values set on them, and the exchange at point 0
            # gives every input its value before the first step (tests/test_batch.py compares with the FMUs)
            for component in self.components.values():
                self.failed |= component.initialize(sc.start_s)
            for obs in self.observers:
                obs.on_start(self)
            for k in range(sc.steps):
                self.begin_point(k)
                for component in self.components.values():
                    self.failed |= component.step(self.time, sc.step_s)
                self.algorithm.after_steps(self, k)
                if self.failed.all():
                    return
            self.end_point()


class BatchRecorder:
    """Observer that keeps every recorded variable of every run at every point: data[point, variable, run]."""

    def on_start(self, master):
        self.names = [f"{inst.name}.{var.name}" for inst, var in master.record]
        points = master.scenario.steps + 1
        self.time, self.data, self.count = np.empty(points), np.empty((points, len(self.names), master.runs)), 0

    def on_step(self, master, k, t):
        self.time[self.count] = t
        row = self.data[self.count]
        for j, (inst, var) in enumerate(master.record):
            row[j] = master.value(inst, var)   # a value shared by all runs is repeated
        self.count += 1

    def on_end(self, master):
        pass

    def arrays(self, r):
        """Run r's time and signals, as the FMU path's Recorder gives them."""
        n = self.count
        return self.time[:n], {name: self.data[:n, j, r] for j, name in enumerate(self.names)}
