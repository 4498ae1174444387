"""The [design] block of a scenario turned into FMU parameter values (K; Ad, Bd, Qn, Rn, M, P0, or for the extended
or the adaptive Kalman filter Qn, Rn, P0 and its model's parameters), as a pure function.

    designed = designed_values(scenario)          # {"lqr": {"K1": ..}, "kalman": {"Ad_11": .., ...}}
    scenario = scenario.with_designed(designed)   # values written in the file win over designed ones
"""
import numpy as np

from pendubot.cosim.scenario import ScenarioError
from pendubot.sources.dynamics import PendubotParameters

PHYSICAL_MODEL_ESTIMATORS = ("ExtendedKalmanEstimator", "AdaptiveKalmanEstimator")   # a model of m1 .. b2, no Ad, Bd


def designed_values(scenario):
    """{component: {parameter: value}}: K, Ad, Bd, Qn, Rn, M, P0 computed from the scenario's [design] block with
    python-control ({} without one). The scenario is not changed (Scenario.with_designed adds the values). A design
    that fails (a weight that is not positive definite, a sampling time for which the Riccati equation has no
    solution) is a ScenarioError naming the file, the line of [design] and the settings."""
    d = scenario.design
    if not d:
        return {}
    try:
        return _designed_values(scenario, d)
    except ScenarioError:
        raise
    except Exception as exc:  # python-control, scipy: LinAlgError, ValueError, ControlArgument ...
        ts = d.get("Ts_s", scenario.step_s)
        raise scenario.error(("design",), f"the [design] block cannot be computed with Ts_s = {ts:g} s (the "
                                         f"experiment's step_s unless given) and its weights: "
                                         f"{type(exc).__name__}: {exc}; check Ts_s, lqr_Q, lqr_R, Qn and Rn") from None


def _designed_values(scenario, d):
    from pendubot.design import lqg   # python-control: imported only for a scenario that has a [design] block
    params = PendubotParameters.paper(**d.get("plant", {}))
    A, B = lqg.linear_model(params)
    ts = float(d.get("Ts_s", scenario.step_s))
    designed = {}
    if "supervisor_component" in d and "lqr_component" not in d:
        raise scenario.error(("design", "supervisor_component"), "design.supervisor_component needs "
                             "design.lqr_component: its catch region is a level set of that LQR's cost-to-go")
    if "lqr_component" in d:
        Q = _matrix(d.get("lqr_Q", np.diag(lqg.PAPER_LQR_Q).tolist()), 4, "design.lqr_Q", scenario)
        R = _matrix(d.get("lqr_R", 1.0), 1, "design.lqr_R", scenario)
        discrete = d.get("lqr_method", "continuous") == "discrete"   # the schema allows continuous and discrete
        K, P = lqg.lqr_design(A, B, Q, R, ts_s=ts if discrete else None)
        designed[d["lqr_component"]] = {f"K{i + 1}": float(k) for i, k in enumerate(K.ravel())}
        if "supervisor_component" in d:   # its catch region is a level set of this LQR's cost-to-go
            designed[d["supervisor_component"]] = {f"P_{i + 1}{j + 1}": float(P[i, j]) for i in range(4)
                                                   for j in range(4)}
    if "kalman_component" in d:
        Qn = _matrix(d.get("Qn", np.diag(lqg.PAPER_QN).tolist()), 4, "design.Qn", scenario)
        Rn = d.get("Rn", np.diag(lqg.PAPER_RN_FOR_L).tolist())
        sensors = 4 if len(Rn) == 4 else 2   # Rn for y1, y2 (the angles) or y1 .. y4 (angles and velocities)
        written = scenario.components[d["kalman_component"]].values.get("sensors", sensors)
        if written != sensors:
            raise scenario.error(("design", "Rn"), f"design.Rn is for {sensors} measured states but "
                                 f"{d['kalman_component']}.sensors = {written}; give Rn {written} entries, or "
                                 f"leave sensors out (the design sets it)")
        Rn = _matrix(Rn, sensors, "design.Rn", scenario, "2 (angles measured) or 4 (angles and velocities)")
        Ad, Bd = lqg.discretize_zoh(A, B, ts)
        kal = lqg.DiscreteKalmanDesign(Ad, Qn, Rn, lqg.measurement_matrix(sensors))
        values = {"sensors": sensors}
        P0 = (kal.P + kal.P.T) / 2
        if _model(scenario, d["kalman_component"]) in PHYSICAL_MODEL_ESTIMATORS:
            # its own model is the design plant; P0 is the linear filter's steady covariance (a start near upright)
            matrices = (("Qn", Qn), ("Rn", Rn), ("P0", P0))
            values.update({name: float(getattr(params, name)) for name in d.get("plant", {})})
        else:
            matrices = (("Ad", Ad), ("Qn", Qn), ("Rn", Rn), ("M", kal.M), ("P0", P0))
            values.update({f"Bd_{i + 1}": float(Bd[i, 0]) for i in range(4)})
        for name, mat in matrices:
            values.update({f"{name}_{i + 1}{j + 1}": float(mat[i, j]) for i in range(mat.shape[0])
                           for j in range(mat.shape[1])})
        designed[d["kalman_component"]] = values
    return designed


def _model(scenario, component):
    """The model name of a component's FMU (the estimator may be the linear or the extended Kalman filter)."""
    from pendubot.cosim.instances import described
    return described(scenario.components[component].fmu).modelName


def _matrix(value, n, key, scenario, sizes=None):
    a = np.atleast_1d(np.array(value, dtype=float))
    if a.shape == (n,):
        a = np.diag(a)
    elif n == 1 and a.shape == (1,):
        a = a.reshape(1, 1)
    if a.shape != (n, n):
        shapes = f"a {n}x{n} matrix" if sizes is None else "a square matrix of that size"
        raise scenario.error(tuple(key.split(".")), f"{key} must be a list of {sizes or n} diagonal entries or {shapes}")
    return a
