"""Tests of controller_src/noise.py (GaussianNoise) and controller_src/lqr.py.

References:
- Noise: sampling statistics of N iid Gaussian draws: the sample mean has std sigma/sqrt(N), the sample variance
  std ~ sigma^2 sqrt(2/N), a sample correlation of independent channels std ~ 1/sqrt(N); bounds are 4 sigma.
  The generator is seeded, so these checks are deterministic (no flakiness), yet a wrong scale (e.g. variance
  used as standard deviation) or a shared draw between channels fails them by far.
- LQR: the paper's control law u = -K x (Section II.C eq. (8), K printed in Section III), the paper's state ordering
  x = [q1 - pi/2, qd1, q2, qd2] (Section II.B).
"""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pendubot.sources import noise as noise
from pendubot.sources import lqr as lqr

pytestmark = pytest.mark.fast

N = 100_000
VARIANCES = (0.001, 0.01, 0.0, 2.0)
PAPER_K = (-59.8531, -38.7811, -59.8290, -37.1507)   # paper, Section III


@pytest.fixture(scope="module")
def samples():
    g = noise.GaussianNoise(seed=2024, channels=4)
    return np.array([g.draw(VARIANCES) for _ in range(N)])


def test_noise_mean_and_variance(samples):
    # reference: 4-sigma sampling bounds (module docstring)
    assert samples.shape == (N, 4)
    for ch, v in enumerate(VARIANCES):
        x = samples[:, ch]
        if v == 0.0:
            assert np.all(x == 0.0), "zero-variance channel must be exactly zero"
            continue
        sigma = math.sqrt(v)
        assert abs(x.mean()) < 4 * sigma / math.sqrt(N), f"channel {ch}: mean {x.mean()}"
        var = x.var(ddof=1)
        assert abs(var - v) < 4 * v * math.sqrt(2.0 / N), f"channel {ch}: variance {var} vs {v}"
        # Gaussian shape: kurtosis 3 (std of sample kurtosis ~ sqrt(24/N))
        kurt = np.mean((x - x.mean()) ** 4) / var ** 2
        assert abs(kurt - 3.0) < 4 * math.sqrt(24.0 / N), f"channel {ch}: kurtosis {kurt}"


def test_noise_channels_uncorrelated(samples):
    # reference: |corr| < 4/sqrt(N) for independent channels
    active = [ch for ch, v in enumerate(VARIANCES) if v > 0]
    corr = np.corrcoef(samples[:, active].T)
    off = corr[~np.eye(len(active), dtype=bool)]
    assert np.max(np.abs(off)) < 4 / math.sqrt(N), f"channel correlations {off}"
    # and no lag-1 autocorrelation within a channel
    for ch in active:
        x = samples[:, ch]
        r1 = np.corrcoef(x[:-1], x[1:])[0, 1]
        assert abs(r1) < 4 / math.sqrt(N), f"channel {ch}: lag-1 autocorrelation {r1}"


def test_noise_different_seeds_uncorrelated(samples):
    # reference: |corr| < 4/sqrt(N) for independent generators
    other = noise.GaussianNoise(seed=2025, channels=4)
    b = np.array([other.draw(VARIANCES) for _ in range(N)])
    for ch in (0, 1, 3):
        r = np.corrcoef(samples[:, ch], b[:, ch])[0, 1]
        assert abs(r) < 4 / math.sqrt(N), f"channel {ch}: seeds 2024/2025 correlated, r = {r}"


def draw_sequence(seed, steps, variances):
    g = noise.GaussianNoise(seed=seed, channels=len(variances))
    return [g.draw(variances) for _ in range(steps)]


def test_noise_same_seed_identical_in_process():
    # reference: determinism of random.Random(seed): two instances, bit-identical sequences
    a = draw_sequence(99, 500, (0.001, 0.01))
    b = draw_sequence(99, 500, (0.001, 0.01))
    assert a == b
    assert a != draw_sequence(100, 500, (0.001, 0.01))


def test_noise_same_seed_identical_across_processes():
    # reference: a separate interpreter (the project venv's python) prints repr of the same draws
    code = ("from pendubot.sources import noise as n; g = n.GaussianNoise(seed=99, channels=2); "
            "print(repr([g.draw((0.001, 0.01)) for _ in range(50)]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == repr(draw_sequence(99, 50, (0.001, 0.01)))


def test_noise_zero_variance_channel_keeps_others_aligned():
    # reference: module contract: every channel consumes one draw per step, whatever its variance
    a = np.array(draw_sequence(5, 200, (0.001, 0.01, 0.5)))
    b = np.array(draw_sequence(5, 200, (0.001, 0.0, 0.5)))
    assert np.array_equal(a[:, [0, 2]], b[:, [0, 2]])
    assert np.all(b[:, 1] == 0.0)
    # a channel's sample scales with sqrt(variance) of the same underlying draw
    c = np.array(draw_sequence(5, 200, (0.004, 0.01, 0.5)))
    np.testing.assert_allclose(c[:, 0], 2.0 * a[:, 0], rtol=1e-15, atol=0)


@pytest.mark.parametrize("channels, warmup", [(2, 10), (3, 7), (1, 3)])   # odd counts: gauss' cached 2nd value
def test_noise_get_state_set_state(channels, warmup):
    # reference: a generator restored from a (JSON round-tripped) snapshot continues bit-identically
    v = tuple([0.01] * channels)
    a = noise.GaussianNoise(seed=11, channels=channels)
    for _ in range(warmup):
        a.draw(v)
    snap = json.loads(json.dumps(a.get_state()))
    cont_a = [a.draw(v) for _ in range(100)]
    b = noise.GaussianNoise(seed=12345, channels=channels)
    b.draw(v)
    b.set_state(snap)
    assert b.current == tuple(snap["current"])
    cont_b = [b.draw(v) for _ in range(100)]
    assert cont_a == cont_b


def test_variance_problems():
    # reference: variances must be finite and >= 0
    assert noise.variance_problems((0.0, 0.001, 2.0)) == []
    msgs = noise.variance_problems((0.001, -1e-9, float("nan"), float("inf"), 0.0))
    assert len(msgs) == 3
    assert msgs[0].startswith("variance2") and msgs[1].startswith("variance3") and msgs[2].startswith("variance4")


def test_lqr_torque_is_minus_K_x():
    # reference: paper eq. (8) u = -K x with the printed K; numpy dot product, tolerance 1e-12
    rng = np.random.default_rng(4)
    K = np.array(PAPER_K)
    assert tuple(lqr.PAPER_K) == PAPER_K
    for _ in range(100):
        x = rng.normal(0, 0.02, 4)
        tau = lqr.lqr_torque(PAPER_K, tuple(x), tau_max=1e6)
        assert abs(tau - float(-K @ x)) <= 1e-12, f"tau {tau} != -K x {-K @ x}"
    # signs: a positive q1 deviation gives positive torque (K1 < 0), i.e. the controller pushes link 1 further
    assert lqr.lqr_torque(PAPER_K, (0.01, 0, 0, 0), 1e6) == pytest.approx(0.598531, rel=1e-12)


def test_lqr_torque_saturates():
    # reference: saturation to [-tau_max, tau_max]
    x = (0.1, 0.2, 0.1, 0.2)                  # -K x = 29.04 N.m
    assert lqr.lqr_torque(PAPER_K, x, 5.0) == 5.0
    assert lqr.lqr_torque(PAPER_K, tuple(-v for v in x), 5.0) == -5.0
    unsat = lqr.lqr_torque(PAPER_K, x, 100.0)
    assert unsat == pytest.approx(-np.dot(PAPER_K, x), rel=1e-14) and unsat < 100.0
    assert lqr.saturate(3.0, 3.0) == 3.0 and lqr.saturate(-3.5, 3.0) == -3.0 and lqr.saturate(0.5, 3.0) == 0.5


def test_deviation_ordering():
    # reference: paper Section II.B, x = [q1 - pi/2, qd1, q2, qd2]; deviation() takes (q1, q2, qd1, qd2)
    dev = lqr.deviation(math.pi / 2 + 0.1, 0.2, 0.3, 0.4)
    assert dev == pytest.approx((0.1, 0.3, 0.2, 0.4), abs=1e-15)
    dev = lqr.deviation(1.0, 0.5, 0.3, 0.4, q1_op=0.8, q2_op=0.2)
    assert dev == pytest.approx((0.2, 0.3, 0.3, 0.4), abs=1e-15)
    # end to end: torque from the physical state equals -K times the paper-ordered deviation
    tau = lqr.lqr_torque(PAPER_K, lqr.deviation(math.pi / 2 + 0.01, -0.02, 0.03, -0.04), 1e6)
    expected = -(PAPER_K[0] * 0.01 + PAPER_K[1] * 0.03 + PAPER_K[2] * -0.02 + PAPER_K[3] * -0.04)
    assert abs(tau - expected) <= 1e-12
