"""Where the open jaws can wait beside a low aircraft: a predicted-clearance search (ARMED).

An aircraft too low for the open jaws to wait `catch.sync_offset_m` under it (T's floor) can
only be waited for where the open gripper is clear of its fuselage, and that depends on where
the aircraft will be over the next fraction of a second, not where it is now (a fuselage
moving sideways across T cannot be outrun in it; one coming in along its axis runs its nose
onto jaws that wait beside it). `ClearanceSearch.choose` scores candidate waiting points by
the smallest clearance the open gripper keeps from the fuselage over `catch.backoff_horizon_s`
and picks one.

**The clearance of a TCP position** from the fuselage (catch point p, yaw ψ; `along` and
`lateral` the TCP's offset from p along the fuselage's axis and across it, `dz` the catch
point's height above the TCP, the jaws' centre): the open gripper is clear when any one of

- beyond the nose or the tail: |along| - `fuselage_reach_m`;
- beside the fuselage: |lateral| - `fuselage_clearance_m`;
- under it, the fuselage above the open jaws' tips: dz - (`sync_offset_m` -
  `wait_backoff_ramp_m`) (the tips clear the underside from there on);
- around it, the fuselage between the open jaws and above the cradle: the smaller of
  `jaw_gap_m` - |lateral| and dz - `tolerance_z_m`[0] (the cradle is deep enough for the
  whole Δz tolerance: the fuselage sits on it at the tolerance's lower end)

(the TCP waits on T's floor; between the open jaws it follows the fuselage down to
`floor_drop_m` lower where the cradle needs that, phases.py `_follow_low`, and the cradle's
dz counts that)

is positive; the clearance is the largest of the four (negative: the depth of the strike the
sim's geometry would judge, sim/catch_geometry.py, with the config's margins).

**The prediction**: the catch point moves at its estimated horizontal velocity over the
horizon, and at its vertical one for at most `backoff_lookahead_s` (a sinking aircraft
levels off above the ground; the same lookahead as the back-off's descent), sampled at
`SAMPLES` instants after now (now, the TCP is where it is whichever candidate it heads
for). The clearance each sample needs grows by `backoff_spread_mps2` t^2 / 2 (the
acceleration the prediction does not know; for a candidate that moves with the
aircraft, which the target follows every tick, only over the TCP's lag behind it,
`backoff_lookahead_s`), so a candidate's score is the smallest of (clearance - spread) over
the samples.

**The candidates** (rows of preallocated arrays): 0 the back-off's own P_T0 (phases.py
`_back_off`, moving with its carry velocity), 1 the point between the open jaws at the
waiting target's distance along the axis, 2 and 3 the points `fuselage_clearance_m` to
either side, these three moving with the aircraft (its horizontal velocity, stopped at the
faces of T shrunk by `wait_inset_m`), and a `GRID` of still points on T shrunk by
`wait_inset_m`. The TCP is modelled leaving where it is for a candidate one
`robot_latency_s` from now at `wait_speed_mps` relative to it (the ARMED target's own limit),
in a straight line: a candidate whose way there crosses the fuselage's forbidden band scores
that.

**The choice**: every score is capped at `backoff_margin_m` (clear enough: beyond it, more
clearance is no better). Among the candidates clear enough, between the open jaws wins
(the TCP then follows the fuselage as it would in SYNC, `_follow_low`, which no sideways or
along motion inside T outruns, and SYNC can start as soon as the aircraft rises), then the
back-off's own P_T0; then the candidate chosen last tick (no dithering between two: the
target in between could be in the band), then the nearest. So the back-off's rule stands
wherever it keeps the margin over the horizon (and between the open jaws is not clear
enough).

Allocation-free: every array is preallocated, every numpy call writes `out=`.
"""

from __future__ import annotations

import math

import numpy as np

SAMPLES = 8            # instants over the horizon, after now
GRID = (6, 11)         # still candidates on T shrunk by wait_inset_m: along x, along y
LEGACY, BETWEEN, LEFT, RIGHT = 0, 1, 2, 3
_MOVING = 4            # rows 0..3 move (velocity per row); the grid rows are still
_PREFER_BETWEEN_M = 0.02   # between the open jaws wins ties by this much
_PREFER_LEGACY_M = 0.01    # the back-off's own P_T0 by this much
_PREFER_LAST_M = 0.005     # the candidate chosen last tick wins ties by this much
_PREFER_NEAR_PER_M = 0.002  # and the nearer one by this much per metre


class ClearanceSearch:
    """The search of the module docstring, for one CatchConfig and TaskSpace."""

    def __init__(self, catch_config, task_space):
        c = catch_config
        self.task_space = task_space
        self.reach = c.fuselage_reach_m
        self.clearance = c.fuselage_clearance_m
        self.gap = c.jaw_gap_m
        self.over = c.sync_offset_m - c.wait_backoff_ramp_m
        self.cradle = c.tolerance_z_m[0]
        self.margin = c.backoff_margin_m
        self.inset = c.wait_inset_m
        nx, ny = GRID
        n = _MOVING + nx * ny
        self.count = n
        # From one sample in (now, where the TCP is, is the same for every candidate).
        t = np.linspace(c.backoff_horizon_s / SAMPLES, c.backoff_horizon_s, SAMPLES)
        self._t = t
        self._t_z = np.minimum(t, c.backoff_lookahead_s)
        # The clearance each sample needs beyond its prediction: the still candidates over the
        # whole horizon, the moving ones (which follow the aircraft every tick) over the
        # TCP's lag behind it (backoff_lookahead_s) only.
        self._spread_still = 0.5 * c.backoff_spread_mps2 * t * t
        lag = np.minimum(t, c.backoff_lookahead_s)
        self._spread_moving = 0.5 * c.backoff_spread_mps2 * lag * lag
        self._moved = np.maximum(t - c.robot_latency_s, 0.0) * c.wait_speed_mps
        lo, hi, inset = task_space.lower_m, task_space.upper_m, c.wait_inset_m
        gx = np.linspace(lo[0] + inset, hi[0] - inset, nx)
        gy = np.linspace(lo[1] + inset, hi[1] - inset, ny)
        self.base = np.zeros((n, 2))          # each candidate's position now (x, y)
        self.base[_MOVING:, 0] = np.repeat(gx, ny)
        self.base[_MOVING:, 1] = np.tile(gy, nx)
        self.velocity = np.zeros((n, 2))      # and its velocity (the grid's stays 0)
        self.score = np.zeros(n)              # the smallest clearance less spread
        self._spread = np.zeros((n, SAMPLES))
        self._spread[:] = self._spread_still
        self._spread_rows = [self._spread[row] for row in range(_MOVING)]
        self._utility = np.zeros(n)
        self._dist = np.zeros(n)
        self._fade = np.zeros((n, SAMPLES))   # the TCP's remaining share of its way there
        self._cx = np.zeros((n, SAMPLES))     # candidate x at each sample, then the TCP's
        self._cy = np.zeros((n, SAMPLES))
        self._along = np.zeros((n, SAMPLES))
        self._lateral = np.zeros((n, SAMPLES))
        self._best = np.zeros((n, SAMPLES))
        self._tmp = np.zeros((n, SAMPLES))
        self._ax = np.zeros(SAMPLES)          # the catch point at each sample
        self._ay = np.zeros(SAMPLES)
        self._dz = np.zeros(SAMPLES)
        self._dz_rows = np.zeros((n, SAMPLES))  # dz per candidate: between the jaws, lower
        self._drop = np.zeros((n, 1))           # by floor_drop_m (phases.py `_follow_low`)
        self._drop[BETWEEN, 0] = c.floor_drop_m
        self._under = np.zeros(SAMPLES)
        self._gx = np.zeros(n)                # the TCP less each candidate, now
        self._gy = np.zeros(n)
        # Column views (n, 1) for broadcasting without new views per call.
        self._base_x, self._base_y = self.base[:, 0:1], self.base[:, 1:2]
        self._vel_x, self._vel_y = self.velocity[:, 0:1], self.velocity[:, 1:2]
        self._gx_col, self._gy_col = self._gx[:, None], self._gy[:, None]
        self._dist_col = self._dist[:, None]
        self._scratch = np.zeros(n)
        self._scratch_col = self._scratch[:, None]
        self._base_x_row, self._base_y_row = self.base[:, 0], self.base[:, 1]
        self._lo_x, self._hi_x = lo[0] + inset, hi[0] - inset
        self._lo_y, self._hi_y = lo[1] + inset, hi[1] - inset
        self.chosen = -1                      # the row chosen last (-1: none yet)

    def reset(self) -> None:
        """Forget the last choice (the back-off is not running)."""
        self.chosen = -1

    def set_moving(self, row: int, x: float, y: float, vx: float, vy: float,
                   follows: bool = True) -> None:
        """Candidate `row` (0..3) is at (x, y) now and moves at (vx, vy); `follows`: the
        ARMED target follows the aircraft there every tick (its spread is the TCP's lag's)."""
        self.base[row, 0] = x
        self.base[row, 1] = y
        self.velocity[row, 0] = vx
        self.velocity[row, 1] = vy
        np.copyto(self._spread_rows[row], self._spread_moving if follows else self._spread_still)

    def choose(self, px: float, py: float, pz: float, vx: float, vy: float, vz: float,
               yaw: float, tcp_x: float, tcp_y: float, tcp_z: float, wait_x: float,
               wait_y: float) -> int:
        """Score every candidate (rows 0..3 set by `set_moving` first) for the catch point
        (px, py, pz) moving at (vx, vy, vz) with the fuselage's yaw, the TCP at (tcp_x, tcp_y)
        waiting at height tcp_z, the ARMED target now at (wait_x, wait_y); return the chosen
        row (module docstring). `score` keeps every row's score."""
        t, ax, ay, dz = self._t, self._ax, self._ay, self._dz
        np.multiply(t, vx, out=ax)
        ax += px
        np.multiply(t, vy, out=ay)
        ay += py
        np.multiply(self._t_z, vz, out=dz)
        dz += pz - tcp_z
        cx, cy, tmp = self._cx, self._cy, self._tmp
        # Where each candidate is at each sample (the moving ones stop at T's faces).
        np.multiply(self._vel_x, t, out=cx)
        cx += self._base_x
        np.maximum(cx, self._lo_x, out=cx)
        np.minimum(cx, self._hi_x, out=cx)
        np.multiply(self._vel_y, t, out=cy)
        cy += self._base_y
        np.maximum(cy, self._lo_y, out=cy)
        np.minimum(cy, self._hi_y, out=cy)
        # The TCP on its way there: the gap from the candidate closes at wait_speed_mps.
        gx, gy, dist = self._gx, self._gy, self._dist
        np.subtract(tcp_x, self._base_x_row, out=gx)
        np.subtract(tcp_y, self._base_y_row, out=gy)
        np.hypot(gx, gy, out=dist)
        fade = self._fade
        np.maximum(self._dist_col, 1e-9, out=self._scratch_col)
        np.divide(self._moved, self._scratch_col, out=fade)
        np.subtract(1.0, fade, out=fade)
        np.maximum(fade, 0.0, out=fade)
        np.multiply(self._gx_col, fade, out=tmp)
        cx += tmp
        np.multiply(self._gy_col, fade, out=tmp)
        cy += tmp
        # In the fuselage's frame.
        ux, uy = math.cos(yaw), math.sin(yaw)
        cx -= ax
        cy -= ay
        along, lateral, best = self._along, self._lateral, self._best
        np.multiply(cx, ux, out=along)
        np.multiply(cy, uy, out=tmp)
        along += tmp
        np.multiply(cy, ux, out=lateral)
        np.multiply(cx, uy, out=tmp)
        lateral -= tmp
        np.abs(along, out=along)
        np.abs(lateral, out=lateral)
        # The four ways to be clear; the best of them.
        np.subtract(along, self.reach, out=best)                   # beyond an end
        np.subtract(lateral, self.clearance, out=tmp)              # beside
        np.maximum(best, tmp, out=best)
        dz_rows = self._dz_rows
        np.subtract(dz, self.over, out=self._under)                # under, below the tips
        np.maximum(best, self._under, out=best)
        np.add(self._drop, dz, out=dz_rows)
        np.subtract(dz_rows, self.cradle, out=dz_rows)             # around, on the cradle
        np.subtract(self.gap, lateral, out=tmp)
        np.minimum(tmp, dz_rows, out=tmp)
        np.maximum(best, tmp, out=best)
        best -= self._spread
        score = self.score
        np.minimum.reduce(best, axis=1, out=score)
        # The choice: capped, ties to the back-off's own, then the last choice, the nearest.
        u = self._utility
        np.minimum(score, self.margin, out=u)
        np.subtract(wait_x, self._base_x_row, out=gx)
        np.subtract(wait_y, self._base_y_row, out=gy)
        np.hypot(gx, gy, out=dist)
        dist *= _PREFER_NEAR_PER_M
        u -= dist
        if score.item(BETWEEN) >= self.margin:
            u[BETWEEN] += _PREFER_BETWEEN_M
        if score.item(LEGACY) >= self.margin:
            u[LEGACY] += _PREFER_LEGACY_M
        if self.chosen >= 0:
            u[self.chosen] += _PREFER_LAST_M
        row = int(u.argmax())
        self.chosen = row
        return row
