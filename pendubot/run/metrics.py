"""The Pendubot's metrics of a run: state deviations from upright, balance, estimation error, control effort, and
a swing-up's (swung_up, time_to_balance, switches)."""
import numpy as np

from pendubot.sources.lqr import wrapped
from pendubot.model.states import BALANCE_LIMIT_RAD, MEASURED_CHANNELS, PLANT_ORDER, UPRIGHT

SETTLE_S, SETTLE_TOLERANCE_RAD = 2.0, 0.05   # a swing-up's default check: within 0.05 rad over the last 2 s


def metric_variables(scenario):
    m = scenario.metrics
    names = []
    if "plant" in m:
        names += [(m["plant"], s) for s in PLANT_ORDER]
    if "estimate" in m:
        names += [(m["estimate"], s) for s in PLANT_ORDER]
    if "measured" in m:
        names += [(m["measured"], ch) for ch in MEASURED_CHANNELS.values()]
    if "torque" in m:
        names.append(tuple(m["torque"].split(".", 1)))
    if "supervisor" in m:
        names += [(m["supervisor"], name) for name in ("mode", "switch_time", "switches")]
    return names


def compute_metrics(scenario, time, signals):
    m = scenario.metrics
    out = {}
    h = scenario.step_s
    if "plant" in m:
        p = m["plant"]
        dev = {s: signals[f"{p}.{s}"] - UPRIGHT[s] for s in PLANT_ORDER}
        for s, v in dev.items():
            out[f"rms_{s}"] = float(np.sqrt(np.mean(v ** 2)))
            out[f"max_abs_{s}"] = float(np.max(np.abs(v)))
        out["rms_state"] = float(np.sqrt(np.mean(sum(v ** 2 for v in dev.values()))))
        if "supervisor" not in m:   # a swing-up starts hanging down: swung_up judges it, not balanced
            out.update(balance_metrics(time, dev, float(m.get("balance_limit_rad", BALANCE_LIMIT_RAD))))
        if "estimate" in m:
            errs = [signals[f"{m['estimate']}.{s}"] - signals[f"{p}.{s}"] for s in PLANT_ORDER]
            for s, e in zip(PLANT_ORDER, errs):
                out[f"rms_estimation_error_{s}"] = float(np.sqrt(np.mean(e ** 2)))
            out["rms_estimation_error"] = float(np.sqrt(np.mean(sum(e ** 2 for e in errs))))
    if "plant" in m and "supervisor" in m:
        out.update(swing_up_metrics(scenario, time, signals))
    if "torque" in m:
        u = signals[m["torque"]]
        held = u[:-1]  # u_k is held over [t_k, t_k + h]
        out["integral_u2"] = float(np.sum(held ** 2) * h)
        out["rms_u"] = float(np.sqrt(np.mean(held ** 2))) if len(held) else float("nan")   # no step taken
        out["max_abs_u"] = float(np.max(np.abs(u)))
        out["total_variation_u"] = float(np.sum(np.abs(np.diff(u))))
    return out


def balance_metrics(time, dev, limit):
    """balanced: every state finite and both angles within limit of upright at every recorded point;
    fell_at_s: the first time they were not (NaN when balanced)."""
    outside = ~np.isfinite(sum(dev.values())) | (np.abs(dev["q1"]) > limit) | (np.abs(dev["q2"]) > limit)
    fell = bool(np.any(outside))
    return {"balanced": not fell, "fell_at_s": float(time[np.argmax(outside)]) if fell else float("nan")}


def swing_up_metrics(scenario, time, signals):
    """A swing-up's: swung_up (both angles within settle_tolerance_rad of upright, wrapped into [-pi, pi), over the
    last settle_s), time_to_balance (the supervisor's last switch, if it ends balancing; else NaN) and the number
    of switches."""
    m = scenario.metrics
    p, sup = m["plant"], m["supervisor"]
    window = time >= time[-1] - float(m.get("settle_s", SETTLE_S)) - 1e-9
    tolerance = float(m.get("settle_tolerance_rad", SETTLE_TOLERANCE_RAD))
    worst = max(float(np.max(np.abs(wrapped(signals[f"{p}.{s}"][window] - UPRIGHT[s])))) for s in ("q1", "q2"))
    balancing = signals[f"{sup}.mode"][-1] == 1
    return {"swung_up": bool(np.isfinite(worst) and worst <= tolerance),
            "time_to_balance": float(signals[f"{sup}.switch_time"][-1]) if balancing else float("nan"),
            "switches": int(signals[f"{sup}.switches"][-1])}
