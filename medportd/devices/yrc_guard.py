"""The last-line guard of every joint setpoint sent to the YRC1000 (STYLE.md habit 9).

Works in the controller's integer pulses, on the positions the controller will actually see
(a setpoint of p pulses is sent as float32(p / pulses_per_rad), which the controller rounds
back to exactly p). For each axis, the next setpoint is

1. finite: a NaN/inf target (or a malformed input) holds the last setpoint;
2. in range: inside the configured joint range with one pulse to spare (so float32 rounding
   stays inside too), and never so fast toward a range end that the axis could not brake
   before it at ACC_MAX (p + v + v^2 / (2 ACC_MAX) <= upper, and alike below);
3. within INC_MAX per cycle and within ACC_MAX of the previous increment: the caps the chosen
   INC/ACC factors give on the controller (medportd.hc10), so the controller stays IN_SYNC and
   follows exactly, with no chase.

Priority when they conflict (only possible after a rebase onto a controller state outside the
range): finite, then range, then the increment limits. The braking constraint keeps the three
compatible from any in-range state reached by the guard itself (the step v - ACC_MAX is always
allowed).
"""

from __future__ import annotations

import math

import numpy as np

from medportd.hc10 import CYCLE_S, PULSES_PER_RAD, IncrementLimits, rad_to_pulses

JOINTS = 6


class SetpointGuard:
    """Limits setpoints [rad] in place. `rebase()` sets the starting point (a controller state);
    `next(q)` returns the array that goes on the wire (a preallocated buffer, valid until the
    next call)."""

    def __init__(self, lower_rad, upper_rad, limits: IncrementLimits):
        ppr = PULSES_PER_RAD
        self.lower_p = np.array([math.ceil(lo * p) + 1 for lo, p in zip(lower_rad, ppr)],
                                dtype=np.int64)
        self.upper_p = np.array([math.floor(hi * p) - 1 for hi, p in zip(upper_rad, ppr)],
                                dtype=np.int64)
        self.inc_max = np.asarray(limits.inc_max_pulses, dtype=np.int64).copy()
        self.acc_max = np.asarray(limits.acc_max_pulses, dtype=np.int64).copy()
        self._acc_f = self.acc_max.astype(np.float64)
        self.pos_p = np.zeros(JOINTS, dtype=np.int64)      # last setpoint [pulse]
        self.inc_p = np.zeros(JOINTS, dtype=np.int64)      # last increment [pulse/cycle]
        self.prev_inc_p = np.zeros(JOINTS, dtype=np.int64)
        self.out_rad = np.zeros(JOINTS)
        self._target = np.zeros(JOINTS)
        self.nonfinite = 0        # setpoints with a non-finite or malformed target
        self.limited = 0          # setpoints changed by the range or increment limits

    def in_range(self, q_rad) -> bool:
        p = rad_to_pulses(q_rad)
        return bool(np.all(p >= self.lower_p) and np.all(p <= self.upper_p))

    def rebase(self, pos_rad, vel_radps=None) -> None:
        """Start from a controller state: position [rad] and velocity [rad/s] of the set
        trajectory (pos_set, vel_set)."""
        self.pos_p[:] = rad_to_pulses(pos_rad)
        if vel_radps is None:
            self.inc_p[:] = 0
        else:
            inc = np.rint(np.asarray(vel_radps, dtype=np.float64) * CYCLE_S * PULSES_PER_RAD)
            inc = np.where(np.isfinite(inc), inc, 0.0)
            self.inc_p[:] = np.clip(inc, -self.inc_max, self.inc_max).astype(np.int64)
        self.prev_inc_p[:] = self.inc_p
        self.out_rad[:] = self.pos_p / PULSES_PER_RAD

    def hold(self) -> np.ndarray:
        """The setpoint that brakes as hard as allowed toward standing still."""
        return self.next(None)

    def next(self, q_rad) -> np.ndarray:
        target = self._target
        ok = True
        if q_rad is None:
            target[:] = np.nan
            ok = False
        else:
            try:
                target[:] = q_rad
            except (TypeError, ValueError):
                target[:] = np.nan
                ok = False
        finite = np.isfinite(target)
        if not finite.all():
            if ok:
                self.nonfinite += 1
            # hold: aim at where the axis would stop at full braking (no step back)
            target[~finite] = (self.pos_p / PULSES_PER_RAD)[~finite]
        target_p = np.rint(np.clip(target * PULSES_PER_RAD, self.lower_p, self.upper_p))
        desired = target_p.astype(np.int64) - self.pos_p

        inc_max, acc_max, acc_f = self.inc_max, self.acc_max, self._acc_f
        lo = np.maximum(-inc_max, self.inc_p - acc_max)
        hi = np.minimum(inc_max, self.inc_p + acc_max)
        room_up = np.maximum(self.upper_p - self.pos_p, 0).astype(np.float64)
        room_dn = np.maximum(self.pos_p - self.lower_p, 0).astype(np.float64)
        brake_up = np.floor(-acc_f + np.sqrt(acc_f * acc_f + 2.0 * acc_f * room_up)).astype(np.int64)
        brake_dn = np.floor(-acc_f + np.sqrt(acc_f * acc_f + 2.0 * acc_f * room_dn)).astype(np.int64)
        hi_b = np.minimum(hi, brake_up)
        lo_b = np.maximum(lo, -brake_dn)
        feasible = lo_b <= hi_b
        lo = np.where(feasible, lo_b, lo)
        hi = np.where(feasible, hi_b, hi)
        inc = np.clip(desired, lo, hi)
        new_p = np.clip(self.pos_p + inc, self.lower_p, self.upper_p)
        inc = new_p - self.pos_p
        if ok and finite.all() and not np.array_equal(inc, desired):
            self.limited += 1
        self.prev_inc_p[:] = self.inc_p
        self.inc_p[:] = inc
        self.pos_p[:] = new_p
        np.divide(new_p, PULSES_PER_RAD, out=self.out_rad)
        return self.out_rad

    @property
    def at_rest(self) -> bool:
        return not self.inc_p.any()
