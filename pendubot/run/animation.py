"""An animation of the two links (GIF, matplotlib's Pillow writer) from a run's time series.

Link 1 turns about the origin from the horizontal by q1; link 2 about link 1's tip by q2 relative to link 1 (the
plant's convention), lengths l1 and l2 of Table 2 unless given. With a supervisor's mode in the time series the
links are drawn in its colour: swinging up or balancing.
"""
import csv
import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402

from pendubot.errors import UsageError  # noqa: E402
from pendubot.sources.dynamics import PAPER_PARAMETERS  # noqa: E402

MODE_COLOURS = {0: ("tab:orange", "swinging up"), 1: ("tab:blue", "balancing")}


def read_timeseries(path):
    """{column: list of floats} of a run's timeseries.csv; a file that is not one raises UsageError."""
    with open(path, newline="", encoding="utf-8", errors="replace") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][:1] != ["time"]:
        raise UsageError(f"{path} is not a time series of `pendubot run --out` (its first column must be time); "
                         f"give the results folder or its timeseries.csv")
    header, body = rows[0], rows[1:]
    try:
        return {name: [float(r[i]) for r in body] for i, name in enumerate(header)}
    except (ValueError, IndexError):
        raise UsageError(f"{path}: a row is not {len(header)} numbers; give an unchanged timeseries.csv") from None


def link_points(q1, q2, l1, l2):
    """(x, y) of the joint, link 1's tip and link 2's tip."""
    x1, y1 = l1 * math.cos(q1), l1 * math.sin(q1)
    return (0.0, x1, x1 + l2 * math.cos(q1 + q2)), (0.0, y1, y1 + l2 * math.sin(q1 + q2))


def animate(series, out, plant="plant", supervisor=None, speed=1.0, fps=20, l1=None, l2=None, title=None):
    """Write the GIF `out` from series (read_timeseries): one frame per 1/fps s of playback, speed times real time."""
    l1 = PAPER_PARAMETERS["l1"] if l1 is None else l1
    l2 = PAPER_PARAMETERS["l2"] if l2 is None else l2
    if not (speed > 0 and fps > 0):
        raise UsageError(f"speed = {speed} and fps = {fps} must be positive")
    time, q1, q2 = series["time"], series[f"{plant}.q1"], series[f"{plant}.q2"]
    if len(time) < 2:
        raise UsageError(f"the time series has {len(time)} point(s); an animation needs two or more (the run "
                         "stopped at its start: see its metrics.json)")
    mode = series.get(f"{supervisor}.mode") if supervisor else None
    step = max(1, round(speed / fps / (time[1] - time[0])))
    frames = range(0, len(time), step)
    reach = 1.1 * (l1 + l2)
    fig, ax = plt.subplots(figsize=(4, 4))
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.plot([0], [0], "ks", ms=8)
    (links,) = ax.plot([], [], "o-", lw=4, ms=6, color=MODE_COLOURS[0][0])
    (trace,) = ax.plot([], [], lw=0.6, color="0.6")
    label = ax.text(0.02, 0.96, "", transform=ax.transAxes, va="top", fontsize=9)
    if title:
        ax.set_title(title, fontsize=9)
    tips_x, tips_y = [], []

    def draw(k):
        finite = math.isfinite(q1[k]) and math.isfinite(q2[k])
        xs, ys = link_points(q1[k], q2[k], l1, l2) if finite else ((), ())
        links.set_data(xs, ys)
        if finite:
            tips_x.append(xs[2])
            tips_y.append(ys[2])
        trace.set_data(tips_x[-60:], tips_y[-60:])
        text = f"t = {time[k]:5.1f} s" + ("" if finite else "  (angles not finite)")
        if mode is not None:
            colour, name = MODE_COLOURS.get(int(mode[k]), ("k", "?"))
            links.set_color(colour)
            text += f"  {name}"
        label.set_text(text)
        return links, trace, label

    out = Path(out)
    tmp = out.with_name(f".{out.stem}.tmp.gif")   # Pillow takes the format from the name; replaced when complete
    try:
        FuncAnimation(fig, draw, frames=frames, blit=True).save(tmp, writer=PillowWriter(fps=fps))
        os.replace(tmp, out)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)
    return out
