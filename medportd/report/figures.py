"""Figures printed for people: formatted so that the text never claims more than the number.

`percent_text(0.99959)` is "99.96", not "100.0": a share that is not all (or not none) is never
printed as 100 % (or 0 %). Used by the reports of `medportd taskspace` and the benchmarks.
"""

from __future__ import annotations

import math

MAX_EXTRA_DECIMALS = 8


def percent_text(fraction: float, decimals: int = 1) -> str:
    """`fraction` (0..1) as a percentage with `decimals` decimals, and more where rounding
    would print 100 for less than all or 0 for more than none; "nan" for NaN."""
    if math.isnan(fraction):
        return "nan"
    value = 100.0 * fraction
    for extra in range(MAX_EXTRA_DECIMALS + 1):
        text = f"{value:.{decimals + extra}f}"
        shown = float(text)
        if (shown == 100.0) == (fraction >= 1.0) and (shown == 0.0) == (fraction <= 0.0):
            return text
    # beyond the decimals we print: say on which side of the bound it lies
    return f"< {100:.{decimals}f}" if fraction < 1.0 and fraction > 0.5 else f"> {0:.{decimals}f}"
