"""The Pendubot's metrics of a run: state deviations from upright, balance, estimation error, control effort."""
import numpy as np

from pendubot.model.states import BALANCE_LIMIT_RAD, MEASURED_CHANNELS, PLANT_ORDER, UPRIGHT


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
        limit = float(m.get("balance_limit_rad", BALANCE_LIMIT_RAD))
        finite = all(np.all(np.isfinite(v)) for v in dev.values())
        out["balanced"] = bool(finite and out["max_abs_q1"] <= limit and out["max_abs_q2"] <= limit)
        if "estimate" in m:
            errs = [signals[f"{m['estimate']}.{s}"] - signals[f"{p}.{s}"] for s in PLANT_ORDER]
            for s, e in zip(PLANT_ORDER, errs):
                out[f"rms_estimation_error_{s}"] = float(np.sqrt(np.mean(e ** 2)))
            out["rms_estimation_error"] = float(np.sqrt(np.mean(sum(e ** 2 for e in errs))))
    if "torque" in m:
        u = signals[m["torque"]]
        held = u[:-1]  # u_k is held over [t_k, t_k + h]
        out["integral_u2"] = float(np.sum(held ** 2) * h)
        out["rms_u"] = float(np.sqrt(np.mean(held ** 2)))
        out["max_abs_u"] = float(np.max(np.abs(u)))
        out["total_variation_u"] = float(np.sum(np.abs(np.diff(u))))
    return out
