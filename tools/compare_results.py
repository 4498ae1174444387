"""Are two sweep results the same? Compares results.parquet of two output folders, run by run (by run_id), on
every column except the ones that depend on the machine (wall_s, cpu_s, worker, worker_peak_rss_mb, finished_at) and
the ones that say how a run was computed (engine, verified): so it also compares a batch-engine sweep with an FMU one.

    python tools/compare_results.py results/sweeps/noise_lqr_vs_lqg /elsewhere/noise_lqr_vs_lqg

Values must be equal bit for bit (a float's 64 bits; NaN equals NaN). Exit status 0 when they are, 1 otherwise (the differing runs
and columns are printed).
"""
import argparse
import math
import struct
import sys
from pathlib import Path

import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from pendubot.sweep.store import NOT_COMPARED  # noqa: E402


def rows(folder):
    table = pq.read_table(Path(folder) / "results.parquet")
    return {r["run_id"]: {k: v for k, v in r.items() if k not in NOT_COMPARED} for r in table.to_pylist()}


def same(a, b):
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or struct.pack("<d", a) == struct.pack("<d", b)
    return type(a) is type(b) and a == b


def differences(a, b):
    out = [f"run {r} only in the first" for r in sorted(set(a) - set(b))]
    out += [f"run {r} only in the second" for r in sorted(set(b) - set(a))]
    for run_id in sorted(set(a) & set(b)):
        for column in sorted(set(a[run_id]) | set(b[run_id])):
            x, y = a[run_id].get(column), b[run_id].get(column)
            if not same(x, y):
                out.append(f"run {run_id} {column}: {x!r} != {y!r}")
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("first")
    parser.add_argument("second")
    args = parser.parse_args(argv)
    a, b = rows(args.first), rows(args.second)
    found = differences(a, b)
    columns = len(next(iter(a.values()), {}))
    print(f"{len(a)} and {len(b)} runs, {columns} columns compared: "
          + ("identical" if not found else f"{len(found)} differences"))
    for line in found[:50]:
        print("  " + line)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
