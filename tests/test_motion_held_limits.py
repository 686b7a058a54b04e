"""The last check while the gripper holds the aircraft: joint accelerations are judged against
`robot.held_max_acceleration_radps2` (the servo's torque limit with the aircraft as payload),
a sequence already beyond them may only ramp back, and every stop brakes within them."""

from __future__ import annotations

import numpy as np
import pytest

from medportd.config import Config
from medportd.motion.limits import SetpointValidator, ValidationStatus, motion_limits
from medportd.motion.stage import MotionStage, MotionStatus

CONFIG = Config()
LIMITS = motion_limits(CONFIG.robot)
DT = LIMITS.cycle_s
HELD = np.array(CONFIG.robot.held_max_acceleration_radps2)


def test_the_held_limits_are_below_the_free_ones_and_from_the_payload_model():
    """92 % of the simulated servo's limit with 2 + 7.5 kg (as the free limits are 92 % of it
    with the gripper's 2 kg), and below the free limits on every joint."""
    from medportd.sim.yrc_servo import payload_acceleration_radps2
    sim = CONFIG.sim.robot
    loaded = payload_acceleration_radps2(sim.payload_kg + CONFIG.catch.aircraft_mass_kg,
                                         sim.servo_acceleration_radps2,
                                         sim.servo_rated_payload_acceleration_radps2,
                                         sim.rated_payload_kg)
    np.testing.assert_allclose(HELD, 0.92 * np.array(loaded), rtol=0.01)
    assert np.all(HELD < np.array(CONFIG.robot.max_acceleration_radps2))


def _accelerate(validator, q0, accelerations, joint=0):
    """Send (validate) setpoints from rest at q0 whose second difference on `joint` is each of
    `accelerations` [rad/s^2] in turn; returns the statuses."""
    statuses = []
    for a in accelerations:
        q = np.array(validator.q_out)
        previous = np.array(validator._q2)
        candidate = 2.0 * q - previous
        candidate[joint] += a * DT * DT
        statuses.append(validator.validate(candidate))
    return statuses


def test_carrying_a_growing_acceleration_beyond_the_held_limit_is_refused(model, q_center):
    """Changed behaviour: 9 rad/s^2 on S is inside the free limit (10) and was sent while the
    aircraft was held; carrying, it is refused (ACCELERATION) and the hold is sent."""
    free = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, model, LIMITS)
    held = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, model, LIMITS)
    for validator in (free, held):
        validator.reset(q_center)
    held.carry(True)
    assert _accelerate(free, q_center, [3.0, 6.0, 9.0]) == [ValidationStatus.OK] * 3
    statuses = _accelerate(held, q_center, [3.0, 6.0, 9.0])
    assert statuses == [ValidationStatus.OK, ValidationStatus.OK, ValidationStatus.ACCELERATION]
    assert held.counts[ValidationStatus.ACCELERATION] == 1 and held.holding
    # The hold brakes within the held limits.
    second = (held.q_out - 2.0 * np.array(held._q2) + np.array(held._q3)) / (DT * DT)
    assert np.all(np.abs(second) <= HELD + 1e-6)


def test_carrying_an_acceleration_beyond_the_held_limit_may_ramp_back_but_not_grow(
        model, q_center):
    """At the hold the commanded sequence was planned with the gripper's limits: it may be
    beyond the held ones. Ramping back is sent; growing again is refused."""
    validator = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, model, LIMITS)
    validator.reset(q_center)
    assert _accelerate(validator, q_center, [4.5, 9.0, 9.0]) == [ValidationStatus.OK] * 3
    validator.carry(True)
    assert _accelerate(validator, q_center, [8.5, 8.0]) == [ValidationStatus.OK] * 2
    assert _accelerate(validator, q_center, [8.2]) == [ValidationStatus.ACCELERATION]
    validator.carry(False)            # released: the free limits again
    validator.reset(q_center)
    assert _accelerate(validator, q_center, [4.5, 9.0, 9.5]) == [ValidationStatus.OK] * 3


@pytest.mark.parametrize("a0", [9.0, -9.5, 6.0])
def test_carrying_the_stop_is_never_refused_and_brakes_within_the_held_limits(q_center, a0):
    """The motion stage's stop (abort while holding) from a sequence accelerating at `a0` on S
    and 0.6 a0 on L (beyond or inside the held limits): every sample passes the last check,
    the accelerations never grow beyond the held limits, and the arm comes to rest."""
    stage = MotionStage(CONFIG)
    stage.reset(q_center)
    validator = stage.validator
    for _ in range(3):
        q = np.array(validator.q_out)
        candidate = 2.0 * q - np.array(validator._q2)
        candidate[0] += a0 * DT * DT
        candidate[1] += 0.6 * a0 * DT * DT
        assert validator.validate(candidate) == ValidationStatus.OK
    stage.smoother.reset(validator.q_out, validator.velocity_radps, validator.acceleration_radps2)
    stage.carry(True)
    assert stage.smoother.brake is validator.held_brake
    last = np.abs(validator.acceleration_radps2)
    for _ in range(300):
        status = stage.stop()
        assert stage.validation_status == ValidationStatus.OK, stage.validation_status
        second = np.abs(validator.acceleration_radps2)
        assert np.all((second <= HELD + 1e-6) | (second <= last + 1e-9))
        last = second
        if status == MotionStatus.STOPPED:
            break
    assert status == MotionStatus.STOPPED
    assert validator.counts.sum() == 0


def test_the_follow_tilt_brake_takes_its_limits_from_the_config():
    """`robot.follow_tilt_accel_radps2` / `follow_tilt_jerk_radps3` (were constants of
    motion.stage): the brake of the gripper's roll and pitch in `follow` uses them."""
    import dataclasses
    robot = dataclasses.replace(CONFIG.robot, follow_tilt_accel_radps2=2.0,
                                follow_tilt_jerk_radps3=200.0)
    stage = MotionStage(dataclasses.replace(CONFIG, robot=robot))
    assert stage._tilt_brake.acc_step == pytest.approx([2.0 * DT * DT] * 6)
    assert stage._tilt_brake.jerk_step == pytest.approx([200.0 * DT ** 3] * 6)
