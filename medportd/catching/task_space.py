"""The task space T (config `catch.task_space`, station frame), P_T0, and the room left in T.

T is an axis-aligned box in the station frame, analysed for the TCP (`medportd taskspace`), so
the state machine asks whether the TCP target that goes with the aircraft is in T: the SYNC
target (catch point less `catch.sync_offset_m`) to follow it, the CAPTURE target (less the rise
profile's offset of the moment) to catch it. Targets stay inside T (just outside, the IK can
fail: the analysis covered T); `catch.task_space.margin_m` is the smoother's room beyond T
(the last check refuses a setpoint outside T + margin), which `limit_outward` keeps it inside.

P_T0 (source paper §2.2, phase 1: "the intersection of the task space boundary and the
estimated trajectory of the aircraft") is computed by `entry_point`: the straight line of the
catch position along its estimated velocity, over at most `catch.entry_horizon_s`, is cut with T
shrunk by `catch.wait_inset_m` (slab method); the first point inside is P_T0. A line that never
enters (or an aircraft already inside) gives the point of the line closest to T's centre within
the horizon, clipped into the shrunk T. The TCP waits `catch.sync_offset_m` below it (clipped
into T as well): that is the ARMED target (phases.py lowers it to the catch point's height now
when that is lower, and moves it away along the fuselage's axis when T's floor keeps it too
high). Without an estimate the waiting point is `catch.wait_position_m`.

The room left to decelerate (`room_to_decelerate`): the force-limited stop of
`deceleration.CartesianStop`, planned from the state the TCP would have when the jaws meet the
fuselage, must come to rest inside T (the stop is monotone per axis except for a sub-millimetre
reversal when the initial acceleration points the other way, so the start and end points
bound it).

The path of a capture (`path_inside`): the aircraft's catch point extrapolated at constant
acceleration, p + v t + a t^2 / 2, must stay inside T shrunk by a clearance that grows as
c + s t^2 / 2 (the acceleration the prediction does not know) for every t of the capture, not
only at its end points: an aircraft near a face, moving out and predicted to turn back, has
both end points inside while the path between them leaves T (paper seeds 10 and 75, whose
capture aborted ~60 ms after it started). Per axis the bound is a quadratic in t, so its
minimum over the interval is at an end or at the vertex: exact, no sampling.

Everything is plain floats on preallocated lists; nothing allocates per call.
"""

from __future__ import annotations

import math

from medportd.config import TaskSpaceConfig


class TaskSpace:
    """The box T: `lower_m`, `upper_m` (station frame, lists of 3 floats)."""

    def __init__(self, task_space: TaskSpaceConfig):
        self.lower_m = [task_space.x_m[0], task_space.y_m[0], task_space.z_m[0]]
        self.upper_m = [task_space.x_m[1], task_space.y_m[1], task_space.z_m[1]]
        self.center_m = [0.5 * (lo + hi) for lo, hi in zip(self.lower_m, self.upper_m)]
        self.margin_m = task_space.margin_m
        self._point = [0.0, 0.0, 0.0]
        self._span = [0.0, 0.0]

    def contains(self, x: float, y: float, z: float, margin_m: float = 0.0) -> bool:
        """Inside T grown by `margin_m` (negative: shrunk). NaN is never inside."""
        lo, hi = self.lower_m, self.upper_m
        return (lo[0] - margin_m <= x <= hi[0] + margin_m
                and lo[1] - margin_m <= y <= hi[1] + margin_m
                and lo[2] - margin_m <= z <= hi[2] + margin_m)

    def clip_into(self, x: float, y: float, z: float, out, inset_m: float = 0.0) -> None:
        """Write the point of T shrunk by `inset_m` nearest to (x, y, z) into out[0:3]."""
        lo, hi = self.lower_m, self.upper_m
        a, b = lo[0] + inset_m, hi[0] - inset_m
        out[0] = 0.5 * (a + b) if a > b else (a if x < a else (b if x > b else x))
        a, b = lo[1] + inset_m, hi[1] - inset_m
        out[1] = 0.5 * (a + b) if a > b else (a if y < a else (b if y > b else y))
        a, b = lo[2] + inset_m, hi[2] - inset_m
        out[2] = 0.5 * (a + b) if a > b else (a if z < a else (b if z > b else z))

    def entry_point(self, px: float, py: float, pz: float, vx: float, vy: float, vz: float,
                    horizon_s: float, inset_m: float, out) -> bool:
        """P_T0 into out[0:3] (module docstring). True when the line enters the shrunk T
        within the horizon (out is that entry point), False when it was clipped."""
        span = self._span
        if self._slab(3, px, py, pz, vx, vy, vz, inset_m, 0.0, horizon_s, span):
            t_enter = span[0]
            out[0] = px + vx * t_enter
            out[1] = py + vy * t_enter
            out[2] = pz + vz * t_enter
            self.clip_into(out[0], out[1], out[2], out, inset_m)  # rounding at the faces
            return True
        c = self.center_m
        speed2 = vx * vx + vy * vy + vz * vz
        t = 0.0
        if speed2 > 1e-12:
            t = ((c[0] - px) * vx + (c[1] - py) * vy + (c[2] - pz) * vz) / speed2
            t = 0.0 if t < 0.0 else (horizon_s if t > horizon_s else t)
        self.clip_into(px + vx * t, py + vy * t, pz + vz * t, out, inset_m)
        return False

    def line_cut_xy(self, ox: float, oy: float, ux: float, uy: float, inset_m: float,
                    out) -> bool:
        """Where the horizontal line (ox, oy) + s (ux, uy) runs inside T shrunk by `inset_m`
        on x and y (`_slab`, as `entry_point` in 3D): the range of s into out[0:2]; False when
        the line misses it (out is then meaningless)."""
        return self._slab(2, ox, oy, 0.0, ux, uy, 0.0, inset_m, -math.inf, math.inf, out)

    def _slab(self, axes: int, px: float, py: float, pz: float, vx: float, vy: float,
              vz: float, inset_m: float, s_lo: float, s_hi: float, out) -> bool:
        """Slab method over the first `axes` axes of T shrunk by `inset_m`: the range of s in
        [s_lo, s_hi] where p + s v is inside, into out[0:2]; False when there is none (out is
        then meaningless). Unrolled into floats: no tuples in the tick."""
        lo, hi = self.lower_m, self.upper_m
        for axis in range(axes):
            p = px if axis == 0 else (py if axis == 1 else pz)
            v = vx if axis == 0 else (vy if axis == 1 else vz)
            a, b = lo[axis] + inset_m, hi[axis] - inset_m
            if abs(v) < 1e-12:
                if p < a or p > b:
                    return False
                continue
            s0, s1 = (a - p) / v, (b - p) / v
            if s0 > s1:
                s0, s1 = s1, s0
            if s0 > s_lo:
                s_lo = s0
            if s1 < s_hi:
                s_hi = s1
        out[0] = s_lo
        out[1] = s_hi
        return s_lo <= s_hi

    def limit_outward(self, position, velocity, acceleration, decel_mps2: float) -> None:
        """Near a face, limit the velocity toward it (in place, lists of 3) so that a stop at
        `decel_mps2` ends inside T + `margin_m`: |v_out| <= sqrt(2 decel d), d the distance
        from `position` to the grown face; a limited axis also loses its outward acceleration.
        """
        lo, hi, m = self.lower_m, self.upper_m, self.margin_m
        for axis in range(3):
            v = velocity[axis]
            if v > 0.0:
                d = hi[axis] + m - position[axis]
            elif v < 0.0:
                d = position[axis] - lo[axis] + m
            else:
                continue
            limit = math.sqrt(2.0 * decel_mps2 * d) if d > 0.0 else 0.0
            if abs(v) > limit:
                velocity[axis] = limit if v > 0.0 else -limit
                a = acceleration[axis]
                if (a > 0.0) == (v > 0.0) and a != 0.0:
                    acceleration[axis] = 0.0

    def path_inside(self, axis: int, p: float, v: float, a: float, t0_s: float, t1_s: float,
                    clearance_m: float, spread_mps2: float) -> bool:
        """True when p + v t + a t^2 / 2 lies inside T's extent along `axis`, shrunk by
        `clearance_m` + `spread_mps2` t^2 / 2, for every t in [t0_s, t1_s] (module
        docstring). NaN is never inside."""
        lo, hi = self.lower_m[axis], self.upper_m[axis]
        half_s = 0.5 * spread_mps2
        # Above the lower face: (p - lo - c) + v t + (a/2 - s/2) t^2 >= 0.
        low = _quadratic_min(p - lo - clearance_m, v, 0.5 * a - half_s, t0_s, t1_s)
        # Below the upper face: (hi - c - p) - v t - (a/2 + s/2) t^2 >= 0.
        high = _quadratic_min(hi - clearance_m - p, -v, -0.5 * a - half_s, t0_s, t1_s)
        return low >= 0.0 and high >= 0.0

    def room_to_decelerate(self, stop, px: float, py: float, pz: float, vx: float, vy: float,
                           vz: float, ax: float, ay: float, az: float, yaw_rad: float,
                           margin_m: float = 0.0) -> bool:
        """True when this TCP state is inside T (grown by `margin_m`) and a force-limited stop
        from it (`stop`: a deceleration.CartesianStop) ends inside too."""
        if not self.contains(px, py, pz, margin_m):
            return False
        f = stop.stop_point(px, py, pz, vx, vy, vz, ax, ay, az, yaw_rad)
        return self.contains(f[0], f[1], f[2], margin_m)


def _quadratic_min(c0: float, c1: float, c2: float, t0: float, t1: float) -> float:
    """The minimum of c0 + c1 t + c2 t^2 over [t0, t1] (NaN in: NaN out)."""
    m0 = c0 + (c1 + c2 * t0) * t0
    m1 = c0 + (c1 + c2 * t1) * t1
    m = m0 if m0 < m1 else m1
    if c2 > 0.0:
        t = -c1 / (2.0 * c2)
        if t0 < t < t1:
            mv = c0 + (c1 + c2 * t) * t
            m = mv if mv < m else m
    if not (m0 == m0 and m1 == m1):
        return math.nan
    return m
