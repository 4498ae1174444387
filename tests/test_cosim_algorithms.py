"""The master's parts: an algorithm object it is given (pendubot.cosim.algorithms), observers and manipulators
derived from the declared interfaces (pendubot.cosim.observers) or plain objects, and the error for a mode name
that names no algorithm.

References: the master's own runs with the algorithm the scenario's mode names, and with the scenario's [[events]]
through TimedEvents: a user's object that does the same must give bit-identical records.
"""
import textwrap
from dataclasses import replace

import numpy as np
import pytest

from pendubot import FMU_DIR, ROOT
from pendubot.cosim.algorithms import (ALGORITHMS, Algorithm, Jacobi, SampledData, algorithm_for, all_at_once,
                                      in_dependency_order)
from pendubot.cosim.events import TimedEvents
from pendubot.cosim.master import Master
from pendubot.cosim.observers import Manipulator, Observer
from pendubot.cosim.scenario import load_scenario
from pendubot.design.block import designed_values
from pendubot.errors import UnknownName, UsageError
from pendubot.run.observers import Recorder

pytestmark = pytest.mark.fmu

NOMINAL = ROOT / "scenarios" / "lqr_nominal.toml"
STOP_S = 0.5   # 50 steps of 0.01 s


def scenario(path=NOMINAL, **experiment):
    overrides = {"experiment.stop_s": STOP_S} | {f"experiment.{k}": v for k, v in experiment.items()}
    sc = load_scenario(path, overrides)
    return sc.with_designed(designed_values(sc))


def record(sc, **master_args):
    recorder = Recorder()
    master = Master(sc, observers=[recorder] + master_args.pop("observers", []), warn=lambda m: None,
                    **master_args)
    master.run()
    return master, recorder.arrays()


def assert_same(a, b):
    np.testing.assert_array_equal(a[0], b[0])
    assert list(a[1]) == list(b[1])
    for name in a[1]:
        np.testing.assert_array_equal(a[1][name], b[1][name], err_msg=name)


class Counting(SampledData):
    """The sampled-data algorithm, noting every call the master makes."""

    def __init__(self):
        self.calls = []

    def initialize(self, master):
        self.calls.append(("initialize", master.time))
        super().initialize(master)

    def at_point(self, master, k):
        self.calls.append(("at_point", k))
        super().at_point(master, k)

    def after_steps(self, master, k):
        self.calls.append(("after_steps", k))
        super().after_steps(master, k)

    def at_end(self, master):
        self.calls.append(("at_end", master.step_index))
        super().at_end(master)


class OwnJacobi(Algorithm):
    """Jacobi written by a user from the base class and the module's two exchanges: the same records as mode
    "jacobi"."""

    def initialize(self, master):
        in_dependency_order(master)   # without it, the first torque would be the LQR's at its inputs' start values

    def at_point(self, master, k):
        if k == 0:
            all_at_once(master)

    def after_steps(self, master, k):
        all_at_once(master)


def test_the_mode_names_the_default_algorithm():
    assert set(ALGORITHMS) == {"sampled-data", "jacobi"}
    assert type(Master(scenario(), warn=lambda m: None).algorithm) is SampledData
    assert type(Master(scenario(mode="jacobi"), warn=lambda m: None).algorithm) is Jacobi


def test_a_user_algorithm_is_called_at_every_point_and_gives_the_same_run():
    sc = scenario()
    steps = sc.steps
    counting = Counting()
    _, own = record(sc, algorithm=counting)
    _, default = record(sc)
    assert_same(own, default)
    assert counting.calls == ([("initialize", sc.start_s)] + [c for k in range(steps)
                                                              for c in (("at_point", k), ("after_steps", k))]
                              + [("at_end", steps)])


def test_a_user_algorithm_overrides_the_mode():
    _, own = record(scenario(), algorithm=OwnJacobi())   # the scenario says sampled-data; the object wins
    _, jacobi = record(scenario(mode="jacobi"))
    _, sampled = record(scenario())
    assert_same(own, jacobi)
    assert not np.array_equal(own[1]["lqr.tau"], sampled[1]["lqr.tau"])   # one step of delay per connection


def test_an_algorithm_that_is_not_one_is_refused_before_the_run():
    with pytest.raises(UsageError, match=r"algorithm=SampledData is a class; .*algorithm=SampledData\(\)"):
        Master(scenario(), algorithm=SampledData, warn=lambda m: None)

    class Half:
        def at_point(self, master, k):
            pass

    with pytest.raises(UsageError, match="has no method initialize, after_steps, at_end"):
        Master(scenario(), algorithm=Half(), warn=lambda m: None)


def test_an_unknown_mode_names_the_choices():
    with pytest.raises(UnknownName) as caught:
        Master(replace(scenario(), mode="gauss-seidel"), warn=lambda m: None)
    message = str(caught.value)
    assert message.startswith("co-simulation mode 'gauss-seidel' is not known; use one of 'sampled-data', 'jacobi'")
    assert "algorithm object" in message
    with pytest.raises(UnknownName, match="'sampled-data', 'jacobi'"):
        algorithm_for("Jacobi")
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, KeyError)


def test_observers_and_manipulators_from_the_base_classes(tmp_path):
    """A manipulator that only overrides transform does what the file's [[events]] add does (TimedEvents), in
    both modes; an observer that only overrides on_step sees every point; the base classes' other methods do
    nothing."""

    class Kick(Manipulator):
        def transform(self, master, inst, var, value):
            if (inst.name, var.name) == ("plant", "tau") and 0.2 - 1e-9 <= master.time < 0.3 - 1e-9:
                return value + 0.2
            return value

    class Points(Observer):
        def __init__(self):
            self.seen = []

        def on_step(self, master, k, t):
            self.seen.append((k, t))

    text = NOMINAL.read_text().replace("../fmus/", f"{FMU_DIR}/") + textwrap.dedent("""
        [[events]]
        at_s = 0.2
        until_s = 0.3
        variable = "plant.tau"
        add = 0.2
    """)
    (tmp_path / "kick.toml").write_text(text)
    for mode in ALGORITHMS:
        with_events = scenario(tmp_path / "kick.toml", mode=mode)
        master = Master(with_events, warn=lambda m: None)
        events = TimedEvents(with_events, master.instances)
        assert isinstance(events, Manipulator)
        master.manipulators.append(events)
        by_file = Recorder()
        master.observers.append(by_file)
        master.run()
        points = Points()
        without = replace(with_events, events=[])
        _, by_hand = record(without, manipulators=[Kick()], observers=[points])
        assert_same(by_hand, by_file.arrays())
        assert points.seen == [(k, without.start_s + k * without.step_s) for k in range(without.steps + 1)]
        _, untouched = record(without)
        k = round(0.2 / without.step_s)
        np.testing.assert_array_equal(by_hand[1]["plant.q1"][:k + 1], untouched[1]["plant.q1"][:k + 1])
        assert not np.array_equal(by_hand[1]["plant.q1"], untouched[1]["plant.q1"])


def test_plain_objects_still_work_as_observers_and_manipulators():
    """Users' duck-typed objects, not derived from the base classes, as before."""

    class Plain:
        def __init__(self):
            self.calls = []

        def on_start(self, master):
            self.calls.append("start")

        def on_step(self, master, k, t):
            self.calls.append(k)

        def on_end(self, master):
            self.calls.append("end")

    class Identity:
        def before_exchange(self, master):
            pass

        def transform(self, master, inst, var, value):
            return value

    sc = scenario()
    plain = Plain()
    _, watched = record(sc, observers=[plain], manipulators=[Identity()])
    _, default = record(sc)
    assert_same(watched, default)
    assert plain.calls == ["start"] + list(range(sc.steps + 1)) + ["end"]


def test_the_batch_engine_takes_the_sampled_data_algorithm_only():
    from pendubot.batch.master import BatchMaster
    with pytest.raises(UsageError, match="mode 'jacobi': the batch engine runs the sampled-data mode only"):
        BatchMaster([scenario(mode="jacobi")])
