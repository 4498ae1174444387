"""Figures (matplotlib, PNG) for a run and the paper's comparison (its Figures 4 to 9)."""
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from pendubot.atomic import replacing  # noqa: E402
from pendubot.model.states import MEASURED_CHANNELS, PLANT_ORDER, UPRIGHT  # noqa: E402

LABELS = {"q1": "q1 - pi/2 [rad]", "q2": "q2 [rad]", "qd1": "qd1 [rad/s]", "qd2": "qd2 [rad/s]"}


def _save(fig, path):
    """Save atomically (a crash mid-write leaves the previous figure)."""
    path = Path(path)
    fig.tight_layout()
    try:
        with replacing(path) as tmp:
            fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def states_figure(result, path, title=None):
    """The four states of the plant, with what the controller saw (measured or estimated) beside them."""
    m, s, t = result.scenario.metrics, result.signals, result.time
    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    for ax, name in zip(axes.T.ravel(), PLANT_ORDER):
        if "measured" in m and f"{m['measured']}.{MEASURED_CHANNELS[name]}" in s and "estimate" not in m:
            ax.plot(t, s[f"{m['measured']}.{MEASURED_CHANNELS[name]}"] - UPRIGHT[name], lw=0.6, color="0.6",
                    label="measured (fed to LQR)")
        if "estimate" in m:
            ax.plot(t, s[f"{m['estimate']}.{name}"] - UPRIGHT[name], lw=0.9, color="tab:orange",
                    label="estimated (fed to LQR)")
        ax.plot(t, s[f"{m['plant']}.{name}"] - UPRIGHT[name], lw=1.4, color="tab:blue", label="true")
        ax.set_ylabel(LABELS[name])
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title or result.scenario.title, fontsize=10)
    return _save(fig, path)


def estimate_figure(result, name, path, title=None):
    """Measured vs estimated vs true angle (the paper's Figures 7 and 8)."""
    m, s, t = result.scenario.metrics, result.signals, result.time
    fig, ax = plt.subplots(figsize=(9, 3.8))
    ax.plot(t, s[f"{m['measured']}.{MEASURED_CHANNELS[name]}"] - UPRIGHT[name], lw=0.6, color="0.6", label="measured")
    ax.plot(t, s[f"{m['estimate']}.{name}"] - UPRIGHT[name], lw=1.2, color="tab:orange", label="Kalman estimate")
    ax.plot(t, s[f"{m['plant']}.{name}"] - UPRIGHT[name], lw=1.0, ls="--", color="tab:blue", label="true")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(LABELS[name])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or f"{name}: measured vs estimated", fontsize=10)
    return _save(fig, path)


def control_figure(results, path, title="Control signal"):
    """Torque of one or more runs on one axis (the paper's Figure 9 with two runs)."""
    fig, ax = plt.subplots(figsize=(9, 3.8))
    for label, result in results:
        ax.step(result.time, result.signals[result.scenario.metrics["torque"]], where="post", lw=0.9, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tau [N.m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return _save(fig, path)


def scenario_figures(result, out):
    m = result.scenario.metrics
    files = []
    if "plant" in m:
        files.append(states_figure(result, Path(out) / "states.png"))
    if "estimate" in m and "measured" in m:
        files += [estimate_figure(result, n, Path(out) / f"estimate_{n}.png") for n in ("q1", "q2")]
    if "torque" in m:
        files.append(control_figure([(result.scenario.title, result)], Path(out) / "control.png"))
    return files


def paper_figures(without_filter, with_filter, out):
    """The paper's Figures 4 (states without filter), 5 (the block diagram of the loop with the filter, drawn from
    its scenario's wiring: pendubot.run.diagram), 6 (with filter), 7, 8 (measured vs estimated q1, q2),
    9 (control with and without the filter)."""
    from pendubot.run.diagram import block_diagram
    out = Path(out)
    return [
        states_figure(without_filter, out / "fig4_states_without_filter.png",
                      "Fig. 4: states, LQR fed by noisy measurements (no filter)"),
        block_diagram(with_filter.scenario, out / "fig5_block_diagram.png",
                      f"Fig. 5: block diagram of the LQG loop ({with_filter.scenario.path.name}), as the master "
                      "runs it"),
        states_figure(with_filter, out / "fig6_states_with_filter.png", "Fig. 6: states, LQG (Kalman filter + LQR)"),
        estimate_figure(with_filter, "q1", out / "fig7_q1_measured_vs_estimated.png",
                        "Fig. 7: link 1 angle, measured vs Kalman estimate"),
        estimate_figure(with_filter, "q2", out / "fig8_q2_measured_vs_estimated.png",
                        "Fig. 8: link 2 angle, measured vs Kalman estimate"),
        control_figure([("without filter (LQR on noisy states)", without_filter),
                        ("with filter (LQG)", with_filter)], out / "fig9_control_with_without_filter.png",
                       "Fig. 9: control signal with and without the Kalman filter"),
    ]
