"""Interim: the catch state machine's interface (BRIEF, `medportd/catching/phases.py`) with a
minimal behaviour, so the station can be wired and tested before engineer "catching" lands the
real one. Delete this module when `medportd.catching.phases` exists (station.py imports that
first).

Behaviour (a subset of the real table): DISARMED -arm-> ARMED (TCP to P_T0: the catch position
clamped into T, below the aircraft) -catch position in T-> SYNC (TCP follows the catch position
`SYNC_OFFSET_M` below, yaw tracked) -left T-> ARMED; ABORT (jerk-limited stop, then back to
ARMED once at rest) on a request or tracking lost longer than `MAX_TRACKING_GAP_S`; FAULT on a
robot fault (stop; a new arm clears it). No CAPTURE: F_t is NaN.
"""

from __future__ import annotations

import enum
import math

import numpy as np

SYNC_OFFSET_M = 0.10
MAX_TRACKING_GAP_S = 0.308
REST_SPEED_MPS = 0.005
REST_TICKS = 10
INSET_M = 0.1             # P_T0 stays this far inside T


class Phase(enum.IntEnum):
    DISARMED = 0
    ARMED = 1
    SYNC = 2
    CAPTURE = 3
    DECELERATE = 4
    HOLD = 5
    ABORT = 6
    FAULT = 7


class MotionRequest(enum.IntEnum):
    IDLE = 0
    TRACK = 1
    STOP = 2


class GripperRequest(enum.IntEnum):
    NONE = 0
    OPEN = 1
    CLOSE = 2


class CatchInputs:
    def __init__(self):
        self.now_s = 0.0
        self.estimate_valid = False
        self.catch_position_m = np.full(3, math.nan)
        self.catch_velocity_mps = np.zeros(3)
        self.catch_acceleration_mps2 = np.zeros(3)
        self.catch_position_cov = np.zeros((3, 3))
        self.yaw_rad = self.yaw_rate_radps = self.roll_rad = self.pitch_rad = 0.0
        self.attitude_sigma_rad = np.zeros(3)
        self.tracking_age_s = math.inf
        self.qtm_measuring = False
        self.tcp_position_m = np.full(3, math.nan)
        self.tcp_velocity_mps = np.zeros(3)
        self.tcp_yaw_rad = 0.0
        self.not_ready: str | None = "starting"
        self.robot_fault: str | None = None
        self.gripper_fault: str | None = None
        self.gripper_holding = False
        self.jaw_position = 1.0
        self.ik_failed = False
        self.setpoint_refused = False
        self.overrun_streak = 0


class CatchCommand:
    def __init__(self):
        self.motion = MotionRequest.IDLE
        self.target_position_m = np.zeros(3)
        self.target_velocity_mps = np.zeros(3)
        self.target_acceleration_mps2 = np.zeros(3)
        self.target_yaw_rad = 0.0
        self.target_yaw_rate_radps = 0.0
        self.feed_forward = False
        self.gripper = GripperRequest.NONE


class CatchStateMachine:
    def __init__(self, catch_config, task_space=None):
        ts = catch_config.task_space
        self._lo = np.array([ts.x_m[0], ts.y_m[0], ts.z_m[0]])
        self._hi = np.array([ts.x_m[1], ts.y_m[1], ts.z_m[1]])
        self.phase = Phase.DISARMED
        self.f_t = math.nan
        self.abort_reason: str | None = None
        self.last_fault: tuple[float, str] | None = None
        self.command = CatchCommand()
        self._pending_abort: str | None = None
        self._rest = 0

    def arm(self, inputs) -> str | None:
        if self.phase not in (Phase.DISARMED, Phase.FAULT):
            return f"refused: already {self.phase.name}"
        if inputs.not_ready is not None:
            return f"refused: {inputs.not_ready}"
        if inputs.robot_fault is not None:
            return f"refused: {inputs.robot_fault}"
        self.phase = Phase.ARMED
        self.abort_reason = None
        self.last_fault = None
        return None

    def request_abort(self, reason: str) -> None:
        self._pending_abort = reason

    def _abort(self, inputs, reason: str, phase=Phase.ABORT) -> None:
        self.abort_reason = reason
        self.last_fault = (inputs.now_s, reason)
        self.phase = phase
        self._rest = 0

    def step(self, inputs) -> CatchCommand:
        cmd = self.command
        cmd.gripper = GripperRequest.NONE
        reason, self._pending_abort = self._pending_abort, None
        phase = self.phase
        if phase != Phase.DISARMED and phase != Phase.FAULT:
            if inputs.robot_fault is not None:
                self._abort(inputs, inputs.robot_fault, Phase.FAULT)
            elif reason is not None:
                self._abort(inputs, reason)
            elif phase in (Phase.ARMED, Phase.SYNC) and \
                    inputs.tracking_age_s > MAX_TRACKING_GAP_S:
                self._abort(inputs, "tracking lost")
            elif inputs.ik_failed and phase == Phase.SYNC:
                self._abort(inputs, "IK failure")
        phase = self.phase
        p = inputs.catch_position_m
        if phase == Phase.DISARMED:
            cmd.motion = MotionRequest.IDLE
            return cmd
        if phase == Phase.FAULT or phase == Phase.ABORT:
            cmd.motion = MotionRequest.STOP
            if phase == Phase.ABORT:
                speed = float(np.linalg.norm(inputs.tcp_velocity_mps))
                self._rest = self._rest + 1 if speed < REST_SPEED_MPS else 0
                if self._rest >= REST_TICKS:
                    self.phase = Phase.ARMED
            return cmd
        inside = inputs.estimate_valid and bool(np.all(p >= self._lo) and np.all(p <= self._hi))
        if phase == Phase.ARMED and inside:
            self.phase = phase = Phase.SYNC
        elif phase == Phase.SYNC and not inside:
            self.phase = phase = Phase.ARMED
        cmd.motion = MotionRequest.TRACK
        target = cmd.target_position_m
        if phase == Phase.SYNC:
            target[:] = p
            target[2] -= SYNC_OFFSET_M
            cmd.target_velocity_mps[:] = inputs.catch_velocity_mps
            cmd.target_acceleration_mps2[:] = inputs.catch_acceleration_mps2
            cmd.target_yaw_rad = inputs.yaw_rad
            cmd.target_yaw_rate_radps = inputs.yaw_rate_radps
            cmd.feed_forward = True
        else:
            if inputs.estimate_valid and math.isfinite(float(p[0] + p[1] + p[2])):
                np.clip(p, self._lo + INSET_M, self._hi - INSET_M, out=target)
            else:
                target[:] = 0.5 * (self._lo + self._hi)
            target[2] = self._lo[2] + INSET_M
            cmd.target_velocity_mps[:] = 0.0
            cmd.target_acceleration_mps2[:] = 0.0
            cmd.target_yaw_rad = inputs.yaw_rad if inputs.estimate_valid else 0.0
            cmd.target_yaw_rate_radps = 0.0
            cmd.feed_forward = False
        return cmd
