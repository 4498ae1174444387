"""Per-step cost of each FMU through fmpy, as a fixed-step master sees it. Prints a table; not a test.

For every FMU: a fresh instance, initialized with its defaults, then N communication steps of
    setReal(inputs) -> getReal(outputs) -> doStep(t_k, h)      (the calls a master makes per step)
timed as a whole, and separately N bare doSteps. Median over R repeats, in microseconds per step.
The plain module call the FMU wraps is timed too, for the FMI/pythonfmu overhead.

    .venv/bin/python benchmarks/fmu_step_cost.py [--fmus fmus] [--steps 2000] [--repeats 5]
"""
import argparse
import math
import os
import platform
import statistics
import time
from pathlib import Path

import fmpy

from pendubot import FMU_DIR
from pendubot.fmi.harness import FmuHarness
from pendubot.sources import dynamics as dyn
from pendubot.sources import kalman as kf
from pendubot.sources import kalman_defaults as kd
from pendubot.sources import lqr as lqr
from pendubot.sources import noise as noise

STEP_S = 0.01
INPUTS = {  # model -> (input names, inputs at step k)
    "PendubotPlant": (("tau",), lambda k: [0.01 * math.sin(0.1 * k)]),
    "NoiseSource": (("u1", "u2", "u3", "u4"), lambda k: [math.pi / 2, 0.0, 0.01 * k, 0.0]),
    "KalmanEstimator": (("y1", "y2", "u"), lambda k: [math.pi / 2 + 0.001 * math.sin(0.1 * k), 0.0, 0.01]),
    "LqrGain": (("q1", "q2", "qd1", "qd2"), lambda k: [math.pi / 2 + 0.001 * math.sin(0.1 * k), 0.0, 0.0, 0.0]),
}
PARAMETERS = {"NoiseSource": dict(variance1=1e-3, variance2=1e-3)}


def cpu_model():
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def time_fmu(path, model, steps, with_exchange):
    fmu = FmuHarness(path)
    try:
        fmu.initialize(**PARAMETERS.get(model, {}))
        names, inputs = INPUTS[model]
        in_vrs = [fmu.variable(n).valueReference for n in names]
        out_vrs = [v.valueReference for v in fmu.description.modelVariables if v.causality == "output"]
        values = [inputs(k) for k in range(steps)]
        slave = fmu.fmu
        start = time.perf_counter()
        if with_exchange:
            for k in range(steps):
                slave.setReal(in_vrs, values[k])
                slave.getReal(out_vrs)
                slave.doStep(k * STEP_S, STEP_S)
        else:
            for k in range(steps):
                slave.doStep(k * STEP_S, STEP_S)
        elapsed = time.perf_counter() - start
        assert not fmu.errors(), fmu.errors()
        return elapsed / steps * 1e6
    finally:
        fmu.close()


def time_module(model, steps):
    """The plain-module work of one step (and of computing the outputs once)."""
    _, inputs = INPUTS[model]
    values = [inputs(k) for k in range(steps)]
    start = time.perf_counter()
    if model == "PendubotPlant":
        p, s = dyn.PendubotParameters.paper(), (math.pi / 2, 0.0, 0.0, 0.0)
        for k in range(steps):
            s = dyn.integrate(p, s, values[k][0], STEP_S, 10)
            dyn.total_energy(p, s)
    elif model == "NoiseSource":
        g = noise.GaussianNoise(1, 4)
        for k in range(steps):
            g.draw([1e-3, 1e-3, 0.0, 0.0])
    elif model == "KalmanEstimator":
        f = kf.DiscreteKalmanFilter(kd.AD, kd.BD, kd.QN, kd.RN, [0.0] * 4, kd.P0, M=kd.M)
        for k in range(steps):
            y = [values[k][0] - math.pi / 2, values[k][1]]
            f.estimate(y, "filter")
            f.step(y, values[k][2])
    else:
        for k in range(steps):
            lqr.lqr_torque(lqr.PAPER_K, lqr.deviation(*values[k]), 1000.0)
    return (time.perf_counter() - start) / steps * 1e6


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fmus", default=str(FMU_DIR), help="folder with the .fmu files (default: fmus/)")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)

    print(f"machine: {os.cpu_count()} CPUs (nproc {len(os.sched_getaffinity(0))}), {cpu_model()}; "
          f"Python {platform.python_version()}, fmpy {fmpy.__version__}")
    print(f"{args.steps} steps of {STEP_S} s, median of {args.repeats} repeats, microseconds per step\n")
    header = f"{'FMU':<17}{'set+get+doStep':>16}{'doStep only':>13}{'plain module':>14}"
    print(header)
    print("-" * len(header))
    for model in INPUTS:
        path = Path(args.fmus) / f"{model}.fmu"
        full = statistics.median(time_fmu(path, model, args.steps, True) for _ in range(args.repeats))
        bare = statistics.median(time_fmu(path, model, args.steps, False) for _ in range(args.repeats))
        plain = statistics.median(time_module(model, args.steps) for _ in range(args.repeats))
        print(f"{model:<17}{full:>16.1f}{bare:>13.1f}{plain:>14.1f}")


if __name__ == "__main__":
    main()
