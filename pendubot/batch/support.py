"""Which scenarios the batch engine runs, and why not the others."""
import math
import zipfile
from functools import lru_cache

import numpy as np

from pendubot.build.bundle import SOURCES, package_name
from pendubot.cosim.instances import Instance, _file_key


def unsupported(scenario):
    """Why the batch engine cannot run this scenario exactly as the FMUs would, or None when it can."""
    if scenario.mode != "sampled-data":
        return f"mode {scenario.mode!r}: the batch engine runs the sampled-data mode only"
    problem = trig_mismatch()
    if problem:
        return problem
    instances = {}
    for name, component in scenario.components.items():
        instances[name] = Instance(name, component.fmu)
        model = instances[name].description.modelName
        if model not in SOURCES:
            return f"component {name} ({component.fmu.name}) is {model!r}, which the batch engine has no model of"
        if not bundles_these_sources(component.fmu, model):
            return (f"component {name} ({component.fmu.name}) was not built from this checkout's sources (rebuild it "
                    "with `pendubot build`)")
    for event in scenario.events:
        var = instances[event.variable[0]].variables.get(event.variable[1])
        if var is not None and var.variability in ("fixed", "constant"):
            return f"an event sets {'.'.join(event.variable)}, which is {var.variability}"
    return None


def bundles_these_sources(path, model):
    """The FMU at path bundles the package built from this checkout's files for its model (same name, same hash)."""
    return _bundles(_file_key(path), package_name(SOURCES[model]))


@lru_cache(maxsize=64)
def _bundles(file_key, package):
    with zipfile.ZipFile(file_key[0]) as z:
        return any(n.startswith(f"resources/{package}/") for n in z.namelist())


@lru_cache(maxsize=1)
def trig_mismatch():
    """The batch engine computes cos and sin with numpy, the FMUs with the C library (math): on this machine they
    must agree to the bit. A text saying where they differ, or None."""
    rng = np.random.default_rng(2026)
    x = np.concatenate([np.linspace(-8.0, 8.0, 20001), rng.normal(0.0, 3.0, 20000), rng.normal(0.0, 1e3, 2000)])
    for name in ("cos", "sin"):
        ours = getattr(np, name)(x)
        libm = np.array([getattr(math, name)(v) for v in x.tolist()])
        differ = np.flatnonzero(ours.view(np.uint64) != libm.view(np.uint64))
        if differ.size:
            v = x[differ[0]]
            return (f"numpy's {name} differs from the C library's on this machine ({name}({v!r}): "
                    f"{ours[differ[0]]!r} vs {libm[differ[0]]!r}), so the batch engine would not match the FMUs")
    return None
