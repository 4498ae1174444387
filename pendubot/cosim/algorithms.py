"""Co-simulation algorithms: when the master moves values between its FMUs, and in which order.

The master (pendubot.cosim.master.Master) owns the FMUs, the plan (the evaluation order and, per instance, the
outputs it reads and its inputs set before or after them) and the loop: initialization, then for each communication
point k its time, the manipulators, the steps of every FMU, and the point after the last step. The algorithm it is
given decides the exchanges around that loop, through four methods the master calls:

    initialize(master)       in initialization mode, after the scenario's values are set, before
                             exitInitializationMode
    at_point(master, k)      at communication point k (0 <= k < steps), time t_k, after the manipulators'
                             before_exchange and before the observers see the point
    after_steps(master, k)   after every FMU stepped over [t_k, t_k + h]; master.time is still t_k
    at_end(master)           at the point after the last step (time t0 + steps h), before the observers see it

An exchange moves values with the master's two primitives, master.read_outputs(inst) and
master.write_inputs(inst, links) (links: master.early[inst.name], master.late[inst.name], or both); this module's
two exchanges, in_dependency_order and all_at_once, are the ones the two shipped algorithms use. A user's algorithm
derives from Algorithm (whose methods do nothing) and overrides what it needs.

The scenario's experiment.mode names the master's default algorithm: algorithm_for(mode), from ALGORITHMS.
docs/scenarios.md, "Co-simulation semantics", says what each one means for a run.
"""
from pendubot.errors import UnknownName


def in_dependency_order(master):
    """Within the instant, in the master's evaluation order: each instance's inputs whose source comes earlier
    in the order are set, then its outputs read; every other input (its source comes later: an input without
    direct feedthrough) is set after all outputs were read."""
    for inst in master.order:
        master.write_inputs(inst, master.early[inst.name])
        master.read_outputs(inst)
    for inst in master.order:
        master.write_inputs(inst, master.late[inst.name])


def all_at_once(master):
    """Jacobi: every instance's outputs are read first, then every input is set."""
    for inst in master.order:
        master.read_outputs(inst)
    for inst in master.order:
        master.write_inputs(inst, master.early[inst.name] + master.late[inst.name])


class Algorithm:
    """Base of a co-simulation algorithm: its four methods do nothing; a subclass overrides what it needs.

    The module's text says when the master calls each method. A method may exchange values (in_dependency_order,
    all_at_once, or its own use of master.read_outputs and master.write_inputs), read master.time, master.step_index
    and master.scenario, and call the FMUs through the master (master.call, master.set_value, master.get_value) so
    that an error names the FMU, the call and the time. It must not step the FMUs nor change master.time: the master
    does."""

    name = "custom"

    def initialize(self, master):
        """In initialization mode, after the scenario's values are set, before exitInitializationMode.

        Parameters
        ----------
        master : Master
            The master running the scenario.
        """

    def at_point(self, master, k):
        """At communication point k, after the manipulators' before_exchange, before the FMUs step from it.

        Parameters
        ----------
        master : Master
            The master running the scenario.
        k : int
            The point's index, 0 <= k < steps; master.time is t_k = t0 + k h [s].
        """

    def after_steps(self, master, k):
        """After every FMU stepped over [t_k, t_k + h]; master.time is still t_k.

        Parameters
        ----------
        master : Master
            The master running the scenario.
        k : int
            The index of the point the FMUs stepped from, 0 <= k < steps.
        """

    def at_end(self, master):
        """At the point after the last step (time t0 + steps h), before the observers see it.

        Parameters
        ----------
        master : Master
            The master running the scenario.
        """

    def __repr__(self):
        return f"{type(self).__name__}()"


class SampledData(Algorithm):
    """Mode "sampled-data": at every point the exchange in dependency order, so no delay is added.

    At t_k and the end point alike, so a chain of direct-feedthrough FMUs acts within the same instant and a value
    is held over the step; no delay is added. Initialization mode gets the same exchange."""

    name = "sampled-data"

    def initialize(self, master):
        in_dependency_order(master)

    def at_point(self, master, k):
        in_dependency_order(master)

    def at_end(self, master):
        in_dependency_order(master)


class Jacobi(Algorithm):
    """Mode "jacobi", libcosim's fixed-step algorithm: every FMU steps, then all values are exchanged at once.

    One step of delay per connection. The exchange in initialization mode propagates start values in dependency
    order; the first exchange after exitInitializationMode (at point 0) is a Jacobi one, so what an FMU uses over
    [t0, t0 + h] is what its sources output right after initialization. The exchange after the steps from t_k
    runs with master.time = t_k (a manipulator's transform sees that time) and gives the values of point k + 1;
    the end point has no exchange of its own."""

    name = "jacobi"

    def initialize(self, master):
        in_dependency_order(master)

    def at_point(self, master, k):
        if k == 0:
            all_at_once(master)

    def after_steps(self, master, k):
        all_at_once(master)


ALGORITHM_METHODS = ("initialize", "at_point", "after_steps", "at_end")   # what the master calls
ALGORITHMS = {algorithm.name: algorithm for algorithm in (SampledData, Jacobi)}   # experiment.mode -> its class


def algorithm_for(mode):
    """A new algorithm object for the mode name of a scenario.

    Parameters
    ----------
    mode : str
        The name, as experiment.mode writes it: "sampled-data" or "jacobi".

    Returns
    -------
    Algorithm
        A new SampledData or Jacobi object.

    Raises
    ------
    UnknownName
        The mode is not known (a UsageError; the message lists the names).
    """
    try:
        return ALGORITHMS[mode]()
    except (KeyError, TypeError):
        raise UnknownName(f"co-simulation mode {mode!r} is not known; use one of "
                          f"{', '.join(map(repr, ALGORITHMS))}, or give the master an algorithm object "
                          "(pendubot.cosim.algorithms)") from None
