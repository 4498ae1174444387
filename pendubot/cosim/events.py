"""Timed events of a scenario ([[events]]) as a master manipulator (pendubot.cosim.observers.Manipulator)."""
from pendubot.cosim.observers import Manipulator


class TimedEvents(Manipulator):
    """Manipulator for [[events]]: sets a parameter or input, or offsets a connected input, at given times.

    An event with `value` sets its variable at at_s; one with `add` offsets a connected input from at_s until
    until_s (default: one step).

    Parameters
    ----------
    scenario : Scenario
        The scenario whose events (scenario.events) to apply, at its step scenario.step_s [s].
    master_instances : dict
        {name: Instance} of the master (Master.instances), to check the events' variables against.

    Raises
    ------
    ScenarioError
        An event names a variable its FMU does not have.
    """

    def __init__(self, scenario, master_instances):
        self.events = scenario.events
        self.step_s = scenario.step_s
        for ev in self.events:
            inst = master_instances[ev.variable[0]]
            inst.variable(ev.variable[1], scenario, ev.key + ("variable",))

    def _active(self, ev, t):
        until = ev.until_s if ev.until_s is not None else ev.at_s + self.step_s
        return ev.at_s - 1e-9 <= t < until - 1e-9

    def before_exchange(self, master):
        for ev in self.events:
            if ev.value is not None and abs(master.time - ev.at_s) < 0.5 * self.step_s:
                inst = master.instances[ev.variable[0]]
                master.set_value(inst, inst.variables[ev.variable[1]], ev.value)

    def transform(self, master, inst, var, value):
        for ev in self.events:
            if ev.add is not None and ev.variable == (inst.name, var.name) and self._active(ev, master.time):
                value = value + ev.add   # a new value: an array of runs (batch engine) is shared, not changed
        return value
