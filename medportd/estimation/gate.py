"""Innovation gating: accept, reject or reset, per measurement, with counters.

A measurement whose squared Mahalanobis distance d^2 = y^T S^-1 y exceeds a chi-square bound is
rejected (not fused) and counted. Rejecting forever would be wrong after a long gap followed by a
real jump (the aircraft really is elsewhere, or the filter drifted): after `reset_after`
consecutive rejections the gate answers RESET and the stage re-initialises the measured states
from the measurement (PX4's EV reset plays the same role). Sporadic outliers (single frames) never
come that many in a row, so they stay rejected.
"""

from __future__ import annotations

import enum
import math

# Chi-square quantiles for 3 degrees of freedom, for documentation and defaults:
# P = 0.999 -> 16.27, 0.9999 -> 21.11, 0.99999 -> 25.90.
CHI2_3DOF_P9999 = 21.11


class GateVerdict(enum.IntEnum):
    ACCEPT = 0
    REJECT = 1
    RESET = 2


class Gate:
    """One measurement's gate. `chi2_bound <= 0` disables gating (always ACCEPT).

    Counters (monotonic): `accepted`, `rejected` (outside the bound), `nonfinite` (a NaN or inf
    distance: a non-finite sample, never fused and never a reason to reset), `resets`;
    `consecutive` is the current run of rejections outside the bound.
    """

    __slots__ = ("name", "chi2_bound", "reset_after", "accepted", "rejected", "nonfinite",
                 "resets", "consecutive", "last_d2")

    def __init__(self, name: str, chi2_bound: float, reset_after: int):
        self.name = name
        self.chi2_bound = float(chi2_bound)
        self.reset_after = max(int(reset_after), 1)
        self.accepted = 0
        self.rejected = 0
        self.nonfinite = 0
        self.resets = 0
        self.consecutive = 0
        self.last_d2 = 0.0

    def judge(self, d2: float) -> GateVerdict:
        """Verdict for one measurement with squared Mahalanobis distance `d2`."""
        self.last_d2 = d2
        if not d2 < math.inf:            # NaN or inf
            self.nonfinite += 1
            return GateVerdict.REJECT
        if self.chi2_bound <= 0.0 or d2 <= self.chi2_bound:
            self.consecutive = 0
            self.accepted += 1
            return GateVerdict.ACCEPT
        self.consecutive += 1
        if self.consecutive >= self.reset_after:
            self.consecutive = 0
            self.resets += 1
            return GateVerdict.RESET
        self.rejected += 1
        return GateVerdict.REJECT
