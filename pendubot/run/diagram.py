"""A scenario's block diagram (the paper's Figure 5 is the Simulink diagram of the LQG loop), drawn from the
scenario's own wiring with matplotlib: one box per component, its FMU's model name, the connections as arrows.

The master plans the scenario (`pendubot.cosim.master.Master`: every check of the file, the ModelStructure
dependencies, the evaluation order; an algebraic loop is refused with its error) and the layout follows the plan:
- boxes left to right in evaluation order, numbered;
- in each box, which of its connected outputs depend directly on which connected inputs (direct feedthrough), and
  the connected inputs no output depends on: those are used in doStep only, so their value is held over the step
  (the plant's torque, the filter's u);
- an arrow per pair of connected components, labelled with its variables (output -> input). Inputs set before
  their component's outputs are read (the source comes earlier in the order) are arrows to the right; the others
  are set after every output of the point has been read and are routed below the boxes (feedback). Arrows that
  pass over boxes are routed above them.
`block_layout` returns the layout (boxes, arrows and their routes) without drawing; `block_diagram` draws it.
"""
from dataclasses import dataclass
from pathlib import Path
import textwrap

from pendubot.atomic import replacing
from pendubot.cosim.master import Master
from pendubot.cosim.scenario import Scenario, load_scenario

BOX_W, GAP = 2.5, 2.2            # box width and the space between boxes (data units)
LINE = 0.24                      # one text line inside a box
LANE = 0.42                      # distance between routing lanes above and below the boxes
INCH = 0.62                      # inches per data unit in the figure


@dataclass(frozen=True)
class Box:
    name: str                    # the component (instance) name
    model: str                   # the FMU's modelName
    fmu: str                     # the FMU file name
    order: int                   # 1-based position in the evaluation order
    x: float                     # left edge
    y: float                     # bottom edge
    w: float
    h: float
    feedthrough: tuple           # ((outputs, inputs they depend on), ...) for the connected outputs
    held: tuple                  # connected inputs no output depends on (used in doStep only)

    @property
    def right(self):
        return self.x + self.w

    @property
    def top(self):
        return self.y + self.h


@dataclass(frozen=True)
class Arrow:
    source: str                  # component names
    target: str
    pairs: tuple                 # ((source output, target input), ...) in the scenario's order
    feedback: bool               # set after every output of the point was read (source not earlier in the order)
    held: bool                   # every input it sets is used in doStep only (held over the step)
    route: str                   # "straight" (neighbours), "above" (over boxes) or "below" (feedback)
    lane: int                    # routing lane above or below the boxes (0 for straight arrows)
    points: tuple                # the polyline ((x, y), ...), from the source's edge to the target's

    @property
    def label(self):
        if all(a == b for a, b in self.pairs):
            return ", ".join(a for a, _ in self.pairs)
        return ", ".join(f"{a}->{b}" for a, b in self.pairs)


@dataclass(frozen=True)
class Layout:
    path: Path
    title: str
    mode: str
    step_s: float
    boxes: tuple
    arrows: tuple

    def box(self, name):
        return next(b for b in self.boxes if b.name == name)

    def arrow(self, source, target):
        return next(a for a in self.arrows if (a.source, a.target) == (source, target))

    @property
    def extent(self):
        """(xmin, xmax, ymin, ymax) of the boxes and routes."""
        xs = [x for b in self.boxes for x in (b.x, b.right)] + [p[0] for a in self.arrows for p in a.points]
        ys = [y for b in self.boxes for y in (b.y, b.top)] + [p[1] for a in self.arrows for p in a.points]
        return min(xs), max(xs), min(ys), max(ys)


def _names(names):
    return ", ".join(names)


def block_layout(scenario, overrides=None):
    """The block diagram of a scenario (a Scenario, or a scenario file with optional --set style overrides) as a
    Layout. Raises the master's ScenarioError for a scenario the master refuses (e.g. an algebraic loop)."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    master = Master(scenario, warn=lambda message: None)
    position = {inst.name: i for i, inst in enumerate(master.order)}
    connected_out, connected_in = {}, {}
    for src, sv, dst, dv, c in master.connections:
        connected_out.setdefault(src.name, []).append(sv.name)
        connected_in.setdefault(dst.name, []).append(dv.name)

    contents = {}
    for inst in master.order:
        deps = inst.output_dependencies()
        outs = list(dict.fromkeys(connected_out.get(inst.name, [])))
        ins = list(dict.fromkeys(connected_in.get(inst.name, [])))
        groups = {}
        for out in outs:
            used = tuple(i for i in ins if i in deps.get(out, ()))
            groups.setdefault(used, []).append(out)
        feedthrough = tuple((tuple(o), i) for i, o in groups.items())
        held = tuple(i for i in ins if i not in inst.feedthrough_inputs())
        contents[inst.name] = (feedthrough, held)
    # wide enough for every component's names (about 0.125 data units per character at their font sizes)
    w = max([BOX_W] + [0.4 + 0.125 * max(len(i.description.modelName), len(i.name) + 3) for i in master.order])
    lines = max(len(_box_lines(f, h, w)) for f, h in contents.values())
    h = 0.4 + LINE * (2.5 + lines)
    boxes = {}
    for inst in master.order:
        feedthrough, held = contents[inst.name]
        boxes[inst.name] = Box(inst.name, inst.description.modelName, inst.path.name, position[inst.name] + 1,
                               position[inst.name] * (w + GAP), -h / 2, w, h, feedthrough, held)

    grouped = {}
    for src, sv, dst, dv, c in master.connections:
        grouped.setdefault((src.name, dst.name), []).append((sv.name, dv.name))
    specs = []
    for (s, t), pairs in grouped.items():
        feedback = position[s] >= position[t]
        held = all(dv in boxes[t].held for _, dv in pairs)
        route = "below" if feedback else ("straight" if position[t] == position[s] + 1 else "above")
        specs.append((s, t, tuple(pairs), feedback, held, route))
    lanes = _lanes(specs, position)
    ends = _attachments(specs, boxes, position)
    arrows = []
    for s, t, pairs, feedback, held, route in specs:
        a, b = boxes[s], boxes[t]
        lane = lanes.get((s, t), 0)
        if route == "straight":
            y = (a.y + a.top) / 2
            points = ((a.right, y), (b.x, y))
        elif route == "above":
            y = a.top + LANE * (lane + 1)
            xs, xt = ends[(s, t)]
            points = ((xs, a.top), (xs, y), (xt, y), (xt, b.top))
        else:
            y = a.y - LANE * (lane + 1) - 0.25
            xs, xt = ends[(s, t)]
            points = ((xs, a.y), (xs, y), (xt, y), (xt, b.y))
        arrows.append(Arrow(s, t, pairs, feedback, held, route, lane, points))
    return Layout(scenario.path, scenario.title, scenario.mode, scenario.step_s,
                  tuple(boxes[i.name] for i in master.order), tuple(arrows))


def _lanes(specs, position):
    """A lane per routed arrow, above and below separately: the shortest spans nearest the boxes, and no two
    arrows in one lane whose spans overlap."""
    lanes = {}
    for side in ("above", "below"):
        taken = []      # per lane: the spans in it
        routed = [(s, t) for s, t, _, _, _, route in specs if route == side]
        for s, t in sorted(routed, key=lambda st: (abs(position[st[0]] - position[st[1]]), position[st[0]])):
            lo, hi = sorted((position[s], position[t]))
            lane = next((n for n, spans in enumerate(taken)
                         if all(hi < a or lo > b for a, b in spans)), len(taken))
            if lane == len(taken):
                taken.append([])
            taken[lane].append((lo, hi))
            lanes[(s, t)] = lane
    return lanes


def _attachments(specs, boxes, position):
    """Where each routed arrow leaves its source's edge and enters its target's: the ends on one edge of a box
    spread over it, ordered so that the vertical segments do not cross."""
    edge = {}     # (box, side) -> [(sort key, arrow key, end)]
    for s, t, _, _, _, route in specs:
        if route == "straight":
            continue
        span = position[t] - position[s]
        edge.setdefault((s, route), []).append((span, (s, t), 0))
        edge.setdefault((t, route), []).append((-span, (s, t), 1))
    ends = {}
    for (name, route), items in edge.items():
        box = boxes[name]
        # on the top edge: arrows going far right leave at the right, arrows coming from far left enter at the left
        items.sort(key=lambda item: item[0])
        n = len(items)
        for k, (_, key, end) in enumerate(items):
            x = box.x + box.w * (k + 1) / (n + 1)
            ends.setdefault(key, [None, None])[end] = x
    return {key: tuple(v) for key, v in ends.items()}


def draw(layout, path, title=None):
    """Draw a Layout to a PNG (written atomically); returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch
    xmin, xmax, ymin, ymax = layout.extent
    spare = max(0.4, (7.0 / INCH - (xmax - xmin)) / 2)   # at least 7 inches wide, the boxes in the middle
    xmin, xmax = xmin - spare, xmax + spare
    width = (xmax - xmin) * INCH
    chars = int(width * 11)
    mode = ("sampled-data: at each communication point the outputs are read left to right, each input set from "
            "an output already read; then every FMU steps" if layout.mode == "sampled-data" else
            "jacobi: every FMU steps, then all values are exchanged: each connection delays by one step")
    notes = [f"Evaluation order left to right; step {layout.step_s:g} s; {mode}.",
             "Solid: set at the same point, before the target's outputs are read (direct feedthrough chain). "
             "Dashed: an input no output depends on (used in doStep only: held over the step). "
             "Red, routed below: fed back, set after every output of the point was read."]
    notes = [line for note in notes for line in textwrap.wrap(note, int(chars * 1.3))]
    header, legend = 1.2, 0.45 + 0.2 * len(notes)
    ymax_fig, ymin_fig = ymax + header, ymin - legend
    height = (ymax_fig - ymin_fig) * INCH
    fig = plt.figure(figsize=(width, height))
    ax = fig.add_axes((0, 0, 1, 1))   # the whole figure: data units are INCH inches wide and high
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin_fig, ymax_fig)
    ax.set_aspect("equal")
    ax.axis("off")
    text = title or f"Block diagram of {layout.path.name}"
    ax.text((xmin + xmax) / 2, ymax_fig - 0.15, "\n".join(textwrap.wrap(text, chars)), ha="center", va="top",
            fontsize=11, weight="bold")
    ax.text((xmin + xmax) / 2, ymax_fig - 0.62, "\n".join(textwrap.wrap(layout.title, int(chars * 1.15))),
            ha="center", va="top", fontsize=8.5, style="italic", color="0.25")
    for box in layout.boxes:
        ax.add_patch(FancyBboxPatch((box.x, box.y), box.w, box.h, boxstyle="round,pad=0,rounding_size=0.12",
                                    facecolor="#eef3fa", edgecolor="#29507a", lw=1.4, zorder=2))
        cx = box.x + box.w / 2
        y = box.top - 0.2
        ax.text(cx, y, f"{box.order}. {box.name}", ha="center", va="top", fontsize=10, weight="bold", zorder=3)
        y -= LINE * 1.15
        ax.text(cx, y, box.model, ha="center", va="top", fontsize=8.5, color="#29507a", zorder=3)
        y -= LINE * 1.35
        for line, held in _box_lines(box.feedthrough, box.held, box.w):
            ax.text(cx, y, line, ha="center", va="top", fontsize=6.8, color="#a33b20" if held else "black",
                    zorder=3)
            y -= LINE
    for arrow in layout.arrows:
        color = "#a33b20" if arrow.feedback else "#1f3550"
        style = (0, (4, 2)) if arrow.held else "-"
        xs, ys = zip(*arrow.points)
        ax.plot(xs[:-1] + (xs[-1],), ys, color=color, lw=1.3, ls=style, zorder=1, solid_joinstyle="miter")
        ax.annotate("", xy=arrow.points[-1], xytext=arrow.points[-2],
                    arrowprops=dict(arrowstyle="-|>", color=color, lw=1.3, shrinkA=0, shrinkB=0,
                                    mutation_scale=14), zorder=4)
        if arrow.route == "straight":
            (x0, y0), (x1, _) = arrow.points
            ax.text((x0 + x1) / 2, y0 + 0.07, "\n".join(_pair_lines(arrow)), ha="center", va="bottom",
                    fontsize=7.5, color=color, linespacing=1.15)
        else:
            (x0, y0), (x1, _) = arrow.points[1], arrow.points[2]
            ax.text((x0 + x1) / 2, y0, arrow.label.replace("->", "\u2192"), ha="center", va="center", fontsize=7.5, color=color,
                    bbox=dict(boxstyle="round,pad=0.12", facecolor="white", edgecolor="none"), zorder=3)
    ax.text(xmin + 0.1, ymin_fig + 0.12, "\n".join(notes), ha="left", va="bottom", fontsize=7.2, color="0.3",
            linespacing=1.3)
    path = Path(path)
    try:
        with replacing(path) as tmp:   # a crash mid-write leaves the previous figure
            fig.savefig(tmp, dpi=120, format="png")
    finally:
        plt.close(fig)
    return path


def _box_lines(feedthrough, held, width):
    """The lines a box shows below its names, as (text, is the held-input line), wrapped to its width (about
    0.085 data units per character at fontsize 6.8)."""
    chars = max(8, int(width / 0.085))
    lines = []
    for outs, ins in feedthrough:
        text = f"{_names(outs)} \u2190 {_names(ins)}" if ins else f"{_names(outs)}: no feedthrough"
        lines += [(line, False) for line in textwrap.wrap(text, chars, break_on_hyphens=False)]
    if held:
        lines += [(line, True) for line in textwrap.wrap(f"held over the step: {_names(held)}", chars,
                                                         break_on_hyphens=False)]
    return lines


def _pair_lines(arrow):
    if all(a == b for a, b in arrow.pairs):
        return [", ".join(a for a, _ in arrow.pairs[i:i + 2]) for i in range(0, len(arrow.pairs), 2)]
    return [f"{a} \u2192 {b}" for a, b in arrow.pairs]


def block_diagram(scenario, path, title=None, overrides=None):
    """Draw the block diagram of a scenario (a Scenario or a file) to the PNG at path; returns the path."""
    return draw(block_layout(scenario, overrides), path, title)
