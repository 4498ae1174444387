"""The recommended design (scenarios/lqg_tuned.toml) against the LQR on noisy states: the README's claims, each
tested as a paired comparison on the README's own sample.

The claims (README.md, "Beyond the paper: estimators compared", and docs/design.md):
- the tuned LQG succeeds at least as often as the LQR on noisy states, with the paper's K (lqr_noisy.toml) and with
  its own K (lqr_noisy_tuned.toml), at every noise variance of the README's first table (1e-5, 3e-5, 1e-4, 3e-4,
  1e-3, 3e-3) and with the plant's masses within +-25 percent (the second table: 1e-5 and 1e-3);
- at 4.6 to 5.6 times lower RMS torque than the LQR with the paper's K from noise 3e-5 up, 3.6 times at 1e-5 (the
  README's sentences; its table's median RMS torques give them: 0.599 / 0.13 = 4.6 at 3e-5 ... 5.99 / 1.06 = 5.6
  at 3e-3, 0.353 / 0.0974 = 3.6 at 1e-5). The LQR with the tuned K uses more torque than the one with the paper's K
  at every level (the table), so the ratio to it is larger still: at least the paper-K ratio.

The samples are the README's: the designs compared, run by the sweeps behind the tables with their seeds and draws
(scenarios/sweeps/lqg_tuned_noise.toml: seed 2027, 500 draws; lqg_tuned_mismatch.toml: seed 2028, 200 draws). A
sweep derives draw d's noise seed (and masses) from its seed and d alone, so the runs here are the table's runs:
the rates and medians equal the table's (1e-3: 0.9 / 0.896 / 0.51 / 0.902; median torque 3.42 / 0.608). They run
on the batch engine (pendubot.sweep.run_sweep, its verification sample rerun on the FMUs).

Paired comparison (McNemar): on draw d both designs meet the same noise and masses, so the difference of their
success rates is the mean of the paired differences d_i = tuned_i - lqr_i in {-1, 0, 1}; its standard error is
that of the paired differences, sd(d_i) / sqrt(N) (only the discordant draws count; two independent rates near 0.9
on 500 draws would have 0.019, the paired one at 1e-3 is 0.0072). "At least as often" fails when the mean
difference is more than two of its standard errors below zero (z < -2); with no discordant draw it is 0 and
passes. Measured on these samples: no discordant draw up to 3e-4 (and at 1e-5 with mass errors), elsewhere
z = +0.28 to +5.84 (the lowest: 1e-3, paper's K). Sensitivity:
- the paper's LQG (lqg.toml) fails the same check where the README's table has it lower (3e-4, 1e-3, 3e-3, and
  both levels with mass errors): the check is part of the test;
- the paper's LQR weights (Q = diag(0.01, 0.1, 0.01, 1)) put into a copy of lqg_tuned.toml (balanced 0.856 of the
  time at 1e-3, 4.4 points below the LQR) give z = -4.08 at 1e-3 against the paper's K (-2.97 against the tuned
  K) and torque ratios 3.50, 4.87, 5.98, 6.47, 6.72, 6.84: three of the tests fail (measured 2026-12-20; the old
  check, two standard errors of two independent rates at 1e-3 only, passed it). With mass errors that design is
  not worse (0.825 against 0.82): the mass-error tests pass with it, as they should.

Tolerances: the ratios are checked to the README's two significant digits (the stated figure +-0.05: 4.55 to 5.65
from 3e-5 up, 3.55 to 3.65 at 1e-5); measured 3.62, 4.61, 5.25, 5.49, 5.62, 5.63. The sample is fixed, so nothing
but the last bits of library arithmetic moves them.
"""
import math

import numpy as np
import pytest

from pendubot import ROOT
from pendubot import sweep as sw

DESIGNS = ("lqr_noisy", "lqr_noisy_tuned", "lqg", "lqg_tuned")
LQRS = {"paper_K": "lqr_noisy", "tuned_K": "lqr_noisy_tuned"}
NOISE_LEVELS = (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3)   # the README's first table
MISMATCH_LEVELS = (1e-5, 1e-3)                       # its second table
STATED_RATIO = {1e-5: (3.6, 3.6)}                    # (low, high) of the README's "3.6 times", "4.6 to 5.6 times"
STATED_RATIO.update({level: (4.6, 5.6) for level in NOISE_LEVELS[1:]})
ROUNDING = 0.05                                      # the README's figures have two significant digits
PAPERS_LQG_WORSE = {"noise": (3e-4, 1e-3, 3e-3), "mass_errors": MISMATCH_LEVELS}   # where its table has it lower
Z_LIMIT = -2.0

SAMPLES = {  # name -> (sweep seed, draws, noise levels, mass errors): those of the README's two sweeps
    "noise": (2027, 500, NOISE_LEVELS, False),              # scenarios/sweeps/lqg_tuned_noise.toml
    "mass_errors": (2028, 200, MISMATCH_LEVELS, True),      # scenarios/sweeps/lqg_tuned_mismatch.toml
}


def sweep_text(seed, draws, levels, masses, tuned="@S/lqg_tuned.toml"):
    text = f"""
title = "tuned design against the LQR on noisy states (the README's sample)"
base = ["@S/lqr_noisy.toml", "@S/lqr_noisy_tuned.toml", "@S/lqg.toml", "{tuned}"]
seed = {seed}
timeout_s = 60

[axes.noise_variance]
values = [{", ".join(repr(level) for level in levels)}]
set = ["noise.variance1", "noise.variance2", "noise.variance3", "noise.variance4"]

[monte_carlo]
runs = {draws}
seeds = ["noise.seed"]
"""
    if masses:
        text += """
[monte_carlo.parameters]
"plant.m1" = { distribution = "uniform", relative = 0.25 }
"plant.m2" = { distribution = "uniform", relative = 0.25 }
"""
    return text.replace("@S", str(ROOT / "scenarios"))


def run_sample(folder, text, draws):
    """{(base, noise variance): {draw: (success, RMS torque)}} of the sweep `text`, run on the batch engine."""
    path = folder / "sample.toml"
    path.write_text(text)
    result = sw.run_sweep(path, out_dir=folder / "out", workers=0, progress=False, plots=False,
                          log=lambda message: None)
    rows = result.table.to_pylist()
    verified = [r["verified"] for r in rows]
    assert set(verified) <= {"", "identical"} and "identical" in verified, set(verified)
    cells = {}
    for r in rows:
        cells.setdefault((r["base"], r["axis.noise_variance"]), {})[r["draw"]] = (bool(r["success"]),
                                                                                  float(r["metric.rms_u"]))
    assert all(sorted(cell) == list(range(draws)) for cell in cells.values()), "a draw is missing"
    return cells


def paired(a, b):
    """(mean of the paired differences of success a - b, its standard error, z) over the common draws."""
    d = np.array([a[k][0] - b[k][0] for k in sorted(a)], dtype=float)
    mean = float(d.mean())
    se = float(d.std(ddof=1) / math.sqrt(len(d)))
    z = mean / se if se > 0 else 0.0   # no discordant draw: the rates are equal
    return mean, se, z


def median_torque(cell):
    return float(np.median([torque for _, torque in cell.values()]))


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    """samples(name) -> {(base, noise variance): {draw: (success, RMS torque)}}, each sample run once per module:
    "noise" (the README's noise sweep: 500 draws at six levels, 12,000 runs, about 2 min) and "mass_errors" (its
    mass-error sweep: 200 draws at two levels, 1,600 runs)."""
    cache = {}

    def get(name):
        if name not in cache:
            seed, draws, levels, masses = SAMPLES[name]
            cache[name] = run_sample(tmp_path_factory.mktemp(name), sweep_text(seed, draws, levels, masses), draws)
        return cache[name]
    return get


SLOW = (pytest.mark.slow, pytest.mark.once)   # numbers of the batch engine: the same on every CI Python
EACH_SAMPLE = pytest.mark.parametrize("name", [pytest.param("noise", marks=SLOW),
                                                pytest.param("mass_errors", marks=pytest.mark.fmu)])


@EACH_SAMPLE
@pytest.mark.parametrize("lqr", LQRS)
def test_the_tuned_lqg_succeeds_at_least_as_often_as_the_lqr_at_every_level(samples, name, lqr):
    cells = samples(name)
    found = {level: paired(cells["lqg_tuned", level], cells[LQRS[lqr], level]) for level in SAMPLES[name][2]}
    worse = {level: result for level, result in found.items() if result[2] < Z_LIMIT}
    assert not worse, f"{name}: the tuned LQG balances less often than the LQR ({lqr}) at (mean difference, " \
                      f"standard error, z): {worse}"


@EACH_SAMPLE
def test_the_papers_lqg_fails_the_same_check(samples, name):
    cells = samples(name)
    found = {level: paired(cells["lqg", level], cells["lqr_noisy", level]) for level in PAPERS_LQG_WORSE[name]}
    assert all(z < Z_LIMIT for _, _, z in found.values()), found


@pytest.mark.slow
@pytest.mark.once
def test_the_torque_ratio_is_the_readmes(samples):
    cells = samples("noise")
    ratios = {level: median_torque(cells["lqr_noisy", level]) / median_torque(cells["lqg_tuned", level])
              for level in NOISE_LEVELS}
    outside = {level: round(r, 3) for level, r in ratios.items()
               if not STATED_RATIO[level][0] - ROUNDING <= r <= STATED_RATIO[level][1] + ROUNDING}
    assert not outside, f"RMS torque ratio LQR (paper's K) / tuned LQG outside the README's: {outside}"
    for level in NOISE_LEVELS:   # the LQR with the tuned K uses more torque still
        assert median_torque(cells["lqr_noisy_tuned", level]) >= median_torque(cells["lqr_noisy", level]), level
