"""The wire clamp of the robot link: what goes on the wire stays inside the controller's caps.

Not the last check before write: that is the motion stage's `SetpointValidator`
(`medportd.motion.limits`), which checks each setpoint against the robot's limits (range with
the stopping distance, INC/ACC, jerk, the task space T) and replaces a refused one by the
jerk-limited brake (`medportd.motion.brake`, the one planner of stops). This clamp has a
different job, the link's own protocol conformance: whatever a caller hands `YrcClient.command`
(the daemon, `robot-check`, a test), each command stays within INC_MAX / ACC_MAX *of the
controller's own set trajectory* -- which only the link knows: after a STALL the controller has
extrapolated, and the clamp is rebased onto its pos_set/vel_set -- so the controller stays
IN_SYNC and never chases. It never refuses and never plans a stop; it clamps. Fed by the
validator's output it changes nothing (the validator's limits lie inside these caps). README:
"Safety: who checks what before write".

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

4. no overshoot of a jump: when the target cannot be reached within the caps (a step, a
   teleport), the chase brakes in time to meet the target's own motion (the same braking bound,
   relative to the target's per-cycle motion), so the axis does not swing past what was asked.

The increment limits are never broken. They can conflict with the range only after a rebase onto
a controller state that is outside the range or too fast to brake before its end (the
controller's STALL extrapolation can carry pos_set there): the guard then brakes at ACC_MAX back
toward the range instead of jumping into it. From any in-range state reached by the guard itself
the braking bound keeps all rules compatible (the step v - ACC_MAX is always allowed).
"""

from __future__ import annotations

import math

from medportd.hc10 import CYCLE_S, PULSES_PER_RAD, IncrementLimits, rad_to_pulses

JOINTS = 6
_NANS = [math.nan] * JOINTS


class IncrementClamp:
    """Clamps setpoints [rad] to the controller's caps. `rebase()` sets the starting point (a controller state);
    `next(q)` returns the six values that go on the wire (a preallocated list, valid until the
    next call). Scalar Python on purpose: for six axes it is several times faster than numpy."""

    def __init__(self, lower_rad, upper_rad, limits: IncrementLimits):
        ppr = [float(p) for p in PULSES_PER_RAD]
        self._ppr = ppr
        self.lower_p = [math.ceil(lo * p) + 1 for lo, p in zip(lower_rad, ppr)]
        self.upper_p = [math.floor(hi * p) - 1 for hi, p in zip(upper_rad, ppr)]
        self.inc_max = [int(v) for v in limits.inc_max_pulses]
        self.acc_max = [int(v) for v in limits.acc_max_pulses]
        self.pos_p = [0] * JOINTS          # last setpoint [pulse]
        self.inc_p = [0] * JOINTS          # last increment [pulse/cycle]
        self.prev_inc_p = [0] * JOINTS
        self.target_p = [None] * JOINTS    # last finite target [pulse], for its motion
        self.out_rad = [0.0] * JOINTS
        # per axis: ppr, lower, upper, INC_MAX, ACC_MAX, and the room beyond which the braking
        # bound cannot bite (INC_MAX + INC_MAX^2 / (2 ACC_MAX) + 2 pulses)
        self._axes = tuple(
            (p, lo, hi, im, am, im + im * im / (2.0 * am) + 2.0)
            for p, lo, hi, im, am in zip(ppr, self.lower_p, self.upper_p, self.inc_max,
                                         self.acc_max))
        self.nonfinite = 0        # setpoints with a non-finite or malformed target
        self.limited = 0          # setpoints changed by the range or increment limits

    def in_range(self, q_rad) -> bool:
        p = rad_to_pulses(q_rad)
        return all(lo <= int(v) <= hi for v, lo, hi in zip(p, self.lower_p, self.upper_p))

    def rebase(self, pos_rad, vel_radps=None) -> None:
        """Start from a controller state: position [rad] and velocity [rad/s] of the set
        trajectory (pos_set, vel_set)."""
        self.pos_p[:] = [int(v) for v in rad_to_pulses(pos_rad)]
        for a in range(JOINTS):
            inc = 0
            if vel_radps is not None:
                v = float(vel_radps[a]) * CYCLE_S * self._ppr[a]
                if math.isfinite(v):
                    inc = max(-self.inc_max[a], min(self.inc_max[a], int(round(v))))
            self.inc_p[a] = inc
            self.prev_inc_p[a] = inc
            self.target_p[a] = None
            self.out_rad[a] = self.pos_p[a] / self._ppr[a]

    def hold(self) -> list:
        """The setpoint that brakes as hard as allowed (ACC_MAX, not jerk-limited) toward
        standing still: what the wire gets when the caller hands nothing usable. Not a planned
        stop -- the daemon's stops come from `motion.brake.JerkLimitedBrake`, and the validator
        upstream never hands the clamp a non-finite value."""
        return self.next(None)

    def next(self, q_rad) -> list:
        ok = q_rad is not None
        if ok:
            try:
                targets = [float(q_rad[a]) for a in range(JOINTS)]
            except Exception:      # anything that is not six numbers: hold (never raise)
                ok = False
        if not ok:
            targets = _NANS
        nonfinite = False
        changed = False
        pos_p, inc_p, prev_inc_p, out = self.pos_p, self.inc_p, self.prev_inc_p, self.out_rad
        target_p = self.target_p
        sqrt, floor, isfinite = math.sqrt, math.floor, math.isfinite
        for a, (ppr, lower, upper, inc_max, acc_max, far) in enumerate(self._axes):
            p0 = pos_p[a]
            v0 = inc_p[a]
            x = targets[a] * ppr
            if isfinite(x):
                # clamp in float first: a huge finite target must not overflow the rounding
                x = lower if x < lower else upper if x > upper else x
                goal = floor(x + 0.5)
                desired = goal - p0
                last_goal = target_p[a]
                # the target's motion per cycle; unknown right after a rebase: assume it moves
                # with the axis (so a stream resumed after a stall is not braked)
                goal_step = v0 if last_goal is None else goal - last_goal
                target_p[a] = goal
            else:
                nonfinite = True
                desired = 0
                goal_step = 0
                target_p[a] = None
            lo = v0 - acc_max
            if lo < -inc_max:
                lo = -inc_max
            hi = v0 + acc_max
            if hi > inc_max:
                hi = inc_max
            cap_lo, cap_hi = lo, hi                  # the increment limits: never broken
            room_up = upper - p0
            room_dn = p0 - lower
            if room_up < far or room_dn < far:       # near a range end: braking bound
                hi_b = min(hi, floor(-acc_max + sqrt(acc_max * acc_max
                                                     + 2.0 * acc_max * max(room_up, 0))))
                lo_b = max(lo, -floor(-acc_max + sqrt(acc_max * acc_max
                                                      + 2.0 * acc_max * max(room_dn, 0))))
                if lo_b <= hi_b:
                    lo, hi = lo_b, hi_b
            if not (lo <= desired <= hi and -acc_max <= desired - goal_step <= acc_max):
                # Not a step the stream can take and then go on from: a chase. Brake in time to
                # meet the target's own motion (gap and speed relative to it), no overshoot.
                gap = desired - goal_step
                if gap > 0:
                    bound = goal_step + floor(-acc_max + sqrt(acc_max * acc_max
                                                              + 2.0 * acc_max * gap))
                    if bound < hi:
                        hi = bound if bound >= lo else lo
                elif gap < 0:
                    bound = goal_step - floor(-acc_max + sqrt(acc_max * acc_max
                                                              - 2.0 * acc_max * gap))
                    if bound > lo:
                        lo = bound if bound <= hi else hi
            inc = lo if desired < lo else hi if desired > hi else desired
            p1 = p0 + inc
            if p1 < lower or p1 > upper:
                # Into the range as far as the increment limits allow (a jump only if allowed).
                into = (lower if p1 < lower else upper) - p0
                inc = cap_lo if into < cap_lo else cap_hi if into > cap_hi else into
                p1 = p0 + inc
            if inc != desired:
                changed = True
            prev_inc_p[a] = v0
            inc_p[a] = inc
            pos_p[a] = p1
            out[a] = p1 / ppr
        if nonfinite and ok:
            self.nonfinite += 1
        elif ok and changed:
            self.limited += 1
        return out

    @property
    def at_rest(self) -> bool:
        return not any(self.inc_p)


SetpointGuard = IncrementClamp
"""Deprecated name (one batch): the clamp used to be called a guard, as if it were the last check
before write."""
