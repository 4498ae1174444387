"""The swing-up law (controller_src/swing_up.py), the mode logic (modes.py) and the swing-up
scenario through the FMUs (SwingUpController, Supervisor, LqrGain with wrapped angles).

References:
- partial feedback linearization: the torque makes the plant's own accelerations (dynamics) give link 1
  the commanded acceleration, to rounding;
- link 2's energy if link 1 stopped: its rate is qd1 G, checked against a central difference along a free motion
  of the plant (no friction), and it is link 2's own energy (1/2 (m22 (qd1 + qd2))^2 / m22 + potential) when
  qd1 = 0;
- the issue's acceptance checks on scenarios/swing_up_lqr.toml: |q1 - pi/2| < 0.05 rad and |q2| < 0.05 rad over
  the last 2 s (angles wrapped), the torque within its 1 N.m limit, the handover inside the catch region;
- the catch region's default P: the paper's LQR's Riccati solution by python-control; its level: half the largest
  level from which that LQR balanced from all 60 sampled states (scenarios/sweeps/catch_region.toml).
"""
import math

import numpy as np
import pytest

from pendubot.sources import modes as modes
from pendubot.sources import swing_up as su
from pendubot.sources.lqr import deviation, wrapped
from pendubot import ROOT
from pendubot.run.runner import run_scenario
from pendubot.sources import dynamics as dyn

P = dyn.PendubotParameters.paper()
RNG = np.random.default_rng(14)
STATES = [tuple(v) for v in RNG.uniform([-4, -4, -3, -3], [4, 4, 3, 3], (20, 4))]   # (q1, q2, qd1, qd2)


@pytest.mark.fast
def test_wrapped_angles_lie_in_minus_pi_to_pi_and_keep_the_angle():
    angles = np.array([0.0, 1.0, -1.0, math.pi, -math.pi, 7.0, -7.0, 100.0, 1e6])
    w = wrapped(angles)
    assert np.all((w >= -math.pi) & (w < math.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(angles), atol=1e-9)   # the same direction (1e6: rounding of 2 pi n)
    np.testing.assert_allclose(np.sin(w), np.sin(angles), atol=1e-9)
    assert [wrapped(float(a)) for a in angles] == list(w)              # floats and arrays alike, bit for bit
    assert math.isnan(wrapped(math.nan)) and math.isnan(wrapped(math.inf))
    # the LQR's deviation: the same for a plant that turned over once
    assert deviation(math.pi / 2 + 0.01, 2 * math.pi - 0.02, 0.0, 0.0, wrap=True) == pytest.approx((0.01, 0, -0.02, 0))


@pytest.mark.fast
@pytest.mark.parametrize("s", STATES[:8])
@pytest.mark.parametrize("v", [-20.0, 0.0, 3.0])
def test_the_linearizing_torque_gives_link_1_the_commanded_acceleration(s, v):
    tau = su.linearizing_torque(P, s, v)
    assert dyn.accelerations(P, s, tau)[0] == pytest.approx(v, abs=1e-9 * (1 + abs(tau)))


@pytest.mark.fast
@pytest.mark.parametrize("s", STATES[:8])
def test_link_2_energy_rate_is_link_1_velocity_times_g(s):
    # along the free motion (no torque, no friction) dE2/dt by a central difference of RK4 steps of 1e-5 s
    # (error ~1e-10 of E2's scale) against qd1 G
    h = 1e-5
    before = dyn.integrate(P, s, 0.0, -h, 1)
    after = dyn.integrate(P, s, 0.0, h, 1)
    rate = (su.link2_energy(P, after)[0] - su.link2_energy(P, before)[0]) / (2 * h)
    energy, g = su.link2_energy(P, s)
    assert rate == pytest.approx(s[2] * g, rel=1e-6, abs=1e-8)


@pytest.mark.fast
def test_link_2_energy_with_link_1_at_rest_is_its_own_energy():
    q1, q2, qd2 = 0.3, 1.1, -0.7
    energy, _ = su.link2_energy(P, (q1, q2, 0.0, qd2))
    kinetic = 0.5 * P.beta2 * qd2 ** 2            # link 2 about its joint: m2 lc2^2 + I2 = beta2
    assert energy == pytest.approx(kinetic + P.beta5 * P.g * math.sin(q1 + q2), rel=1e-15)
    assert su.link2_energy(P, (math.pi / 2, 0.0, 0.0, 0.0))[0] == pytest.approx(su.upright_link2_energy(P))


@pytest.mark.fast
def test_the_torque_is_clipped_and_arrays_give_the_floats_bits():
    torques = [su.swing_up_torque(P, s, su.DEFAULT_GAINS, 0.2) for s in STATES]
    assert max(abs(t) for t in torques) == 0.2                      # some states need more than 0.2 N.m
    columns = tuple(np.array(c) for c in zip(*STATES))
    batch = su.swing_up_torque(P, columns, su.DEFAULT_GAINS, 0.2, np)
    assert list(batch) == torques


# --- the modes ---------------------------------------------------------------------------------------------------

P_PAPER, LEVEL, RELEASE = modes.PAPER_LQR_P, modes.CATCH_LEVEL, modes.RELEASE_ANGLE
UP = math.pi / 2


@pytest.mark.fast
def test_the_default_p_is_the_papers_lqr_riccati_solution():
    from pendubot.design import lqg
    A, B = lqg.linear_model(P)
    K, Pdesign = lqg.lqr_design(A, B)
    np.testing.assert_allclose(np.array(P_PAPER), Pdesign, rtol=1e-9)   # python-control, this install: to rounding
    np.testing.assert_allclose(K.ravel(), [-59.8531, -38.7811, -59.8290, -37.1507], atol=6e-5)   # the paper's K


@pytest.mark.fast
def test_the_cost_to_go_is_the_quadratic_form_of_the_wrapped_deviation():
    x = np.array([0.01, -0.02, 0.005, 0.03])                 # [q1 - pi/2, qd1, q2, qd2]
    s = (UP + x[0] + 2 * math.pi, x[2] - 2 * math.pi, x[1], x[3])   # turned over once each
    assert modes.cost_to_go(s, P_PAPER) == pytest.approx(x @ np.array(P_PAPER) @ x, rel=1e-9)
    assert math.isnan(modes.cost_to_go((math.nan, 0.0, 0.0, 0.0), P_PAPER))


def on_level(direction, level):
    """A state on the level set x' P x = level, in the direction [q1 - pi/2, qd1, q2, qd2]."""
    d = np.array(direction, float)
    x = d * math.sqrt(level / (d @ np.array(P_PAPER) @ d))
    return (UP + x[0], x[2], x[1], x[3])


@pytest.mark.fast
@pytest.mark.parametrize("mode, s, expected", [
    (modes.SWING_UP, on_level([0, 0, 1, 0.5], 0.9 * LEVEL), modes.BALANCE),       # inside the catch region
    (modes.SWING_UP, on_level([0, 0, 1, 0.5], 1.1 * LEVEL), modes.SWING_UP),      # just outside
    (modes.SWING_UP, (UP + 0.01, 2 * math.pi - 0.01, 0.0, 0.0), modes.BALANCE),   # link 2 turned over: wrapped
    (modes.SWING_UP, (UP + 0.015, 0.015, 0.0, 0.0), modes.SWING_UP),   # small angles, but the LQR cannot catch them
    (modes.BALANCE, (UP + 0.5, 0.3, 2.0, 1.0), modes.BALANCE),               # between the regions: hysteresis
    (modes.BALANCE, (UP + 0.8, 0.0, 0.0, 0.0), modes.SWING_UP),              # beyond release_angle
    (modes.BALANCE, (UP, -0.8, 0.0, 0.0), modes.SWING_UP),
    (modes.BALANCE, (math.nan, 0.0, 0.0, 0.0), modes.SWING_UP),              # nothing balances a NaN state
    (modes.SWING_UP, (UP, 0.0, math.nan, 0.0), modes.SWING_UP),
])
def test_next_mode(mode, s, expected):
    assert modes.next_mode(mode, s, P_PAPER, LEVEL, RELEASE) == expected


@pytest.mark.fast
def test_a_state_on_the_catch_edge_does_not_chatter():
    # a state that moves in and out of the catch region: once balancing, only release_angle ends it
    mode = modes.SWING_UP
    history = [mode]
    for k in range(200):
        s = on_level([1, 0, -1, 0], LEVEL * (1 + 0.2 * math.sin(0.3 * k)))
        mode = modes.next_mode(mode, s, P_PAPER, LEVEL, RELEASE)
        history.append(mode)
    assert sum(a != b for a, b in zip(history, history[1:])) == 1


@pytest.mark.fast
@pytest.mark.parametrize("changes, words", [
    (dict(level=0.0), ["catch_level = 0.0 must be a positive number"]),
    (dict(release=math.nan), ["release_angle = nan"]),
    (dict(release=4.0), ["release_angle = 4.0 must be below pi"]),
    (dict(P=[[1.0, 2.0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]), ["P is not symmetric"]),
    (dict(P=[[-1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]), ["P is not positive definite"]),
    (dict(P=[[1.0, 1e4, 0, 0], [1e4, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]), ["P is not positive definite"]),
])
def test_region_problems_name_the_parameter(changes, words):
    text = " ".join(modes.region_problems(changes.get("P", P_PAPER), changes.get("level", LEVEL),
                                          changes.get("release", RELEASE)))
    assert all(w in text for w in words), text
    assert modes.region_problems(P_PAPER, LEVEL, RELEASE) == []


# --- the scenario through the FMUs ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def swing_up():
    result = run_scenario(ROOT / "scenarios" / "swing_up_lqr.toml", warn=lambda message: None)
    assert result.status == "ok", result.error
    return result


@pytest.mark.fmu
def test_it_swings_up_and_the_lqr_holds_it(swing_up):
    t, sig = swing_up.time, swing_up.signals
    last = t >= t[-1] - 2.0
    assert np.max(np.abs(wrapped(sig["plant.q1"][last] - UP))) < 0.05
    assert np.max(np.abs(wrapped(sig["plant.q2"][last]))) < 0.05
    assert swing_up.metrics["swung_up"] and swing_up.metrics["switches"] == 1
    # measured: the handover at 28.6 s; the scenario's 60 s leave over 30 s of balancing
    assert 10.0 < swing_up.metrics["time_to_balance"] < t[-1] - 2.0


@pytest.mark.fmu
def test_the_torque_and_energy_stay_within_their_limits(swing_up):
    sig = swing_up.signals
    assert np.max(np.abs(sig["supervisor.tau"])) <= 1.0          # the plant's tau_max: nothing is clipped there
    assert np.max(np.abs(sig["swing_up.tau"])) <= 1.0            # the swing-up controller's own limit
    # link 2's energy (if link 1 stopped) approaches its upright value from below and never passes it by more
    # than 1 percent (measured: 0.16 percent, 2.6e-4 J over 0.165 J)
    e2 = np.array([su.link2_energy(P, s)[0] for s in zip(*(sig[f"plant.{n}"] for n in ("q1", "q2", "qd1", "qd2")))])
    assert np.max(e2) <= 1.01 * su.upright_link2_energy(P)
    np.testing.assert_allclose(sig["swing_up.energy_error"], su.upright_link2_energy(P) - e2, rtol=0, atol=1e-12)


@pytest.mark.fmu
def test_the_handover_happens_inside_the_catch_region(swing_up):
    sig = swing_up.signals
    k = int(np.argmax(sig["supervisor.mode"] == modes.BALANCE))
    assert sig["supervisor.mode"][k - 1] == modes.SWING_UP
    s = tuple(sig[f"plant.{n}"][k] for n in ("q1", "q2", "qd1", "qd2"))
    assert modes.cost_to_go(s, P_PAPER) <= LEVEL           # the scenario's P: the paper's LQR, from [design]
    assert sig["supervisor.switch_time"][k] == pytest.approx(swing_up.time[k])
    # before it the supervisor passed on the swing-up torque, after it the LQR's
    assert sig["supervisor.tau"][k - 1] == sig["swing_up.tau"][k - 1]
    assert np.array_equal(sig["supervisor.tau"][k:], sig["lqr.tau"][k:])
