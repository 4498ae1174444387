"""Progress while a sweep runs, and the summary table after it."""
import json
import math
import sys
import time
from pathlib import Path

from pendubot.atomic import replacing


class SweepProgress:
    """A progress bar with rate and ETA on a terminal; on a log, one line every 10 percent or 30 s."""

    def __init__(self, name, total, already=0, stream=None, enabled=True, width=28):
        self.stream = stream or sys.stderr
        self.name, self.total, self.already, self.width = name, total, already, width
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.done = self.failed = 0
        self.t0 = time.perf_counter()
        self.last_draw = self.last_line = 0.0
        self.last_decile = -1

    def update(self, row):
        self.done += 1
        self.failed += row.get("status") != "ok"
        if not self.enabled:
            return
        now = time.perf_counter()
        finished = self.already + self.done
        if self.tty:
            if now - self.last_draw >= 0.1 or finished == self.total:
                self.last_draw = now
                self.stream.write("\r" + self.line() + "   ")
                self.stream.flush()
        else:
            decile = int(10 * finished / max(self.total, 1))
            if decile != self.last_decile or now - self.last_line >= 30:
                self.last_decile, self.last_line = decile, now
                self.stream.write(self.line() + "\n")
                self.stream.flush()

    def line(self):
        finished = self.already + self.done
        fraction = finished / max(self.total, 1)
        filled = int(self.width * fraction)
        elapsed = time.perf_counter() - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - finished) / rate if rate > 0 else float("inf")
        return (f"{self.name}: [{'#' * filled}{'.' * (self.width - filled)}] {finished}/{self.total} "
                f"{100 * fraction:3.0f}%  {rate:.2f} runs/s  ETA {_duration(eta)}  failed {self.failed}")

    def close(self):
        if self.enabled and self.tty and self.done:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds):
    if not math.isfinite(seconds):
        return "--"
    seconds = int(round(seconds))
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m" if seconds >= 3600 else f"{seconds // 60}m{seconds % 60:02d}s"


DEFAULT_SUMMARY_METRICS = ("rms_u", "max_abs_q1")


def summarize(table, sweep):
    """Rows of the summary: per group (report.group_by, default base and every axis), the run count, failures,
    success rate and the median of report.metrics over the runs that finished ok."""
    import numpy as np
    rows = table.to_pylist()
    group_by = sweep.report.get("group_by") or (["base"] + [a.name for a in sweep.axes])
    columns = [g if g in ("base", "draw", "seed") else f"axis.{g}" for g in group_by]
    metrics = sweep.report.get("metrics") or [m for m in DEFAULT_SUMMARY_METRICS
                                              if any(f"metric.{m}" in r for r in rows)]
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r.get(c) for c in columns), []).append(r)
    out = []
    for key, members in groups.items():
        ok = [r for r in members if r["status"] == "ok"]
        entry = {g: k for g, k in zip(group_by, key)}
        entry.update(runs=len(members), failed=len(members) - len(ok),
                     success_rate=sum(bool(r["success"]) for r in members) / len(members))
        for m in metrics:
            values = [r.get(f"metric.{m}") for r in ok if r.get(f"metric.{m}") is not None]
            entry[f"median_{m}"] = float(np.median(values)) if values else float("nan")
        out.append(entry)
    return out


def format_summary(summary, max_rows=60):
    if not summary:
        return "(no finished runs)"
    keys = list(summary[0])
    cells = [[_fmt(e.get(k)) for k in keys] for e in summary[:max_rows]]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    lines = ["  ".join(k.rjust(w) for k, w in zip(keys, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    if len(summary) > max_rows:
        lines.append(f"... {len(summary) - max_rows} more rows in summary.csv")
    return "\n".join(lines)


def _fmt(v):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return "" if v is None else str(v)


def write_summary(out_dir, summary):
    import csv
    out = Path(out_dir)
    with replacing(out / "summary.csv") as tmp, open(tmp, "w", newline="") as f:
        if summary:
            writer = csv.DictWriter(f, fieldnames=list(summary[0]))
            writer.writeheader()
            writer.writerows(summary)
    with replacing(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return [out / "summary.csv", out / "summary.json"]

