"""Comparing a computed number with one the paper prints to a given number of significant digits."""
import math

import numpy as np


def assert_sig_digits(computed, printed, digits=4, zero_atol=1e-9, what=""):
    """Each nonzero printed entry agrees with `computed` to `digits` significant digits, i.e. the error is at most
    half a unit in the `digits`-th significant digit of the printed value; printed zeros must be |computed| <= zero_atol.

    (A plain rtol of 5e-5 is stricter than "4 significant digits" for entries whose leading digit is small,
    e.g. the paper's -0.2631 vs the exact -0.263132: relative error 1.2e-4, but well within half a unit of 1e-4.)
    """
    computed, printed = np.asarray(computed, float), np.asarray(printed, float)
    assert computed.shape == printed.shape, f"{what}: shape {computed.shape} != {printed.shape}"
    for idx in np.ndindex(printed.shape):
        p, c = printed[idx], computed[idx]
        if p == 0.0:
            assert abs(c) <= zero_atol, f"{what}{idx}: paper prints 0, computed {c!r}"
        else:
            half_unit = 0.5 * 10.0 ** (math.floor(math.log10(abs(p))) - (digits - 1))
            assert abs(c - p) <= half_unit, (
                f"{what}{idx}: computed {c!r} vs paper {p!r} differ by {abs(c - p):.3g} > {half_unit:.3g} "
                f"(not {digits} significant digits)")
