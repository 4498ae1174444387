"""Fuzzing the FMUs through fmpy: hypothesis rule-based state machines drive random FMI 2.0 call sequences.

The FMUs' Linux binary is the C guard native/pendubot_fmi2_proxy.c in front of pythonfmu; this file checks its
semantics (and the Python slaves', fmu_runtime/guarded_slave.py) call by call, with the exact status of every call.

Calls: instantiate (logging on or off), setupExperiment, enter/exitInitializationMode, fmi2Set/GetReal and Integer
on any variable (by its type), doStep with random steps (also at a wrong time), get/set/free/serialize/
deserializeFMUstate, reset, terminate, freeInstance, setDebugLogging, fmi2Get*Status, the functions the FMUs do not
provide (cancelStep, directional and input/output derivatives); values include NaN, +-inf, +-1e308, denormals,
negatives and full-range integers. Illegal calls are in the mix too: every call in a phase that does not allow it
(doStep before initialization, enterInitializationMode twice, setupExperiment after it, get in instantiated, set
after terminate, ...), a non-finite start time, step or communication point, a value reference that is unknown or
of another type, a fixed parameter set after initialization, FMU-state handles that are NULL, freed or made up,
serialized states that are garbage: random bytes, random JSON, truncated, one byte flipped, tampered JSON, another
FMU's GUID, an invalid phase in the header; and, with a correct header and checksum built around them (as the C
code computes it), random bytes, random JSON, truncated or tampered JSON, which reach the Python slave's own check.

Properties (every call is checked; a violation is shrunk by hypothesis to a minimal call sequence):
- the host process never crashes or hangs: each FMU is fuzzed in its own subprocess (this file run as a script);
  a signal or a timeout fails the test with the last calls of the example that killed it;
- every call returns a status, never fmi2Fatal; every message is passed as data ("%s") with a category that
  matches its status (logStatusError ...) and only when the logging settings (loggingOn, setDebugLogging) let it
  through, errors always; the status of a call is the worst status logged during it (fmi2Discard of a step comes
  with a warning), so with logging on a non-OK status always comes with a message, with logging off an error does;
- a call outside the phases that allow it (FMI 2.0 co-simulation state machine, enforced by the guard) returns
  exactly fmi2Error with exactly the message "<instance>: fmi2X is not allowed when the instance is <phase>";
  every other refused call (argument checks of the guard, value-reference, fixed-parameter and time checks of the
  slave, garbage FMU states) returns exactly fmi2Error with exactly its message (or its stated start); a refused
  call leaves everything as it was: the serialized FMU state (all variables, the slave's internal state, the
  guard's phase and last successful time) is byte-identical before and after, and no FMU state is made;
- statuses are exact where the semantics fix them: a legal call is fmi2OK without a message;
  exitInitializationMode with invalid parameters is fmi2Error with the problems, puts the instance in step mode,
  and every doStep then is fmi2Error with the same problems until a tunable parameter is set; a doStep with a
  non-finite input is fmi2Error naming the inputs; one whose state would become non-finite is fmi2Discard with a
  warning and changes nothing; fmi2GetRealStatus(fmi2LastSuccessfulTime) is the end of the last accepted step;
- after fmi2Reset the instance behaves like a fresh one: the same random call sequence on a reset instance and on
  a new instance gives bit-identical statuses, values, serialized states and messages;
- setFMUstate gives back exactly the state saved, phase included (also via serialize/deserialize, also after
  reset or in a new instance): its serialization is byte-identical to the one saved, and so are the values;
  serialize(deserialize(bytes)) gives the same bytes back;
- a legal sequence with legal values (model-specific ranges below) gives fmi2OK everywhere, no error message
  and finite outputs; a NaN input comes out as NaN on the outputs that depend on it (NoiseSource, LqrGain,
  SwingUpController).

Every run draws new sequences: the seed is printed (in the test's report line and in every failure) and
PENDUBOT_FUZZ_SEED=<seed> runs the same sequences again. CI runs FUZZ_EXAMPLES (default 100) examples per FMU, the
FMUs in parallel subprocesses, and checks that each FMU's refusal paths were reached (every outcome listed in
test_fuzz_fmu_call_sequences, and a refused fixed-parameter set after initialization for each FMU that has fixed
parameters: all but SwingUpController). The rule fixed_parameter_in_step_mode aims at that refusal: without it
seed 12345 reached it in neither ExtendedKalmanEstimator nor AdaptiveKalmanEstimator, with it 65 and 82 times.
Measured (2026-12-20, seeds 1, 2, 3, 4): every FMU reached every path in every run, 82 to 148 s for the eight on
the shared 2-core machine. With the `continue` after the fixed-parameter refusal in fmu_runtime/guarded_slave.py
removed (in a copy), 7 of 8 fail (SwingUpController has no fixed parameter: the path cannot be reached there).
test_a_fixed_parameter_set_after_initialization_is_refused_and_changes_nothing checks the fixed-parameter refusal
deterministically for every FMU, whatever the fuzzer draws.
A longer run:  PENDUBOT_FUZZ_EXAMPLES=2000 .venv/bin/python -m pytest -q tests/test_fmu_fuzz.py
(PENDUBOT_FUZZ_STEPS sets the calls per example.)
One FMU by hand:  .venv/bin/python tests/test_fmu_fuzz.py fmus/KalmanEstimator.fmu 2000 /tmp/trace.txt [SEED]
"""
import json
import math
import os
import random
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

DEFAULT_EXAMPLES = 100
EXAMPLES = int(os.environ.get("PENDUBOT_FUZZ_EXAMPLES", DEFAULT_EXAMPLES))
SEED_VARIABLE = "PENDUBOT_FUZZ_SEED"
STEPS_PER_EXAMPLE = int(os.environ.get("PENDUBOT_FUZZ_STEPS", 25))
TIMEOUT_S = 120 + 2.0 * EXAMPLES  # a hang (e.g. a doStep that never ends) fails the test instead of blocking CI
MODELS = ("PendubotPlant", "NoiseSource", "KalmanEstimator", "ExtendedKalmanEstimator", "AdaptiveKalmanEstimator",
          "LqrGain", "SwingUpController", "Supervisor")
SUMMARY_TAG = "FUZZ-SUMMARY "

# --- the pytest side: one subprocess per FMU ------------------------------------------------------------------

if __name__ != "__main__":
    import pytest

    @pytest.fixture(scope="module")
    def fuzz_seed():
        """This run's seed: PENDUBOT_FUZZ_SEED, or a new one (printed, so that a failure can be run again)."""
        given = os.environ.get(SEED_VARIABLE, "")
        seed = int(given) if given else random.SystemRandom().randrange(2 ** 32)
        print(f"\nfuzzing with {SEED_VARIABLE}={seed}", file=sys.__stderr__, flush=True)
        return seed

    @pytest.fixture(scope="module")
    def fuzz_runs(built_fmus, tmp_path_factory, fuzz_seed, request):
        """Start the fuzzers of the selected tests at once (each in its own process); model -> (process, trace)."""
        folder = tmp_path_factory.mktemp("fuzz")
        runs = {}
        selected = {item.callspec.params["model"] for item in request.session.items
                    if getattr(item, "originalname", "") == "test_fuzz_fmu_call_sequences"}
        for model in [m for m in MODELS if m in selected]:
            trace = folder / f"{model}.trace"
            command = [sys.executable, __file__, str(built_fmus[model]), str(EXAMPLES), str(trace), str(fuzz_seed)]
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

    @pytest.mark.slow
    @pytest.mark.parametrize("model", MODELS)
    def test_fuzz_fmu_call_sequences(fuzz_runs, fuzz_seed, built_fmus, model, capsys):
        process, trace = fuzz_runs[model]
        again = (f"run again with {SEED_VARIABLE}={fuzz_seed} .venv/bin/python -m pytest -q {__file__} -k {model}"
                 f" (PENDUBOT_FUZZ_EXAMPLES={EXAMPLES})")
        try:
            out, err = process.communicate(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
            pytest.fail(f"{model}: the fuzzer did not finish in {TIMEOUT_S} s (a call hangs?); {again}; last calls "
                        f"of the running example:\n{_trace_tail(trace)}\nstderr:\n{err[-3000:]}")
        if process.returncode < 0:
            pytest.fail(f"{model}: the host process CRASHED (signal {-process.returncode}); {again}; last calls of "
                        f"the example that crashed it:\n{_trace_tail(trace)}\nstderr:\n{err[-3000:]}")
        assert process.returncode == 0, \
            f"{model}: a property failed; {again}\nstdout:\n{out[-6000:]}\nstderr:\n{err[-8000:]}"
        (line,) = [line for line in out.splitlines() if line.startswith(SUMMARY_TAG)]
        summary = json.loads(line[len(SUMMARY_TAG):])
        with capsys.disabled():  # the counts are part of the test's report, also in a quiet run
            print(f"\n{model} {SEED_VARIABLE}={fuzz_seed} {json.dumps(summary)}")
        assert summary["model"] == model
        assert summary["examples"] >= EXAMPLES  # hypothesis really ran the examples asked for
        # the sequences reached the interesting places: stepping, state round trips, reset, the illegal calls
        unreached = [op for op in ("step", "set_state", "deserialize", "garbage_state", "reset_vs_fresh",
                                   "wrong_access", "fmi_status", "bad_handle", "unsupported", "debug_logging")
                     if not summary["ops"].get(op)]
        assert not unreached and summary["ok_steps"] > 0 and summary["bad_values"] > 0, \
            f"{model}: not reached: {unreached}; {again} or raise PENDUBOT_FUZZ_EXAMPLES ({summary})"
        # every refusal path: the guard's phase and argument checks, the slave's (value references, fixed
        # parameters, wrong-time steps), forged states, invalid parameters at exit and at doStep
        paths = ["not_allowed", "guard_refused", "slave_refused", "forged_state_refused", "exit_error", "step_error",
                 "logging_off"]
        if fixed_parameters(built_fmus[model]):
            paths.append("fixed_refused")
        unreached = [outcome for outcome in paths if not summary["outcomes"].get(outcome)]
        assert not unreached, f"{model}: refusal paths not reached: {unreached}; {again} or raise " \
                              f"PENDUBOT_FUZZ_EXAMPLES ({summary['outcomes']})"

    def fixed_parameters(fmu):
        from fmpy import read_model_description
        return [v for v in read_model_description(str(fmu)).modelVariables
                if v.causality == "parameter" and v.variability == "fixed"]

    @pytest.mark.fmu
    @pytest.mark.parametrize("model", MODELS)
    def test_a_fixed_parameter_set_after_initialization_is_refused_and_changes_nothing(open_fmu, built_fmus, model):
        """FMI 2.0 forbids setting a fixed parameter after initialization; the runtime (fmu_runtime/guarded_slave.py,
        _set_values) refuses it with fmi2Error and keeps the value. For each fixed parameter of each FMU: the set is
        fmi2Error with the runtime's message, the value reads as before, the serialized FMU state (every variable
        and the model's internal state) is byte-identical, and the next step equals that of an instance that was
        not asked. SwingUpController has no fixed parameter (every parameter is tunable), so there it checks that
        the description says so and that a tunable parameter set after initialization is taken up."""
        fixed = fixed_parameters(built_fmus[model])
        if not fixed:
            assert model == "SwingUpController", f"{model} has no fixed parameter"
            fmu = open_fmu(model)
            assert fmu.initialize() == 0
            fmu.set(q1=-HALF_PI + 0.3, q2=0.2, qd1=0.1, qd2=-0.1)
            before = fmu.get("tau")
            assert fmu.set(tau_max=1e-3) == 0 and fmu.get("tau_max") == 1e-3
            assert fmu.do_step(0.0, 0.01) == 0, fmu.errors()
            assert fmu.get("tau") != before and abs(fmu.get("tau")) <= 1e-3
            return
        for v in fixed:
            fmu, twin = open_fmu(model), open_fmu(model, instance_name=f"{model}_twin")
            for instance in (fmu, twin):
                assert instance.initialize() == 0 and instance.do_step(0.0, 0.01) == 0, instance.errors()
            start = fmu.get(v.name)
            new = start + 1 if v.type == "Integer" else start + 0.25
            state = fmu.fmu.getFMUstate()
            before = fmu.fmu.serializeFMUstate(state)
            fmu.fmu.freeFMUstate(state)
            assert fmu.set(**{v.name: new}) == 3, f"{model}.{v.name}: a fixed parameter set in step mode was accepted"
            assert f"on the fixed parameter {v.name} in phase 'stepping' ignored" in fmu.errors()[-1], fmu.errors()
            assert fmu.get(v.name) == start, f"{model}.{v.name}: refused, but the value is now {fmu.get(v.name)}"
            state = fmu.fmu.getFMUstate()
            after = fmu.fmu.serializeFMUstate(state)
            fmu.fmu.freeFMUstate(state)
            assert after == before, f"{model}.{v.name}: the refused set changed the FMU state"
            outputs = [o.name for o in read_outputs(built_fmus[model])]
            assert fmu.do_step(0.01, 0.01) == twin.do_step(0.01, 0.01) == 0, (fmu.errors(), twin.errors())
            assert fmu.get(*outputs) == twin.get(*outputs), f"{model}.{v.name}: the refused set changed the run"
            fmu.close()
            twin.close()

    def read_outputs(fmu):
        from fmpy import read_model_description
        return [v for v in read_model_description(str(fmu)).modelVariables if v.causality == "output"]


    @pytest.mark.fmu
    def test_kalman_outputs_follow_the_filter_when_time_cannot_move(open_fmu):
        """Found by the 2000-example run: at t = 1e16 a step of 0.01 leaves the communication point where it was
        (0.01 is below the spacing of doubles there), but the filter advances; the estimator's output caches were
        keyed on the communication point and kept showing the values from before. Reference: the plain filter."""
        from pendubot.sources import kalman as kf
        from pendubot.sources import kalman_defaults as kd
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
NON_FINITE = (math.nan, -math.nan, math.inf, -math.inf)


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
              "Rn_11": st.floats(1e-4, 1e-1), "Rn_22": st.floats(1e-4, 1e-1), "sensors": st.sampled_from([2, 4]),
              "y3": around(0.0, 1.0), "y4": around(0.0, 1.0), "Rn_33": st.floats(1e-4, 1e-1),
              "Rn_44": st.floats(1e-4, 1e-1)}
    kalman.update({f"Qn_{i}{i}": st.floats(0.0, 1e-4) for i in range(1, 5)})  # Qn, Rn are diagonal by default
    lqr = {"q1": around(HALF_PI, 0.5), "q2": around(0.0, 1.0), "qd1": around(0.0, 1.0), "qd2": around(0.0, 1.0),
           "q1_op": around(HALF_PI, 0.1), "q2_op": around(0.0, 0.1), "tau_max": st.floats(0.1, 1000.0)}
    lqr.update({f"K{i}": around(0.0, 100.0) for i in range(1, 5)})
    lqr["wrap_angles"] = st.integers(0, 1)
    ekf = {name: kalman[name] for name in kalman if name not in ("gain_mode", "q1_op", "q2_op")}
    ekf.update({name: plant[name] for name in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g", "b1", "b2")})
    ekf["substeps"] = st.integers(1, 4)
    adaptive = {name: ekf[name] for name in ekf if name != "substeps"}
    adaptive.update({"mass_std": st.floats(1e-3, 0.3), "mass_walk": st.floats(0.0, 1e-4),
                     "mass_range": st.floats(0.05, 0.95)})
    # the swing-up law from anywhere (it wraps q1, and its torque is clipped): any finite state, gains >= 0
    swing_up = {"q1": around(0.0, 10.0), "q2": around(0.0, 10.0), "qd1": around(0.0, 20.0),
                "qd2": around(0.0, 20.0), "kpos": st.floats(0.0, 10.0), "ke": st.floats(0.0, 1e4),
                "k": st.floats(0.0, 10.0), "kv": st.floats(0.0, 100.0), "v_max": st.floats(0.0, 100.0),
                "tau_max": st.floats(1e-3, 10.0)}
    swing_up.update({name: plant[name] for name in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g", "b1",
                                                    "b2")})
    # the state in and out of the catch region (x' P x <= catch_level: within a few mrad and mrad/s of upright
    # with the default P) and beyond the release angle; P's diagonal raised (P stays symmetric positive definite:
    # the default is close to singular, so a lower diagonal entry may not be legal)
    supervisor = {"q1": st.one_of(around(HALF_PI, 0.003), around(HALF_PI, 4.0)),
                  "q2": st.one_of(around(0.0, 0.003), around(0.0, 4.0)),
                  "qd1": st.one_of(around(0.0, 0.003), around(0.0, 10.0)),
                  "qd2": st.one_of(around(0.0, 0.003), around(0.0, 10.0)),
                  "tau_swing_up": around(0.0, 2.0), "tau_balance": around(0.0, 2.0),
                  "catch_level": st.floats(1e-4, 1.0), "release_angle": st.floats(0.2, 3.0),
                  "mode_0": st.integers(0, 1)}
    diagonal = (1164.5687467369098, 485.5535313975451, 1132.1953439301647, 420.16143355432166)   # the default P's
    supervisor.update({f"P_{i}{i}": st.floats(1.0, 3.0).map(lambda f, p=p: p * f) for i, p in enumerate(diagonal, 1)})
    return {"PendubotPlant": plant, "NoiseSource": noise, "KalmanEstimator": kalman, "ExtendedKalmanEstimator": ekf,
            "AdaptiveKalmanEstimator": adaptive, "LqrGain": lqr, "SwingUpController": swing_up,
            "Supervisor": supervisor}


# outputs that follow their inputs whatever the phase. Not the Supervisor: a NaN state selects swinging up
# (modes: nothing balances a NaN state), its mode and count are integers, and tau passes on the swing-up
# torque as it is
NAN_PROPAGATING = ("NoiseSource", "LqrGain", "SwingUpController")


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


# --- what the C guard promises (native/pendubot_fmi2_proxy.c) ----------------------------------------------

PHASES = ("instantiated", "initialization", "stepping", "terminated")
PHASE_CODE = {"instantiated": 1, "initialization": 2, "stepping": 4, "terminated": 8}  # as in the header
PHASE_TEXT = {"instantiated": "instantiated (call fmi2EnterInitializationMode next)",
              "initialization": "initialization mode (call fmi2ExitInitializationMode next)",
              "stepping": "step mode",
              "terminated": "terminated (call fmi2Reset or fmi2FreeInstance next)"}
GET_PHASES = ("initialization", "stepping", "terminated")
SET_PHASES = ("instantiated", "initialization", "stepping")
STATUS_PHASES = ("stepping", "terminated")
ALLOWED = {"fmi2SetupExperiment": ("instantiated",), "fmi2EnterInitializationMode": ("instantiated",),
           "fmi2ExitInitializationMode": ("initialization",), "fmi2DoStep": ("stepping",),
           "fmi2Terminate": ("stepping",),
           **{f"fmi2Get{t}": GET_PHASES for t in ("Real", "Integer", "Boolean", "String")},
           **{f"fmi2Set{t}": SET_PHASES for t in ("Real", "Integer", "Boolean", "String")},
           **{f"fmi2Get{t}Status": STATUS_PHASES for t in ("", "Real", "Integer", "Boolean", "String")}}
# every other call (FMU states, reset, setDebugLogging, the unsupported functions) is allowed in every phase
CATEGORY = {1: "logStatusWarning", 2: "logStatusDiscard", 3: "logStatusError", 4: "logStatusFatal"}
KNOWN_CATEGORIES = ("logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll")
STATUS_KINDS = {"fmi2DoStepStatus": 0, "fmi2PendingStatus": 1, "fmi2LastSuccessfulTime": 2, "fmi2Terminated": 3}

# serialized FMU states: an 88-byte header, then pythonfmu's JSON (layout: native/README.md, "The guard")
STATE_MAGIC, HEADER_SIZE = b"PDBTST01", 88
GUID_AT, PHASE_AT, TIME_AT, START_AT, LENGTH_AT, CHECKSUM_AT = 8, 48, 56, 64, 72, 80
U64 = 2 ** 64 - 1


def c_g(x):
    """printf("%g", x) of glibc (Python's %g, but a NaN with the sign bit set is "-nan")."""
    if math.isnan(x):
        return "-nan" if math.copysign(1.0, x) < 0 else "nan"
    return "%g" % x


def fnv1a(data, h=0xcbf29ce484222325):
    for byte in data:
        h = ((h ^ byte) * 0x100000001b3) & U64
    return h


def seal(header, payload, **fields):
    """A serialized state: `header` (the first HEADER_SIZE bytes of a real one) with the given fields replaced, the
    length of `payload`, and the checksum computed as the C code does (FNV-1a over header[:72] and payload)."""
    h = bytearray(header[:HEADER_SIZE])
    if "guid" in fields:
        h[GUID_AT:PHASE_AT] = fields["guid"].encode()[:PHASE_AT - GUID_AT].ljust(PHASE_AT - GUID_AT, b"\0")
    if "phase" in fields:
        struct.pack_into("<I", h, PHASE_AT, fields["phase"])
    struct.pack_into("<Q", h, LENGTH_AT, len(payload))
    struct.pack_into("<Q", h, CHECKSUM_AT, fnv1a(payload, fnv1a(h[:CHECKSUM_AT])))
    return bytes(h) + payload


def guard_verdict(blob, name, guid):
    """The message with which fmi2DeSerializeFMUstate refuses `blob` (its checks in its order), None if it passes."""
    n = len(blob)
    if n < HEADER_SIZE or blob[:8] != STATE_MAGIC:
        return (f"{name}: the {n} bytes given to fmi2DeSerializeFMUstate are no serialized state of this FMU (it "
                "writes them with fmi2SerializeFMUstate)")
    written = blob[GUID_AT:PHASE_AT].split(b"\0")[0]
    if written != guid.encode():
        try:
            shown = written.decode("utf-8")
        except UnicodeDecodeError:
            shown = "?"
        return (f"{name}: fmi2DeSerializeFMUstate: the state was serialized by another FMU (GUID {shown}, this one "
                f"is {guid})")
    (phase,) = struct.unpack_from("<I", blob, PHASE_AT)
    (length,) = struct.unpack_from("<Q", blob, LENGTH_AT)
    (checksum,) = struct.unpack_from("<Q", blob, CHECKSUM_AT)
    if length != n - HEADER_SIZE:
        return f"{name}: fmi2DeSerializeFMUstate with {n} bytes; the state written had {(length + HEADER_SIZE) & U64}"
    if checksum != fnv1a(blob[HEADER_SIZE:], fnv1a(blob[:CHECKSUM_AT])) or phase not in PHASE_CODE.values():
        return f"{name}: fmi2DeSerializeFMUstate: the bytes are corrupt (checksum mismatch)"
    return None


def payload_of(blob):
    return json.loads(blob[HEADER_SIZE:])


def header_time(blob):
    return struct.unpack_from("<d", blob, TIME_AT)[0]


def delivers(logging_on, categories, status, category):
    """Whether the guard passes a message to the host (its `wanted`): errors always, else by the settings."""
    if status >= 3:
        return True
    if not logging_on:
        return False
    return not categories or any(c in (category, "logAll") for c in categories)


class Instance:
    """One fmpy FMU2Slave with a message log; `call` checks the status and message properties of every call."""

    def __init__(self, info, trace, counters, name="fuzzed", logging=True):
        from ctypes import CFUNCTYPE, c_char_p, c_int, c_void_p, cast
        from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
        self.info, self.trace, self.counters, self.name = info, trace, counters, name
        self.messages = []   # (status, category, format, text)
        self.returned = []   # the statuses the FMI functions returned during the current `call`
        self.logging_on, self.categories = logging, []
        self.fmu = FMU2Slave(guid=info.md.guid, unzipDirectory=info.unzip_dir,
                             modelIdentifier=info.model, instanceName=name)
        fmpy_call = self.fmu._call

        def recording_call(fname, *args):  # fmpy raises only for statuses above fmi2Warning: record them all
            from fmpy.fmi1 import FMICallException
            try:
                result = fmpy_call(fname, *args)
            except FMICallException as exc:
                self.returned.append(exc.status)
                raise
            if self.fmu._functions[fname].restype == c_int:
                self.returned.append(result)
            return result
        self.fmu._call = recording_call
        # No fmpy.logging.addLoggerProxy here: its target logger is one process-global pointer, so with two
        # instances alive all messages would go to the newer one, and a log after that one's callback was
        # garbage-collected jumps into freed memory. The guard passes every message as ("%s", text): on x86-64
        # (System V) the one variadic argument arrives where a sixth parameter would, so it is declared as one.
        self._logger = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p, c_void_p)(self._log)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = cast(self._logger, fmi2CallbackLoggerTYPE)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = callbacks  # the FMU keeps a pointer to this struct: it must outlive the instance
        self.trace.write(f"instantiate {name} loggingOn={logging}")
        self.fmu.instantiate(loggingOn=logging, callbacks=callbacks)
        self.alive = True

    def _log(self, env, instance, status, category, fmt, arg):
        from ctypes import string_at
        text = string_at(arg) if fmt == b"%s" and arg else fmt
        self.messages.append((int(status), category, fmt, text.decode("utf-8", errors="replace")))

    def delivers(self, status, category):
        return delivers(self.logging_on, self.categories, status, category)

    def full_logging(self):
        return all(self.delivers(s, CATEGORY[s]) for s in (1, 2))

    def call(self, what, fn, *args):
        """(status, result, new messages as (status, text)). Asserts: a status in OK..Error that is the worst
        status logged during the call, no fatal, each message as data, with its category, and only if wanted."""
        from fmpy.fmi1 import FMICallException
        self.trace.write(f"{what} {args!r}"[:400])
        self.counters["calls"] += 1
        mark, self.returned = len(self.messages), []
        try:
            result, raised = fn(*args), None
        except FMICallException as exc:
            result, raised = None, exc.status
        assert self.returned, f"{what}: no FMI function was called"
        status = max(self.returned)
        assert raised is None or raised == status, (what, raised, self.returned)
        new = self.messages[mark:]
        if status == 4 or any(s == 4 for s, *_ in new):
            self.alive = False  # the guard answers every later call with fmi2Error; do not rely on the instance
        assert status in (0, 1, 2, 3), f"{what}{args!r:.200} returned status {status}; messages {new}"
        assert not [m for m in new if m[0] == 4 or "Fatal py exception" in m[3]], f"{what}: fatal message {new}"
        for s, category, fmt, text in new:
            assert fmt == b"%s", f"{what}: a message not passed as data: format {fmt!r}"
            assert category and category.decode() == CATEGORY.get(s, category.decode()) and \
                category.decode() in KNOWN_CATEGORIES, f"{what}: message {text!r} of status {s} in {category!r}"
            assert self.delivers(s, category.decode()), (f"{what}: message {text!r} delivered although logging is "
                                                         f"{self.logging_on} with categories {self.categories}")
        worst = max((min(s, 3) for s, *_ in new), default=0)
        assert status >= worst, f"{what} returned {status}, but a message of status {worst} was logged: {new}"
        if status == 3:
            assert worst == 3, f"{what}{args!r:.200} returned fmi2Error without an error message: {new}"
        if self.full_logging():
            assert status == worst or (status == 2 and worst == 1 and what == "doStep"), \
                f"{what}{args!r:.200} returned {status}; messages {new}"
        if not self.logging_on:
            self.counters["outcomes"]["logging_off"] = self.counters["outcomes"].get("logging_off", 0) + 1
        return status, result, [(s, text) for s, _, _, text in new]

    def do_step(self, t, h):
        return self.call("doStep", self.fmu.doStep, t, h)

    def reader(self, type_name, vrs):
        """fmi2GetReal/Integer that returns the values also with fmi2Error (fmpy raises and drops them): an output
        the slave cannot compute is NaN (0 for an integer) then, and the status is in `call`'s record."""
        from fmpy.fmi1 import FMICallException
        from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference
        vr = (fmi2ValueReference * len(vrs))(*vrs)
        values = ((fmi2Real if type_name == "Real" else fmi2Integer) * len(vrs))()

        def read():
            try:
                getattr(self.fmu, f"fmi2Get{type_name}")(self.fmu.component, vr, len(vrs), values)
            except FMICallException:
                pass
            return list(values)
        return read

    def free(self):
        if self.alive:
            self.alive = False
            self.trace.write("freeInstance")
            self.fmu.freeInstance()


class Driver:
    """Applies operations to one instance and keeps what the FMU must be: phase, start time, communication point,
    the parameter problems of the run (known list, or None while a tunable change is unchecked), 'clean'.

    clean: since instantiate/reset only legal calls with legal values happened, so everything must succeed with
    finite outputs. Every operation returns an observation (compared bit-exactly in the reset property)."""

    def __init__(self, info, trace, counters, name="fuzzed", logging=True):
        self.info, self.trace, self.counters = info, trace, counters
        self.inst = Instance(info, trace, counters, name, logging)
        self.name, self.guid = name, info.md.guid
        self.fresh_model()
        self.states = []  # [(fmi2FMUstate, snapshot)]
        self.blobs = []   # [(bytes, snapshot)]

    def fresh_model(self):
        self.phase, self.start, self.t, self.clean, self.problems = "instantiated", 0.0, None, True, None
        self.guard_t = 0.0  # the guard's last successful time (fmi2LastSuccessfulTime, also in the serialized header)

    def snapshot(self, blob):
        return dict(phase=self.phase, start=self.start, t=self.t, clean=self.clean, problems=self.problems,
                    guard_t=self.guard_t, blob=blob, values=self.values())

    def restore_model(self, snap):
        self.phase, self.start, self.t, self.clean = snap["phase"], snap["start"], snap["t"], snap["clean"]
        self.problems, self.guard_t = snap["problems"], snap["guard_t"]

    def outcome(self, what):
        self.counters["outcomes"][what] = self.counters["outcomes"].get(what, 0) + 1

    def not_allowed(self, call):
        """The guard's message for `call` in the current phase, or None if the phase allows it."""
        if self.phase in ALLOWED.get(call, PHASES):
            return None
        return f"{self.name}: {call} is not allowed when the instance is {PHASE_TEXT[self.phase]}"

    # --- reading ---------------------------------------------------------------------------------------------
    def fingerprint(self):
        """The serialized FMU state now: every variable, the slave's internal state, the guard's phase and time."""
        fmu = self.inst.fmu
        status, state, new = self.inst.call("getFMUstate", fmu.getFMUstate)
        assert status == 0 and not new, new
        status, blob, new = self.inst.call("serializeFMUstate", fmu.serializeFMUstate, state)
        assert status == 0 and not new, new
        status, _, new = self.inst.call("freeFMUstate", fmu.freeFMUstate, state)
        assert status == 0 and not new and not state, new
        assert blob[:8] == STATE_MAGIC and guard_verdict(blob, self.name, self.guid) is None, blob[:HEADER_SIZE]
        (phase,) = struct.unpack_from("<I", blob, PHASE_AT)
        assert phase == PHASE_CODE[self.phase], f"the guard's phase is {phase}, expected {self.phase}"
        assert canon(header_time(blob)) == canon(self.guard_t), \
            f"the guard's last successful time is {header_time(blob)!r}, expected {self.guard_t!r}"
        return blob

    def values(self, check=True, blob=None):
        """All Real and Integer values: one getReal and one getInteger where the phase allows them, with the output
        properties checked; in instantiated (where the guard refuses them) the variables of the serialized state."""
        info, fmu = self.info, self.inst.fmu
        vrs = [v.valueReference for v in info.reals]
        if self.phase not in GET_PHASES:
            status, _, new = self.inst.call("getReal(all)", fmu.getReal, vrs)
            assert status == 3 and new == [(3, self.not_allowed("fmi2GetReal"))], new
            variables = payload_of(blob or self.fingerprint())["variables"]
            values = {v.name: float(variables[v.name]) for v in info.reals}
            values.update({v.name: int(variables[v.name]) for v in info.integers})
            return values
        status, reals, new = self.inst.call("getReal(all)", self.inst.reader("Real", vrs))
        ints = []
        if info.integers:
            more_status, ints, more = self.inst.call("getInteger(all)", self.inst.reader(
                "Integer", [v.valueReference for v in info.integers]))
            status, new = max(status, more_status), new + more
        # an output that cannot be computed (e.g. from an invalid parameter) is NaN with an error: fmi2Error
        computing = f"{self.name}: computing output "
        assert all(s == 3 and text.startswith(computing) for s, text in new) and status == (3 if new else 0), \
            f"reading all variables: {status} {new}"
        if self.clean:
            assert status == 0, f"legal sequence, but reading logged errors: {new}"
        values = dict(zip([v.name for v in info.reals], reals))
        values.update(zip([v.name for v in info.integers], ints))
        if check:
            if self.clean:
                bad = {v.name: values[v.name] for v in info.outputs if not math.isfinite(values[v.name])}
                assert not bad, f"legal sequence with legal values, but non-finite outputs {bad}"
            if info.model in NAN_PROPAGATING:
                for out, deps in info.dependencies.items():
                    if any(math.isnan(values[d]) for d in deps):
                        assert math.isnan(values[out]), (f"input {deps} holds NaN, but the output {out} = "
                                                         f"{values[out]} looks valid")
        return values

    def refused(self, what, fn, message, outcome="guard_refused"):
        """A call that must be refused: exactly fmi2Error with exactly `message` (a text, or a predicate on the
        texts), and nothing changed. Returns the observation."""
        before = self.fingerprint()
        status, _, new = self.inst.call(what, fn)
        if callable(message):
            assert status == 3 and message([text for _, text in new]) and all(s == 3 for s, _ in new), \
                f"{what}: expected the refusal, got {status} {new}"
        else:
            assert status == 3 and new == [(3, message)], f"{what}: expected [(3, {message!r})], got {status} {new}"
        after = self.fingerprint()
        assert after == before, diff_states(before, after, f"before {what}", f"after the refused {what}")
        self.clean = False
        self.outcome("not_allowed" if " is not allowed when the instance is " in new[0][1] else outcome)
        return status, new, after

    # --- operations ------------------------------------------------------------------------------------------
    def apply(self, op):
        self.counters["ops"][op[0]] = self.counters["ops"].get(op[0], 0) + 1
        return getattr(self, "op_" + op[0])(*op[1:])

    def op_setup(self, start):
        fn = lambda: self.inst.fmu.setupExperiment(startTime=start)  # noqa: E731
        refusal = self.not_allowed("fmi2SetupExperiment") or (
            None if math.isfinite(start) else
            f"{self.name}: fmi2SetupExperiment with start time {c_g(start)}; give a finite start time")
        if refusal:
            return self.refused("setupExperiment", fn, refusal)
        status, _, new = self.inst.call("setupExperiment", fn)
        assert status == 0 and not new, new
        self.start = start
        return status, new

    def op_enter(self):
        return self.transition("enterInitializationMode", "fmi2EnterInitializationMode",
                               self.inst.fmu.enterInitializationMode, "initialization")

    def transition(self, call, fmi_name, fn, phase):
        """A call that only moves the state machine: refused where FMI 2.0 does not allow it, else fmi2OK with no
        message and the instance in `phase`."""
        refusal = self.not_allowed(fmi_name)
        if refusal:
            return self.refused(call, fn, refusal)
        status, _, new = self.inst.call(call, fn)
        assert status == 0 and not new, new
        self.phase = phase
        return status, new

    def op_exit(self):
        fn = self.inst.fmu.exitInitializationMode
        refusal = self.not_allowed("fmi2ExitInitializationMode")
        if refusal:
            return self.refused("exitInitializationMode", fn, refusal)
        status, _, new = self.inst.call("exitInitializationMode", fn)
        # invalid parameters: fmi2Error with the problems, and the instance is in step mode all the same
        assert all(s == 3 for s, _ in new) and status == (3 if new else 0), f"exitInitializationMode: {status} {new}"
        if self.clean:
            assert status == 0, f"legal initialization, but {new}"
        if status:
            self.clean = False
            self.outcome("exit_error")
        self.phase, self.t, self.guard_t = "stepping", self.start, self.start
        self.problems = [text for _, text in new]
        return status, new

    def op_set(self, name, value, legal):
        v = self.info.by_name[name]
        call = f"fmi2Set{v.type}"
        fn = self.inst.fmu.setInteger if v.type == "Integer" else self.inst.fmu.setReal
        what = f"set{v.type}({name})"
        if not legal:
            self.clean = False
            self.counters["bad_values"] += 1
        refusal = self.not_allowed(call)
        if refusal:
            return self.refused(what, lambda: fn([v.valueReference], [value]), refusal)
        if v.variability == "fixed" and self.phase == "stepping":  # illegal in FMI 2.0: refused by the slave
            self.outcome("fixed_refused")
            start = (f"{self.name}: {call} on the fixed parameter {name} in phase 'stepping' ignored (it stays ")
            return self.refused(what, lambda: fn([v.valueReference], [value]),
                                lambda texts: len(texts) == 1 and texts[0].startswith(start), "slave_refused")
        status, _, new = self.inst.call(what, fn, [v.valueReference], [value])
        assert status == 0 and not new, new
        after = self.values(check=False)[name]
        assert canon(after) == canon(int(value) if v.type == "Integer" else float(value)), (name, value, after)
        if v.causality == "parameter" and self.phase == "stepping":
            self.problems = None  # a tunable parameter changed during the run: checked again at the next doStep
        return status, new, after

    def op_get_all(self):
        return self.values()

    def step_refusal(self, t, h):
        return self.not_allowed("fmi2DoStep") or (
            None if math.isfinite(t) and math.isfinite(h) and h > 0.0 else
            f"{self.name}: fmi2DoStep at t = {c_g(t)} with step size {c_g(h)}; the communication point must be "
            "finite and the step positive and finite")

    def op_step(self, h, legal):
        t = self.t if self.t is not None else self.start
        if not legal:
            self.clean = False
            self.counters["bad_values"] += 1
        refusal = self.step_refusal(t, h)
        if refusal:
            return self.refused("doStep", lambda: self.inst.fmu.doStep(t, h), refusal) + (self.values(),)
        known = self.problems is not None
        before = self.fingerprint() if known else None
        status, _, new = self.inst.do_step(t, h)
        texts = [text for _, text in new]
        if self.clean:
            assert status == 0 and not new, f"legal doStep(t={t}, h={h}) failed: {status} {new}"
        if known:
            variables = payload_of(before)["variables"]
            inputs = sorted(f"{self.name}: input {v.name} = {float(variables[v.name])} is not finite; connect a "
                            "finite signal" for v in self.info.inputs if not math.isfinite(variables[v.name]))
            problems = self.problems
            if problems or inputs:  # refused before anything is computed
                assert status == 3 and all(s == 3 for s, _ in new) and texts[:len(problems)] == problems and \
                    sorted(texts[len(problems):]) == inputs, \
                    f"doStep with problems {problems} and inputs {inputs}: {status} {new}"
            else:
                assert status in (0, 2), f"doStep(t={t}, h={h}) with valid parameters and inputs: {status} {new}"
                if status == 2:  # the state would become non-finite: discarded, with a warning
                    discarded = f"{self.name}: doStep at t = {t} discarded: "
                    assert all(s == 1 and text.startswith(discarded) for s, text in new) and \
                        len(new) == (1 if self.inst.delivers(1, CATEGORY[1]) else 0), new
                    self.outcome("step_discard")
                else:
                    assert not new, new
            if status >= 2:
                after = self.fingerprint()
                assert after == before, diff_states(before, after, "before doStep", "after the refused doStep")
        else:
            assert status in (0, 2, 3), (status, new)
        if status <= 1:
            self.t = self.guard_t = t + h
            self.problems = []
            self.counters["ok_steps"] += 1
        else:
            self.clean = False  # fmi2Discard puts an FMI 2.0 slave into its stepFailed state
            if status == 3:
                self.outcome("step_error")
        return status, new, self.values()

    def op_step_at(self, offset, h):
        now = self.t if self.t is not None else self.start
        t = now + offset * max(1.0, abs(now))  # off by at least 1e-6 relative; the FMUs accept 1e-9
        message = self.step_refusal(t, h) or (
            f"{self.name}: doStep at t = {t!r}, but the current communication point is t = {self.t!r}; step from "
            "where the last step ended")
        return self.refused("doStep", lambda: self.inst.fmu.doStep(t, h), message, "slave_refused") + (self.values(),)

    def op_terminate(self):
        return self.transition("terminate", "fmi2Terminate", self.inst.fmu.terminate, "terminated")

    def op_reset(self):
        status, _, new = self.inst.call("reset", self.inst.fmu.reset)
        assert status == 0 and not new, new
        self.fresh_model()
        blob = self.fingerprint()
        return status, new, blob, self.values(blob=blob)

    def op_get_state(self):
        status, state, new = self.inst.call("getFMUstate", self.inst.fmu.getFMUstate)
        assert status == 0 and not new, new
        status, blob, new = self.inst.call("serializeFMUstate", self.inst.fmu.serializeFMUstate, state)
        assert status == 0 and not new, new
        snap = self.snapshot(blob)
        self.states.append((state, snap))
        return status, snap["values"], blob

    def op_set_state(self, index):
        if not self.states:
            return None
        state, snap = self.states[index % len(self.states)]
        status, _, new = self.inst.call("setFMUstate", self.inst.fmu.setFMUstate, state)
        assert status == 0 and not new, f"setFMUstate of a saved state: {new}"
        self.restore_model(snap)  # the phase too: the guard restores the phase saved with the state
        blob = self.fingerprint()
        assert blob == snap["blob"], diff_states(snap["blob"], blob, "saved", "restored")
        values = self.values(blob=blob)
        assert canon(values) == canon(snap["values"]), diff(snap["values"], values, "saved", "restored")
        return status, values

    def op_serialize(self, index):
        if not self.states:
            return None
        state, snap = self.states[index % len(self.states)]
        status, blob, new = self.inst.call("serializeFMUstate", self.inst.fmu.serializeFMUstate, state)
        assert status == 0 and not new and blob == snap["blob"], (new, diff_states(snap["blob"], blob, "saved", "now"))
        self.blobs.append((blob, snap))
        return status, len(blob)

    def op_deserialize(self, index):
        if not self.blobs:
            return None
        blob, snap = self.blobs[index % len(self.blobs)]
        status, state, new = self.inst.call("deSerializeFMUstate", self.inst.fmu.deSerializeFMUstate, blob)
        assert status == 0 and not new and state, new
        status, again, new = self.inst.call("serializeFMUstate", self.inst.fmu.serializeFMUstate, state)
        assert status == 0 and not new and again == blob, (new, diff_states(blob, again, "serialized", "again"))
        self.states.append((state, snap))
        return status

    def op_free_state(self, index):
        if not self.states:
            return None
        state, _ = self.states.pop(index % len(self.states))
        status, _, new = self.inst.call("freeFMUstate", self.inst.fmu.freeFMUstate, state)
        assert status == 0 and not new and not state, new
        return status

    def op_garbage_state(self, garbage):
        """Bytes that are no state of this FMU. With our header the guard refuses them at deserialization; with a
        correct header built around them they pass the guard and the slave refuses them at setFMUstate. Either
        way: exactly fmi2Error with the message, and nothing changed, no FMU state made."""
        from fmpy.fmi2 import fmi2FMUstate
        fmu = self.inst.fmu
        before = self.fingerprint()
        blob, forged = self.garbage_bytes(garbage, before)
        verdict = guard_verdict(blob, self.name, self.guid)
        assert (verdict is None) == forged, (garbage, verdict)
        state = fmi2FMUstate()
        status, _, new = self.inst.call("deSerializeFMUstate(garbage)", fmu.deSerializeFMUstate, blob, state)
        if not forged:
            assert status == 3 and new == [(3, verdict)] and not state, \
                f"garbage state {blob[:100]!r} (len {len(blob)}): expected [(3, {verdict!r})], got {status} {new}"
            self.outcome("guard_refused")
        else:
            assert status == 0 and not new and state, f"a state with a correct header was refused: {new}"
            status, _, new = self.inst.call("setFMUstate(garbage)", fmu.setFMUstate, state)
            refusal = (f"{self.name}: setFMUstate refused an invalid state (", "); nothing was changed. Pass a state "
                       "that this model saved with getFMUstate or serialized with serializeFMUstate")
            assert status == 3 and len(new) == 1 and new[0][0] == 3 and new[0][1].startswith(refusal[0]) and \
                new[0][1].endswith(refusal[1]), f"forged state {blob[HEADER_SIZE:HEADER_SIZE + 100]!r}: {status} {new}"
            status_free, _, more = self.inst.call("freeFMUstate(garbage)", fmu.freeFMUstate, state)
            assert status_free == 0 and not more and not state, more
            self.outcome("forged_state_refused")
        after = self.fingerprint()  # nothing was changed, so the clean flag stays as it was
        assert after == before, diff_states(before, after, "before", "after the refused state")
        return status, [text for _, text in new]

    def garbage_bytes(self, garbage, real):
        """(bytes, whether they carry a correct header) made from `garbage` and `real`, a serialized state."""
        kind, arg, forged = garbage
        payload = real[HEADER_SIZE:]
        if kind == "bytes":
            payload = arg
        elif kind == "json":
            payload = json.dumps(arg).encode()
        elif kind == "truncate":  # raw: the serialized state cut short; forged: its JSON cut short
            if not forged:
                return real[:int(arg * (len(real) - 1))], False
            payload = payload[:int(arg * (len(payload) - 1))]
        elif kind == "tamper":
            payload = json.dumps(tamper(payload_of(real), self.info, *arg)).encode()
            if not forged:
                return real[:HEADER_SIZE] + payload, False  # length or checksum no longer match
        elif kind == "flip":  # one byte changed anywhere, header or JSON
            position, mask = int(arg[0] * (len(real) - 1)), arg[1]
            flipped = bytearray(real)
            flipped[position] ^= mask
            return bytes(flipped), False
        elif kind == "foreign":  # a correct state of an FMU with another GUID
            return seal(real, payload, guid=arg), False
        elif kind == "phase":  # a correct checksum over a phase that does not exist
            return seal(real, payload, phase=arg), False
        return (seal(real, payload), True) if forged else (payload, False)

    def op_wrong_access(self, kind, index):
        info, fmu, name = self.info, self.inst.fmu, self.name
        ints, reals = info.integers, info.reals
        unknown = info.max_vr + 1 + index
        real = reals[index % len(reals)]
        integer = ints[index % len(ints)] if ints else None

        def no_such(call, vr):
            return (f"{name}: {call} with value reference {vr}, which this FMU does not have; take the value "
                    "references from modelDescription.xml")

        def wrong_type(call, v):
            return (f"{name}: {call} on {v.name} (value reference {v.valueReference}), which is a {v.type}; use "
                    f"fmi2Get/Set{v.type}")

        calls = {  # kind -> (FMI function, call, the slave's message)
            "setReal_on_integer": ("fmi2SetReal", lambda: fmu.setReal([integer.valueReference], [1.0]),
                                   wrong_type("fmi2SetReal", integer)) if ints else
            ("fmi2SetReal", lambda: fmu.setReal([unknown], [1.0]), no_such("fmi2SetReal", unknown)),
            "setInteger_on_real": ("fmi2SetInteger", lambda: fmu.setInteger([real.valueReference], [1]),
                                   wrong_type("fmi2SetInteger", real)),
            "getInteger_on_real": ("fmi2GetInteger", lambda: fmu.getInteger([real.valueReference]),
                                   wrong_type("fmi2GetInteger", real)),
            "getReal_on_integer": ("fmi2GetReal", lambda: fmu.getReal([integer.valueReference]),
                                   wrong_type("fmi2GetReal", integer)) if ints else
            ("fmi2GetReal", lambda: fmu.getReal([unknown]), no_such("fmi2GetReal", unknown)),
            "getBoolean": ("fmi2GetBoolean", lambda: fmu.getBoolean([real.valueReference]),
                           wrong_type("fmi2GetBoolean", real)),
            "getString": ("fmi2GetString", lambda: fmu.getString([real.valueReference]),
                          wrong_type("fmi2GetString", real)),
            "setBoolean": ("fmi2SetBoolean", lambda: fmu.setBoolean([real.valueReference], [True]),
                           wrong_type("fmi2SetBoolean", real)),
            "setString": ("fmi2SetString", lambda: fmu.setString([real.valueReference], ["1.5"]),
                          wrong_type("fmi2SetString", real)),
            "getReal_unknown_vr": ("fmi2GetReal", lambda: fmu.getReal([unknown]), no_such("fmi2GetReal", unknown)),
            "setReal_unknown_vr": ("fmi2SetReal", lambda: fmu.setReal([unknown], [2.0]),
                                   no_such("fmi2SetReal", unknown)),
            # pythonfmu hands value references to Python as signed 32-bit integers: 2**32 - 1 arrives as -1
            "getReal_max_vr": ("fmi2GetReal", lambda: fmu.getReal([2 ** 32 - 1]), no_such("fmi2GetReal", -1)),
        }
        call, fn, message = calls[kind]
        before = self.values(check=False)
        refusal = self.not_allowed(call)
        status, new, _ = self.refused(kind, fn, refusal or message, "slave_refused")
        after = self.values()
        assert canon(after) == canon(before), diff(before, after, "before", f"after {kind}")
        return status, [text for _, text in new]

    def op_fmi_status(self, function, kind):
        """fmi2Get*Status: the guard answers fmi2LastSuccessfulTime and fmi2Terminated, in step mode and
        terminated; everything else is fmi2Error with a message."""
        fmu, name = self.inst.fmu, self.name
        fn = getattr(fmu, f"get{function}Status")
        call = f"fmi2Get{function}Status"
        refusal = self.not_allowed(call)
        if not refusal:
            if function == "Real" and kind == STATUS_KINDS["fmi2LastSuccessfulTime"]:
                status, value, new = self.inst.call(call, fn, kind)
                assert status == 0 and not new, new
                assert canon(value) == canon(self.t), f"fmi2LastSuccessfulTime = {value!r}, last step ended at {self.t!r}"
                return status, value
            if function == "Boolean" and kind == STATUS_KINDS["fmi2Terminated"]:
                status, value, new = self.inst.call(call, fn, kind)
                assert status == 0 and not new and value is False, (value, new)
                return status, value
            refusal = {
                "Real": f"{name}: fmi2GetRealStatus answers only fmi2LastSuccessfulTime, into a non-NULL pointer",
                "Boolean": f"{name}: fmi2GetBooleanStatus answers only fmi2Terminated, into a non-NULL pointer",
                "Integer": f"{name}: fmi2GetIntegerStatus({kind}): FMI 2.0 defines no integer status",
                "String": f"{name}: fmi2GetStringStatus({kind}): there is no asynchronous step to ask about",
                "": f"{name}: fmi2GetStatus({kind}): there is no asynchronous step to ask about"}[function]
        status, new, _ = self.refused(call, lambda: fn(kind), refusal)
        return status, new

    def op_unsupported(self, function):
        fmu, name = self.inst.fmu, self.name
        vr = [self.info.reals[0].valueReference]
        calls = {
            "cancelStep": (fmu.cancelStep, f"{name}: fmi2CancelStep: doStep never runs asynchronously here"),
            "getDirectionalDerivative": (lambda: fmu.getDirectionalDerivative(vr, vr, [1.0]),
                                         f"{name}: fmi2GetDirectionalDerivative is not provided "
                                         "(providesDirectionalDerivative is false)"),
            "setRealInputDerivatives": (lambda: fmu.setRealInputDerivatives(vr, [1], [0.5]),
                                        f"{name}: fmi2SetRealInputDerivatives is not supported (canInterpolateInputs "
                                        "is false)"),
            "getRealOutputDerivatives": (lambda: fmu.getRealOutputDerivatives(vr, [1]),
                                         f"{name}: fmi2GetRealOutputDerivatives is not supported "
                                         "(maxOutputDerivativeOrder is 0)")}
        fn, message = calls[function]
        status, new, _ = self.refused(function, fn, message)
        return status, new

    def op_bad_handle(self, function, handle, pointer):
        """An FMU-state handle the guard never made or already freed: refused without being read."""
        from fmpy.fmi2 import fmi2FMUstate
        fmu, name = self.inst.fmu, self.name
        if handle == "freed":
            status, state, _ = self.inst.call("getFMUstate", fmu.getFMUstate)
            pointer = state.value
            self.inst.call("freeFMUstate", fmu.freeFMUstate, state)
        elif handle == "null":
            pointer = None
        state = fmi2FMUstate(pointer)
        call = {"set": "fmi2SetFMUstate", "free": "fmi2FreeFMUstate", "serialize": "fmi2SerializedFMUstateSize"}[
            function]
        fn = {"set": lambda: fmu.setFMUstate(state), "free": lambda: fmu.freeFMUstate(state),
              "serialize": lambda: fmu.serializeFMUstate(state)}[function]
        if pointer is None and function == "free":  # FMI: freeing a NULL state does nothing
            status, _, new = self.inst.call(call, fn)
            assert status == 0 and not new, new
            return status
        shown = "NULL (nil)" if pointer is None else hex(pointer)
        message = (f"{name}: {call} with {shown}, which is no FMU state of this FMU (freed, never made, or of another "
                   "FMU); pass one that fmi2GetFMUstate or fmi2DeSerializeFMUstate returned")
        status, new, _ = self.refused(call, fn, message)
        return status, new

    def op_debug_logging(self, on, categories):
        """fmi2SetDebugLogging: allowed in every phase; an unknown category is a warning (sent when the settings
        before or after the call let it through); from then on only what the new settings let through arrives."""
        unknown = [c for c in categories if c not in KNOWN_CATEGORIES]
        before = self.inst.logging_on, self.inst.categories
        self.inst.logging_on, self.inst.categories = on, list(categories)
        if not self.inst.delivers(1, CATEGORY[1]):  # the call is checked under the settings that let warnings out
            self.inst.logging_on, self.inst.categories = before
        warned = self.inst.delivers(1, CATEGORY[1])
        status, _, new = self.inst.call("setDebugLogging", self.inst.fmu.setDebugLogging, on, list(categories))
        self.inst.logging_on, self.inst.categories = on, list(categories)
        expected = [(1, f'{self.name}: unknown log category "{c}"; the categories are logStatusWarning, '
                        'logStatusDiscard, logStatusError, logStatusFatal, logAll') for c in unknown]
        assert status == (1 if unknown else 0) and new == (expected if warned else []), (status, new)
        return status, new

    def close(self):
        if self.inst.alive:
            for state, _ in self.states:
                self.inst.call("freeFMUstate", self.inst.fmu.freeFMUstate, state)
        self.states = []
        self.inst.free()


def diff(a, b, name_a, name_b):
    changed = {k: (a[k], b.get(k)) for k in a if canon(a[k]) != canon(b.get(k))}
    return f"values differ ({name_a}, {name_b}): {changed}"


def diff_states(a, b, name_a, name_b):
    """What differs between two serialized states (header fields, then the JSON parts)."""
    if a == b:
        return "same"
    lines = [f"serialized states differ ({name_a}, {name_b}):"]
    for field, at, fmt in (("phase", PHASE_AT, "<I"), ("last time", TIME_AT, "<d"), ("length", LENGTH_AT, "<Q")):
        x, y = struct.unpack_from(fmt, a, at)[0], struct.unpack_from(fmt, b, at)[0]
        if canon(x) != canon(y):
            lines.append(f" header {field}: {x!r} / {y!r}")
    try:
        ja, jb = payload_of(a), payload_of(b)
        for key in sorted(set(ja) | set(jb)):
            if key == "variables":
                for name in ja[key]:
                    if json.dumps(ja[key][name]) != json.dumps(jb[key].get(name)):
                        lines.append(f" {name}: {ja[key][name]!r} / {jb[key].get(name)!r}")
            elif json.dumps(ja.get(key)) != json.dumps(jb.get(key)):
                lines.append(f" {key}: {ja.get(key)!r:.300} / {jb.get(key)!r:.300}")
    except ValueError as exc:
        lines.append(f" (not JSON: {exc})")
    return "\n".join(lines)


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
    any_real = st.one_of(st.sampled_from(REAL_EXTREMES), st.sampled_from((math.nan, math.inf, -math.inf)),
                         st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e3, 1e3))
    any_int = st.one_of(st.sampled_from(INT_EXTREMES), st.integers(-2 ** 31, 2 ** 31 - 1))

    @st.composite
    def set_op(draw, names, legal_only=False):  # names, not fmpy variables: hypothesis reprs its arguments
        v = info.by_name[draw(st.sampled_from(names))]
        if legal_only or draw(st.integers(0, 3)):  # mostly legal values, so that runs get deep into stepping
            value = draw(legal[v.name]) if v.name in legal else info.start(v)
            return ("set", v.name, value, True)
        return ("set", v.name, draw(any_int if v.type == "Integer" else any_real), False)

    legal_h = st.floats(1e-3, 0.05)
    any_h = st.one_of(st.sampled_from((0.0, -0.01, math.nan, -math.nan, math.inf, -math.inf, 5e-324, 1e300, 1e-300,
                                       1.0)),
                      st.floats(allow_nan=True, allow_infinity=True))
    legal_step = legal_h.map(lambda h: ("step", h, True))
    step = st.one_of(legal_step, legal_step, any_h.map(lambda h: ("step", h, False)))
    offset = st.one_of(st.sampled_from((1e-6, -1e-6, 0.5, -0.5, 1e9, math.nan, math.inf, -math.inf)),
                       st.floats(1e-5, 10.0), st.floats(-10.0, -1e-5))
    forged = st.booleans()
    garbage = st.one_of(
        st.tuples(st.just("bytes"), st.binary(max_size=80), forged),
        st.tuples(st.just("bytes"), st.sampled_from((b"", b"\x00", b"\xff\xfe", b"null", b"[]", b"{}", b"1e999",
                                                      b'{"variables": {}}', b"[" * 5000, b"9" * 5000,
                                                      STATE_MAGIC + b"\0" * 72)), forged),
        st.tuples(st.just("json"), st.recursive(
            st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=6),
            lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=6), children,
                                                                              max_size=3), max_leaves=8), forged),
        st.tuples(st.just("truncate"), st.floats(0.0, 0.999), forged),
        st.tuples(st.just("tamper"), st.tuples(
            st.sampled_from(("drop_key", "extra_key", "top", "variable", "drop_variable", "extra_variable", "phase",
                             "internal")), st.integers(0, 500), st.integers(0, 5)), forged),
        st.tuples(st.just("flip"), st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), st.just(False)),
        st.tuples(st.just("foreign"), st.uuids().map(lambda u: "{%s}" % u), st.just(False)),
        st.tuples(st.just("phase"), st.one_of(st.sampled_from((0, 3, 5, 16, 2 ** 32 - 1)),
                                              st.integers(0, 2 ** 32 - 1)).filter(lambda p: p not in (1, 2, 4, 8)),
                  st.just(False)))
    wrong = st.tuples(st.just("wrong_access"), st.sampled_from((
        "setReal_on_integer", "setInteger_on_real", "getInteger_on_real", "getReal_on_integer", "getBoolean",
        "getString", "setBoolean", "setString", "getReal_unknown_vr", "setReal_unknown_vr", "getReal_max_vr")),
        st.integers(0, 200))
    index = st.integers(0, 50)
    start = st.one_of(st.just(0.0), st.sampled_from((1.5, -3.0, 1e9, math.nan, math.inf, -math.inf)),
                      st.floats(-1e3, 1e3))
    kinds = st.one_of(st.sampled_from(sorted(STATUS_KINDS.values())), st.integers(-2 ** 31, 2 ** 31 - 1))
    fmi_status = st.tuples(st.just("fmi_status"), st.sampled_from(("Real", "Boolean", "Integer", "String", "")),
                           kinds)
    unsupported = st.tuples(st.just("unsupported"), st.sampled_from((
        "cancelStep", "getDirectionalDerivative", "setRealInputDerivatives", "getRealOutputDerivatives")))
    bad_handle = st.tuples(st.just("bad_handle"), st.sampled_from(("set", "free", "serialize")),
                           st.sampled_from(("freed", "null", "made_up")), st.integers(1, 2 ** 47))
    debug_logging = st.tuples(st.just("debug_logging"), st.booleans(), st.lists(
        st.sampled_from(KNOWN_CATEGORIES + ("logEvents", "nonsense", "")), max_size=3))
    fixed = [v.name for v in info.settable if v.causality == "parameter" and v.variability == "fixed"]
    return {
        "set_fixed": set_op(fixed) if fixed else None,   # None: the model has no fixed parameter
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
        "guard_calls": st.one_of(fmi_status, fmi_status, unsupported, bad_handle, debug_logging),
        "fmi_status": fmi_status,
    }


def make_machine(info, trace, counters):
    from hypothesis import strategies as st
    from hypothesis.stateful import RuleBasedStateMachine, initialize, rule

    ops = strategies(info)
    # how far to initialize, with which values; then up to two of the rarer calls in the phase reached (so that
    # every example has a chance at them, whatever rules hypothesis picks)
    init_sequence = st.tuples(st.sampled_from(("full", "full", "full", "enter", "none")),
                              st.lists(ops["set"], max_size=4), ops["setup"],
                              st.lists(st.one_of(ops["guard_calls"], ops["wrong_access"], ops["garbage_state"],
                                                 ops["get_state"]), max_size=2))
    logging = st.sampled_from((True, True, True, False))  # loggingOn of a new instance
    probe = st.tuples(
        st.one_of(st.lists(ops["set"], max_size=3), st.just(None)),  # None: no initialization in the probe
        st.lists(st.one_of(ops["step"], ops["set_input"], ops["get_state"], ops["set_state"], ops["serialize"],
                           ops["deserialize"], ops["terminate"], ops["setup"], ops["enter"], ops["garbage_state"],
                           ops["fmi_status"]),
                 max_size=8))

    class FmuCalls(RuleBasedStateMachine):
        @initialize(sequence=init_sequence, logging_on=logging)
        def instantiate(self, sequence, logging_on):
            counters["examples"] += 1
            trace.new_example(counters["examples"])
            self.driver = Driver(info, trace, counters, logging=logging_on)
            self.initialization(sequence)

        def initialization(self, sequence):
            how, sets, setup, extras = sequence
            if how in ("full", "enter"):
                self.driver.apply(("setup", 0.0) if how == "full" else setup)
                self.driver.apply(("enter",))
                for op in sets:
                    self.driver.apply(op)
                if how == "full":
                    self.driver.apply(("exit",))
            for op in extras:
                self.driver.apply(op)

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
            self.driver.apply(("fmi_status", "Real", STATUS_KINDS["fmi2LastSuccessfulTime"]))

        @rule(sets=st.lists(ops["legal_set"], max_size=2), bad=st.sampled_from(NON_FINITE), data=st.data(),
              h=ops["legal_step"])
        def nonfinite_input_run(self, sets, bad, data, h):
            """A legal run, then a non-finite input: the step is fmi2Error naming it and changes nothing; with the
            input legal again the run goes on."""
            name = data.draw(st.sampled_from([v.name for v in info.inputs]))
            self.driver.apply(("reset",))
            for op in [("setup", 0.0), ("enter",), *sets, ("exit",), h]:
                self.driver.apply(op)
            self.driver.apply(("set", name, bad, False))
            assert self.driver.apply(h)[0] == 3
            self.driver.apply(data.draw(ops["legal_input"].filter(lambda op: op[1] == name)))
            assert self.driver.apply(h)[0] in (0, 2)

        @rule(sets=st.lists(ops["legal_set"], max_size=2), bad=st.sampled_from(NON_FINITE), data=st.data(),
              run=st.lists(ops["step"], min_size=1, max_size=3))
        def invalid_parameter_run(self, sets, bad, data, run):
            """A non-finite parameter at initialization: exitInitializationMode is fmi2Error if the model checks it,
            then (in step mode) every doStep is fmi2Error with the same problems, until the parameter is set again."""
            name = data.draw(st.sampled_from([v.name for v in info.variables if v.causality == "parameter"
                                              and v.type == "Real"]))
            self.driver.apply(("reset",))
            for op in [("setup", 0.0), ("enter",), *sets, ("set", name, bad, False), ("exit",), *run,
                       ("set", name, info.start(info.by_name[name]), True), *run]:
                self.driver.apply(op)

        if ops["set_fixed"] is not None:
            @rule(sets=st.lists(ops["legal_set"], max_size=2), op=ops["set_fixed"],
                  run=st.lists(ops["legal_step"], max_size=2))
            def fixed_parameter_in_step_mode(self, sets, op, run):
                """Initialize, maybe step, then set a fixed parameter: refused, nothing changed (Driver.op_set)."""
                self.driver.apply(("reset",))
                for step in [("setup", 0.0), ("enter",), *sets, ("exit",), *run, op]:
                    self.driver.apply(step)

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

        @rule(op=ops["guard_calls"])
        def guard_calls(self, op):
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
            """Reset, then the same sequence on the reset instance and on a new one: bit-identical observations.
            The new instance gets the logging settings of the old one (fmi2Reset keeps them)."""
            counters["ops"]["reset_vs_fresh"] = counters["ops"].get("reset_vs_fresh", 0) + 1
            sets, body = probe
            sequence = ([] if sets is None else [("setup", 0.0), ("enter",), *sets, ("exit",)]) + body
            older = self.driver.states, self.driver.blobs
            self.driver.states, self.driver.blobs = [], []  # probe-local, so both sides see the same lists
            observed = [canon(self.driver.apply(("reset",)))] + [canon(self.driver.apply(op)) for op in sequence]
            inst = self.driver.inst
            fresh = Driver(info, trace, counters, logging=inst.logging_on)
            try:
                if inst.categories:
                    fresh.inst.call("setDebugLogging", fresh.inst.fmu.setDebugLogging, inst.logging_on,
                                    inst.categories)
                    fresh.inst.categories = list(inst.categories)
                blob = fresh.fingerprint()
                expected = [canon((0, [], blob, fresh.values(blob=blob)))] + [canon(fresh.apply(op))
                                                                               for op in sequence]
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

        @rule(sequence=init_sequence, logging_on=logging)
        def free_and_instantiate(self, sequence, logging_on):
            blobs = self.driver.blobs
            self.driver.close()
            self.driver = Driver(info, trace, counters, logging=logging_on)
            self.driver.blobs = blobs  # serialized states outlive their instance
            self.initialization(sequence)

    return FmuCalls


def fuzz(fmu_path, examples, trace_path, seed=None):
    """Run `examples` examples on the FMU: from `seed` (the same seed, the same sequences), else derandomized."""
    from fmpy import extract
    from hypothesis import HealthCheck, Phase, settings
    from hypothesis import seed as with_seed
    from hypothesis.stateful import get_state_machine_test

    with tempfile.TemporaryDirectory(prefix="pendubot_fuzz_") as folder:
        info = ModelInfo(fmu_path, extract(fmu_path, unzipdir=folder))
        trace = Trace(trace_path)
        counters = {"model": info.model, "examples": 0, "calls": 0, "ok_steps": 0, "bad_values": 0, "ops": {},
                    "outcomes": {}}
        machine = make_machine(info, trace, counters)
        test = get_state_machine_test(machine, settings=settings(
            max_examples=examples, stateful_step_count=STEPS_PER_EXAMPLE, deadline=None, database=None,
            derandomize=seed is None, print_blob=True, suppress_health_check=list(HealthCheck),
            # no Phase.explain: its line tracing also traces the FMUs' Python code, which then crawls
            phases=(Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink)))
        (test if seed is None else with_seed(seed)(test))()
        print(SUMMARY_TAG + json.dumps(counters), flush=True)


if __name__ == "__main__":
    import faulthandler
    faulthandler.enable()  # a crash prints the Python stack of the call that crashed to stderr
    faulthandler.dump_traceback_later(float(os.environ.get("PENDUBOT_FUZZ_HANG_S", TIMEOUT_S - 10)), exit=True)
    fuzz(sys.argv[1], int(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else None,
         int(sys.argv[4]) if len(sys.argv) > 4 else None)
