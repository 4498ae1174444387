"""Results on disk: part files written as runs finish, one consolidated results.parquet at the end, time series."""
import json
import os
import sys
import time
import uuid
from pathlib import Path

from pendubot.atomic import replacing, writable_folder
from pendubot.errors import one_line
from pendubot.provenance import provenance

NONDETERMINISTIC_COLUMNS = ("wall_s", "cpu_s", "worker", "worker_peak_rss_mb", "finished_at")
ENGINE_COLUMNS = ("engine", "verified")   # how a run was computed: the batch engine or the FMUs, and its check
NOT_COMPARED = NONDETERMINISTIC_COLUMNS + ENGINE_COLUMNS   # when two results of the same runs are compared


COLUMN_ORDER = ("run_id", "index", "base", "base_file", "draw", "seed", "axis.", "set.", "design.", "status",
                "outcome", "success", "error_kind", "error", "metric.", "steps", "wall_s", "cpu_s", "worker",
                "worker_peak_rss_mb", "warnings", "finished_at")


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


DAMAGED = "damaged"   # parts/damaged/: part files that could not be read, moved aside (never deleted)


def read_rows(parts_dir, log=None):
    """The rows of a sweep's part files, by run_id; a later file's row of a run wins.

    A file in parts/ that cannot be read, or that is no sweep's part file (no run_id column), costs only its own
    runs: it is moved to parts/damaged/ (never deleted) and said in one line; its runs count as not run.

    Parameters
    ----------
    parts_dir : str or pathlib.Path
        The sweep's parts/ folder (a missing folder holds no rows).
    log : callable, optional
        Called with the line about a damaged file (default: print to stderr).

    Returns
    -------
    dict
        {run_id: row}, each row a dict of the columns of results.parquet.
    """
    import pyarrow.parquet as pq
    log = log or (lambda message: print(message, file=sys.stderr))
    rows = {}
    parts_dir = Path(parts_dir)
    if not parts_dir.is_dir():
        return rows
    for part in sorted(parts_dir.glob("*.parquet")):
        try:
            table = pq.read_table(part)
            if "run_id" not in table.column_names:
                raise ValueError("it has no run_id column: not a part file of a sweep")
            part_rows = table.to_pylist()
        except Exception as exc:
            log(f"warning: part file {part} cannot be read ({_one_line(exc)}); {_set_aside(part)}; its runs count "
                "as not run")
            continue
        for row in part_rows:
            if row.get("run_id") is not None:
                rows[row["run_id"]] = row
    return rows


def _one_line(exc):
    return one_line(f"{type(exc).__name__}: {exc}")[:300]


def _set_aside(part):
    """Move a part file to parts/damaged/ (under a new name if that one is taken); says what was done."""
    folder = part.parent / DAMAGED
    try:
        folder.mkdir(exist_ok=True)
        dest = folder / part.name
        if dest.exists():
            dest = folder / f"{part.stem}-{uuid.uuid4().hex[:8]}{part.suffix}"
        os.replace(part, dest)
    except OSError as exc:
        return f"it could not be moved aside ({_one_line(exc)}), left in place"
    return f"moved to {dest}"


def check_out_dir(out, timeseries=False, name="out_dir="):
    """Before any run: the results folder, its parts/ (and timeseries/) are folders, created if missing, that this
    process can write in. Raises EnvironmentFault (one line; name: how the caller gives the folder)."""
    out = Path(out)
    for folder in [out, out / "parts"] + ([out / "timeseries"] if timeseries else []):
        writable_folder(folder, "the sweep's results folder", name)


def save_elsewhere(rows, name):
    """Rows that could not be written to parts/: written to a file in the temporary folder instead. Returns its
    path, or None if that fails too."""
    import tempfile
    import pyarrow.parquet as pq
    path = Path(tempfile.gettempdir()) / f"pendubot-sweep-{name}-unsaved-{uuid.uuid4().hex[:8]}.parquet"
    try:
        pq.write_table(rows_to_table(rows), path)
    except Exception:
        Path(path).unlink(missing_ok=True)
        return None
    return path


class PartWriter:
    """Buffers finished rows and writes them as out/parts/part-*.parquet, at least every flush_s seconds."""

    def __init__(self, parts_dir, flush_s=1.0, max_rows=200):
        self.dir = Path(parts_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.flush_s, self.max_rows = flush_s, max_rows
        self.buffer, self.last = [], time.perf_counter()
        self.written = 0

    def add(self, row, flush=True):
        row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        self.buffer.append(row)
        if flush and (len(self.buffer) >= self.max_rows or time.perf_counter() - self.last >= self.flush_s):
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


def consolidate(out_dir, sweep, specs, log=None):
    """Write out/results.parquet (atomically): one row per finished run of the current sweep, in run order,
    inputs taken from the current expansion. Returns the pyarrow Table. The part files stay as they were written
    (never rewritten into one, never deleted): a damaged one costs only its own runs."""
    out = Path(out_dir)
    rows = read_rows(out / "parts", log)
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
    return table
