"""The task space T, P_T0, the room to decelerate, and the force-limited stop profile."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from medportd.catching.deceleration import (GRAVITY_MPS2, CartesianStop, DecelerationLimits,
                                            StopProfile)
from medportd.catching.task_space import TaskSpace
from medportd.config import Config, parse_config
from medportd.errors import ConfigError


def _space() -> TaskSpace:
    return TaskSpace(Config().catch.task_space)


def test_contains_with_margin():
    t = _space()                                  # x 0.3..0.9, y -0.5..0.5, z 1.3..1.7
    assert t.contains(0.6, 0.0, 1.5)
    assert not t.contains(0.95, 0.0, 1.5)
    assert t.contains(0.95, 0.0, 1.5, margin_m=0.05)
    assert not t.contains(0.85, 0.0, 1.5, margin_m=-0.06)
    assert not t.contains(math.nan, 0.0, 1.5)


def test_clip_into_keeps_inside_points_and_clamps_outside_ones():
    t = _space()
    out = [0.0, 0.0, 0.0]
    t.clip_into(0.6, 0.1, 1.5, out)
    assert out == [0.6, 0.1, 1.5]
    t.clip_into(2.0, -3.0, 1.0, out, 0.05)
    assert out == pytest.approx([0.85, -0.45, 1.35])


def test_entry_point_is_where_the_line_crosses_the_inset_boundary():
    t = _space()
    out = [0.0, 0.0, 0.0]
    assert t.entry_point(2.0, 0.2, 1.6, -1.0, 0.0, 0.0, 2.0, 0.05, out)
    assert out == pytest.approx([0.85, 0.2, 1.6])
    # Diagonal approach from above and beside: the later of the slab entries counts.
    assert t.entry_point(1.2, 0.8, 1.9, -0.5, -0.5, -0.2, 5.0, 0.0, out)
    s = max((1.2 - 0.9) / 0.5, (0.8 - 0.5) / 0.5, (1.9 - 1.7) / 0.2)
    assert out == pytest.approx([1.2 - 0.5 * s, 0.8 - 0.5 * s, 1.9 - 0.2 * s])
    assert t.contains(*out)


def test_entry_point_without_an_entry_is_the_clipped_closest_approach():
    t = _space()
    out = [0.0, 0.0, 0.0]
    # Moving away: the closest point to T's centre is now; clipped into the inset box.
    assert not t.entry_point(2.0, 0.0, 1.6, 1.0, 0.0, 0.0, 2.0, 0.05, out)
    assert out == pytest.approx([0.85, 0.0, 1.6])
    # Too far to arrive within the horizon.
    assert not t.entry_point(5.0, 0.0, 1.6, -1.0, 0.0, 0.0, 1.0, 0.05, out)
    assert out == pytest.approx([0.85, 0.0, 1.6])
    # Inside already: the point itself.
    assert t.entry_point(0.6, 0.1, 1.5, 0.3, 0.0, 0.0, 2.0, 0.05, out)
    assert out == pytest.approx([0.6, 0.1, 1.5])


def test_limit_outward_keeps_a_stop_inside_t_plus_margin():
    t = _space()                                   # x 0.3..0.9, margin 0.05
    position, velocity, accel = [0.88, 0.0, 1.5], [1.0, -0.2, 0.0], [3.0, 1.0, 0.0]
    t.limit_outward(position, velocity, accel, 5.0)
    assert velocity[0] == pytest.approx(math.sqrt(2 * 5.0 * 0.07))
    assert accel[0] == 0.0 and velocity[1] == -0.2 and accel[1] == 1.0
    # Moving inward is never limited; beyond the grown face an outward velocity becomes 0.
    position, velocity, accel = [0.96, 0.0, 1.5], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    t.limit_outward(position, velocity, accel, 5.0)
    assert velocity[0] == -1.0
    velocity[0] = 0.5
    t.limit_outward(position, velocity, accel, 5.0)
    assert velocity[0] == 0.0


def test_room_to_decelerate_depends_on_speed_and_distance_to_the_face():
    config = Config().catch
    t = _space()
    stop = CartesianStop(DecelerationLimits(config))
    assert t.room_to_decelerate(stop, 0.6, 0.0, 1.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # 0.5 m/s along y needs ~ v^2/(2 a_y) = 0.25/8 + jerk time > 0.03 m: not 1 cm from the face.
    assert not t.room_to_decelerate(stop, 0.6, 0.49, 1.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert t.room_to_decelerate(stop, 0.6, 0.40, 1.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0)
    # Falling: the weight leaves little upward deceleration (z bound ~1.9 m/s^2).
    assert not t.room_to_decelerate(stop, 0.6, 0.0, 1.35, 0.0, 0.0, -0.5, 0.0, 0.0, 0.0, 0.0)
    assert not t.room_to_decelerate(stop, 1.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_deceleration_limits_from_the_force_limits():
    config = Config().catch
    limits = DecelerationLimits(config)
    u, m = config.force_use_fraction, config.aircraft_mass_kg
    fx, fy, fz = config.max_force_n
    assert limits.a_hi[0] == pytest.approx(u * fx / m)
    assert limits.a_lo[1] == pytest.approx(-u * fy / m)
    assert limits.a_hi[2] == pytest.approx(u * fz / m - GRAVITY_MPS2)
    assert limits.a_lo[2] == pytest.approx(max(-u * fz / m - GRAVITY_MPS2,
                                               -config.max_decel_mps2))
    hovering = dataclasses.replace(config, weight_carried_fraction=0.0)
    assert DecelerationLimits(hovering).a_hi[2] == pytest.approx(u * fz / m)


def test_config_refuses_a_z_force_limit_below_the_carried_weight():
    with pytest.raises(ConfigError, match=r"catch.max_force_n: .*carried weight"):
        parse_config("catch:\n  max_force_n: [75.0, 37.5, 80.0]\n", "m.yaml")


def test_config_refuses_a_waiting_point_outside_t():
    with pytest.raises(ConfigError, match=r"^m.yaml:2: catch.wait_position_m: must lie inside"):
        parse_config("catch:\n  wait_position_m: [2.0, 0.0, 1.5]\n", "m.yaml")


def _integrate(profile: StopProfile, steps: int = 2000):
    ts = np.linspace(0.0, profile.duration_s, steps)
    p, v, a = [], [], []
    for t in ts:
        profile.sample(t)
        p.append(profile.position)
        v.append(profile.velocity)
        a.append(profile.acceleration)
    return ts, np.array(p), np.array(v), np.array(a)


def test_stop_profile_reaches_rest_within_its_bounds_and_jerk():
    rng = np.random.default_rng(21)
    for case in range(150):
        v0, a0 = rng.uniform(-2.0, 2.0), rng.uniform(-20.0, 20.0)
        lo, hi = -rng.uniform(0.5, 15.0), rng.uniform(0.5, 15.0)
        jerk = rng.uniform(20.0, 500.0)
        profile = StopProfile()
        profile.plan(0.1, v0, a0, lo, hi, jerk)
        ts, p, v, a = _integrate(profile)
        assert abs(v[-1]) < 1e-9 and abs(a[-1]) < 1e-9, case
        # Inside the bounds, except for an initial acceleration already beyond them.
        assert np.all(a >= min(lo, a0) - 1e-9) and np.all(a <= max(hi, a0) + 1e-9), case
        beyond = (a < lo - 1e-9) | (a > hi + 1e-9)
        if beyond.any():
            assert not (a0 >= lo and a0 <= hi)
            assert np.all(np.diff(np.abs(a[beyond])) <= 1e-9)     # only ramping back in
        # Jerk within the limit (finite differences of the sampled acceleration).
        da = np.diff(a) / np.diff(ts)
        assert np.max(np.abs(da)) <= jerk * (1 + 1e-6) + 1e-6, case
        # Consistent: the position is the integral of the velocity.
        assert np.trapezoid(v, ts) == pytest.approx(p[-1] - p[0], abs=1e-5)
        assert profile.final_position == pytest.approx(p[-1], abs=1e-12)


def test_stop_profile_of_a_still_axis_is_empty():
    profile = StopProfile()
    profile.plan(0.5, 0.0, 0.0, -5.0, 5.0, 100.0)
    assert profile.duration_s == 0.0 and profile.final_position == 0.5


def test_cartesian_stop_respects_the_force_limits_in_the_gripper_frame():
    config = Config().catch
    limits = DecelerationLimits(config)
    stop = CartesianStop(limits)
    m, u = config.aircraft_mass_kg, config.force_use_fraction
    rng = np.random.default_rng(22)
    for case in range(50):
        yaw = rng.uniform(-math.pi, math.pi)
        v = rng.uniform(-1.0, 1.0, 3)
        a = rng.uniform(-1.5, 1.5, 3)
        stop.plan(0.6, 0.0, 1.5, *v, *a, yaw, rng.uniform(-0.3, 0.3))
        c, s = math.cos(yaw), math.sin(yaw)
        for k in range(200):
            stop.sample(stop.duration_s * k / 199)
            ax, ay, az = stop.acceleration_mps2
            if k == 0:
                continue
            gx, gy = c * ax + s * ay, -s * ax + c * ay
            assert m * abs(gx) <= u * config.max_force_n[0] + 1e-6
            assert m * abs(gy) <= u * config.max_force_n[1] + 1e-6
            assert m * abs(az + GRAVITY_MPS2) <= u * config.max_force_n[2] + 1e-6
        assert stop.velocity_mps == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
        assert stop.yaw_rate_radps == pytest.approx(0.0, abs=1e-9)
        assert stop.position_m == pytest.approx(stop.final_position_m, abs=1e-12)


def test_cartesian_stop_brings_an_initial_acceleration_beyond_the_budget_back_quickly():
    """Changed behaviour (was: ramped back at decel_jerk_mps3, which kept the 6.1 m/s^2
    commanded at the hold in seed 19 of the paper campaign above the 4 m/s^2 lateral budget for
    14 ms). The stop of the held aircraft ramps it back at `decel_recover_jerk_mps3` (a step
    would be a joint jerk the last check refuses), then stays inside the budget; the room
    check's stop point agrees with the plan."""
    config = Config().catch
    limits = DecelerationLimits(config)
    stop = CartesianStop(limits)
    yaw = 0.4
    c, s = math.cos(yaw), math.sin(yaw)
    # 6.1 m/s^2 along gripper y, 12 m/s^2 along x (budget 4 and 8), 5 m/s^2 up (budget 1.9),
    # and a yaw acceleration of -16 rad/s^2 (budget 5).
    ax, ay = c * 12.0 - s * 6.1, s * 12.0 + c * 6.1
    stop.plan(0.6, 0.0, 1.5, 0.1, 0.2, 0.05, ax, ay, 5.0, yaw, 0.2, -16.0)
    final = list(stop.final_position_m)
    recover = limits.recover_jerk
    back = max(4.0 / recover, 2.1 / recover, 3.1 / recover)     # the longest excess, x
    samples = np.linspace(0.0, stop.duration_s, 600)
    previous = None
    for t in samples:
        stop.sample(t)
        a = stop.acceleration_mps2
        g = (c * a[0] + s * a[1], -s * a[0] + c * a[1], a[2])
        if t >= back + 1e-9:
            for k in range(3):
                assert limits.a_lo[k] - 1e-9 <= g[k] <= limits.a_hi[k] + 1e-9, (t, k, g)
        if previous is not None:         # the jerk: the recovery's at most
            assert max(abs(x - y) for x, y in zip(g, previous)) <= \
                recover * (samples[1] - samples[0]) * (1 + 1e-6) + 1e-9
        previous = g
    assert stop.velocity_mps == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert stop.yaw_rate_radps == pytest.approx(0.0, abs=1e-9)
    assert stop.position_m == pytest.approx(final, abs=1e-12)
    assert stop.stop_point(0.6, 0.0, 1.5, 0.1, 0.2, 0.05, ax, ay, 5.0, yaw) == \
        pytest.approx(final, abs=1e-12)
    # The yaw acceleration comes back inside at the yaw recovery jerk.
    t_yaw = (16.0 - limits.yaw_accel) / limits.yaw_recover_jerk
    stop.sample(t_yaw * 0.5)
    assert stop.yaw.acceleration == pytest.approx(-16.0 + 0.5 * t_yaw
                                                  * limits.yaw_recover_jerk)


def test_path_inside_sees_the_vertex_between_two_ends_inside():
    """`paper` seed 75: 1 mm inside T's +x face (0.9), 0.05 m/s outward, 0.9 m/s^2 back: both
    ends of a 0.5 s path are inside, its vertex (t 56 ms) 0.4 mm outside."""
    space = _space()
    face = space.upper_m[0]
    p, v, a = face - 0.001, 0.05, -0.9
    for t in (0.0, 0.5):
        assert space.contains(p + v * t + 0.5 * a * t * t, 0.0, 1.5)
    assert not space.path_inside(0, p, v, a, 0.0, 0.5, 0.0, 0.0)
    assert space.path_inside(0, p, 0.0, a, 0.0, 0.5, 0.0, 0.0)          # no outward motion
    # Lower face, mirrored; an interval that starts after the vertex is inside.
    lo = space.lower_m[1]
    assert not space.path_inside(1, lo + 0.001, -0.05, 0.9, 0.0, 0.5, 0.0, 0.0)
    assert space.path_inside(1, lo + 0.001, -0.05, 0.9, 0.1, 0.5, 0.0, 0.0)


@pytest.mark.parametrize("inside_m, clearance_m, spread, expect", [
    (0.021, 0.02, 0.0, True), (0.019, 0.02, 0.0, False),
    (0.02 + 0.5 * 0.3 * 0.25 + 1e-4, 0.02, 0.3, True),
    (0.02 + 0.5 * 0.3 * 0.25 - 1e-4, 0.02, 0.3, False)])
def test_path_inside_clearance_grows_as_spread_t_squared(inside_m, clearance_m, spread, expect):
    """At rest `inside_m` from the +y face over 0.5 s: inside when the clearance + spread t^2/2
    at the end fits; NaN is never inside."""
    space = _space()
    p = space.upper_m[1] - inside_m
    assert space.path_inside(1, p, 0.0, 0.0, 0.0, 0.5, clearance_m, spread) is expect
    assert not space.path_inside(1, math.nan, 0.0, 0.0, 0.0, 0.5, clearance_m, spread)


def test_line_cut_xy_is_where_the_horizontal_line_runs_inside_the_shrunk_box():
    ts = TaskSpace(Config().catch.task_space)
    cut = [0.0, 0.0]
    rng = np.random.default_rng(3)
    s = np.linspace(-3.0, 3.0, 60001)
    for _ in range(200):
        ox, oy = rng.uniform(-1.0, 1.5, 2)
        angle = rng.uniform(-math.pi, math.pi)
        ux, uy = math.cos(angle), math.sin(angle)
        x, y = ox + s * ux, oy + s * uy
        inside = s[(ts.lower_m[0] + 0.05 <= x) & (x <= ts.upper_m[0] - 0.05)
                   & (ts.lower_m[1] + 0.05 <= y) & (y <= ts.upper_m[1] - 0.05)]
        hit = ts.line_cut_xy(ox, oy, ux, uy, 0.05, cut)
        assert hit == (len(inside) > 0)
        if hit:
            assert cut[0] == pytest.approx(inside[0], abs=2e-4)
            assert cut[1] == pytest.approx(inside[-1], abs=2e-4)
    assert not ts.line_cut_xy(0.6, 2.0, 1.0, 0.0, 0.05, cut)     # along x, beside T in y
    assert ts.line_cut_xy(0.6, 0.0, 0.0, 1.0, 0.05, cut)         # along y, through T
    assert cut == pytest.approx([-0.45, 0.45])
