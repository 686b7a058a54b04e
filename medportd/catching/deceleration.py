"""Phase 3: the force-limited, jerk-limited stop of the held aircraft (and its stop distance).

Force on the fuselage. Once the jaws hold, Newton along each gripper axis (x along the
fuselage, y lateral, z up; the gripper is level, so gripper z is station z) gives the force of
the gripper on the fuselage F = m a - m g_vec - thrust. With `catch.weight_carried_fraction` f
(1: the thrust is cut at the catch, the gripper carries the whole weight) the remaining thrust is
(1 - f) m g up, so

    F_x = m a_x,   F_y = m a_y,   F_z = m (a_z + f g).

Keeping |F_i| <= u F_max,i (u = `catch.force_use_fraction`, F_max = `catch.max_force_n`) bounds
the TCP acceleration per gripper axis to

    a_x, a_y in [-u F/m, +u F/m],   a_z in [-u F_z/m - f g, u F_z/m - f g],

each further capped to +-`catch.max_decel_mps2` (the robot side). With the defaults (75, 37.5,
110 N, 7.5 kg, u 0.8, f 1): x +-8 m/s^2, y +-4 m/s^2, z -15...+1.9 m/s^2 (the force would
allow -21.5; the 15 m/s^2 cap rules). A falling aircraft is stopped gently: the weight already
uses most of the z budget.

The profile, per gripper axis, independently (the limits are per axis): from the state at the
catch (v0, a0) to rest (v = 0, a = 0) with jerk +-J (`catch.decel_jerk_mps3`) and at most three
segments: ramp the acceleration to the braking value -Ap, hold it, ramp it back to zero. The
braking direction is the sign of the velocity left after ramping a0 to zero,
v0 + a0 |a0| / (2J); Ap is the bound of that direction, or less when the stop is short
(Ap = sqrt(J |v| + a0^2 / 2), no constant segment). `StopProfile` ramps an initial acceleration
beyond the bound back into it at the jerk limit; `CartesianStop` (`RecoveringStop` per axis)
first ramps it to the bound at `catch.decel_recover_jerk_mps3` (the yaw's at
`decel_yaw_recover_jerk_radps3`), then plans the StopProfile from there: the held aircraft's
stop starts from the commanded state, whose acceleration can be beyond the budget after the
smoother's last ticks (6.1 m/s^2 lateral in seed 19 of the paper campaign: ramped at
150 m/s^3 it stayed above the 4 m/s^2 for 14 ms), and a step back into the budget is a joint
jerk the last check refuses (seed 8: JERK). Closed form, no iteration; every value of the
profile is inside the bounds except such an initial excess while it is ramped back. The yaw rate is
brought to zero the same way with `catch.decel_yaw_*`; the x/y split uses the gripper yaw at the
catch (the yaw changes by omega^2 / (2 alpha) during the stop: < 0.01 rad at 0.3 rad/s).

Within the joints' limits with the aircraft as payload. The force budget is Cartesian; the
servo's torque limit is per joint and lower once it carries the aircraft (2 + 7.5 kg: S/L about
8.1 rad/s^2 against ~11 with the gripper alone). Asked for more, the axes lag behind the sent
stop and brake hard after its end (paper seed 67: L commanded 13 rad/s^2, the held fuselage saw
39 N lateral 40 ms after the stop's last command). So `plan` can take the joint map of the
commanded state (`joints`: `motion.commanded.CommandedTcp` after `joint_map()`: J^-1 and the
velocity term b = -J^-1 Jdot qdot at the stop's start, the held limits L =
`robot.held_max_acceleration_radps2`, and a_t = `robot.follow_tilt_accel_radps2`, the largest
roll/pitch acceleration of the tilt brake in `MotionStage.follow`, whose joint accelerations
count too). A joint's acceleration in the stop is q''_i = b_i + sum_k M_ik a_k(t) + tilt
(k: gripper x, y, z and the yaw; M = J^-1 along those axes); its room is

    room_i = u_j L_i - |b_i| - a_t (|J^-1_i,roll| + |J^-1_i,pitch|)

(u_j = `catch.decel_joint_use_fraction`). Each a_k(t) is piecewise linear, so max_t
|sum_k M_ik a_k(t)| is reached at one of the profiles' breakpoints (an initial acceleration
beyond the bounds counted at the bound: it is the joints' already, ramped back at the recovery
jerk, not the plan's to scale). Where it exceeds room_i on some joint, every axis' bounds
become s x its force-limited peak P_k and the stop is planned again, s refined from the
breakpoints up to `JOINT_FIT_ITERATIONS` times; if that does not converge, s = min_i room_i /
sum_k |M_ik| P_k, the bound with every axis at its peak at once (the new peaks are <= s P_k, so
it always holds); never below `MIN_JOINT_SCALE`. `joint_scale` keeps s (1: the force budget
ruled). The stop gets longer by about 1/s; the room checks (`stop_point`) keep the force budget
alone. J is taken at the start (the stop travels centimetres) and b at the start's speed (it
falls with the speed): the rest of 1 - u_j covers both.

Everything is preallocated; `plan` and `sample` use plain floats.
"""

from __future__ import annotations

import math

GRAVITY_MPS2 = 9.80665
# The joint fit never slows the stop below this share of its force-limited braking (a velocity
# term alone beyond a joint's limit would otherwise ask for no braking at all).
MIN_JOINT_SCALE = 0.1
# Refinements of the joint fit's scale from the planned profiles' breakpoints before the bound
# from the peaks alone is taken.
JOINT_FIT_ITERATIONS = 4


def _braking(v0: float, a0: float, a_lo: float, a_hi: float, jerk: float):
    """(s, j1, t1, t2, t3) of the stop: the braking direction s (+1: brake with a negative
    acceleration), the jerk of the first segment in the mirrored frame, and the three segment
    durations (the braking acceleration is s x -t3 jerk)."""
    v_after = v0 + a0 * abs(a0) / (2.0 * jerk)
    if v_after >= 0.0:          # brake with a negative acceleration
        s, u, a, bound = 1.0, v0, a0, -a_lo
    else:                       # mirror: brake with a positive one
        s, u, a, bound = -1.0, -v0, -a0, a_hi
    # In the mirrored frame: u + a|a|/(2J) >= 0, braking acceleration -ap, ap <= bound.
    if a < -bound:
        ap = bound
        j1 = jerk
        t1 = (-a - bound) / jerk
        t2 = (u - a * a / (2.0 * jerk)) / bound
    else:
        ap = bound
        t2 = (u + a * a / (2.0 * jerk) - ap * ap / jerk) / ap
        if t2 < 0.0:
            ap = math.sqrt(max(jerk * u + 0.5 * a * a, 0.0))
            t2 = 0.0
        j1 = -jerk if a > -ap else jerk
        t1 = abs(a + ap) / jerk
    if t2 < 0.0:                # rounding at the boundary of the cases
        t2 = 0.0
    return s, j1, t1, t2, ap / jerk


def stop_displacement(v0: float, a0: float, a_lo: float, a_hi: float, jerk: float) -> float:
    """How far one axis travels in its stop from (v0, a0) (StopProfile.plan's final position
    less the start), without keeping the segments."""
    s, j1, t1, t2, t3 = _braking(v0, a0, a_lo, a_hi, jerk)
    j = s * j1
    p = v0 * t1 + 0.5 * a0 * t1 * t1 + j * t1 * t1 * t1 / 6.0
    v = v0 + a0 * t1 + 0.5 * j * t1 * t1
    acc = a0 + j * t1
    p += v * t2 + 0.5 * acc * t2 * t2
    v += acc * t2
    return p + v * t3 + 0.5 * acc * t3 * t3 + s * jerk * t3 * t3 * t3 / 6.0


def _recovery(v0: float, a0: float, lo: float, hi: float, jerk: float):
    """(t, j, p, v, a) of the ramp that brings an initial acceleration a0 beyond [lo, hi] back
    to the bound at `jerk`: its duration, its jerk, and the displacement, velocity and
    acceleration at its end (t = 0 and the start state when a0 is inside)."""
    if a0 > hi:
        j = -jerk
        t = (a0 - hi) / jerk
    elif a0 < lo:
        j = jerk
        t = (lo - a0) / jerk
    else:
        return 0.0, 0.0, 0.0, v0, a0
    return (t, j, v0 * t + 0.5 * a0 * t * t + j * t * t * t / 6.0,
            v0 + a0 * t + 0.5 * j * t * t, a0 + j * t)


class RecoveringStop:
    """One axis: a `StopProfile` preceded by the recovery ramp of an initial acceleration
    beyond the bounds (at `recover_jerk`, faster than the profile's jerk). Same attributes and
    `sample(t)` as StopProfile."""

    __slots__ = ("profile", "recover_s", "recover_jerk", "p0", "v0", "a0", "duration_s",
                 "final_position", "position", "velocity", "acceleration")

    def __init__(self):
        self.profile = StopProfile()
        self.recover_s = self.recover_jerk = 0.0
        self.p0 = self.v0 = self.a0 = 0.0
        self.duration_s = 0.0
        self.final_position = self.position = self.velocity = self.acceleration = 0.0

    def plan(self, p0: float, v0: float, a0: float, a_lo: float, a_hi: float, jerk: float,
             recover_jerk: float) -> None:
        t, j, dp, v, a = _recovery(v0, a0, a_lo, a_hi, recover_jerk)
        self.recover_s, self.recover_jerk = t, j
        self.p0, self.v0, self.a0 = p0, v0, a0
        profile = self.profile
        profile.plan(p0 + dp, v, a, a_lo, a_hi, jerk)
        self.duration_s = t + profile.duration_s
        self.final_position = profile.final_position
        self.position, self.velocity, self.acceleration = p0, v0, a0

    def sample(self, t: float) -> None:
        if t < self.recover_s:
            if t < 0.0:
                t = 0.0
            a0, j = self.a0, self.recover_jerk
            self.position = self.p0 + self.v0 * t + 0.5 * a0 * t * t + j * t * t * t / 6.0
            self.velocity = self.v0 + a0 * t + 0.5 * j * t * t
            self.acceleration = a0 + j * t
            return
        profile = self.profile
        profile.sample(t - self.recover_s)
        self.position, self.velocity, self.acceleration = \
            profile.position, profile.velocity, profile.acceleration


def _recovered_displacement(v0: float, a0: float, lo: float, hi: float, jerk: float,
                            recover_jerk: float) -> float:
    """`RecoveringStop`'s travel: the recovery ramp's, then the stop's."""
    _, _, dp, v, a = _recovery(v0, a0, lo, hi, recover_jerk)
    return dp + stop_displacement(v, a, lo, hi, jerk)


class StopProfile:
    """One axis: the jerk-limited stop from (p0, v0, a0) to rest within [a_lo, a_hi].

    After `plan`, `duration_s` and `final_position` hold; `sample(t)` writes `position`,
    `velocity`, `acceleration` at t [s] after the start (at rest at the final position for
    t >= duration_s)."""

    __slots__ = ("t_start", "p_start", "v_start", "a_start", "jerk", "duration_s",
                 "final_position", "position", "velocity", "acceleration", "peak_abs_accel")

    def __init__(self):
        self.t_start = [0.0, 0.0, 0.0]
        self.p_start = [0.0, 0.0, 0.0]
        self.v_start = [0.0, 0.0, 0.0]
        self.a_start = [0.0, 0.0, 0.0]
        self.jerk = [0.0, 0.0, 0.0]
        self.duration_s = 0.0
        self.final_position = 0.0
        self.position = 0.0
        self.velocity = 0.0
        self.acceleration = 0.0
        self.peak_abs_accel = 0.0

    def plan(self, p0: float, v0: float, a0: float, a_lo: float, a_hi: float,
             jerk: float) -> None:
        """Plan the stop. Needs a_lo < 0 < a_hi and jerk > 0."""
        s, j1, t1, t2, t3 = _braking(v0, a0, a_lo, a_hi, jerk)
        ap = t3 * jerk
        # Segment starts in the original frame (multiply back by s); unrolled: no tuples.
        ts, ps, vs, as_, js = self.t_start, self.p_start, self.v_start, self.a_start, self.jerk
        ts[0], ps[0], vs[0], as_[0] = 0.0, p0, v0, a0
        j = js[0] = s * j1
        p = p0 + v0 * t1 + 0.5 * a0 * t1 * t1 + j * t1 * t1 * t1 / 6.0
        v = v0 + a0 * t1 + 0.5 * j * t1 * t1
        acc = a0 + j * t1                       # = -s ap
        ts[1], ps[1], vs[1], as_[1] = t1, p, v, acc
        js[1] = 0.0
        p += v * t2 + 0.5 * acc * t2 * t2
        v += acc * t2
        ts[2], ps[2], vs[2], as_[2] = t1 + t2, p, v, acc
        j = js[2] = s * jerk
        p += v * t3 + 0.5 * acc * t3 * t3 + j * t3 * t3 * t3 / 6.0
        self.duration_s = t1 + t2 + t3
        self.final_position = p
        self.peak_abs_accel = ap if ap > abs(a0) else abs(a0)
        self.position, self.velocity, self.acceleration = p0, v0, a0

    def sample(self, t: float) -> None:
        """Write position, velocity, acceleration at t [s] after the start."""
        if t >= self.duration_s:
            self.position = self.final_position
            self.velocity = 0.0
            self.acceleration = 0.0
            return
        if t < 0.0:
            t = 0.0
        ts = self.t_start
        k = 2 if t >= ts[2] else (1 if t >= ts[1] else 0)
        d = t - ts[k]
        a, j = self.a_start[k], self.jerk[k]
        v = self.v_start[k]
        self.position = self.p_start[k] + v * d + 0.5 * a * d * d + j * d * d * d / 6.0
        self.velocity = v + a * d + 0.5 * j * d * d
        self.acceleration = a + j * d


class DecelerationLimits:
    """The per-gripper-axis acceleration bounds of the deceleration (module docstring)."""

    __slots__ = ("a_lo", "a_hi", "jerk", "yaw_accel", "yaw_jerk", "recover_jerk",
                 "yaw_recover_jerk", "joint_use_fraction")

    def __init__(self, catch_config):
        c = catch_config
        m = c.aircraft_mass_kg
        u = c.force_use_fraction
        f = c.weight_carried_fraction
        cap = c.max_decel_mps2
        fx, fy, fz = (u * force / m for force in c.max_force_n)
        weight = f * GRAVITY_MPS2
        self.a_lo = [max(-fx, -cap), max(-fy, -cap), max(-fz - weight, -cap)]
        self.a_hi = [min(fx, cap), min(fy, cap), min(fz - weight, cap)]
        self.jerk = c.decel_jerk_mps3
        self.yaw_accel = c.decel_yaw_accel_radps2
        self.yaw_jerk = c.decel_yaw_jerk_radps3
        self.recover_jerk = c.decel_recover_jerk_mps3
        self.yaw_recover_jerk = c.decel_yaw_recover_jerk_radps3
        self.joint_use_fraction = c.decel_joint_use_fraction


class CartesianStop:
    """The stop of the held aircraft in the station frame: three StopProfiles in the gripper
    frame (yaw `yaw_rad` at the catch) plus one for the yaw rate.

    `plan(...)` at the catch, then `sample(t)` every tick writes `position_m`, `velocity_mps`,
    `acceleration_mps2` (lists, station frame), `yaw_rad`, `yaw_rate_radps`."""

    def __init__(self, limits: DecelerationLimits):
        self.limits = limits
        self.axes = (RecoveringStop(), RecoveringStop(), RecoveringStop())
        self.yaw = RecoveringStop()
        self.cos_yaw = 1.0
        self.sin_yaw = 0.0
        self.origin_m = [0.0, 0.0, 0.0]
        self.position_m = [0.0, 0.0, 0.0]
        self.velocity_mps = [0.0, 0.0, 0.0]
        self.acceleration_mps2 = [0.0, 0.0, 0.0]
        self.final_position_m = [0.0, 0.0, 0.0]
        self.yaw_rad = 0.0
        self.yaw_rate_radps = 0.0
        self.duration_s = 0.0
        self.joint_scale = 1.0
        # Per joint, |M_ik| along gripper x, y, z and the yaw (module docstring), and the
        # bounds of a joint-fitted plan (gripper x, y, z, yaw).
        self._joint_gain = [[0.0] * 4 for _ in range(6)]
        self._joint_room = [0.0] * 6
        self._joint_demand = [0.0] * 6
        self._axis_accel = [0.0] * 4
        self._force_peaks = [0.0] * 4
        self._planned_lo = [0.0] * 4      # the bounds of the last plan, per axis
        self._planned_hi = [0.0] * 4
        self._fit_lo = [0.0] * 4
        self._fit_hi = [0.0] * 4

    def plan(self, px: float, py: float, pz: float, vx: float, vy: float, vz: float,
             ax: float, ay: float, az: float, yaw_rad: float, yaw_rate_radps: float,
             yaw_acceleration_radps2: float = 0.0, joints=None) -> None:
        """Plan from the TCP state at the catch (station frame) and the gripper yaw, yaw rate
        and yaw acceleration; with `joints` (`inverse_jacobian`, `joint_bias_radps2`,
        `held_acceleration_radps2` of that state) within the joint limits (module
        docstring)."""
        lim = self.limits
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        self.cos_yaw, self.sin_yaw = c, s
        o = self.origin_m
        o[0], o[1], o[2] = px, py, pz
        lo, hi = lim.a_lo, lim.a_hi
        state = (c * vx + s * vy, c * ax + s * ay, -s * vx + c * vy, -s * ax + c * ay, vz, az,
                 yaw_rad, yaw_rate_radps, yaw_acceleration_radps2)
        self._plan_axes(state, lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], -lim.yaw_accel,
                        lim.yaw_accel)
        self.joint_scale = 1.0
        if joints is not None:
            self._fit_joints(joints, state, c, s)
        gx, gy = self.axes[0], self.axes[1]
        self.duration_s = max(gx.duration_s, gy.duration_s, self.axes[2].duration_s,
                              self.yaw.duration_s)
        dx, dy, dz = gx.final_position, gy.final_position, self.axes[2].final_position
        f = self.final_position_m
        f[0] = px + c * dx - s * dy
        f[1] = py + s * dx + c * dy
        f[2] = pz + dz

    def _plan_axes(self, state, x_lo: float, x_hi: float, y_lo: float, y_hi: float,
                   z_lo: float, z_hi: float, yaw_lo: float, yaw_hi: float) -> None:
        """The four profiles from `state` (gripper x v, a; y v, a; z v, a; yaw, rate, accel)
        within the given bounds."""
        lim = self.limits
        jerk, recover = lim.jerk, lim.recover_jerk
        vgx, agx, vgy, agy, vz, az, yaw, yaw_rate, yaw_accel = state
        planned_lo, planned_hi = self._planned_lo, self._planned_hi
        planned_lo[0], planned_lo[1], planned_lo[2], planned_lo[3] = x_lo, y_lo, z_lo, yaw_lo
        planned_hi[0], planned_hi[1], planned_hi[2], planned_hi[3] = x_hi, y_hi, z_hi, yaw_hi
        self.axes[0].plan(0.0, vgx, agx, x_lo, x_hi, jerk, recover)
        self.axes[1].plan(0.0, vgy, agy, y_lo, y_hi, jerk, recover)
        self.axes[2].plan(0.0, vz, az, z_lo, z_hi, jerk, recover)
        self.yaw.plan(yaw, yaw_rate, yaw_accel, yaw_lo, yaw_hi, lim.yaw_jerk,
                      lim.yaw_recover_jerk)

    def _fit_joints(self, joints, state, c: float, s: float) -> None:
        """Re-plan the profiles just planned within the joints' limits (module docstring):
        the scale from the breakpoints (`_joint_ratio`), refined a few times; if that does
        not converge, the bound from the peaks alone, which always holds."""
        inverse = joints.inverse_jacobian
        gain = self._joint_gain
        for i in range(6):
            jx, jy = inverse.item(i, 0), inverse.item(i, 1)
            row = gain[i]
            row[0] = c * jx + s * jy
            row[1] = -s * jx + c * jy
            row[2] = inverse.item(i, 2)
            row[3] = inverse.item(i, 5)
        use = self.limits.joint_use_fraction
        room = self._joint_room
        tilt = joints.tilt_acceleration_radps2
        for i in range(6):
            room[i] = use * float(joints.held_acceleration_radps2[i]) - \
                abs(joints.joint_bias_radps2.item(i)) - \
                tilt * (abs(inverse.item(i, 3)) + abs(inverse.item(i, 4)))
        axes = (self.axes[0], self.axes[1], self.axes[2], self.yaw)
        peaks = self._force_peaks
        for k in range(4):
            peaks[k] = axes[k].profile.peak_abs_accel
        scale = 1.0
        for _ in range(JOINT_FIT_ITERATIONS):
            ratio = self._joint_ratio()
            if ratio >= 1.0:
                break
            scale *= 0.98 * ratio if ratio > 0.0 else 0.0
            if not scale >= MIN_JOINT_SCALE:
                scale = MIN_JOINT_SCALE
            self._plan_scaled(state, scale)
        else:
            if self._joint_ratio() < 1.0:
                # Not converged: the bound from the peaks, every axis at its peak at once.
                bound = 1.0
                for i in range(6):
                    row = gain[i]
                    demand = abs(row[0]) * peaks[0] + abs(row[1]) * peaks[1] + \
                        abs(row[2]) * peaks[2] + abs(row[3]) * peaks[3]
                    if demand > 0.0 and room[i] < bound * demand:
                        bound = room[i] / demand
                scale = min(scale, bound)
                if not scale >= MIN_JOINT_SCALE:
                    scale = MIN_JOINT_SCALE
                self._plan_scaled(state, scale)
        self.joint_scale = scale

    def _plan_scaled(self, state, scale: float) -> None:
        """Plan again with every axis' bounds at `scale` x its force-limited peak."""
        lim = self.limits
        lo, hi = lim.a_lo, lim.a_hi
        bounds = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], -lim.yaw_accel, lim.yaw_accel)
        fit_lo, fit_hi = self._fit_lo, self._fit_hi
        for k in range(4):
            peak = scale * self._force_peaks[k]
            if peak < 1e-3:
                peak = 1e-3
            fit_lo[k] = max(bounds[2 * k], -peak)
            fit_hi[k] = min(bounds[2 * k + 1], peak)
        self._plan_axes(state, fit_lo[0], fit_hi[0], fit_lo[1], fit_hi[1], fit_lo[2],
                        fit_hi[2], fit_lo[3], fit_hi[3])

    def _joint_ratio(self) -> float:
        """min over joints of room_i / max_t |sum_k M_ik a_k(t)| for the planned profiles
        (inf: no demand). Each a_k(t) is piecewise linear, so the maximum is at one of the
        profiles' breakpoints (the recovery's end, the segment starts, t = 0)."""
        axes = (self.axes[0], self.axes[1], self.axes[2], self.yaw)
        demand = self._joint_demand
        for i in range(6):
            demand[i] = 0.0
        gain = self._joint_gain
        accel = self._axis_accel
        planned_lo, planned_hi = self._planned_lo, self._planned_hi
        for axis in axes:
            r = axis.recover_s
            starts = axis.profile.t_start
            for t in (0.0, r, r + starts[1], r + starts[2]):
                for k in range(4):
                    axes[k].sample(t)
                    a = axes[k].acceleration
                    # An initial acceleration beyond the bounds is the joints' already; its
                    # ramp back is not the plan's to scale.
                    lo, hi = planned_lo[k], planned_hi[k]
                    accel[k] = lo if a < lo else (hi if a > hi else a)
                for i in range(6):
                    row = gain[i]
                    d = abs(row[0] * accel[0] + row[1] * accel[1] + row[2] * accel[2] +
                            row[3] * accel[3])
                    if d > demand[i]:
                        demand[i] = d
        ratio = math.inf
        room = self._joint_room
        for i in range(6):
            if demand[i] > 0.0:
                r = room[i] / demand[i] if room[i] > 0.0 else 0.0
                if r < ratio:
                    ratio = r
        return ratio

    def stop_point(self, px: float, py: float, pz: float, vx: float, vy: float, vz: float,
                   ax: float, ay: float, az: float, yaw_rad: float) -> list:
        """Where a stop planned now would come to rest (station frame), in `final_position_m`
        (returned; the yaw profile is not planned)."""
        lim = self.limits
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        lo, hi, jerk, recover = lim.a_lo, lim.a_hi, lim.jerk, lim.recover_jerk
        dx = _recovered_displacement(c * vx + s * vy, c * ax + s * ay, lo[0], hi[0], jerk,
                                     recover)
        dy = _recovered_displacement(-s * vx + c * vy, -s * ax + c * ay, lo[1], hi[1], jerk,
                                     recover)
        dz = _recovered_displacement(vz, az, lo[2], hi[2], jerk, recover)
        f = self.final_position_m
        f[0] = px + c * dx - s * dy
        f[1] = py + s * dx + c * dy
        f[2] = pz + dz
        return f

    def sample(self, t: float) -> None:
        """The profile t [s] after the catch, station frame."""
        gx, gy, gz = self.axes
        gx.sample(t)
        gy.sample(t)
        gz.sample(t)
        self.yaw.sample(t)
        c, s, o = self.cos_yaw, self.sin_yaw, self.origin_m
        p, v, a = self.position_m, self.velocity_mps, self.acceleration_mps2
        p[0] = o[0] + c * gx.position - s * gy.position
        p[1] = o[1] + s * gx.position + c * gy.position
        p[2] = o[2] + gz.position
        v[0] = c * gx.velocity - s * gy.velocity
        v[1] = s * gx.velocity + c * gy.velocity
        v[2] = gz.velocity
        a[0] = c * gx.acceleration - s * gy.acceleration
        a[1] = s * gx.acceleration + c * gy.acceleration
        a[2] = gz.acceleration
        self.yaw_rad = self.yaw.position
        self.yaw_rate_radps = self.yaw.velocity
