"""The master's two extension points besides its algorithm (pendubot.cosim.algorithms): observers, which see the
run, and manipulators, which change what the FMUs get.

Derive from Observer or Manipulator and override what you need: the other methods do nothing. The master also
takes plain objects that are not derived from them (duck typing), as long as they have every method of the
interface (an observer: on_start, on_step and on_end; a manipulator: before_exchange and transform).

    master = Master(scenario, observers=[recorder], manipulators=[events])
    master.observers.append(other)   # before run()
"""


class Observer:
    """Sees every communication point of a run, in the order the master was given its observers.

    An observer may read the master (master.time, master.step_index, master.scenario, master.instances,
    master.record, master.value(inst, var) for a variable's value at this point) and keep what it likes. It should
    not set values (a Manipulator does that). An exception it raises stops the run: the master frees the FMUs and
    the exception reaches the caller of run() (the runner keeps what was recorded until then, with status
    "failed"; a KeyboardInterrupt makes it "interrupted")."""

    def on_start(self, master):
        """Once, after exitInitializationMode of every FMU and before the first point (master.time = t0).

        Parameters
        ----------
        master : Master
            The master running the scenario.
        """

    def on_step(self, master, k, t):
        """At every communication point, once its values are exchanged and before the FMUs step from it.

        Parameters
        ----------
        master : Master
            The master running the scenario.
        k : int
            The point's index, 0 <= k <= steps; k = steps is the point after the last step.
        t : float
            The point's time t0 + k h [s].
        """

    def on_end(self, master):
        """Once, when the run ends, whether it completed or stopped on an error.

        After an error it is called before the FMUs are freed: values may no longer be readable. An exception here
        is raised after a completed run; after a failed one, the first error is the one raised.

        Parameters
        ----------
        master : Master
            The master running the scenario.
        """


class Manipulator:
    """Changes inputs or parameters during a run (as pendubot.cosim.events.TimedEvents does for [[events]]).

    A manipulator may set values through the master (master.set_value(inst, var, value)) in before_exchange, and
    change the values moving along connections in transform; it must not step the FMUs nor change master.time."""

    def before_exchange(self, master):
        """At each point k < steps, before the algorithm's exchange of that point and before the observers see it.

        master.time is t_k; not called at the point after the last step (nothing steps after it).

        Parameters
        ----------
        master : Master
            The master running the scenario.
        """

    def transform(self, master, inst, var, value):
        """The value that input var of instance inst gets from its connection.

        Called at every exchange, also the one in initialization mode, with master.time the time the exchange runs
        at (t0 in initialization mode; t_k for the Jacobi exchange after the steps from t_k).

        Parameters
        ----------
        master : Master
            The master running the scenario.
        inst : Instance
            The instance whose input is set.
        var : ScalarVariable
            The input.
        value : float, int or numpy.ndarray
            The value its source gave (on the batch engine: an array of runs).

        Returns
        -------
        float, int or numpy.ndarray
            value unchanged, or a new value: do not change value in place (the batch engine shares one array of
            runs between inputs).
        """
        return value
