"""Ruckig in the loop: limits, tracking with target velocity/acceleration, stops, errors."""

from __future__ import annotations

import math

import numpy as np

from medportd import hc10
from medportd.config import Config, RobotConfig
from medportd.motion.limits import motion_limits
from medportd.motion.smoothing import JointSmoother, SmootherStatus

CONFIG = Config()
LIMITS = motion_limits(CONFIG.robot)
DT = LIMITS.cycle_s
Q0 = np.array([-0.27, 0.25, -0.38, 0.0, 2.2, -0.27])


def smoother() -> JointSmoother:
    s = JointSmoother(LIMITS, CONFIG.robot.config_lower_rad, CONFIG.robot.config_upper_rad)
    s.reset(Q0)
    return s


def assert_within_limits(states: np.ndarray, slack: float = 1e-6):
    """states: (n, 3, 6) of q, qd, qdd per tick."""
    assert np.all(np.abs(states[:, 1]) <= LIMITS.velocity_radps * (1 + slack))
    assert np.all(np.abs(states[:, 2]) <= LIMITS.acceleration_radps2 * (1 + slack))
    jerk = np.diff(states[:, 2], axis=0) / DT
    assert np.all(np.abs(jerk) <= LIMITS.jerk_radps3 * (1 + 1e-3))


def run(s: JointSmoother, targets) -> np.ndarray:
    out = []
    for q, qd, qdd in targets:
        s.update(q, qd, qdd)
        out.append((s.q_setpoint.copy(), s.qd_setpoint.copy(), s.qdd_setpoint.copy()))
    return np.array(out)


def test_limits_stay_inside_the_controller_caps_for_any_factors():
    for inc, acc in ((0.1, 0.01), (0.5, 0.05), (1.0, 0.05), (1.0, 1.0)):
        robot = RobotConfig(inc_factor=inc, acc_factor=acc,
                            max_acceleration_radps2=(1e4,) * 6)
        limits = motion_limits(robot)
        caps = hc10.increment_limits(inc, acc)
        assert np.all(limits.velocity_radps * DT * hc10.PULSES_PER_RAD <= caps.inc_max_pulses - 1)
        assert np.all(limits.acceleration_radps2 * DT ** 2 * hc10.PULSES_PER_RAD
                      <= caps.acc_max_pulses - 2)
        assert np.all(limits.velocity_radps <= np.array(robot.max_velocity_radps))


def test_static_target_is_reached_within_limits():
    s = smoother()
    target = Q0 + np.array([0.3, -0.2, 0.25, 0.1, -0.3, 0.5])
    states = run(s, [(target, np.zeros(6), np.zeros(6))] * 400)
    assert s.status == SmootherStatus.REACHED
    assert np.abs(s.q_setpoint - target).max() < 1e-9
    assert_within_limits(states)


def test_target_velocity_and_acceleration_reduce_the_tracking_error():
    """One joint follows a sinusoid: the target velocity lowers the RMS error, the target
    acceleration also the worst error (DESIGN.md §7a)."""
    rms, worst = {}, {}
    for mode in ("position", "velocity", "acceleration"):
        s = smoother()
        errors = []
        for k in range(1, 1000):
            t = k * DT
            q = Q0.copy()
            qd = np.zeros(6)
            qdd = np.zeros(6)
            q[0] += 0.3 * math.sin(2.0 * t)
            if mode != "position":
                qd[0] = 0.6 * math.cos(2.0 * t)
            if mode == "acceleration":
                qdd[0] = -1.2 * math.sin(2.0 * t)
            s.update(q, qd, qdd)
            if k > 250:
                errors.append(s.q_setpoint[0] - q[0])
        errors = np.array(errors)
        rms[mode] = float(np.sqrt(np.mean(errors ** 2)))
        worst[mode] = float(np.abs(errors).max())
    assert rms["velocity"] < 0.6 * rms["position"]
    assert rms["acceleration"] < 0.6 * rms["position"]
    assert worst["acceleration"] < worst["position"]


def test_stop_is_jerk_limited_and_ends_at_rest():
    s = smoother()
    run(s, [(Q0 + 1.0, LIMITS.velocity_radps * 0.5, np.zeros(6))] * 60)   # moving fast
    assert np.abs(s.qd_setpoint).max() > 0.3
    states = []
    for _ in range(300):
        status = s.stop()
        states.append((s.q_setpoint.copy(), s.qd_setpoint.copy(), s.qdd_setpoint.copy()))
        if status == SmootherStatus.STOPPED:
            break
    assert status == SmootherStatus.STOPPED
    assert np.abs(s.qd_setpoint).max() < 1e-9
    assert_within_limits(np.array(states))


def test_non_finite_target_takes_a_stop_cycle():
    s = smoother()
    run(s, [(Q0 + 0.5, np.zeros(6), np.zeros(6))] * 20)
    before = s.q_setpoint.copy()
    bad = Q0.copy()
    bad[2] = math.nan
    assert s.update(bad, np.zeros(6), np.zeros(6)) == SmootherStatus.INVALID_TARGET
    assert np.isfinite(s.q_setpoint).all() and s.invalid_target_count == 1
    assert np.all(np.abs(s.q_setpoint - before) <= LIMITS.velocity_radps * DT * (1 + 1e-9))
    assert s.update(Q0, [0.0] * 5, np.zeros(6)) == SmootherStatus.INVALID_TARGET  # wrong length


def test_ruckig_error_is_caught_in_the_stage():
    s = smoother()
    s.inp.max_jerk = [-1.0] * 6          # Ruckig rejects this input (raises RuckigError)
    status = s.update(Q0 + 0.1, np.zeros(6), np.zeros(6))
    assert status == SmootherStatus.ERROR
    assert s.error_count >= 1
    assert np.isfinite(s.q_setpoint).all()


def test_target_velocity_beyond_the_limit_is_clipped_not_an_error():
    s = smoother()
    too_fast = 10.0 * LIMITS.velocity_radps
    targets = [(Q0 + too_fast * (k * DT), too_fast, 1e4 * np.ones(6)) for k in range(30)]
    states = run(s, targets)
    assert s.error_count == 0
    assert_within_limits(states)


def catch_up(intercept: bool) -> tuple[np.ndarray, np.ndarray, JointSmoother]:
    """The catch-up from a waiting pose to a moving target, as when the catch starts shadowing
    the aircraft from P_T0: the arm at rest at Q0, the target 0.12 rad away on L and U (0.05 on
    S) and coming toward the arm at 0.35 rad/s (0.2 on S), so that the arm must first move
    toward it and then turn to its velocity. Returns the target and the commanded positions
    per tick, and the smoother."""
    s = JointSmoother(LIMITS, CONFIG.robot.config_lower_rad, CONFIG.robot.config_upper_rad,
                      horizon_s=CONFIG.robot.tracking_horizon_s, intercept=intercept)
    s.reset(Q0)
    offset = np.array([0.05, 0.12, -0.12, 0.0, 0.0, 0.0])
    speed = np.array([-0.2, -0.35, 0.35, 0.0, 0.0, 0.0])
    targets, commanded = [], []
    for k in range(300):
        q = Q0 + offset + speed * k * DT
        s.update(q, speed, np.zeros(6))
        targets.append(q)
        commanded.append(s.q_setpoint.copy())
    return np.array(targets), np.array(commanded), s


def settled_tick(error: np.ndarray, tolerance: float = 1e-3) -> int:
    """The first tick from which |error| stays within the tolerance on every joint."""
    outside = np.nonzero(np.any(np.abs(error) > tolerance, axis=1))[0]
    return int(outside[-1]) + 1 if len(outside) else 0


def test_a_moving_target_out_of_reach_within_the_horizon_is_intercepted_without_overshoot():
    """Far from a moving target the plan to its state H ahead takes longer than H; aimed at
    that stale state and re-planned every tick, the catch-up crosses the target's path (37 mrad
    on L) and settles late. Intercepting (the plan's horizon lengthened until the target
    extrapolated that far is reachable in it) meets the target without crossing it, sooner."""
    direction = np.sign(np.array([0.05, 0.12, -0.12]))
    target, commanded, s = catch_up(intercept=True)
    error = commanded - target
    assert s.intercept_count > 0
    assert (error[:, :3] * direction).max() <= 0.001          # never > 1 mrad past it
    new_settled = settled_tick(error)
    assert np.abs(error[new_settled:]).max() <= 1e-3
    old_target, old_commanded, old = catch_up(intercept=False)
    old_error = old_commanded - old_target
    assert old.intercept_count == 0
    assert (old_error[:, :3] * direction).max() > 0.02         # the old plans: > 20 mrad past
    assert new_settled < 0.8 * settled_tick(old_error)
