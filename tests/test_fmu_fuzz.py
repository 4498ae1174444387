"""Fuzzing the four FMUs through fmpy: hypothesis rule-based state machines drive random FMI 2.0 call sequences.

Calls: instantiate, setupExperiment, enter/exitInitializationMode, fmi2Set/GetReal and Integer on any variable
(by its type), doStep with random steps (also at a wrong time), get/set/free/serialize/deserializeFMUstate,
reset, terminate, freeInstance; values include NaN, +-inf, +-1e308, denormals, negatives and full-range integers.
Illegal calls are in the mix too: a call in the wrong phase (doStep before initialization, enterInitializationMode
twice, setupExperiment after it, get/set after terminate), setFMUstate with garbage (random bytes, random JSON,
truncated or tampered serialized states), a value reference that is unknown or of another type, a fixed
parameter set after initialization.

Properties (every call is checked; a violation is shrunk by hypothesis to a minimal call sequence):
- the host process never crashes or hangs: each FMU is fuzzed in its own subprocess (this file run as a script);
  a signal or a timeout fails the test with the last calls of the example that killed it;
- every call returns a status, never fmi2Fatal, and a non-OK status comes with a log message;
- an illegal call gets a clear error (doStep: fmi2Discard with a message; the others can only return fmi2OK in
  pythonfmu, so: a logged error) or is a harmless OK, and leaves every variable as it was;
- after fmi2Reset the instance behaves like a fresh one: the same random call sequence on a reset instance and on
  a new instance gives bit-identical statuses, values and messages;
- setFMUstate gives back exactly the values seen when the state was saved (also via serialize/deserialize,
  also after reset or in a new instance); a garbage state is refused with an error and changes nothing;
- a legal sequence with legal values (model-specific ranges below) gives fmi2OK everywhere, no error message
  and finite outputs; a NaN input comes out as NaN on the outputs that depend on it (NoiseSource, LqrGain).

CI runs FUZZ_EXAMPLES (default 50) examples per FMU, derandomized, the four FMUs in parallel subprocesses.
A longer, random run:  PENDUBOT_FUZZ_EXAMPLES=2000 .venv/bin/python -m pytest -q tests/test_fmu_fuzz.py
(PENDUBOT_FUZZ_RANDOM=1 draws new examples in the default-sized run; PENDUBOT_FUZZ_STEPS sets the calls per example.)
One FMU by hand:  .venv/bin/python tests/test_fmu_fuzz.py fmus/KalmanEstimator.fmu 2000 /tmp/trace.txt
"""
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

DEFAULT_EXAMPLES = 50
EXAMPLES = int(os.environ.get("PENDUBOT_FUZZ_EXAMPLES", DEFAULT_EXAMPLES))
RANDOM = os.environ.get("PENDUBOT_FUZZ_RANDOM", "1" if EXAMPLES != DEFAULT_EXAMPLES else "0") == "1"
STEPS_PER_EXAMPLE = int(os.environ.get("PENDUBOT_FUZZ_STEPS", 25))
TIMEOUT_S = 120 + 2.0 * EXAMPLES  # a hang (e.g. a doStep that never ends) fails the test instead of blocking CI
MODELS = ("PendubotPlant", "NoiseSource", "KalmanEstimator", "LqrGain")
SUMMARY_TAG = "FUZZ-SUMMARY "

# --- the pytest side: one subprocess per FMU ------------------------------------------------------------------

if __name__ != "__main__":
    import pytest

    @pytest.fixture(scope="module")
    def fuzz_runs(built_fmus, tmp_path_factory):
        """Start the four fuzzers at once (each in its own process); model -> (process, trace file)."""
        folder = tmp_path_factory.mktemp("fuzz")
        runs = {}
        for model in MODELS:
            trace = folder / f"{model}.trace"
            command = [sys.executable, __file__, str(built_fmus[model]), str(EXAMPLES), str(trace)]
            runs[model] = (subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                            cwd=folder), trace)
        yield runs
        for process, _ in runs.values():
            if process.poll() is None:
                process.kill()
                process.communicate()

    def _trace_tail(trace, lines=40):
        try:
            text = trace.read_text(errors="replace").splitlines()
        except OSError:
            return "(no trace)"
        return "\n".join(text[-lines:])

    @pytest.mark.parametrize("model", MODELS)
    def test_fuzz_fmu_call_sequences(fuzz_runs, model):
        process, trace = fuzz_runs[model]
        try:
            out, err = process.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
            pytest.fail(f"{model}: the fuzzer did not finish in {TIMEOUT_S} s (a call hangs?); last calls of the "
                        f"running example:\n{_trace_tail(trace)}\nstderr:\n{err[-3000:]}")
        if process.returncode < 0:
            pytest.fail(f"{model}: the host process CRASHED (signal {-process.returncode}); last calls of the "
                        f"example that crashed it:\n{_trace_tail(trace)}\nstderr:\n{err[-3000:]}")
        assert process.returncode == 0, f"{model}: a property failed\nstdout:\n{out[-6000:]}\nstderr:\n{err[-8000:]}"
        (line,) = [line for line in out.splitlines() if line.startswith(SUMMARY_TAG)]
        summary = json.loads(line[len(SUMMARY_TAG):])
        print(model, json.dumps(summary))
        assert summary["model"] == model
        assert summary["examples"] >= EXAMPLES  # hypothesis really ran the examples asked for
        # the sequences reached the interesting places: stepping, state round trips, reset, the illegal calls
        for op in ("step", "set_state", "deserialize", "garbage_state", "reset_vs_fresh", "wrong_access"):
            assert summary["ops"].get(op, 0) > 0, (op, summary["ops"])
        assert summary["ok_steps"] > 0 and summary["bad_values"] > 0


    def test_kalman_outputs_follow_the_filter_when_time_cannot_move(open_fmu):
        """Found by the 2000-example run: at t = 1e16 a step of 0.01 leaves the communication point where it was
        (0.01 is below the spacing of doubles there), but the filter advances; the estimator's output caches were
        keyed on the communication point and kept showing the values from before. Reference: the plain filter."""
        from controller_src import pendubot_kalman as kf
        from controller_src import pendubot_kalman_defaults as kd
        P0 = [[1e-2 if i == j else 0.0 for j in range(4)] for i in range(4)]
        fmu = open_fmu("KalmanEstimator")
        fmu.initialize(start_time=1e16, gain_mode=1, **{f"P0_{i + 1}{j + 1}": P0[i][j] for i in range(4)
                                                         for j in range(4)})
        reference = kf.DiscreteKalmanFilter(kd.AD, kd.BD, kd.QN, kd.RN, [0.0] * 4, P0, M=kd.M,
                                            gain_mode="time_varying")
        fmu.set(y1=HALF_PI + 0.01, y2=-0.01, u=0.0)
        for k in range(4):
            expected = reference.covariance("filter")
            assert fmu.get("var_q1", "var_qd1", "var_q2", "var_qd2") == [expected[i][i] for i in range(4)], k
            assert fmu.do_step(1e16, 0.01) == 0, fmu.errors()
            reference.step([0.01, -0.01], 0.0)


# --- the fuzzer (runs in the subprocess) --------------------------------------------------------------------

REAL_EXTREMES = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324,
                 2.2250738585072014e-308, 1e-300, -1e-300, 0.0, -0.0, 1e30, -1e30, -1.0)
INT_EXTREMES = (-2 ** 31, 2 ** 31 - 1, -1, 0, 1, 2, 3, 1000, 1001, 10 ** 6)
HALF_PI = math.pi / 2


def legal_values(st):
    """Variable name -> strategy of legal values, per model. A variable not listed is legal only at its start."""
    def around(centre, half):
        return st.floats(centre - half, centre + half)

    def scaled(start):
        return st.floats(0.5, 2.0).map(lambda f: start * f)

    plant = {"tau": around(0.0, 0.2), "q1_0": around(HALF_PI, 0.1), "q2_0": around(0.0, 0.1),
             "qd1_0": around(0.0, 0.5), "qd2_0": around(0.0, 0.5), "b1": st.floats(0.0, 0.01),
             "b2": st.floats(0.0, 0.01), "tau_max": st.floats(0.1, 1000.0), "substeps": st.integers(5, 20),
             "g": st.floats(0.0, 20.0)}
    plant.update({name: scaled(start) for name, start in
                  dict(m1=0.1, m2=0.08, l1=0.3, l2=0.4, lc1=0.17, lc2=0.21, I1=0.04, I2=0.06).items()})
    noise = {f"u{i}": around(0.0, 10.0) for i in range(1, 5)}
    noise.update({f"variance{i}": st.floats(0.0, 1.0) for i in range(1, 5)})
    noise["seed"] = st.integers(-2 ** 31, 2 ** 31 - 1)
    kalman = {"y1": around(HALF_PI, 0.2), "y2": around(0.0, 0.2), "u": around(0.0, 1.0),
              "form": st.integers(0, 1), "gain_mode": st.integers(0, 1), "q1_0": around(HALF_PI, 0.1),
              "qd1_0": around(0.0, 0.5), "q2_0": around(0.0, 0.1), "qd2_0": around(0.0, 0.5),
              "q1_op": around(HALF_PI, 0.1), "q2_op": around(0.0, 0.1),
              "Rn_11": st.floats(1e-4, 1e-1), "Rn_22": st.floats(1e-4, 1e-1)}
    kalman.update({f"Qn_{i}{i}": st.floats(0.0, 1e-4) for i in range(1, 5)})  # Qn, Rn are diagonal by default
    lqr = {"q1": around(HALF_PI, 0.5), "q2": around(0.0, 1.0), "qd1": around(0.0, 1.0), "qd2": around(0.0, 1.0),
           "q1_op": around(HALF_PI, 0.1), "q2_op": around(0.0, 0.1), "tau_max": st.floats(0.1, 1000.0)}
    lqr.update({f"K{i}": around(0.0, 100.0) for i in range(1, 5)})
    return {"PendubotPlant": plant, "NoiseSource": noise, "KalmanEstimator": kalman, "LqrGain": lqr}


NAN_PROPAGATING = ("NoiseSource", "LqrGain")  # outputs that follow their inputs whatever the phase


def canon(value):
    """Bit-exact, NaN-aware comparison key for nested observations."""
    if isinstance(value, float):
        return ("f", value.hex())
    if isinstance(value, (list, tuple)):
        return tuple(canon(v) for v in value)
    if isinstance(value, dict):
        return tuple((k, canon(v)) for k, v in value.items())
    return value


class Trace:
    """The calls of the current example, flushed line by line, so that a crash leaves its cause on disk."""

    def __init__(self, path):
        self.file = open(path, "w", buffering=1) if path else None

    def new_example(self, number):
        if self.file:
            self.file.seek(0)
            self.file.truncate()
            self.write(f"=== example {number}")

    def write(self, line):
        if self.file:
            self.file.write(line[:400] + "\n")
            self.file.flush()


class ModelInfo:
    def __init__(self, fmu_path, unzip_dir):
        from fmpy import read_model_description
        md = read_model_description(fmu_path)
        self.md, self.unzip_dir = md, unzip_dir
        self.model = md.coSimulation.modelIdentifier
        self.variables = list(md.modelVariables)
        self.by_name = {v.name: v for v in self.variables}
        self.reals = [v for v in self.variables if v.type == "Real"]
        self.integers = [v for v in self.variables if v.type == "Integer"]
        self.outputs = [v for v in self.reals if v.causality == "output"]
        self.settable = [v for v in self.variables if v.causality in ("input", "parameter")]
        self.inputs = [v for v in self.variables if v.causality == "input"]
        self.dependencies = {u.variable.name: [d.name for d in (u.dependencies or [])] for u in md.outputs}
        self.max_vr = max(v.valueReference for v in self.variables)

    def start(self, v):
        return int(v.start) if v.type == "Integer" else float(v.start)


class Instance:
    """One fmpy FMU2Slave with a message log; `call` checks the status properties of every call."""

    def __init__(self, info, trace, counters, name="fuzzed"):
        from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
        self.info, self.trace, self.counters = info, trace, counters
        self.messages = []
        self.fmu = FMU2Slave(guid=info.md.guid, unzipDirectory=info.unzip_dir,
                             modelIdentifier=info.model, instanceName=name)
        # No fmpy.logging.addLoggerProxy here: its target logger is one process-global pointer, so with two
        # instances alive all messages would go to the newer one, and a log after that one's callback was
        # garbage-collected jumps into freed memory. pythonfmu passes finished messages (no printf arguments).
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = callbacks  # the FMU keeps a pointer to this struct: it must outlive the instance
        self.trace.write(f"instantiate {name}")
        self.fmu.instantiate(loggingOn=True, callbacks=callbacks)
        self.alive = True

    def _log(self, env, instance, status, category, message):
        self.messages.append((int(status), message.decode("utf-8", errors="replace")))

    def call(self, what, fn, *args):
        """(status, result, new messages). Asserts: a status in OK..Error, no fatal message, non-OK comes logged."""
        from fmpy.fmi1 import FMICallException
        self.trace.write(f"{what} {args!r}"[:400])
        self.counters["calls"] += 1
        mark = len(self.messages)
        try:
            result, status = fn(*args), 0
        except FMICallException as exc:
            result, status = None, exc.status
        new = self.messages[mark:]
        if status == 4 or any(s == 4 for s, _ in new):
            self.alive = False  # pythonfmu dropped the Python instance: any further call may crash the process
        assert status in (0, 1, 2, 3), f"{what}{args!r:.200} returned status {status}; messages {new}"
        assert not [m for m in new if m[0] == 4 or "Fatal py exception" in m[1]], f"{what}: fatal message {new}"
        if status != 0:
            assert new, f"{what}{args!r:.200} returned status {status} without a log message"
        return status, result, new

    def do_step(self, t, h):
        return self.call("doStep", lambda: self._raw_step(t, h))

    def _raw_step(self, t, h):
        from fmpy.fmi1 import FMICallException
        status = self.fmu.fmi2DoStep(self.fmu.component, t, h, True)  # fmpy raises for status > warning
        if status:
            raise FMICallException("fmi2DoStep", status)
        return status

    def free(self):
        if self.alive:
            self.alive = False
            self.trace.write("freeInstance")
            self.fmu.freeInstance()


def errors_in(messages):
    return [text for status, text in messages if status >= 2]


class Driver:
    """Applies operations to one instance and keeps the expected FMI phase, time and 'clean' flag.

    clean: since instantiate/reset only legal calls with legal values happened, so everything must succeed with
    finite outputs. Every operation returns an observation (compared bit-exactly in the reset property)."""

    def __init__(self, info, trace, counters, name="fuzzed"):
        self.info, self.trace, self.counters = info, trace, counters
        self.inst = Instance(info, trace, counters, name)
        self.fresh_model()
        self.states = []  # [(fmi2FMUstate, snapshot)]
        self.blobs = []   # [(bytes, snapshot)]

    def fresh_model(self):
        self.phase, self.start, self.t, self.clean = "instantiated", 0.0, None, True

    def snapshot(self):
        return dict(phase=self.phase, start=self.start, t=self.t, clean=self.clean, values=self.values())

    def restore_model(self, snap):
        self.phase, self.start, self.t, self.clean = snap["phase"], snap["start"], snap["t"], snap["clean"]

    # --- reading ---------------------------------------------------------------------------------------------
    def values(self, check=True):
        """All Real and Integer values (one getReal, one getInteger), with the output properties checked."""
        info, fmu = self.info, self.inst.fmu
        _, reals, new = self.inst.call("getReal(all)", fmu.getReal, [v.valueReference for v in info.reals])
        ints = []
        if info.integers:
            _, ints, more = self.inst.call("getInteger(all)", fmu.getInteger,
                                           [v.valueReference for v in info.integers])
            new = new + more
        values = dict(zip([v.name for v in info.reals], reals))
        values.update(zip([v.name for v in info.integers], ints))
        if check:
            if self.clean:
                assert not errors_in(new), f"legal sequence, but reading logged errors: {new}"
                bad = {v.name: values[v.name] for v in info.outputs if not math.isfinite(values[v.name])}
                assert not bad, f"legal sequence with legal values, but non-finite outputs {bad}"
            if info.model in NAN_PROPAGATING:
                for out, deps in info.dependencies.items():
                    if any(math.isnan(values[d]) for d in deps):
                        assert math.isnan(values[out]), (f"input {deps} holds NaN, but the output {out} = "
                                                         f"{values[out]} looks valid")
        return values

    # --- operations ------------------------------------------------------------------------------------------
    def apply(self, op):
        self.counters["ops"][op[0]] = self.counters["ops"].get(op[0], 0) + 1
        return getattr(self, "op_" + op[0])(*op[1:])

    def op_setup(self, start):
        status, _, new = self.inst.call("setupExperiment", lambda: self.inst.fmu.setupExperiment(startTime=start))
        if self.phase == "instantiated" and math.isfinite(start):
            self.start = start
            assert not errors_in(new), new
        else:
            self.clean = False
            assert any("setupExperiment" in text for text in errors_in(new)), f"wrong setupExperiment: {new}"
        return status, new

    def op_enter(self):
        status, _, new = self.inst.call("enterInitializationMode", self.inst.fmu.enterInitializationMode)
        if self.phase == "instantiated":
            self.phase = "initialization"
            assert not errors_in(new), new
        else:
            self.clean = False
            assert any("enterInitializationMode" in text for text in errors_in(new)), new
        return status, new

    def op_exit(self):
        status, _, new = self.inst.call("exitInitializationMode", self.inst.fmu.exitInitializationMode)
        if self.phase == "initialization":
            self.phase, self.t = "stepping", self.start
            if self.clean:
                assert not errors_in(new), f"legal initialization, but errors {new}"
        else:
            self.clean = False
            assert any("exitInitializationMode" in text for text in errors_in(new)), new
        return status, new

    def op_set(self, name, value, legal):
        v = self.info.by_name[name]
        fn = self.inst.fmu.setInteger if v.type == "Integer" else self.inst.fmu.setReal
        before = self.values(check=False)[name]
        status, _, new = self.inst.call(f"set{v.type}({name})", fn, [v.valueReference], [value])
        after = self.values(check=False)[name]
        late_fixed = v.variability == "fixed" and self.phase not in ("instantiated", "initialization")
        if late_fixed:  # illegal in FMI 2.0: refused with an error, nothing changes
            assert canon(after) == canon(before), f"fixed {name} changed after initialization"
            assert any(name in text for text in errors_in(new)), f"no error for setting fixed {name}: {new}"
            self.clean = False
        else:
            assert canon(after) == canon(value if v.type == "Integer" else float(value)), (name, value, after)
            assert not errors_in(new), new
        if not legal:
            self.clean = False
            self.counters["bad_values"] += 1
        if self.phase == "terminated":
            self.clean = False
        return status, new, after

    def op_get_all(self):
        return self.values()

    def op_step(self, h, legal):
        t = self.t if self.t is not None else self.start
        status, _, new = self.inst.do_step(t, h)
        assert status in (0, 2), f"doStep returned {status}: {new}"
        if self.phase != "stepping":
            assert status == 2 and any("phase" in text for text in errors_in(new)), f"doStep in {self.phase}: {new}"
            self.clean = False
        else:
            if not legal:
                self.clean = False
                self.counters["bad_values"] += 1
            if self.clean:
                assert status == 0 and not errors_in(new), f"legal doStep(t={t}, h={h}) failed: {new}"
            if status == 0:
                self.t = t + h
                self.counters["ok_steps"] += 1
            else:
                self.clean = False  # fmi2Discard puts an FMI 2.0 slave into its stepFailed state
        return status, new, self.values()

    def op_step_at(self, offset, h):
        now = self.t if self.t is not None else self.start
        t = now + offset * max(1.0, abs(now))  # off by at least 1e-6 relative; the FMUs accept 1e-9
        status, _, new = self.inst.do_step(t, h)
        assert status == 2 and new, f"doStep at a wrong time t = {t} (expected {self.t}) gave {status}: {new}"
        self.clean = False
        return status, new, self.values()

    def op_terminate(self):
        status, _, new = self.inst.call("terminate", self.inst.fmu.terminate)
        if self.phase != "stepping":
            self.clean = False
        self.phase = "terminated"
        return status, new

    def op_reset(self):
        status, _, new = self.inst.call("reset", self.inst.fmu.reset)
        assert status == 0, new
        self.fresh_model()
        return status, new, self.values()

    def op_get_state(self):
        status, state, new = self.inst.call("getFMUstate", self.inst.fmu.getFMUstate)
        assert status == 0 and not errors_in(new), new
        snap = self.snapshot()
        self.states.append((state, snap))
        return status, snap["values"]

    def op_set_state(self, index):
        if not self.states:
            return None
        state, snap = self.states[index % len(self.states)]
        status, _, new = self.inst.call("setFMUstate", self.inst.fmu.setFMUstate, state)
        assert status == 0 and not errors_in(new), f"setFMUstate of a saved state: {new}"
        self.restore_model(snap)
        values = self.values()
        assert canon(values) == canon(snap["values"]), diff(snap["values"], values, "saved", "restored")
        return status, values

    def op_serialize(self, index):
        if not self.states:
            return None
        state, snap = self.states[index % len(self.states)]
        status, blob, new = self.inst.call("serializeFMUstate", self.inst.fmu.serializeFMUstate, state)
        assert status == 0 and blob and not errors_in(new), new
        self.blobs.append((blob, snap))
        return status, len(blob)

    def op_deserialize(self, index):
        if not self.blobs:
            return None
        blob, snap = self.blobs[index % len(self.blobs)]
        status, state, new = self.inst.call("deSerializeFMUstate", self.inst.fmu.deSerializeFMUstate, blob)
        assert status == 0 and not errors_in(new), new
        self.states.append((state, snap))
        return status

    def op_free_state(self, index):
        if not self.states:
            return None
        state, _ = self.states.pop(index % len(self.states))
        status, _, new = self.inst.call("freeFMUstate", self.inst.fmu.freeFMUstate, state)
        assert status == 0, new
        return status

    def op_garbage_state(self, garbage):
        blob = self.garbage_bytes(garbage)
        before = self.values(check=False)
        status, state, new = self.inst.call("deSerializeFMUstate(garbage)", self.inst.fmu.deSerializeFMUstate, blob)
        assert status == 0, new
        status, _, new = self.inst.call("setFMUstate(garbage)", self.inst.fmu.setFMUstate, state)
        assert any("setFMUstate" in text for text in errors_in(new)), f"garbage state {blob[:80]!r} accepted: {new}"
        self.inst.call("freeFMUstate(garbage)", self.inst.fmu.freeFMUstate, state)
        after = self.values()  # nothing was changed, so the clean flag stays as it was
        assert canon(after) == canon(before), diff(before, after, "before", "after the refused state")
        return status, [text for _, text in new]

    def garbage_bytes(self, garbage):
        kind, arg = garbage
        if kind == "bytes":
            return arg
        if kind == "json":
            return json.dumps(arg).encode()
        # a real serialized state of this instance, made invalid in one place
        _, state, _ = self.inst.call("getFMUstate", self.inst.fmu.getFMUstate)
        _, blob, _ = self.inst.call("serializeFMUstate", self.inst.fmu.serializeFMUstate, state)
        self.inst.call("freeFMUstate", self.inst.fmu.freeFMUstate, state)
        if kind == "truncate":
            return blob[:int(arg * (len(blob) - 1))]
        return json.dumps(tamper(json.loads(blob), self.info, *arg)).encode()

    def op_wrong_access(self, kind, index):
        info, fmu = self.info, self.inst.fmu
        ints, reals = info.integers, info.reals
        unknown = info.max_vr + 1 + index
        calls = {
            "setReal_on_integer": lambda: fmu.setReal([ints[index % len(ints)].valueReference], [1.0]) if ints
            else fmu.setReal([unknown], [1.0]),
            "setInteger_on_real": lambda: fmu.setInteger([reals[index % len(reals)].valueReference], [1]),
            "getInteger_on_real": lambda: fmu.getInteger([reals[index % len(reals)].valueReference]),
            "getReal_on_integer": lambda: fmu.getReal([ints[index % len(ints)].valueReference]) if ints
            else fmu.getReal([unknown]),
            "getBoolean": lambda: fmu.getBoolean([reals[index % len(reals)].valueReference]),
            "getString": lambda: fmu.getString([reals[index % len(reals)].valueReference]),
            "setBoolean": lambda: fmu.setBoolean([reals[index % len(reals)].valueReference], [True]),
            "setString": lambda: fmu.setString([reals[index % len(reals)].valueReference], ["1.5"]),
            "getReal_unknown_vr": lambda: fmu.getReal([unknown]),
            "setReal_unknown_vr": lambda: fmu.setReal([unknown], [2.0]),
            "getReal_max_vr": lambda: fmu.getReal([2 ** 32 - 1]),
        }
        before = self.values(check=False)
        status, _, new = self.inst.call(kind, calls[kind])
        assert errors_in(new), f"{kind} gave no error message: {new}"
        after = self.values()
        assert canon(after) == canon(before), diff(before, after, "before", f"after {kind}")
        return status, [text for _, text in new]

    def close(self):
        if self.inst.alive:
            for state, _ in self.states:
                self.inst.call("freeFMUstate", self.inst.fmu.freeFMUstate, state)
        self.states = []
        self.inst.free()


def diff(a, b, name_a, name_b):
    changed = {k: (a[k], b.get(k)) for k in a if canon(a[k]) != canon(b.get(k))}
    return f"values differ ({name_a}, {name_b}): {changed}"


JUNK = ("x", [[["x"]]], {"junk": 1})
REAL_JUNK = ("x", None, [], {}, True, 10 ** 400)
INT_JUNK = (1.5, "x", None, True, 2 ** 40, -2 ** 31 - 1)


def tamper(state, info, where, index, junk):
    """The parsed state with one field made invalid (a type or shape that no saved state has)."""
    keys = sorted(state)
    if where == "drop_key":
        del state[keys[index % len(keys)]]
    elif where == "extra_key":
        state["unexpected"] = 0
    elif where == "top":
        state[keys[index % len(keys)]] = JUNK[junk % len(JUNK)]
    elif where == "variable":
        v = info.variables[index % len(info.variables)]
        state["variables"][v.name] = (INT_JUNK if v.type == "Integer" else REAL_JUNK)[junk % 6]
    elif where == "drop_variable":
        del state["variables"][info.variables[index % len(info.variables)].name]
    elif where == "extra_variable":
        state["variables"]["no_such_variable"] = 1.0
    elif where == "phase":
        state["phase"] = "running"
    elif where == "internal":
        state["internal"] = ("x", [], {"x": 1}, [[]], 7, [1.0])[junk % 6]
    return state


def strategies(info):
    """Hypothesis strategies of operations: kind -> strategy of op tuples (the same ones the probes use)."""
    from hypothesis import strategies as st
    legal = legal_values(st)[info.model]
    any_real = st.one_of(st.sampled_from(REAL_EXTREMES), st.floats(allow_nan=True, allow_infinity=True),
                         st.floats(-1e3, 1e3))
    any_int = st.one_of(st.sampled_from(INT_EXTREMES), st.integers(-2 ** 31, 2 ** 31 - 1))

    @st.composite
    def set_op(draw, names, legal_only=False):  # names, not fmpy variables: hypothesis reprs its arguments
        v = info.by_name[draw(st.sampled_from(names))]
        if legal_only or draw(st.integers(0, 3)):  # mostly legal values, so that runs get deep into stepping
            value = draw(legal[v.name]) if v.name in legal else info.start(v)
            return ("set", v.name, value, True)
        return ("set", v.name, draw(any_int if v.type == "Integer" else any_real), False)

    legal_h = st.floats(1e-3, 0.05)
    any_h = st.one_of(st.sampled_from((0.0, -0.01, math.nan, math.inf, -math.inf, 5e-324, 1e300, 1e-300, 1.0)),
                      st.floats(allow_nan=True, allow_infinity=True))
    legal_step = legal_h.map(lambda h: ("step", h, True))
    step = st.one_of(legal_step, legal_step, any_h.map(lambda h: ("step", h, False)))
    offset = st.one_of(st.sampled_from((1e-6, -1e-6, 0.5, -0.5, 1e9, math.nan, math.inf, -math.inf)),
                       st.floats(1e-5, 10.0), st.floats(-10.0, -1e-5))
    garbage = st.one_of(
        st.tuples(st.just("bytes"), st.binary(max_size=80)),
        st.tuples(st.just("bytes"), st.sampled_from((b"", b"\x00", b"\xff\xfe", b"null", b"[]", b"{}", b"1e999",
                                                      b'{"variables": {}}', b"[" * 5000, b"9" * 5000))),
        st.tuples(st.just("json"), st.recursive(
            st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=6),
            lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=6), children,
                                                                              max_size=3), max_leaves=8)),
        st.tuples(st.just("truncate"), st.floats(0.0, 0.999)),
        st.tuples(st.just("tamper"), st.tuples(
            st.sampled_from(("drop_key", "extra_key", "top", "variable", "drop_variable", "extra_variable", "phase",
                             "internal")), st.integers(0, 500), st.integers(0, 5))))
    wrong = st.tuples(st.just("wrong_access"), st.sampled_from((
        "setReal_on_integer", "setInteger_on_real", "getInteger_on_real", "getReal_on_integer", "getBoolean",
        "getString", "setBoolean", "setString", "getReal_unknown_vr", "setReal_unknown_vr", "getReal_max_vr")),
        st.integers(0, 200))
    index = st.integers(0, 50)
    start = st.one_of(st.just(0.0), st.sampled_from((1.5, -3.0, 1e9, math.nan, math.inf)), st.floats(-1e3, 1e3))
    return {
        "set": set_op([v.name for v in info.settable]),
        "set_input": set_op([v.name for v in info.inputs]),
        "legal_set": set_op([v.name for v in info.settable if v.name in legal], legal_only=True),
        "legal_input": set_op([v.name for v in info.inputs], legal_only=True),
        "legal_step": legal_step,
        "get_all": st.just(("get_all",)),
        "step": step,
        "step_at": st.tuples(st.just("step_at"), offset, legal_h),
        "setup": start.map(lambda t: ("setup", t)),
        "enter": st.just(("enter",)),
        "exit": st.just(("exit",)),
        "terminate": st.just(("terminate",)),
        "get_state": st.just(("get_state",)),
        "set_state": index.map(lambda i: ("set_state", i)),
        "serialize": index.map(lambda i: ("serialize", i)),
        "deserialize": index.map(lambda i: ("deserialize", i)),
        "free_state": index.map(lambda i: ("free_state", i)),
        "garbage_state": garbage.map(lambda g: ("garbage_state", g)),
        "wrong_access": wrong,
    }


def make_machine(info, trace, counters):
    from hypothesis import strategies as st
    from hypothesis.stateful import RuleBasedStateMachine, initialize, rule

    ops = strategies(info)
    init_sequence = st.tuples(st.sampled_from(("full", "full", "full", "enter", "none")),
                              st.lists(ops["set"], max_size=4), ops["setup"])
    probe = st.tuples(
        st.one_of(st.lists(ops["set"], max_size=3), st.just(None)),  # None: no initialization in the probe
        st.lists(st.one_of(ops["step"], ops["set_input"], ops["get_state"], ops["set_state"], ops["serialize"],
                           ops["deserialize"], ops["terminate"], ops["setup"], ops["enter"], ops["garbage_state"]),
                 max_size=8))

    class FmuCalls(RuleBasedStateMachine):
        @initialize(sequence=init_sequence)
        def instantiate(self, sequence):
            counters["examples"] += 1
            trace.new_example(counters["examples"])
            self.driver = Driver(info, trace, counters)
            self.initialization(sequence)

        def initialization(self, sequence):
            how, sets, setup = sequence
            if how in ("full", "enter"):
                self.driver.apply(("setup", 0.0) if how == "full" else setup)
                self.driver.apply(("enter",))
                for op in sets:
                    self.driver.apply(op)
                if how == "full":
                    self.driver.apply(("exit",))

        def teardown(self):
            if hasattr(self, "driver"):
                self.driver.close()

        @rule(op=st.one_of(ops["set"], ops["get_all"]))
        def set_or_get(self, op):
            self.driver.apply(op)

        @rule(op=st.one_of(ops["setup"], ops["enter"], ops["exit"]))
        def phase_change(self, op):
            self.driver.apply(op)

        @rule(burst=st.lists(st.tuples(st.lists(ops["set_input"], max_size=2), ops["step"]), min_size=1,
                             max_size=8))
        def steps(self, burst):
            for sets, step in burst:
                for op in sets:
                    self.driver.apply(op)
                self.driver.apply(step)

        @rule(sets=st.lists(ops["legal_set"], max_size=4),
              run=st.lists(st.tuples(st.lists(ops["legal_input"], max_size=2), ops["legal_step"]), min_size=1,
                           max_size=10))
        def legal_run(self, sets, run):
            """Reset, initialize with legal values and step: every call must succeed, every output be finite."""
            counters["ops"]["legal_run"] = counters["ops"].get("legal_run", 0) + 1
            self.driver.apply(("reset",))
            for op in [("setup", 0.0), ("enter",), *sets, ("exit",)]:
                self.driver.apply(op)
            for inputs, step in run:
                for op in inputs:
                    self.driver.apply(op)
                status = self.driver.apply(step)[0]
                assert status == 0 and self.driver.clean  # (op_step asserts the details)

        @rule(op=ops["step_at"])
        def step_at_a_wrong_time(self, op):
            self.driver.apply(op)

        @rule(op=st.one_of(ops["get_state"], ops["set_state"], ops["serialize"], ops["deserialize"],
                           ops["free_state"]))
        def fmu_state(self, op):
            self.driver.apply(op)

        @rule(op=ops["garbage_state"])
        def garbage_state(self, op):
            self.driver.apply(op)

        @rule(op=ops["wrong_access"])
        def wrong_access(self, op):
            self.driver.apply(op)

        @rule()
        def terminate(self):
            self.driver.apply(("terminate",))

        @rule(sequence=init_sequence)
        def reset(self, sequence):
            self.driver.apply(("reset",))
            self.initialization(sequence)

        @rule(probe=probe)
        def reset_vs_fresh(self, probe):
            """Reset, then the same sequence on the reset instance and on a new one: bit-identical observations."""
            counters["ops"]["reset_vs_fresh"] = counters["ops"].get("reset_vs_fresh", 0) + 1
            sets, body = probe
            sequence = ([] if sets is None else [("setup", 0.0), ("enter",), *sets, ("exit",)]) + body
            older = self.driver.states, self.driver.blobs
            self.driver.states, self.driver.blobs = [], []  # probe-local, so both sides see the same lists
            observed = [canon(self.driver.apply(("reset",)))] + [canon(self.driver.apply(op)) for op in sequence]
            fresh = Driver(info, trace, counters)
            try:
                expected = [canon((0, [], fresh.values()))] + [canon(fresh.apply(op)) for op in sequence]
            finally:
                fresh.close()
            self.driver.states, self.driver.blobs = older[0] + self.driver.states, older[1] + self.driver.blobs
            for i, (got, want) in enumerate(zip(observed, expected)):
                assert got == want, (f"after reset, call {i} {(['reset'] + sequence)[i]!r:.120} differs from a new "
                                     f"instance:\n reset: {got!r:.600}\n new:   {want!r:.600}")

        @rule(data=st.data())
        def state_of_another_life(self, data):
            """A blob serialized before a reset or by a freed instance, restored here."""
            if self.driver.blobs:
                self.driver.apply(("deserialize", data.draw(st.integers(0, 50))))
                self.driver.apply(("set_state", -1))

        @rule(sequence=init_sequence)
        def free_and_instantiate(self, sequence):
            blobs = self.driver.blobs
            self.driver.close()
            self.driver = Driver(info, trace, counters)
            self.driver.blobs = blobs  # serialized states outlive their instance
            self.initialization(sequence)

    return FmuCalls


def fuzz(fmu_path, examples, trace_path):
    from fmpy import extract
    from hypothesis import HealthCheck, Phase, settings
    from hypothesis.stateful import run_state_machine_as_test

    with tempfile.TemporaryDirectory(prefix="pendubot_fuzz_") as folder:
        info = ModelInfo(fmu_path, extract(fmu_path, unzipdir=folder))
        trace = Trace(trace_path)
        counters = {"model": info.model, "examples": 0, "calls": 0, "ok_steps": 0, "bad_values": 0, "ops": {}}
        machine = make_machine(info, trace, counters)
        run_state_machine_as_test(machine, settings=settings(
            max_examples=examples, stateful_step_count=STEPS_PER_EXAMPLE, deadline=None, database=None,
            derandomize=not RANDOM, print_blob=True, suppress_health_check=list(HealthCheck),
            # no Phase.explain: its line tracing also traces the FMUs' Python code, which then crawls
            phases=(Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink)))
        print(SUMMARY_TAG + json.dumps(counters), flush=True)


if __name__ == "__main__":
    import faulthandler
    faulthandler.enable()  # a crash prints the Python stack of the call that crashed to stderr
    faulthandler.dump_traceback_later(float(os.environ.get("PENDUBOT_FUZZ_HANG_S", TIMEOUT_S - 10)), exit=True)
    fuzz(sys.argv[1], int(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else None)
