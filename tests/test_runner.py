"""Scenario runner: wiring without delay, Jacobi delay, events, records kept on failure, foreign FMUs.

References: an independent sampled-data simulation written here (scipy solve_ivp, rtol 1e-12, on the
plain right-hand side; LQR law evaluated at each 0.01 s sample and held), not the FMUs.
"""
import json
import math
import platform
import textwrap

import numpy as np
import pytest
import scipy
from scipy.integrate import solve_ivp

import pendubot
from pendubot import FMU_DIR, ROOT
from pendubot.design.lqg import lqr_gain, linear_model
from pendubot.run.runner import run_scenario
from pendubot.sources import dynamics as dyn

pytestmark = pytest.mark.fmu

H = 0.01
STEPS = 400


def reference_sampled_data(x0_dev, delay_steps=0):
    """Nonlinear plant, torque u_k = -K x(t_{k - delay}) held over [t_k, t_k+1] (ZOH); tight integration."""
    p = dyn.PendubotParameters.paper()
    K = lqr_gain(*linear_model()).ravel()
    s = np.array([math.pi / 2 + x0_dev[0], x0_dev[2], x0_dev[1], x0_dev[3]])
    states, torques = [s.copy()], []
    for k in range(STEPS):
        src = states[max(k - delay_steps, 0)]
        x = np.array([src[0] - math.pi / 2, src[2], src[1], src[3]])
        tau = float(-K @ x)
        sol = solve_ivp(lambda t, y: dyn.rhs(p, tuple(y), tau), (0, H), s, method="DOP853", rtol=1e-12, atol=1e-13)
        s = sol.y[:, -1]
        states.append(s.copy())
        torques.append(tau)
    return np.array(states), np.array(torques)


def test_noise_free_lqr_matches_independent_sampled_data_simulation():
    """The sampled-data master adds no delay: plant outputs -> LQR -> torque held over the same step."""
    result = run_scenario(ROOT / "scenarios" / "lqr_nominal.toml")
    assert result.status == "ok", result.error
    ref, ref_tau = reference_sampled_data((0.01, 0.0, 0.0, 0.0))
    assert len(result.time) == STEPS + 1
    np.testing.assert_allclose(result.time, np.arange(STEPS + 1) * H, rtol=0, atol=1e-12)
    for i, name in enumerate(("q1", "q2")):
        err = np.max(np.abs(result.signals[f"plant.{name}"] - ref[:, i]))
        assert err < 1e-6, f"{name} differs from the reference by {err} rad"
    np.testing.assert_allclose(result.signals["lqr.tau"][:-1], ref_tau, rtol=0, atol=1e-5)


def test_jacobi_mode_is_one_step_late_per_connection():
    """Jacobi: the plant receives the torque computed from the previous exchange; the loop
    plant -> lqr -> plant has two connections, so tau_k uses the state of step k - 1 (after the initial exchange)."""
    result = run_scenario(ROOT / "scenarios" / "lqr_nominal.toml", mode="jacobi")
    assert result.status == "ok", result.error
    sampled = run_scenario(ROOT / "scenarios" / "lqr_nominal.toml")
    diff = np.max(np.abs(result.signals["plant.q1"] - sampled.signals["plant.q1"]))
    assert diff > 1e-4, "Jacobi mode should differ visibly from the sampled-data mode"
    ref, _ = reference_sampled_data((0.01, 0.0, 0.0, 0.0), delay_steps=1)
    err = np.max(np.abs(result.signals["plant.q1"] - ref[:, 0]))
    assert err < 1e-6, f"Jacobi run differs from a one-step-delay reference by {err} rad"


def test_metrics_and_files_written(tmp_path):
    result = run_scenario(ROOT / "scenarios" / "lqg.toml", out_dir=tmp_path, plot=True)
    assert result.status == "ok"
    from fmpy.util import read_csv
    table = read_csv(str(tmp_path / "timeseries.csv"))
    np.testing.assert_array_equal(table["plant.q1"], result.signals["plant.q1"])
    m = result.metrics
    u = result.signals["lqr.tau"]
    assert m["total_variation_u"] == pytest.approx(np.sum(np.abs(np.diff(u))), rel=1e-12)
    assert m["integral_u2"] == pytest.approx(np.sum(u[:-1] ** 2) * H, rel=1e-12)
    for name in ("states.png", "estimate_q1.png", "control.png", "metrics.json"):
        assert (tmp_path / name).stat().st_size > 1000
    # what made the result: reference, this process's own versions
    made_by = json.loads((tmp_path / "metrics.json").read_text())["provenance"]
    assert made_by["pendubot"] == pendubot.__version__ and made_by["python"] == platform.python_version()
    assert made_by["libraries"]["numpy"] == np.__version__ and made_by["libraries"]["scipy"] == scipy.__version__
    assert made_by["git_commit"] is None or len(made_by["git_commit"]) == 40


def test_lqg_control_is_smoother_than_lqr_on_noisy_states():
    """The paper's claim (Fig. 9): the filter makes the torque smoother. Same noise variance (0.001), same seed."""
    lqr = run_scenario(ROOT / "scenarios" / "lqr_noisy.toml").metrics
    lqg = run_scenario(ROOT / "scenarios" / "lqg.toml").metrics
    assert lqg["total_variation_u"] < 0.1 * lqr["total_variation_u"]
    assert lqg["rms_u"] < 0.5 * lqr["rms_u"]


def test_torque_kick_event_changes_the_run(tmp_path):
    scenario = ROOT / "scenarios" / "lqr_nominal.toml"
    text = scenario.read_text().replace('../fmus/', f'{FMU_DIR}/') + textwrap.dedent("""
        [[events]]
        at_s = 1.0
        until_s = 1.1
        variable = "plant.tau"
        add = 0.2
    """)
    path = tmp_path / "kick.toml"
    path.write_text(text)
    kicked = run_scenario(path)
    base = run_scenario(scenario)
    k = int(round(1.0 / H))
    np.testing.assert_array_equal(kicked.signals["plant.q1"][:k + 1], base.signals["plant.q1"][:k + 1])
    assert abs(kicked.signals["plant.q1"][k + 20] - base.signals["plant.q1"][k + 20]) > 1e-4
