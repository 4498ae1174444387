"""Figures of a sweep's results (results.parquet), chosen by the sweep file's [[report.plots]]:

    kind = "vs_axis"   x = AXIS, metrics = ["rms_u", ...], log_x = true|false
                       success rate (with 95 percent Wilson intervals) and the median (25-75 percent band) of each
                       metric over the runs that finished, against one axis, one line per base scenario
    kind = "region"    axes = [AXIS_Q1, AXIS_Q2]: success against the initial offset along each axis (the other axes
                       at their default: combine = "one_at_a_time"), or a success map when the grid is a product
    kind = "mismatch"  parameters = ["plant.m1", "plant.m2"]: Monte Carlo draws in the plane of relative parameter
                       deviations (success / failure) and the success rate against the largest relative deviation
    kind = "pareto"    metrics = ["rms_u"], axes = [AXIS, ...]: every design (a base and a value of each other axis)
                       as a point of success rate against the median of the metric, one panel per value of `axes`;
                       the designs that no other beats on both counts (more success, less of the metric) are joined
                       and labelled: the Pareto front of success against effort

Without [[report.plots]], one vs_axis figure per axis. `make_plots(table, meta, out_dir)` returns the files written;
`plot_results(out_dir)` redraws them from a results folder.
"""
import json
import math
from pathlib import Path

import numpy as np

from pendubot.atomic import replacing

MARKERS = "os^vD<>"
METRIC_LABELS = {"rms_u": "RMS torque [N.m]", "integral_u2": "integral of u^2 [N^2.m^2.s]",
                 "max_abs_u": "max abs torque [N.m]", "total_variation_u": "total variation of torque [N.m]",
                 "max_abs_q1": "max abs(q1 - pi/2) [rad]", "max_abs_q2": "max abs(q2) [rad]",
                 "rms_state": "RMS state deviation", "rms_estimation_error": "RMS estimation error"}


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_results(out_dir):
    import pyarrow.parquet as pq
    table = pq.read_table(Path(out_dir) / "results.parquet")
    meta = json.loads(table.schema.metadata[b"pendubot.sweep"])
    return make_plots(table, meta, out_dir)


def make_plots(table, meta, out_dir, warn=print):
    rows = table.to_pylist()
    specs = (meta.get("report") or {}).get("plots") or [{"kind": "vs_axis", "x": a["name"]} for a in meta["axes"]
                                                          if len(a["values"]) <= 60]
    files = []
    for i, spec in enumerate(specs):
        kind = spec.get("kind", "vs_axis")
        draw = {"vs_axis": plot_vs_axis, "region": plot_region, "mismatch": plot_mismatch,
                "pareto": plot_pareto}.get(kind)
        if draw is None:
            raise ValueError(f"[[report.plots]] kind = {kind!r}; use vs_axis, region, mismatch or pareto")
        default_name = f"vs_axis_{spec.get('x') or meta['axes'][0]['name']}.png" if kind == "vs_axis" else f"{kind}.png"
        name = spec.get("file") or default_name
        path = Path(out_dir) / name
        try:
            fig = draw(rows, meta, spec)
        except Exception as exc:   # a figure must never cost the results (they are written before)
            warn(f"warning: figure {name} ({kind}) failed: {type(exc).__name__}: {exc}")
            continue
        if fig is not None:
            _save(fig, path)
            files.append(path)
    return files


def _save(fig, path):
    try:
        with replacing(path) as tmp:
            fig.savefig(tmp, dpi=120, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    finally:
        _pyplot().close(fig)


def _labels(meta):
    labels = dict((meta.get("report") or {}).get("labels") or {})
    return {b: labels.get(b, b) for b in meta["bases"]}


def _axis(meta, name):
    for a in meta["axes"]:
        if a["name"] == name:
            return a
    raise ValueError(f"[[report.plots]]: no axis named {name!r}; axes: {[a['name'] for a in meta['axes']]}")


def _at_defaults(rows, meta, keep):
    """Rows whose axes other than `keep` are at their default (one_at_a_time sweeps); all rows otherwise."""
    if meta.get("combine") != "one_at_a_time":
        return rows
    others = [a for a in meta["axes"] if a["name"] not in keep]
    return [r for r in rows if all(_same(r.get(f"axis.{a['name']}"), _default_label(a)) for a in others)]


def _default_label(a):
    if a.get("labels"):
        return a["labels"][a["values"].index(a["default"])]
    return a["default"]


def _same(x, y):
    if isinstance(x, float) and isinstance(y, (int, float)):
        return math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-15)
    return x == y


def wilson(successes, n, z=1.96):
    """95 percent Wilson score interval of a success rate."""
    if n == 0:
        return float("nan"), float("nan")
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _error_bars(rate, lo_hi):
    """errorbar's yerr from rates and (low, high) intervals; never negative (rounding at rates 0 and 1)."""
    return np.array([[max(0.0, r - lo) for r, (lo, _) in zip(rate, lo_hi)],
                     [max(0.0, hi - r) for r, (_, hi) in zip(rate, lo_hi)]]).reshape(2, len(rate))


def success_by(rows, column):
    """x value -> (runs, successes) for the rows given."""
    out = {}
    for r in rows:
        n, s = out.get(r.get(column), (0, 0))
        out[r.get(column)] = (n + 1, s + bool(r["success"]))
    return out


def attraction_interval(rows, column, threshold=1.0):
    """The largest interval of the axis around 0 (its value nearest 0) over which every grid value's success rate
    is at least `threshold`: (low, high), or None if the value nearest 0 misses it."""
    stats = success_by(rows, column)
    xs = sorted(x for x in stats if isinstance(x, (int, float)))
    if not xs:
        return None
    ok = [stats[x][1] / stats[x][0] >= threshold for x in xs]
    centre = min(range(len(xs)), key=lambda i: abs(xs[i]))
    if not ok[centre]:
        return None
    lo = hi = centre
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < len(xs) - 1 and ok[hi + 1]:
        hi += 1
    return xs[lo], xs[hi]


def _numeric(values):
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_vs_axis(rows, meta, spec):
    plt = _pyplot()
    x_name = spec.get("x") or meta["axes"][0]["name"]
    axis = _axis(meta, x_name)
    column = f"axis.{x_name}"
    metrics = spec.get("metrics", ["rms_u"])
    rows = _at_defaults(rows, meta, {x_name})
    order = axis["labels"] or axis["values"]
    numeric = _numeric(order)
    log_x = spec.get("log_x", numeric and min(order) > 0 and max(order) / min(order) > 100)
    fig, panels = plt.subplots(1, 1 + len(metrics), figsize=(5.0 * (1 + len(metrics)), 4.0), squeeze=False)
    panels = panels[0]
    labels = _labels(meta)
    for k, base in enumerate(meta["bases"]):
        mine = [r for r in rows if r["base"] == base]
        if not mine:
            continue
        stats = success_by(mine, column)
        xs = [x for x in order if x in stats]
        pos = xs if numeric else [order.index(x) for x in xs]
        rate = [stats[x][1] / stats[x][0] for x in xs]
        lo_hi = [wilson(stats[x][1], stats[x][0]) for x in xs]
        err = _error_bars(rate, lo_hi)
        color = f"C{k % 10}"   # one color per base in every panel, also where a base has no value of a metric
        panels[0].errorbar(pos, rate, yerr=err, marker=MARKERS[k % len(MARKERS)], capsize=3, label=labels[base],
                           color=color)
        for panel, metric in zip(panels[1:], metrics):
            med, q1, q3, px = [], [], [], []
            for x, p in zip(xs, pos):
                values = [r.get(f"metric.{metric}") for r in mine if r.get(column) == x and r["status"] == "ok"
                          and r.get(f"metric.{metric}") is not None]
                if values:
                    px.append(p)
                    med.append(float(np.median(values)))
                    q1.append(float(np.percentile(values, 25)))
                    q3.append(float(np.percentile(values, 75)))
            if px:
                panel.plot(px, med, marker=MARKERS[k % len(MARKERS)], label=labels[base], color=color)
                panel.fill_between(px, q1, q3, alpha=0.2, color=color)
    panels[0].set_ylabel("success rate (95 percent interval)")
    panels[0].set_ylim(-0.03, 1.03)
    for panel, metric in zip(panels[1:], metrics):
        panel.set_ylabel(METRIC_LABELS.get(metric, metric))
        panel.set_title("median and 25-75 percent band, runs that finished", fontsize=8)
        if spec.get("log_y", True):
            panel.set_yscale("log")
    for panel in panels:
        panel.set_xlabel(x_name)
        if log_x:
            panel.set_xscale("log")
        if not numeric:
            panel.set_xticks(range(len(order)))
            panel.set_xticklabels(order, rotation=20)
        panel.grid(True, which="both", alpha=0.3)
        panel.legend(fontsize=8)
    return _finish(fig, spec, meta)


def plot_region(rows, meta, spec):
    plt = _pyplot()
    names = spec.get("axes") or [a["name"] for a in meta["axes"]][:2]
    labels = _labels(meta)
    if meta.get("combine") == "product" and len(names) == 2:
        return _success_map(rows, meta, names, spec, labels)
    fig, panels = plt.subplots(1, len(names), figsize=(5.5 * len(names), 4.0), squeeze=False)
    for panel, name in zip(panels[0], names):
        column = f"axis.{name}"
        line_rows = _at_defaults(rows, meta, {name})
        for k, base in enumerate(meta["bases"]):
            mine = [r for r in line_rows if r["base"] == base]
            stats = success_by(mine, column)
            xs = sorted(x for x in stats if isinstance(x, (int, float)))
            if not xs:
                continue
            rate = [stats[x][1] / stats[x][0] for x in xs]
            interval = attraction_interval(mine, column)
            extra = f"; all succeed in [{interval[0]:.3g}, {interval[1]:.3g}]" if interval else ""
            panel.plot(xs, rate, marker=MARKERS[k % len(MARKERS)], label=f"{labels[base]}{extra}")
        _success_panel(panel, name, "success rate")
    return _finish(fig, spec, meta)


def _success_map(rows, meta, names, spec, labels):
    plt = _pyplot()
    ax_x, ax_y = (_axis(meta, n) for n in names)
    xs, ys = sorted(set(ax_x["values"])), sorted(set(ax_y["values"]))
    fig, panels = plt.subplots(1, len(meta["bases"]), figsize=(5.0 * len(meta["bases"]), 4.2), squeeze=False)
    for panel, base in zip(panels[0], meta["bases"]):
        grid = np.full((len(ys), len(xs)), np.nan)
        for (x, y), (n, s) in _pairs(rows, base, names).items():
            if x in xs and y in ys:
                grid[ys.index(y), xs.index(x)] = s / n
        image = panel.imshow(grid, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="RdYlGn",
                             extent=_extent(xs) + _extent(ys))
        panel.set_title(labels[base], fontsize=9)
        panel.set_xlabel(names[0])
        panel.set_ylabel(names[1])
    fig.colorbar(image, ax=list(panels[0]), label="success rate")
    fig.suptitle(spec.get("title") or meta["title"], fontsize=10)
    return fig


def _pairs(rows, base, names):
    out = {}
    for r in rows:
        if r["base"] == base:
            key = (r.get(f"axis.{names[0]}"), r.get(f"axis.{names[1]}"))
            n, s = out.get(key, (0, 0))
            out[key] = (n + 1, s + bool(r["success"]))
    return out


def _extent(values):
    if len(values) == 1:
        return [values[0] - 0.5, values[0] + 0.5]
    step = (values[-1] - values[0]) / (len(values) - 1)
    return [values[0] - step / 2, values[-1] + step / 2]


def relative_deviation(rows, meta, target):
    """Per row: value / nominal - 1 of a Monte Carlo parameter (nominal of the row's base)."""
    nominal = next((p.get("nominal", {}) for p in meta["parameters"] if p["target"] == target), {})
    out = []
    for r in rows:
        value, nom = r.get(f"set.{target}", r.get(f"design.{target[len('design.'):]}")), nominal.get(r["base"])
        out.append(value / nom - 1.0 if value is not None and nom else float("nan"))
    return np.array(out)


def mismatch_bins(rows, meta, parameters, width=0.05):
    """group label -> (bin centres, runs, successes) against the largest relative deviation over `parameters`,
    per base and value of the other axes."""
    return {text: _bins(mine, meta, parameters, width) for _, text, mine in _groups(rows, meta)}


def _groups(rows, meta, exclude=()):
    """(key, label, rows) per base and value of every other axis, in sweep order."""
    labels = _labels(meta)
    others = [a["name"] for a in meta["axes"] if a["name"] not in exclude]
    out = {}
    for r in rows:
        key = (r["base"],) + tuple(r.get(f"axis.{n}") for n in others)
        if key not in out:
            text = labels[r["base"]] + "".join(f", {n} = {_fmt(v)}" for n, v in zip(others, key[1:]))
            out[key] = (text, [])
        out[key][1].append(r)
    return [(k, text, members) for k, (text, members) in out.items()]


def _fmt(v):
    return f"{v:g}" if isinstance(v, float) else str(v)


def plot_mismatch(rows, meta, spec):
    plt = _pyplot()
    parameters = spec.get("parameters") or [p["target"] for p in meta["parameters"]][:2]
    groups = _groups(rows, meta)
    columns = max(len(groups), 1)
    fig = plt.figure(figsize=(4.2 * columns, 8.0))
    grid = fig.add_gridspec(2, columns)
    for col, (_, text, mine) in enumerate(groups):
        panel = fig.add_subplot(grid[0, col])
        dx = 100 * relative_deviation(mine, meta, parameters[0])
        dy = 100 * relative_deviation(mine, meta, parameters[1]) if len(parameters) > 1 else np.zeros_like(dx)
        ok = np.array([bool(r["success"]) for r in mine])
        panel.scatter(dx[ok], dy[ok], s=14, marker="o", color="tab:green", label=f"success ({ok.sum()})")
        panel.scatter(dx[~ok], dy[~ok], s=22, marker="x", color="tab:red", label=f"failure ({(~ok).sum()})")
        panel.set_xlabel(f"{parameters[0]} off nominal [percent]")
        if col == 0:
            panel.set_ylabel(f"{parameters[1]} off nominal [percent]" if len(parameters) > 1 else "")
        panel.set_title(text, fontsize=8)
        panel.grid(True, alpha=0.3)
        panel.legend(fontsize=7, loc="upper right")
    panel = fig.add_subplot(grid[1, :])
    width = spec.get("bin_width", 0.05)
    for k, (_, text, mine) in enumerate(groups):
        centres, runs, wins = _bins(mine, meta, parameters, width)
        rate = [w / n for w, n in zip(wins, runs)]
        lo_hi = [wilson(w, n) for w, n in zip(wins, runs)]
        err = _error_bars(rate, lo_hi)
        panel.errorbar(100 * np.array(centres) + 0.3 * (k - len(groups) / 2), rate, yerr=err, capsize=3,
                       marker=MARKERS[k % len(MARKERS)], label=text)
    _success_panel(panel, f"largest relative deviation of {', '.join(parameters)} from nominal [percent] "
                          f"(bins of {100 * width:g})", "success rate (95 percent interval)")
    return _finish(fig, spec, meta)


def pareto_points(rows, meta, metric, panel_axes=()):
    """{panel key: [(label, success rate, median metric, runs, base)]} per design; panel key: the values of
    panel_axes; label: the base's label and the design's values of the other axes."""
    labels = _labels(meta)
    panels = {}
    for r in rows:
        panels.setdefault(tuple(r.get(f"axis.{a}") for a in panel_axes), []).append(r)
    out = {}
    for key, mine in panels.items():
        for _, _, design in _groups(mine, meta, exclude=panel_axes):
            first = design[0]
            values = [first.get(f"axis.{a['name']}") for a in meta["axes"] if a["name"] not in panel_axes]
            text = labels[first["base"]] + "".join(f" / {_fmt(v)}" for v in values)
            measured = [r[f"metric.{metric}"] for r in design
                        if r["status"] == "ok" and r.get(f"metric.{metric}") is not None]
            rate = sum(bool(r["success"]) for r in design) / len(design)
            median = float(np.median(measured)) if measured else math.nan
            out.setdefault(key, []).append((text, rate, median, len(design), first["base"]))
    return out


def pareto_front(points):
    """The points no other beats on both counts (a success rate at least as high and a metric at most as high,
    one of them strictly), ordered by the metric."""
    def beaten(p):
        return any(q[1] >= p[1] and q[2] <= p[2] and (q[1] > p[1] or q[2] < p[2]) for q in points)
    return sorted((p for p in points if not math.isnan(p[2]) and not beaten(p)), key=lambda p: p[2])


def plot_pareto(rows, meta, spec):
    plt = _pyplot()
    metric = (spec.get("metrics") or ["rms_u"])[0]
    panel_axes = tuple(spec.get("axes", ()))
    panels = pareto_points(rows, meta, metric, panel_axes)
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 5.5), squeeze=False)
    labels = _labels(meta)
    for panel, (key, points) in zip(axes[0], panels.items()):
        for k, base in enumerate(meta["bases"]):
            mine = [p for p in points if p[4] == base]
            panel.scatter([p[2] for p in mine], [p[1] for p in mine], s=18, marker=MARKERS[k % len(MARKERS)],
                          alpha=0.6, label=labels[base])
        front = pareto_front(points)
        panel.plot([p[2] for p in front], [p[1] for p in front], color="black", lw=1, label="Pareto front")
        for p in front:
            panel.annotate(p[0], (p[2], p[1]), fontsize=6, xytext=(4, -8), textcoords="offset points")
        panel.set_xscale("log")
        panel.set_title(", ".join(f"{a} = {_fmt(v)}" for a, v in zip(panel_axes, key)) or "all", fontsize=9)
        _success_panel(panel, f"median {METRIC_LABELS.get(metric, metric)}", "success rate")
    return _finish(fig, spec, meta)


def _success_panel(panel, xlabel, ylabel):
    panel.set_xlabel(xlabel)
    panel.set_ylabel(ylabel)
    panel.set_ylim(-0.03, 1.03)
    panel.grid(True, alpha=0.3)
    panel.legend(fontsize=8)


def _finish(fig, spec, meta):
    fig.suptitle(spec.get("title") or meta["title"], fontsize=10)
    fig.tight_layout()
    return fig


def _bins(rows, meta, parameters, width):
    dev = np.max(np.abs(np.vstack([relative_deviation(rows, meta, p) for p in parameters])), axis=0)
    success = np.array([bool(r["success"]) for r in rows])
    edges = np.arange(0.0, np.nanmax(dev) + width, width)
    idx = np.digitize(dev, edges) - 1
    centres, runs, wins = [], [], []
    for b in range(len(edges) - 1):
        sel = idx == b
        if sel.any():
            centres.append(0.5 * (edges[b] + edges[b + 1]))
            runs.append(int(sel.sum()))
            wins.append(int(success[sel].sum()))
    return centres, runs, wins
