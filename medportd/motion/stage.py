"""The motion stage of one tick: IK -> joint-space target state -> Ruckig -> validation.

`MotionStage.track(...)` takes the (predicted) catch pose of the TCP with its velocity and
acceleration in the station frame, solves IK warm-started from the last solution, maps the
velocity and acceleration to joint space, runs one Ruckig cycle and validates the result.
`MotionStage.stop()` runs one cycle of the jerk-limited stop instead. Either way `q_setpoint`
is the value to write (already validated: on any violation it is the validator's hold).

Ruckig knows the joint limits but not T: catching up with a moving target near a face of T,
its time-optimal plan can carry the TCP toward the face faster than a stop from there could
end inside T + margin, and the last check would refuse it (the refusal aborts the catch). So
`track` asks the last check first (`SetpointValidator.check`, the same stopping model): when
Ruckig's step breaks a stopping bound (OUTSIDE_TASK_SPACE or OUT_OF_RANGE, the joint range
with the stopping distance), the stage proposes the brake's step instead
(`JerkLimitedBrake`, the one planner of stops: exactly the sample a refusal would send as the
hold), the last check validates that, and Ruckig continues from it next tick (status
BRAKING, counted in `braking_count`). The last check is not weakened: every sent setpoint is
still one it passed, or its hold. Only when the brake's step itself is refused (its stop
pokes out further than the last sent one's), or the arm is at rest (the brake's step is to
stay: braking would stall the arm for good), is the setpoint refused. The other refusals
(INCREMENT, INCREMENT_CHANGE, JERK, NOT_FINITE) mean Ruckig broke its own limits: they are
never braked around.

After a refused setpoint the smoother is re-synchronised to what was actually sent, so that
its next outputs continue the sent sequence (jerk-limited). If IK fails (any status but OK or
NEAR_SINGULAR) the stage stops instead of tracking; the catch state machine decides whether
that aborts. Everything is preallocated in `__init__`.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from medportd.config import Config
from medportd.frames import euler_from_rotation, rotation_from_euler_into
from medportd.motion.brake import JerkLimitedBrake
from medportd.motion.differential import DifferentialMap
from medportd.motion.ik import IkSolver, IkStatus
from medportd.motion.limits import SetpointValidator, ValidationStatus, motion_limits
from medportd.motion.model import Hc10dtpModel
from medportd.motion.smoothing import JointSmoother, SmootherStatus


class MotionStatus(enum.IntEnum):
    TRACKING = 0     # IK ok, Ruckig tracking, setpoint valid
    STOPPING = 1     # a stop is in progress (asked for, or after an IK failure)
    STOPPED = 2      # at rest
    IK_FAILED = 3    # IK did not give a usable solution: a stop cycle was taken
    HOLD = 4         # the validator refused the setpoint: its jerk-limited hold was sent
    BRAKING = 5      # Ruckig's step would break a stopping bound: the brake's step was sent


# Enum members as module constants: an Enum attribute lookup costs ~0.2 us, which the
# tick pays a dozen times.
_MOTION_BRAKING = MotionStatus.BRAKING
_MOTION_HOLD = MotionStatus.HOLD
_MOTION_IK_FAILED = MotionStatus.IK_FAILED
_MOTION_STOPPED = MotionStatus.STOPPED
_MOTION_STOPPING = MotionStatus.STOPPING
_MOTION_TRACKING = MotionStatus.TRACKING
_IK_NEAR_SINGULAR = IkStatus.NEAR_SINGULAR
_IK_OK = IkStatus.OK
_IK_NOT_CONVERGED = IkStatus.NOT_CONVERGED
_SMOOTHER_REACHED = SmootherStatus.REACHED
_SMOOTHER_STOPPED = SmootherStatus.STOPPED
_SMOOTHER_TRACKING = SmootherStatus.TRACKING
_VALIDATION_OK = ValidationStatus.OK
_VALIDATION_OUT_OF_RANGE = ValidationStatus.OUT_OF_RANGE
_VALIDATION_OUTSIDE_TASK_SPACE = ValidationStatus.OUTSIDE_TASK_SPACE
# `follow` solves the IK this tightly: a path sent as it is carries the IK's residual into its
# second differences (the tracking tolerance, 0.1 mm, would be up to 12 m/s^2 at 4 ms; 1e-8 m
# is 1e-3 m/s^2). Newton converges quadratically from the last solution: one or two steps.
FOLLOW_TOLERANCE = 1e-8


class MotionStage:
    """IK + smoothing + validation for the HC10DT P TCP (station frame, SI units).

    Attributes after each call: `q_setpoint` (what to write), `status`, `ik_status`,
    `smoother_status`, `validation_status`, `ik_condition`; `braking_count` counts the ticks
    whose Ruckig step was replaced by the brake's (module docstring). Never raises on bad
    numbers."""

    def __init__(self, config: Config, synchronization: str = "time"):
        robot = config.robot
        self.model = Hc10dtpModel(robot, config.frames.station_from_base)
        self.limits = motion_limits(robot)
        self.ik = IkSolver(self.model, robot)
        self.follow_ik = IkSolver(self.model, robot, dataclasses.replace(
            robot.ik, position_tolerance_m=FOLLOW_TOLERANCE,
            rotation_tolerance_rad=FOLLOW_TOLERANCE))
        self.differential = DifferentialMap(self.ik)
        self.smoother = JointSmoother(self.limits, robot.config_lower_rad, robot.config_upper_rad,
                                      synchronization=synchronization,
                                      horizon_s=robot.tracking_horizon_s)
        self.validator = SetpointValidator(robot, config.catch.task_space, self.model,
                                           self.limits)
        # The joint acceleration limits while the gripper holds the aircraft, the last check's
        # (the state machine plans the held stop within them through `CommandedTcp.joint_map`).
        self.held_acceleration_radps2 = self.validator.held_limits.acceleration_radps2
        self.q_setpoint = self.validator.q_out
        self.q_ik = np.zeros(6)
        self.status = _MOTION_STOPPED
        self.ik_status = _IK_OK
        self.smoother_status = _SMOOTHER_STOPPED
        self.validation_status = _VALIDATION_OK
        self.ik_condition = float("nan")
        self.braking_count = 0
        self._zero3 = np.zeros(3)
        self._follow_rotation = np.eye(3)
        dt = self.limits.cycle_s
        # `follow` brakes the gripper's tilt (which the smoother left moving) to rest within
        # robot.follow_tilt_accel_radps2 and follow_tilt_jerk_radps3.
        self.tilt_acceleration_radps2 = robot.follow_tilt_accel_radps2
        self._tilt_brake = JerkLimitedBrake.from_steps(
            [robot.follow_tilt_accel_radps2 * dt * dt] * 6,
            [robot.follow_tilt_jerk_radps3 * dt ** 3] * 6)
        self._tilt = ([0.0] * 6, [0.0] * 6, [0.0] * 6)
        self._following = False
        self._q_tilt = np.zeros(6)
        self._euler = np.zeros(3)

    def carry(self, carrying: bool) -> None:
        """The gripper holds the aircraft (True) or not (the station calls it every tick): the
        last check judges joint accelerations against `robot.held_max_acceleration_radps2`
        and every stop (the validator's hold, `stop()`) brakes within them
        (`SetpointValidator.carry`)."""
        self.validator.carry(carrying)
        self.smoother.brake = self.validator.brake

    def reset(self, q_rad) -> None:
        """Start at rest from the robot's commanded joint position (call at arm time)."""
        self.q_ik[:] = q_rad
        self.smoother.reset(q_rad)
        self.validator.reset(q_rad)
        self.status = _MOTION_STOPPED
        self._following = False

    def track(self, position_m, yaw_rad: float, velocity_mps=None, yaw_rate_radps: float = 0.0,
              acceleration_mps2=None, yaw_acceleration_radps2: float = 0.0,
              intercept: bool = True) -> MotionStatus:
        """One tick toward the TCP target. Leave `velocity_mps` None to give Ruckig a zero target
        velocity, `acceleration_mps2` None for a zero target acceleration. `intercept`: let the
        smoother lengthen its horizon to intercept a moving target it cannot reach within it
        (`JointSmoother.update`; for a target that moves on as extrapolated, e.g. the aircraft,
        not for a profile that comes to rest)."""
        self._following = False
        result = self.ik.solve_yaw(position_m, yaw_rad, self.q_ik)
        status = self.ik_status = result.status
        self.ik_condition = result.condition
        if status is not _IK_OK and status is not _IK_NEAR_SINGULAR:
            if status is _IK_NOT_CONVERGED:
                # A target far from the last solution (the first target after arming) takes
                # more than one tick's iterations: go on from where this tick's ended.
                self.q_ik[:] = result.q_rad
            return self._stop_for_ik()
        self.q_ik[:] = result.q_rad
        if velocity_mps is None:
            qd, qdd = self.differential.map(self._zero3, 0.0)
        else:
            qd, qdd = self.differential.map(velocity_mps, yaw_rate_radps, acceleration_mps2,
                                            yaw_acceleration_radps2)
        self.smoother_status = self.smoother.update(result.q_rad, qd, qdd, intercept)
        if self._validate_or_brake():
            return self.status
        if self.status != _MOTION_HOLD:
            self.status = _MOTION_TRACKING \
                if self.smoother_status in (_SMOOTHER_TRACKING, _SMOOTHER_REACHED) \
                else _MOTION_STOPPING
        return self.status

    def follow(self, position_m, yaw_rad: float) -> MotionStatus:
        """One tick of a TCP path that is already jerk-limited, sent as it is: IK (to
        `FOLLOW_TOLERANCE`, warm-started from the last solution; position and yaw as given,
        roll and pitch continuing the sent sequence's, braked to rest), no smoothing, then the
        last check. For the catch's stop of the held aircraft, whose accelerations are the
        force on the fuselage: re-planned through Ruckig's horizon (which extrapolates a target
        at constant acceleration, while the profile's jerk segments change it) they came out
        up to ~7 m/s^2 off the profile's 4 m/s^2 lateral (tests/test_catching_motion_loop.py).
        The path must start from the commanded state (`motion.commanded.CommandedTcp`); after
        it `track()` or `stop()` continue from what was sent."""
        # The gripper's tilt (roll, pitch) continues from the sent sequence and is braked to
        # rest, not levelled: Ruckig smooths in joint space, so the sent TCP is off level by
        # ~1e-3 rad and its tilt still moves (seed 8 of the paper campaign: -21 rad/s^2 of
        # pitch); levelling or freezing it in one cycle is a joint step or jerk the last check
        # refuses (INCREMENT_CHANGE / JERK: 22 of 40 paper runs aborted at the hold so).
        if not self._following:
            self._start_tilt()
        t1, t2, t3 = self._tilt
        nxt = self._tilt_brake.next(t1, t2, t3)
        self._tilt = (nxt, t1, t2)
        rotation = self._follow_rotation
        rotation_from_euler_into(nxt[0], nxt[1], yaw_rad, rotation)
        result = self.follow_ik.solve(position_m, rotation, self.q_ik)
        status = self.ik_status = result.status
        self.ik_condition = result.condition
        if status is not _IK_OK and status is not _IK_NEAR_SINGULAR:
            return self._stop_for_ik()
        self.q_ik[:] = result.q_rad
        self.smoother_status = self.smoother.take(result.q_rad)
        self._validate()
        if self.status == _MOTION_HOLD:
            self._following = False      # the hold was sent: the tilt restarts from it
        return self.status

    def _stop_for_ik(self) -> MotionStatus:
        """IK gave no usable solution: a stop cycle instead (IK_FAILED unless it was held)."""
        self._following = False
        self.smoother_status = self.smoother.stop()
        self._validate()
        if self.status != _MOTION_HOLD:
            self.status = _MOTION_IK_FAILED
        return self.status

    def _start_tilt(self) -> None:
        """The gripper's roll and pitch at the last three sent setpoints (newest first), in
        the brake's six-axis lists (the other four stay 0)."""
        validator = self.validator
        sent = JerkLimitedBrake.history(validator.q_out, validator.velocity_radps,
                                        validator.acceleration_radps2, self.limits.cycle_s)
        tilt = []
        for q in sent:
            self._q_tilt[:] = q
            euler_from_rotation(self.model.fk(self._q_tilt)[1], self._euler)
            tilt.append([self._euler.item(0), self._euler.item(1), 0.0, 0.0, 0.0, 0.0])
        self._tilt = tuple(tilt)
        self._following = True

    def stop(self) -> MotionStatus:
        """One tick of the jerk-limited stop."""
        self._following = False
        self.smoother_status = self.smoother.stop()
        self._validate()
        if self.status != _MOTION_HOLD:
            self.status = _MOTION_STOPPED if self.smoother_status == _SMOOTHER_STOPPED \
                else _MOTION_STOPPING
        return self.status

    def _validate_or_brake(self) -> bool:
        """Validate Ruckig's step, or the brake's step when Ruckig's breaks a stopping bound
        (module docstring). True when the brake's step was sent (status BRAKING)."""
        validator = self.validator
        smoother = self.smoother
        status = validator.check(smoother.q_setpoint)
        if (status is not _VALIDATION_OUTSIDE_TASK_SPACE
                and status is not _VALIDATION_OUT_OF_RANGE) or validator.at_rest:
            # At rest the brake's step is to stay: braking would stall the arm for good
            # instead of reporting that the planner asks for what the check refuses.
            self._send(status)
            return False
        # The brake's step from what was sent (the smoother's history already holds
        # Ruckig's refused step): if the last check refuses that too, it is the hold anyway.
        self._send(validator.check(validator.brake_sample()))
        if self.status == _MOTION_HOLD:
            return False
        smoother.reset(validator.q_out, validator.velocity_radps, validator.acceleration_radps2)
        self.smoother_status = smoother.status
        self.braking_count += 1
        self.status = _MOTION_BRAKING
        return True

    def _validate(self) -> None:
        self._send(self.validator.check(self.smoother.q_setpoint))

    def _send(self, status) -> None:
        validator = self.validator
        self.validation_status = validator.send(status)
        if self.validation_status != _VALIDATION_OK:
            self.smoother.reset(validator.q_out, validator.velocity_radps,
                                validator.acceleration_radps2)
            self.status = _MOTION_HOLD
        else:
            self.status = _MOTION_TRACKING
