"""The commanded TCP state (motion.commanded) and a path sent as planned (MotionStage.follow):
what the catch's stop of the held aircraft starts from and how it is executed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medportd.catching.deceleration import CartesianStop, DecelerationLimits
from medportd.frames import euler_from_rotation, rotation_from_euler
from medportd.motion.commanded import CommandedTcp
from medportd.motion.limits import ValidationStatus
from medportd.motion.stage import MotionStatus

from test_motion_stage import CENTER, CONFIG, stage  # noqa: F401  (stage: the fixture)

PERIOD_S = 0.004


def _track_a_swing(stage, ticks: int = 200):
    """Track a lateral swing (0.2 m/s, ~1.6 m/s^2 peak) for `ticks` ticks."""
    w = 2.0
    for k in range(ticks):
        t = PERIOD_S * k
        p = CENTER + np.array([0.05 * math.sin(w * t), 0.1 * math.sin(w * t), 0.0])
        v = np.array([0.05 * w * math.cos(w * t), 0.1 * w * math.cos(w * t), 0.0])
        stage.track(p, 0.1 + 0.2 * t, v, 0.2, -w * w * (p - CENTER), 0.0)


def test_the_commanded_state_continues_the_sent_setpoints(stage):
    """The state at the newest sent setpoint whose constant-jerk-free extrapolation back one and
    two cycles gives the two before it: the TCP of the samples the controller received (not
    Ruckig's instantaneous acceleration, mostly 0 or at a limit with its sub-cycle ramps)."""
    w = 2.0
    sent = []
    for k in range(120):
        t = PERIOD_S * k
        p = CENTER + np.array([0.05 * math.sin(w * t), 0.1 * math.sin(w * t), 0.0])
        v = np.array([0.05 * w * math.cos(w * t), 0.1 * w * math.cos(w * t), 0.0])
        stage.track(p, 0.1 + 0.2 * t, v, 0.2, -w * w * (p - CENTER), 0.0)
        sent.append(stage.q_setpoint.copy())
    commanded = CommandedTcp(stage)
    assert commanded.update()
    tcp, yaw = [], []
    for q in sent[-3:][::-1]:                      # newest first
        position, rotation = stage.model.fk(q)
        tcp.append(position.copy())
        yaw.append(math.atan2(rotation[1, 0], rotation[0, 0]))
    p, v, a = commanded.position_m, commanded.velocity_mps, commanded.acceleration_mps2
    dt = PERIOD_S
    np.testing.assert_allclose(p, tcp[0], atol=1e-9)
    np.testing.assert_allclose(p - v * dt + 0.5 * a * dt * dt, tcp[1], atol=1e-9)
    np.testing.assert_allclose(p - 2 * v * dt + 2 * a * dt * dt, tcp[2], atol=1e-9)
    assert np.linalg.norm(v) > 0.05                 # really moving
    rate = commanded.yaw_rate_radps
    assert commanded.yaw_rad == pytest.approx(yaw[0], abs=1e-9)
    assert rate == pytest.approx(0.2, abs=0.02)
    assert commanded.yaw_rad - rate * dt + 0.5 * ((yaw[0] - yaw[1]) - (yaw[1] - yaw[2])) \
        == pytest.approx(yaw[1], abs=1e-9)


def test_follow_sends_the_path_as_planned_and_a_stop_continues_it(stage):
    """A force-limited stop from the commanded state, sent with follow: the sent TCP is the
    profile (to the IK's 1e-8 m), its second differences are the profile's accelerations
    (none beyond the force budget), and a later stop() starts from what was sent."""
    _track_a_swing(stage)
    commanded = CommandedTcp(stage)
    assert commanded.update()
    limits = DecelerationLimits(CONFIG.catch)
    stop = CartesianStop(limits)
    p, v, a = commanded.position_m, commanded.velocity_mps, commanded.acceleration_mps2
    stop.plan(*p, *v, *a, commanded.yaw_rad, commanded.yaw_rate_radps)
    sent = [np.array(p)]
    ticks = int(stop.duration_s / PERIOD_S) + 3
    for k in range(ticks):
        stop.sample((k + 1) * PERIOD_S)
        assert stage.follow(stop.position_m, stop.yaw_rad) == MotionStatus.TRACKING
        assert stage.validation_status == ValidationStatus.OK
        tcp = np.array(stage.model.tcp_position(stage.q_setpoint))
        np.testing.assert_allclose(tcp, stop.position_m, atol=2e-8)
        sent.append(tcp)
    sent = np.array(sent)
    accel = np.diff(sent, n=2, axis=0) / PERIOD_S ** 2
    c, s = stop.cos_yaw, stop.sin_yaw
    lateral = -s * accel[:, 0] + c * accel[:, 1]
    assert np.max(np.abs(lateral)) <= limits.a_hi[1] * (1 + 1e-3) + 1e-3
    np.testing.assert_allclose(sent[-1], stop.final_position_m, atol=2e-8)
    # At rest: a stop from the sent sequence stays where it is.
    assert stage.stop() == MotionStatus.STOPPED
    np.testing.assert_allclose(stage.model.tcp_position(stage.q_setpoint), sent[-1],
                               atol=2e-8)


def test_a_stop_after_follow_brakes_from_the_sent_motion_without_a_jump(stage):
    _track_a_swing(stage)
    commanded = CommandedTcp(stage)
    assert commanded.update()
    stop = CartesianStop(DecelerationLimits(CONFIG.catch))
    stop.plan(*commanded.position_m, *commanded.velocity_mps, *commanded.acceleration_mps2,
              commanded.yaw_rad, commanded.yaw_rate_radps)
    q = []
    for k in range(5):
        stop.sample((k + 1) * PERIOD_S)
        stage.follow(stop.position_m, stop.yaw_rad)
        q.append(stage.q_setpoint.copy())
    increment = q[-1] - q[-2]
    assert np.linalg.norm(increment) / PERIOD_S > 0.05    # still moving when the stop takes over
    stage.stop()
    assert stage.validation_status == ValidationStatus.OK
    # The brake continues the sent increments: it changes each by at most the acceleration
    # limit in one cycle (from a wrong history it would jump, or start from rest).
    change = (stage.q_setpoint - q[-1]) - increment
    assert np.all(np.abs(change) <= stage.limits.acceleration_radps2 * PERIOD_S ** 2 * 1.01)
    assert np.all((stage.q_setpoint - q[-1]) * increment >= 0.0)


def test_follow_keeps_the_sent_tilt_of_the_gripper(stage):
    """Ruckig smooths in joint space, so the sent TCP is slightly off level; follow turns the
    sent orientation to the new yaw instead of levelling it in one cycle (a joint step the last
    check refused: INCREMENT_CHANGE, 22 of 40 paper runs aborted at the hold)."""
    tilted = stage.ik.solve(CENTER, rotation_from_euler(0.004, -0.003, 0.1), stage.q_ik)
    stage.reset(tilted.q_rad.copy())
    before = euler_from_rotation(stage.model.fk(stage.q_setpoint)[1].copy())
    assert stage.follow(CENTER + (0.0, 0.0001, 0.0), 0.1002) == MotionStatus.TRACKING
    assert stage.validation_status == ValidationStatus.OK
    position, rotation = stage.model.fk(stage.q_setpoint)
    after = euler_from_rotation(rotation.copy())
    np.testing.assert_allclose(after[:2], before[:2], atol=1e-8)
    assert after[2] == pytest.approx(0.1002, abs=1e-8)
    np.testing.assert_allclose(position, CENTER + (0.0, 0.0001, 0.0), atol=2e-8)



def test_the_joint_map_inverts_the_jacobian_and_gives_the_velocity_term(stage):
    """`joint_map()` at the commanded state: J^-1 inverts the TCP Jacobian (station-aligned,
    by central differences of the FK), and the velocity term is -J^-1 Jdot qdot (Jdot qdot
    by central differences of J along the joint velocity): the joint accelerations of a TCP
    acceleration a are J^-1 a + b (what the held stop is fitted with)."""
    import pinocchio as pin
    _track_a_swing(stage)
    commanded = CommandedTcp(stage)
    assert commanded.joint_map() is False          # before update(): nothing to map
    assert commanded.update() and commanded.joint_map()
    validator = stage.validator
    q = np.array(validator.q_out)
    qd = np.array(validator.velocity_radps)
    assert np.linalg.norm(qd) > 0.05
    model, data, frame = stage.model.model, stage.model.model.createData(), \
        stage.model.tcp_frame_id

    def jacobian(qq):
        return pin.computeFrameJacobian(model, data, qq, frame, pin.LOCAL_WORLD_ALIGNED).copy()

    np.testing.assert_allclose(commanded.inverse_jacobian @ jacobian(q), np.eye(6), atol=1e-9)
    h = 1e-5
    jdot_qd = (jacobian(q + h * qd) - jacobian(q - h * qd)) @ qd / (2.0 * h)
    np.testing.assert_allclose(commanded.joint_bias_radps2,
                               -commanded.inverse_jacobian @ jdot_qd, rtol=1e-4, atol=1e-8)
    assert np.abs(commanded.joint_bias_radps2).max() > 5e-5    # a real velocity term
    np.testing.assert_array_equal(commanded.held_acceleration_radps2,
                                  np.minimum(CONFIG.robot.held_max_acceleration_radps2,
                                             stage.limits.acceleration_radps2))
