"""Wall time of one 4 s LQG run (scenarios/lqg.toml) and the share of it spent inside each FMU's calls.

    .venv/bin/python benchmarks/lqg_run_profile.py [--repeats 5]

Imports and the first (warm-up) run are excluded. Per-FMU time is the wall time spent in fmpy calls on that
instance (setReal/getReal/doStep ...), measured by wrapping Master.call; "master" is the rest (Python glue,
recording, design). Prints a table and writes benchmarks/results/lqg_run_profile.json.
"""
import argparse
import json
import os
import platform
import statistics
import time
from collections import defaultdict
from pathlib import Path

from pendubot import ROOT
from pendubot.cosim import master as master_mod
from pendubot.run.runner import run_scenario


def machine():
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
               platform.processor())
    return f"{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}"


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scenario = ROOT / "scenarios" / "lqg.toml"
    run_scenario(scenario)  # warm-up: imports, first extraction
    per_fmu = defaultdict(list)
    walls = []
    original = master_mod.Master.call
    for _ in range(args.repeats):
        spent = defaultdict(float)

        def timed(self, inst, what, fn, *a, _spent=spent):
            t0 = time.perf_counter()
            try:
                return original(self, inst, what, fn, *a)
            finally:
                _spent[inst.name] += time.perf_counter() - t0

        master_mod.Master.call = timed
        try:
            result = run_scenario(scenario)
        finally:
            master_mod.Master.call = original
        walls.append(result.wall_s)
        for name, s in spent.items():
            per_fmu[name].append(s)
    wall = statistics.median(walls)
    rows = {name: statistics.median(v) for name, v in per_fmu.items()}
    rows["master (rest)"] = wall - sum(rows.values())
    print(f"one 4 s LQG run (400 steps), median of {args.repeats}: {wall * 1e3:.1f} ms wall   [{machine()}]")
    print(f"{'part':16s}{'ms':>10s}{'share':>9s}")
    for name, s in rows.items():
        print(f"{name:16s}{s * 1e3:10.1f}{100 * s / wall:8.1f} %")
    out = ROOT / "benchmarks" / "results"
    out.mkdir(exist_ok=True)
    (out / "lqg_run_profile.json").write_text(json.dumps(
        {"machine": machine(), "wall_s": wall, "parts_s": rows, "repeats": args.repeats}, indent=2))


if __name__ == "__main__":
    main()
