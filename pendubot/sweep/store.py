"""Results on disk: part files written as runs finish, one consolidated results.parquet at the end, time series."""
import json
import os
import sys
import time
import uuid
from pathlib import Path

from pendubot.atomic import replacing
from pendubot.provenance import provenance

NONDETERMINISTIC_COLUMNS = ("wall_s", "cpu_s", "worker", "worker_peak_rss_mb", "finished_at")
ENGINE_COLUMNS = ("engine", "verified")   # how a run was computed: the batch engine or the FMUs, and its check
NOT_COMPARED = NONDETERMINISTIC_COLUMNS + ENGINE_COLUMNS   # when two results of the same runs are compared


COLUMN_ORDER = ("run_id", "index", "base", "base_file", "draw", "seed", "axis.", "set.", "design.", "status",
                "success", "error_kind", "error", "metric.", "steps", "wall_s", "cpu_s", "worker", "worker_peak_rss_mb",
                "warnings", "finished_at")


def rows_to_table(rows, metadata=None):
    import pyarrow as pa
    names = []
    for row in rows:
        for k in row:
            if k not in names and not k.startswith("_"):
                names.append(k)

    def rank(name):
        for i, prefix in enumerate(COLUMN_ORDER):
            if name == prefix or (prefix.endswith(".") and name.startswith(prefix)):
                return i
        return len(COLUMN_ORDER)

    names.sort(key=rank)   # stable: within a prefix, first-seen order
    columns = {}
    for name in names:
        values = [row.get(name) for row in rows]
        try:
            columns[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            columns[name] = pa.array([None if v is None else str(v) for v in values], pa.string())
    return pa.table(columns, metadata=metadata)


def read_rows(parts_dir):
    """run_id -> row from every complete part file (a truncated one is skipped with a warning)."""
    import pyarrow.parquet as pq
    rows = {}
    parts_dir = Path(parts_dir)
    if not parts_dir.is_dir():
        return rows
    for part in sorted(parts_dir.glob("*.parquet")):
        try:
            table = pq.read_table(part)
        except Exception as exc:
            print(f"warning: skipping unreadable part file {part} ({exc})", file=sys.stderr)
            continue
        for row in table.to_pylist():
            rows[row["run_id"]] = row
    return rows


class PartWriter:
    """Buffers finished rows and writes them as out/parts/part-*.parquet, at least every flush_s seconds."""

    def __init__(self, parts_dir, flush_s=1.0, max_rows=200):
        self.dir = Path(parts_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.flush_s, self.max_rows = flush_s, max_rows
        self.buffer, self.last = [], time.perf_counter()
        self.written = 0

    def add(self, row):
        row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        self.buffer.append(row)
        if len(self.buffer) >= self.max_rows or time.perf_counter() - self.last >= self.flush_s:
            self.flush()

    def flush(self):
        if not self.buffer:
            return
        name = f"{_part_prefix()}-{os.getpid()}-{uuid.uuid4().hex[:8]}.parquet"
        _write_parquet_atomic(rows_to_table(self.buffer), self.dir / name)
        self.written += len(self.buffer)
        self.buffer, self.last = [], time.perf_counter()


def _part_prefix():
    """Part files sort by the time they were written (read_rows lets a later row of a run_id win)."""
    return f"part-{time.time_ns():020d}"


def _write_parquet_atomic(table, path):
    import pyarrow.parquet as pq
    with replacing(path) as tmp:
        pq.write_table(table, tmp)


def write_timeseries(out_dir, run_id, series):
    import pyarrow as pa
    folder = Path(out_dir) / "timeseries"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{run_id}.parquet"
    _write_parquet_atomic(pa.table({k: pa.array(v, pa.float64()) for k, v in series.items()}), path)
    return path


def consolidate(out_dir, sweep, specs):
    """Write out/results.parquet (atomically): one row per finished run of the current sweep, in run order,
    inputs taken from the current expansion. Compacts parts/ into one file. Returns the pyarrow Table."""
    out = Path(out_dir)
    rows = read_rows(out / "parts")
    ordered = []
    for spec in specs:
        row = rows.get(spec.run_id)
        if row is not None:
            # None: a column this run does not have, padded in by the part file it was read from (whose column
            # order follows the order the runs finished in); dropped, so the table's columns are in run order
            row = {k: v for k, v in row.items() if v is not None and not (
                k.startswith("axis.") or k.startswith("set.") or k.startswith("design."))}
            row.update(spec.inputs())
            ordered.append(row)
    meta = {"pendubot.sweep": json.dumps(sweep.meta()), "pendubot.runs_total": str(len(specs)),
            "pendubot.provenance": json.dumps(provenance())}
    table = rows_to_table(ordered, metadata={k.encode(): v.encode() for k, v in meta.items()})
    _write_parquet_atomic(table, out / "results.parquet")
    parts = sorted((out / "parts").glob("*.parquet"))
    if len(parts) > 1:   # keep every row (also of runs no longer in the sweep), in one file
        # named like PartWriter's files, so that parts written later (a resumed retry) sort after it
        compact = out / "parts" / f"{_part_prefix()}-compacted-{uuid.uuid4().hex[:8]}.parquet"
        _write_parquet_atomic(rows_to_table(list(rows.values())), compact)
        for part in parts:
            part.unlink(missing_ok=True)
    return table

