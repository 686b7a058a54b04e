"""The motion stage: joint-space target velocity/acceleration, IK failure, stop, tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medportd.config import Config
from medportd.motion.ik import IkStatus
from medportd.motion.brake import JerkLimitedBrake
from medportd.motion.limits import SetpointValidator, ValidationStatus
from medportd.motion.stage import MotionStage, MotionStatus

CONFIG = Config()
CENTER = np.array([0.6, 0.0, 1.5])


@pytest.fixture
def stage():
    stage = MotionStage(CONFIG)
    stage.ik.max_iterations = 200
    q0 = stage.ik.solve_yaw(CENTER, 0.1, 0.5 * (stage.ik.lower_rad + stage.ik.upper_rad)).q_rad
    stage.ik.max_iterations = CONFIG.robot.ik.max_iterations
    stage.reset(q0.copy())
    return stage


def test_differential_map_reproduces_the_tcp_velocity_and_acceleration(stage):
    """FK along q + qd t + qdd t^2/2 matches p + v t + a t^2/2 to third order."""
    velocity = np.array([0.4, -0.7, 0.2])
    acceleration = np.array([-2.0, 1.5, 3.0])
    yaw_rate, yaw_acceleration = 0.3, -0.8
    result = stage.ik.solve_yaw(CENTER, 0.1, stage.q_ik)
    assert result.status == IkStatus.OK
    q = result.q_rad.copy()
    start, start_rotation = (a.copy() for a in stage.model.fk(q))
    start_yaw = math.atan2(start_rotation[1, 0], start_rotation[0, 0])
    qd, qdd = (a.copy() for a in stage.differential.map(velocity, yaw_rate, acceleration,
                                                         yaw_acceleration))
    for dt in (1e-3, 2e-3):
        position, rotation = stage.model.fk(q + qd * dt + qdd * dt * dt / 2)
        expected = start + velocity * dt + acceleration * dt * dt / 2
        assert np.linalg.norm(position - expected) < 50 * dt ** 3
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
        expected_yaw = start_yaw + yaw_rate * dt + yaw_acceleration * dt * dt / 2
        assert abs(yaw - expected_yaw) < 50 * dt ** 3
        assert abs(rotation[2, 2] - 1.0) < 1e-9 + 50 * dt ** 3      # stays level


def test_tracks_a_moving_target_closely(stage):
    errors = []
    for k in range(500):
        t = 0.004 * k
        w = 2.0
        p = CENTER + np.array([0.1 * math.sin(w * t), 0.2 * math.sin(w * t), 0.0])
        v = np.array([0.1 * w * math.cos(w * t), 0.2 * w * math.cos(w * t), 0.0])
        a = -w * w * (p - CENTER)
        assert stage.track(p, 0.1, v, 0.0, a, 0.0) == MotionStatus.TRACKING
        if k > 150:
            errors.append(np.linalg.norm(np.array(stage.model.tcp_position(stage.q_setpoint)) - p))
    assert max(errors) < 3e-3
    assert stage.validator.counts.sum() == 0


def test_unreachable_target_stops_the_arm(stage):
    far = np.array([3.0, 0.0, 1.5])
    statuses = [stage.track(far, 0.0, np.zeros(3), 0.0, None, 0.0) for _ in range(5)]
    assert all(s == MotionStatus.IK_FAILED for s in statuses)
    assert stage.ik_status in (IkStatus.OUT_OF_RANGE, IkStatus.NOT_CONVERGED)
    for _ in range(200):
        if stage.stop() == MotionStatus.STOPPED:
            break
    assert stage.status == MotionStatus.STOPPED


def test_stop_from_motion_is_jerk_limited_and_comes_to_rest(stage):
    for k in range(100):
        stage.track(CENTER + np.array([0.0, 0.002 * k, 0.0]), 0.1, np.array([0.0, 0.5, 0.0]),
                    0.0, None, 0.0)
    sent = []
    for _ in range(200):
        status = stage.stop()
        sent.append(stage.q_setpoint.copy())
        if status == MotionStatus.STOPPED:
            break
    assert status == MotionStatus.STOPPED
    assert np.abs(stage.smoother.qd_setpoint).max() < 1e-9
    at_rest = stage.q_setpoint.copy()
    assert stage.stop() == MotionStatus.STOPPED
    assert np.array_equal(stage.q_setpoint, at_rest)
    assert stage.validator.counts.sum() == 0


def _stage_at_rest_above_the_catch_up():
    """A motion stage at rest with the TCP at (0.85, -0.23, 1.5) m, and its q."""
    stage = MotionStage(CONFIG)
    stage.ik.max_iterations = 200
    middle = 0.5 * (stage.ik.lower_rad + stage.ik.upper_rad)
    q0 = stage.ik.solve_yaw(np.array([0.85, -0.23, 1.5]), 0.0, middle).q_rad.copy()
    stage.ik.max_iterations = CONFIG.robot.ik.max_iterations
    stage.reset(q0.copy())
    return stage, q0


def _target_on_the_floor(k: int):
    """Tick k of the catch-up's target: from 0.12 m below the TCP at 0.8 m/s, clipped onto T's
    floor (z 1.3 m) as the state machine clips it: (position, velocity)."""
    p = _CATCH_UP_START + _CATCH_UP_VELOCITY * 0.004 * k
    v = _CATCH_UP_VELOCITY.copy()
    floor = CONFIG.catch.task_space.z_m[0]
    if p[2] < floor:
        p[2], v[2] = floor, 0.0
    return p, v


_CATCH_UP_START = np.array([0.85, -0.23, 1.38])
_CATCH_UP_VELOCITY = np.array([-0.8, -0.2, -0.15])


def test_catching_up_toward_a_face_of_t_brakes_instead_of_being_refused():
    """The SYNC catch-up of seeds 10/18/32/33 (paper scenario): the TCP at rest 12 cm above a
    target that moves at 0.8 m/s and sits on T's floor (z 1.3 m, clipped as the state machine
    clips it). Ruckig's time-optimal catch-up carries the TCP down toward the floor faster than
    a stop from there could end inside T + margin: the last check used to refuse those steps
    (which aborts the catch). Now the stage sends the brake's step instead, and an independent
    validator fed what was sent passes every setpoint (nothing the check refuses is sent; a
    braking step is exactly the hold a refusal would have sent)."""
    stage, q0 = _stage_at_rest_above_the_catch_up()
    shadow = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, stage.model, stage.limits)
    shadow.reset(q0)
    brake = JerkLimitedBrake(stage.limits)
    sent = [q0.tolist()] * 3                     # the last three sent setpoints, newest first
    braked = []
    for k in range(130):
        p, v = _target_on_the_floor(k)
        hold = brake.next(*sent)                 # what a refusal would send
        # intercept=False: Ruckig's catch-up aimed at the target state 30 ms ahead, which
        # dives toward the floor (intercepting, the stage stays clear of it: the test below)
        status = stage.track(p, 0.0, v, 0.0, np.zeros(3), 0.0, False)
        assert stage.validation_status == ValidationStatus.OK, k
        assert shadow.validate(stage.q_setpoint) == ValidationStatus.OK, k
        sent = [stage.q_setpoint.tolist()] + sent[:2]
        braked.append((status, np.abs(stage.q_setpoint - hold).max()))
    braking = [gap for status, gap in braked if status == MotionStatus.BRAKING]
    assert len(braking) == stage.braking_count > 0
    assert max(braking) < 1e-12                  # a braking step is the hold, exactly
    assert stage.validator.counts.sum() == 0
    # ... and it still catches up: the TCP on the target within 4 cm (x lags most), 1 cm in z
    error = np.array(stage.model.tcp_position(stage.q_setpoint)) - p
    assert abs(error[2]) < 0.01 and np.linalg.norm(error) < 0.04


def test_intercepting_the_same_catch_up_neither_brakes_nor_is_refused():
    """The catch-up above with the smoother intercepting the target (the station's way while
    it follows the aircraft): the plan arrives at the target's state when the target does, so
    it never dives toward the floor faster than a stop could end inside T + margin."""
    stage, _ = _stage_at_rest_above_the_catch_up()
    for k in range(130):
        p, v = _target_on_the_floor(k)
        stage.track(p, 0.0, v, 0.0, np.zeros(3))
        assert stage.validation_status == ValidationStatus.OK, k
    assert stage.braking_count == 0 and stage.validator.counts.sum() == 0
    assert stage.smoother.intercept_count > 0
    error = np.array(stage.model.tcp_position(stage.q_setpoint)) - p
    assert abs(error[2]) < 0.01 and np.linalg.norm(error) < 0.04


def test_a_step_out_of_t_from_rest_is_still_refused_not_braked_forever():
    """At rest the brake's step is to stay where the arm is, which the check passes: braking
    there would stall the arm for good. So a refused first step from rest stays a refusal
    (the catch aborts, as before): here the TCP parked just outside T + margin and a target
    further out."""
    stage = MotionStage(CONFIG)
    stage.ik.max_iterations = 200
    middle = 0.5 * (stage.ik.lower_rad + stage.ik.upper_rad)
    outside = CONFIG.catch.task_space.x_m[1] + CONFIG.catch.task_space.margin_m + 0.02
    q0 = stage.ik.solve_yaw(np.array([outside, 0.0, 1.5]), 0.0, middle).q_rad.copy()
    stage.ik.max_iterations = CONFIG.robot.ik.max_iterations
    stage.reset(q0.copy())
    assert stage.track(np.array([outside + 0.1, 0.0, 1.5]), 0.0) == MotionStatus.HOLD
    assert stage.validation_status == ValidationStatus.OUTSIDE_TASK_SPACE
    assert stage.braking_count == 0
    assert np.array_equal(stage.q_setpoint, q0)
