"""Run an .ssp archive in ecos (the Ecos co-simulation engine, through ecospy from PyPI) and return the samples.

    time, signals = run_ssp_in_ecos("lqg.ssp", stop_s=4.0, step_s=0.01, variables=["plant.q1", "lqr.tau"])

ecos reads the SSP's parameter bindings into named parameter sets and applies ONE of them, the one named at
initialization (`init(parameter_set=NAME)`, `--parameterSet NAME` on its command line); none when no name is given.
Our export gives every component's set the same name (ssp_format.PARAMETER_SET_NAME, "values"), so that one name
applies every value. ecos steps like libcosim and our Jacobi mode: every model steps, then the connections pass
the values on. Samples are read after initialization (t0) and after every step.

ecospy's library needs libtbb.so.12 (oneTBB). Where the system has none, the `tbb` wheel from PyPI (in the
`test` extra) puts one in the environment's lib/ folder; it is loaded first, so the library finds it.
"""
import ctypes
import sys
from pathlib import Path

import numpy as np

from pendubot.errors import PendubotError
from pendubot.interop.ssp_format import PARAMETER_SET_NAME, validate_ssp


class EcosError(PendubotError, RuntimeError):
    """ecos refused the archive or failed during the run; the message carries ecos's last error."""


def _load():
    """ecospy's classes, after loading the environment's libtbb.so.12 when there is one."""
    tbb = Path(sys.prefix, "lib", "libtbb.so.12")
    if sys.platform.startswith("linux") and tbb.is_file():
        ctypes.CDLL(str(tbb), mode=ctypes.RTLD_GLOBAL)
    from ecospy import EcosLib, EcosSimulation
    return EcosLib, EcosSimulation


def ecos_available():
    """(True, "") when ecospy imports and its library loads, else (False, reason)."""
    try:
        _load()
        return True, ""
    except Exception as exc:   # ImportError, OSError from the shared library
        return False, f"ecospy cannot be used here (pip install ecospy tbb): {exc!r}"


def run_ssp_in_ecos(ssp_file, stop_s, step_s, variables, parameter_set=PARAMETER_SET_NAME, log_level="warn"):
    """Run ssp_file from t = 0 to stop_s in steps of step_s with the named parameter set; return (time in s,
    {"inst.var": array}) with n + 1 samples for n steps. variables: Real or Integer variables "inst.var"."""
    validate_ssp(ssp_file)   # our checks first (ScenarioError): ecos unpacks the archive itself
    EcosLib, EcosSimulation = _load()
    EcosLib.set_log_level(log_level)
    steps = round(stop_s / step_s)
    try:
        sim = EcosSimulation(step_size=step_s, ssp_path=str(ssp_file))
    except Exception as exc:
        raise EcosError(f"ecos could not load {ssp_file}: {exc}") from None
    try:
        if not sim.init(0.0, parameter_set=parameter_set):
            raise EcosError(f"ecos could not initialize {ssp_file} with parameter set {parameter_set!r}: "
                            f"{EcosLib.get_last_error()}")
        getters = {v: _getter(sim, v) for v in variables}
        samples = {v: np.empty(steps + 1) for v in variables}
        time = np.empty(steps + 1)
        for k in range(steps + 1):
            if k:
                sim.step(1)
            time[k] = sim.get_time()
            for v, get in getters.items():
                samples[v][k] = get()
        sim.terminate()
    except EcosError:
        raise
    except Exception as exc:
        raise EcosError(f"ecos run of {ssp_file} failed: {exc}") from None
    finally:
        sim.free()
    return time, samples


def _getter(sim, name):
    """A function reading the variable "inst.var" (ecos names it "inst::var") as a float: Real, else Integer."""
    ident = name.replace(".", "::", 1)
    try:
        sim.get_real(ident)
        return lambda: sim.get_real(ident)
    except Exception:
        sim.get_integer(ident)   # raises with ecos's message when it is neither
        return lambda: float(sim.get_integer(ident))
