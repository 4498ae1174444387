"""Run an .ssp archive in libcosim (through libcosimpy, PyPI) and return the recorded trajectories.

    time, signals = run_ssp_in_libcosim("lqg.ssp", stop_s=4.0, step_s=0.01, variables=["plant.q1", "lqr.tau"])

libcosim is a C++ master with a fixed-step Jacobi algorithm; it loads our pythonfmu FMUs in-process (this
process has libpython). Its clock counts int64 nanoseconds. How it orders a run (libcosim's
fixed_step_algorithm and slave_simulator):
- initialization: start values (the SSP parameter bindings), setupExperiment + enterInitializationMode, then
  as many rounds of "set inputs, get outputs, transfer along every connection" as there are simulators,
  then exitInitializationMode, get outputs, one transfer;
- each step: every simulator sets the inputs transferred to it, does doStep(t_k, h) and gets its outputs;
  then every connection is transferred (Jacobi: what a simulator reads during [t_k, t_k + h] is what the
  others output at t_k, after their own step to t_k);
- a time-series observer samples every observed variable from those cached values: once after
  initialization (step 0, t0) and after every step (step k, t0 + k h). So a sample at t_k is the value that
  was transferred at t_k.
"""
import numpy as np

from pendubot.errors import PendubotError

NS_PER_S = 1_000_000_000


class LibcosimError(PendubotError, RuntimeError):
    """libcosim refused the file or failed during the run; the message carries libcosim's last error."""


def libcosim_available():
    """(True, "") when libcosimpy imports and its libcosimc library loads, else (False, reason)."""
    try:
        from libcosimpy._internal import libcosimc
        libcosimc()
        return True, ""
    except Exception as exc:  # ImportError, OSError from the shared library
        return False, f"libcosimpy cannot be used here: {exc!r}"


def run_ssp_in_libcosim(ssp_file, stop_s, step_s=None, variables=None, log_level="warning"):
    """Run ssp_file from its start time to stop_s in libcosim; return (time in s, {"inst.var": array}).

    step_s: the communication step (None: the SSP's OSP FixedStepAlgorithm annotation). variables: names
    "inst.var" (Real or Integer; None: every output of every component). One sample per communication point,
    t0 ... stop_s (n + 1 samples for n steps). Raises LibcosimError with libcosim's message on any failure, and
    ScenarioError (before libcosim sees it) for an archive validate_ssp refuses."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    from pendubot.interop.ssp_format import osp_step, validate_ssp

    log_output_level(getattr(CosimLogLevel, log_level.upper()))
    root = validate_ssp(ssp_file)   # our checks first: libcosim unpacks the archive itself, without size limits
    if step_s is None:
        step_s = osp_step(root)
    step_ns = _nanoseconds(step_s, "step_s")
    try:
        execution = CosimExecution.from_ssp_file(str(ssp_file), step_size=step_ns)
    except AssertionError:
        raise LibcosimError(f"libcosim could not load {ssp_file}: {get_last_error_message()}") from None
    start_ns = int(execution.status().current_time)
    stop_ns = _nanoseconds(stop_s, "stop_s")
    steps, rest = divmod(stop_ns - start_ns, step_ns)
    if steps < 1 or rest:
        raise LibcosimError(f"stop_s = {stop_s} is not a whole number (>= 1) of steps of {step_s} s after the "
                            f"start time {start_ns / NS_PER_S} s")

    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    catalog = {}  # "inst.var" -> (slave index, value reference, type)
    for inst, index in slaves.items():
        for v in execution.slave_variables(index):
            catalog[f"{inst}.{v.name.decode()}"] = (index, v.reference, CosimVariableType(v.type),
                                                    CosimVariableCausality(v.causality))
    if variables is None:
        variables = [n for n, (_, _, _, c) in catalog.items() if c == CosimVariableCausality.OUTPUT]
    names = [v if isinstance(v, str) else ".".join(v) for v in variables]
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    for name in names:
        if name not in catalog:
            raise LibcosimError(f"no variable {name!r} in {ssp_file}; components: {sorted(slaves)}")
        index, ref, vtype, _ = catalog[name]
        if vtype not in (CosimVariableType.REAL, CosimVariableType.INTEGER):
            raise LibcosimError(f"{name} is {vtype.name}: libcosim's time-series observer takes Real and Integer")
        observer.start_time_series(index, ref, vtype)

    if not execution.simulate_until(stop_ns) or execution.status().current_time != stop_ns:
        raise LibcosimError(f"libcosim run of {ssp_file} failed at t = {execution.status().current_time / NS_PER_S}"
                            f" s: {get_last_error_message()}")

    time = None
    signals = {}
    for name in names:
        index, ref, vtype, _ = catalog[name]
        t_ns, values = _samples(observer, index, ref, vtype, steps)
        if time is None:
            time = np.array(t_ns, dtype=np.int64)
        elif not np.array_equal(time, t_ns):
            raise LibcosimError(f"{name}: samples at other time points than the first variable's")
        signals[name] = np.array(values, dtype=float)
    expected = start_ns + step_ns * np.arange(steps + 1, dtype=np.int64)
    if time is not None and not np.array_equal(time, expected):
        raise LibcosimError("libcosim sampled at unexpected time points")
    return expected / NS_PER_S, signals


def _samples(observer, index, ref, vtype, steps):
    """Samples of steps 0..steps. libcosimpy 0.0.6 trims a result by the number of zero step numbers, which
    drops one sample of any request that contains step 0; so step 0 is asked for on its own (with one more
    slot) and steps 1..n in one request, and every step number is checked."""
    from libcosimpy.CosimEnums import CosimVariableType
    get = (observer.time_series_real_samples if vtype == CosimVariableType.REAL
           else observer.time_series_integer_samples)
    t0, s0, v0 = get(index, ref, from_step=0, sample_count=2)
    first = [i for i, s in enumerate(s0) if s == 0]
    t, s, v = get(index, ref, from_step=1, sample_count=steps)
    if len(first) != 1 or list(s) != list(range(1, steps + 1)):
        raise LibcosimError(f"time-series observer returned steps {list(s0)[:2]} and {list(s)[:3]}...; expected "
                            f"0 and 1..{steps}")
    return [t0[first[0]]] + list(t), [v0[first[0]]] + list(v)


def _nanoseconds(seconds, what):
    ns = float(seconds) * NS_PER_S
    if ns != int(ns):
        raise LibcosimError(f"{what} = {seconds} s is not a whole number of nanoseconds (libcosim's time unit)")
    return int(ns)
