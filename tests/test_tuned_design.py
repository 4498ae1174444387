"""The recommended design (scenarios/lqg_tuned.toml) against the LQR on noisy states, on fixed-seed samples.

Reference: the issue's acceptance claim, checked on a sample here and on 500 seeds per cell in
scenarios/sweeps/lqg_tuned_noise.toml (docs/design.md, "Beyond the paper"): at the paper's noise variance 0.001 the
tuned LQG succeeds at least as often as the LQR on noisy states, with the paper's K and with the tuned K, at RMS
torque at least 4 times lower; and so it does with the plant's masses within +-25 percent of the design's
(scenarios/sweeps/lqg_tuned_mismatch.toml, 200 draws).

The sample: N = 100 noise seeds, the same for every design (common random numbers). A success rate measured on N
runs has a standard error of at most sqrt(p (1 - p) / N); for the difference of two rates near p = 0.9 (what both
reach at this noise) it is at most sqrt(2 * 0.9 * 0.1 / N) = 0.042 (smaller with common seeds, which correlate
the two). "At least as often" is checked as: tuned rate >= LQR rate - 2 * 0.042 (two standard errors). The paper's
LQG (rate about 0.5 here) must fail that same check, so the check can tell a better design from a worse one.
With mass errors (a second sample of N draws of masses and seeds) the rates are near 0.8: two standard errors are
2 * sqrt(2 * 0.8 * 0.2 / N) = 0.113, and the paper's LQG (about 0.3) must fail that check too.
"""
import numpy as np
import pytest

from pendubot import ROOT
from pendubot import sweep as sw

N = 100
TOLERANCE = 2 * np.sqrt(2 * 0.9 * 0.1 / N)   # two standard errors of a difference of success rates near 0.9
MISMATCH_TOLERANCE = 2 * np.sqrt(2 * 0.8 * 0.2 / N)   # the same near 0.8
SWEEP = """
title = "tuned design against the LQR on noisy states"
base = ["@S/lqr_noisy.toml", "@S/lqr_noisy_tuned.toml", "@S/lqg.toml", "@S/lqg_tuned.toml"]
seed = 99
[monte_carlo]
runs = %d
seeds = ["noise.seed"]
""" % N
MASSES = """
[monte_carlo.parameters]
"plant.m1" = { distribution = "uniform", relative = 0.25 }
"plant.m2" = { distribution = "uniform", relative = 0.25 }
"""


def run_sample(folder, text):
    path = folder / "sample.toml"
    path.write_text(text.replace("@S", str(ROOT / "scenarios")))
    result = sw.run_sweep(path, out_dir=folder / "out", workers=0, progress=False, plots=False,
                          log=lambda message: None)
    rows = result.table.to_pylist()
    out = {}
    for base in ("lqr_noisy", "lqr_noisy_tuned", "lqg", "lqg_tuned"):
        mine = [r for r in rows if r["base"] == base]
        assert len(mine) == N and all(r["verified"] is not False for r in mine)
        out[base] = (np.mean([r["success"] for r in mine]), np.median([r["metric.rms_u"] for r in mine]))
    return out


SAMPLES = {"nominal": (SWEEP, TOLERANCE), "mass_errors": (SWEEP + MASSES, MISMATCH_TOLERANCE)}


@pytest.fixture(scope="module", params=list(SAMPLES))
def sample(request, tmp_path_factory):
    """(the sample's rates and torques per design, its tolerance): at nominal masses and with mass errors."""
    text, tolerance = SAMPLES[request.param]
    return run_sample(tmp_path_factory.mktemp(request.param), text), tolerance


@pytest.mark.parametrize("lqr", ["lqr_noisy", "lqr_noisy_tuned"], ids=["paper_K", "tuned_K"])
def test_the_tuned_lqg_succeeds_as_often_as_the_lqr_on_noisy_states_at_a_quarter_of_the_torque(sample, lqr):
    designs, tolerance = sample
    tuned_rate, tuned_torque = designs["lqg_tuned"]
    lqr_rate, lqr_torque = designs[lqr]
    assert tuned_rate >= lqr_rate - tolerance, (tuned_rate, lqr_rate, tolerance)
    assert lqr_torque >= 4 * tuned_torque, (lqr_torque, tuned_torque)


def test_the_papers_lqg_fails_the_same_check(sample):
    designs, tolerance = sample
    assert designs["lqg"][0] < designs["lqr_noisy"][0] - tolerance, (designs["lqg"], designs["lqr_noisy"])
