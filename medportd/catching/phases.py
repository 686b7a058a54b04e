"""The catch phase state machine (source paper §2.2; DESIGN.md §2).

Pure logic: the station fills a preallocated `CatchInputs` every tick and calls
`CatchStateMachine.step(inputs)`, which returns the preallocated `CatchCommand`. No devices, no
I/O, no allocation in steady state. Times are `inputs.now_s` [s]; positions in the station
frame [m]; the TCP target is what the motion stage should track (its target reaches the TCP
one `catch.robot_latency_s` later, which is why the catch inputs are predicted that far ahead).

Transition table (first matching row wins; "armed" = ARMED, SYNC, CAPTURE, DECELERATE, HOLD;
"in T": the TCP target that goes with the aircraft inside T, see task_space.py):

| from | condition | to | reason (abort_reason / last_fault) |
|---|---|---|---|
| DISARMED, FAULT | `arm()`: `not_ready` None, QTM measuring, no robot or gripper fault, jaws open | ARMED | (clears abort_reason and last_fault) |
| armed, ABORT | `robot_fault` set (link fault, stall streak, DEMO_MODE, protective stop, alarm) | FAULT | "robot fault: <robot_fault>" |
| armed | `gripper_fault` set | ABORT | "gripper fault: <gripper_fault>" |
| armed | `overrun_streak` >= `catch.max_overrun_streak` | ABORT | "overrun streak of N ticks" |
| armed | `request_abort(reason)` (medportctl abort) | ABORT | reason, verbatim |
| ARMED, SYNC, CAPTURE, DECELERATE | `ik_failed` | ABORT | "IK failed" |
| ARMED, SYNC, CAPTURE, DECELERATE | `setpoint_refused` | ABORT | "setpoint refused by the last check" |
| SYNC, CAPTURE | QTM not measuring | ABORT | "QTM not measuring" |
| SYNC, CAPTURE | no valid estimate, or `tracking_age_s` > `catch.max_tracking_gap_s` | ABORT | "tracking lost longer than 0.308 s" |
| CAPTURE | the CAPTURE target (catch point - the rise profile's offset) outside T (vertically: by more than `capture_z_slack_m`) | ABORT | "aircraft left the task space during capture" |
| CAPTURE | jaws past `jaws_missed_position` without holding, or no hold by contact + `grip_confirm_s` | ABORT | "jaws closed without holding the aircraft" |
| CAPTURE | at the planned close moment F_t < `f_t_close_threshold` for longer than `close_wait_s` | ABORT | "capture window lost: F_t below the close threshold" |
| DECELERATE, HOLD | the gripper stops reporting holding (after it reported it) | ABORT | "gripper lost its hold on the aircraft" |
| DECELERATE, HOLD | (`decel_at_contact`, no hold yet) as CAPTURE's jaws check | ABORT | "jaws closed without holding the aircraft" |
| ARMED | estimate valid, tracking fresh, QTM measuring, SYNC target in T, the approach gap closed and the offset settled for a latency, and the TCP converged on it (horizontal tracking error <= `sync_entry_error_m` for `SYNC_ENTRY_TICKS` = 5 ticks) | SYNC | |
| SYNC | SYNC target outside T | ARMED (escaping below the aircraft: `_step_escape`) | (not an abort: wait for it again) |
| SYNC | F_t >= `f_t_threshold` for `f_t_hold_ticks` consecutive ticks, and SYNC lasted `min_sync_s` | CAPTURE | |
| CAPTURE | the gripper reports holding (`decel_at_contact`: one latency before the planned contact) | DECELERATE | |
| DECELERATE | the force-limited profile has reached rest | HOLD | |
| ABORT | stopped (>= latency + 20 ms in STOP, TCP speed < `rest_speed_mps`) and holding | DISARMED | (a held aircraft stays where it stopped) |
| ABORT | stopped, nothing held | ABORT (retreat) | |
| ABORT (retreat) | retreat profile done and TCP within `retreat_tolerance_m` of P_T0, or 2 s later | DISARMED | |
| ABORT (retreat) | `ik_failed` or `setpoint_refused` | ABORT (stop), then DISARMED at rest | |

What each phase commands (`CatchCommand`):

- DISARMED: motion IDLE (hold where the robot is), nothing else; F_t is still computed.
- ARMED: TRACK toward P_T0, the waiting point (`task_space.TaskSpace.entry_point`: the catch
  point predicted forward along its velocity into T, less `sync_offset_m` below the lower of
  that entry point and the catch point now), or `wait_position_m` while there is no fresh
  estimate; the target moves toward it at most at `wait_speed_mps` (from the TCP at arm), with
  zero target velocity (feed_forward False), but is never higher than `sync_offset_m` below
  the catch point (as low as T allows), at once; yaw = the aircraft's (the gripper is
  pre-aligned) or the TCP's yaw at arm. An aircraft too low to wait under (T's floor keeps
  the jaws less than `sync_offset_m` below it): P_T0 stays where it is clear of the
  fuselage's side (`fuselage_clearance_m` across its axis), crosses out to that clearance
  beyond the fuselage's end (`fuselage_reach_m` along) or from beside it (more than
  `jaw_gap_m` across), else slides along the axis, never across it, to `wait_backoff_m` from the catch point (fully once the clearance is
  `wait_backoff_ramp_m` short; as far as T allows): open jaws never wait beside the fuselage
  at its height (the simulated station's strikes before SYNC; `_back_off`). That geometry is
  the moving fuselage's: between the jaws the target moves across with the aircraft (its
  velocity across the axis fed forward) and centres it; beside it, while the aircraft closes
  in, it moves with it and the clearance grows by the closing speed x `backoff_lookahead_s`;
  beyond the fuselage's end counts once the TCP is too; a sinking aircraft counts as low
  where it will be `backoff_lookahead_s` ahead. Once the SYNC target
  is in T, ARMED shadows the aircraft: it commands what SYNC would (below), with two
  differences: the gap from where the target waited to the follow target closes at
  `approach_speed_mps` relative to the aircraft (not a step of up to T's size, which the last
  check refuses), and the offset below the catch point deepens at once but rises at most at
  `approach_speed_mps` (the approach offset counting the TCP's horizontal distance from the
  aircraft too). SYNC starts only when the gap is closed, the offset settled and the TCP has
  converged, so SYNC begins with a small error instead of the catch-up from P_T0 (which the
  simulated station measured at ~235 mm p99 in x). When the follow target leaves T through a
  side face or the ceiling (SYNC falls back, or shadowing ends) ARMED *escapes* below the
  aircraft before it waits: it follows it as SYNC does (feed-forward, its vertical motion
  included), the offset deepening from where it was at `escape_speed_mps` to `sync_offset_m` +
  `approach_offset_m` (no deeper than `wait_inset_m` above T's floor), the target standing
  still across a face it is pinned on, until the aircraft is `fuselage_clearance_m` across
  from the gripper's axis, back in T (shadowing), low (lower than floor + `sync_offset_m`, a
  sinking one `backoff_lookahead_s` ahead: the back-off's), or the estimate is stale; then the
  wait starts from the escape's last target.
  (A still wait target there was planned to at rest by the smoother, time-synchronised with
  the braking at the face: the TCP held its height while the aircraft sank past the jaws,
  `paper` seed 156, or rose, `rated` seed 8.)
- SYNC (phase 1): TRACK p_c = catch point - `sync_offset_m` z (clipped into T; deeper by up
  to `approach_offset_m` while the horizontal tracking error is above `approach_error_lo_m`,
  fully at `approach_error_hi_m`: the open jaws come in under the fuselage), target
  velocity and acceleration = the aircraft's (feed-forward; near a face of T the outward
  velocity is limited so that a stop at `wall_decel_mps2` ends inside T + the task-space
  margin, where the last check would refuse), yaw and yaw rate = the aircraft's.
- CAPTURE (phase 2): as SYNC, but the vertical offset follows a quintic (jerk-limited) profile
  over `capture_rise_s` from the current offset to the grip height (aiming at the middle of
  the Δz tolerance; its velocity and acceleration are added to the aircraft's). The TCP arrives
  one latency after the profile ends; then, if F_t for the remaining time to contact is
  >= `f_t_close_threshold`, the gripper gets CLOSE (the jaws meet the fuselage
  `gripper_latency_s` + (1 - contact) x closing time later: the contact horizon of F_t).
  In the last latency before that contact (executed on the held aircraft) the horizontal
  target's correction relative to the aircraft is limited (`_limit_final_correction`).
  CAPTURE starts only when F_t's room holds: the capture target's whole path to the contact
  inside T with a clearance growing for the unknown acceleration (`_capture_path_inside`).
- DECELERATE (phase 3): TRACK the force-limited, jerk-limited stop of
  `deceleration.CartesianStop` with `exact` (the station sends it as planned,
  `MotionStage.follow`), planned from the commanded TCP state (`inputs.commanded_tcp`; without
  one, from this tick's follow target) and within the joints' acceleration limits with the
  aircraft as payload (`commanded_tcp.joint_map()`: J^-1 there; without it, the force budget
  alone), and sampled one command cycle ahead; entered when the
  gripper reports holding, or with `catch.decel_at_contact` one latency before the planned
  contact (the hold is then confirmed in DECELERATE/HOLD).
- HOLD: TRACK (exact) the profile's rest point until the TCP is at rest there (>= latency +
  20 ms and speed < `rest_speed_mps`: an IDLE earlier would hand a still-moving sequence to the
  motion stage's joint-limited stop, a jolt on the fuselage), then IDLE; the gripper stays
  closed.
- ABORT: motion STOP (the motion stage's jerk-limited stop) until at rest; then, if nothing is
  held, TRACK a quintic retreat (peak `retreat_speed_mps`) to P_T0, then DISARMED. The gripper
  gets OPEN on entry only if nothing is held.
- FAULT: motion STOP (commanding is impossible; the station keeps holding), gripper OPEN on
  entry only if nothing is held; latched until `arm()` succeeds.

Gripper requests are edges: OPEN or CLOSE on the one tick the machine decides it, NONE
otherwise (`gripper_commanded` keeps the last one). `feed_forward` is the constructor's
`feed_forward` flag in SYNC and CAPTURE (False: the paper's direct baseline, `--method direct`,
where the station also feeds a non-predicted estimate); ARMED waiting is False (a still
target) except while its back-off moves across with a low aircraft (that velocity), and ARMED
shadowing is as SYNC; DECELERATE and the retreat are the machine's own profiles and always carry their velocity and
acceleration. `last_fault` latches (time, reason) of every abort and fault, and of a robot or
gripper fault appearing while disarmed, until the next successful `arm()`. `arm()` refusals
are, in order: "already armed (PHASE)", the station's `not_ready` verbatim (it names the
controller's not-ready condition), "QTM not measuring", "robot fault: ...", "gripper fault:
...", "gripper jaws are not open".

An abort during DECELERATE (IK failure, refused setpoint, overrun streak, medportctl abort)
hands the held aircraft to the motion stage's STOP, which keeps the joint limits but knows
nothing of the force budget on the fuselage.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from medportd.catching.deceleration import CartesianStop, DecelerationLimits
from medportd.catching.success import SuccessModel
from medportd.catching.task_space import TaskSpace
from medportd.frames import wrap_pi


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
    IDLE = 0        # hold where the robot is
    TRACK = 1       # track the target
    STOP = 2        # jerk-limited stop (the motion stage executes it)


class GripperRequest(enum.IntEnum):
    NONE = 0
    OPEN = 1
    CLOSE = 2


# Module constants: enum attribute lookups cost ~0.2 us each in the tick.
_DISARMED, _ARMED, _SYNC, _CAPTURE = Phase.DISARMED, Phase.ARMED, Phase.SYNC, Phase.CAPTURE
_DECELERATE, _HOLD, _ABORT, _FAULT = Phase.DECELERATE, Phase.HOLD, Phase.ABORT, Phase.FAULT
_IDLE, _TRACK, _STOP = MotionRequest.IDLE, MotionRequest.TRACK, MotionRequest.STOP
_NONE, _OPEN, _CLOSE = GripperRequest.NONE, GripperRequest.OPEN, GripperRequest.CLOSE

REASON_QTM_NOT_MEASURING = "QTM not measuring"
REASON_LEFT_T = "aircraft left the task space during capture"
REASON_IK_FAILED = "IK failed"
REASON_SETPOINT_REFUSED = "setpoint refused by the last check"
REASON_JAWS_MISSED = "jaws closed without holding the aircraft"
REASON_WINDOW_LOST = "capture window lost: F_t below the close threshold"
REASON_HOLD_LOST = "gripper lost its hold on the aircraft"
REASON_JAWS_NOT_OPEN = "gripper jaws are not open"
_RISE_SAMPLES = 8              # F_t's room: the rise's vertical path sampled at 9 points
SYNC_ENTRY_TICKS = 5           # ARMED -> SYNC: converged for this many consecutive ticks
JAWS_OPEN_POSITION = 0.9        # arm() needs the jaws at least this open (1 = fully open)


class CatchInputs:
    """What the station gives the state machine every tick (preallocated; station frame, SI).

    The catch_* values are the aircraft's catch point (`catch.catch_point_body_m` in the body
    frame) predicted at now + `catch.robot_latency_s`; `catch_velocity_cov` (optional, zeros
    by default) lets F_t grow the covariance to the contact time.

    `commanded_tcp` (optional, None by default): the TCP motion the robot has been commanded
    so far (the motion stage's last sent joint state), read on demand: an object whose
    `update()` returns True when it could fill `position_m`, `velocity_mps`,
    `acceleration_mps2` (station frame), `yaw_rad`, `yaw_rate_radps`,
    `yaw_acceleration_radps2` (e.g.
    `motion.commanded.CommandedTcp`). The stop of the held aircraft starts from it; None (or
    False from `update()`) starts it from this tick's follow target instead."""

    __slots__ = ("now_s", "estimate_valid", "catch_position_m", "catch_velocity_mps",
                 "catch_acceleration_mps2", "catch_position_cov", "catch_velocity_cov",
                 "yaw_rad", "yaw_rate_radps", "roll_rad", "pitch_rad", "attitude_sigma_rad",
                 "tracking_age_s", "qtm_measuring", "tcp_position_m", "tcp_velocity_mps",
                 "tcp_yaw_rad", "not_ready", "robot_fault", "gripper_fault",
                 "gripper_holding", "jaw_position", "ik_failed", "setpoint_refused",
                 "overrun_streak", "commanded_tcp")

    def __init__(self):
        self.now_s = 0.0
        self.estimate_valid = False
        self.catch_position_m = np.zeros(3)
        self.catch_velocity_mps = np.zeros(3)
        self.catch_acceleration_mps2 = np.zeros(3)
        self.catch_position_cov = np.eye(3) * 1e-4
        self.catch_velocity_cov = np.zeros((3, 3))
        self.yaw_rad = 0.0
        self.yaw_rate_radps = 0.0
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.attitude_sigma_rad = np.full(3, 1e-3)
        self.tracking_age_s = math.inf
        self.qtm_measuring = False
        self.tcp_position_m = np.zeros(3)
        self.tcp_velocity_mps = np.zeros(3)
        self.tcp_yaw_rad = 0.0
        self.not_ready: str | None = "no inputs yet"
        self.robot_fault: str | None = None
        self.gripper_fault: str | None = None
        self.gripper_holding = False
        self.jaw_position = 1.0
        self.ik_failed = False
        self.setpoint_refused = False
        self.overrun_streak = 0
        self.commanded_tcp = None


class CatchCommand:
    """What the state machine asks of the motion stage and the gripper this tick.

    `exact` (TRACK only): the target is the machine's own jerk- and force-limited stop of the
    held aircraft (DECELERATE, HOLD), to be sent as it is (`MotionStage.follow`: IK, no
    smoothing), since its accelerations are the force on the fuselage; False: smooth it."""

    __slots__ = ("motion", "target_position_m", "target_velocity_mps",
                 "target_acceleration_mps2", "target_yaw_rad", "target_yaw_rate_radps",
                 "feed_forward", "gripper", "exact")

    def __init__(self):
        self.motion = _IDLE
        self.target_position_m = np.zeros(3)
        self.target_velocity_mps = np.zeros(3)
        self.target_acceleration_mps2 = np.zeros(3)
        self.target_yaw_rad = 0.0
        self.target_yaw_rate_radps = 0.0
        self.feed_forward = False
        self.gripper = _NONE
        self.exact = False


def _quintic(tau: float):
    """Minimum-jerk blend s, ds/dtau, d2s/dtau2 at tau in [0, 1] (clamped)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    t3 = t2 * tau
    return (t3 * (10.0 - 15.0 * tau + 6.0 * t2),
            30.0 * t2 * (1.0 - tau) * (1.0 - tau),
            60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau))


class CatchStateMachine:
    """The catch phases (module docstring). Attributes read by the station and recorder:
    `phase`, `f_t`, `abort_reason`, `last_fault`, `command`, `tracking_error_m` (TCP minus the
    target it was commanded one latency ago, station frame, list of 3), `p_t0_m` (P_T0, the TCP's waiting point, list of 3), `entry_point_m`,
    `contact_horizon_s`, `gripper_commanded`, `success` (the SuccessModel with F_t's parts)."""

    def __init__(self, catch_config, task_space=None, *, period_s: float = 0.004,
                 feed_forward: bool = True):
        c = self.config = catch_config
        if task_space is None:
            task_space = TaskSpace(c.task_space)
        elif not isinstance(task_space, TaskSpace):
            task_space = TaskSpace(task_space)
        self.task_space = task_space
        self.feed_forward = bool(feed_forward)
        self.period_s = float(period_s)
        self.success = SuccessModel(c)
        self.stop = CartesianStop(DecelerationLimits(c))
        self._room_stop = CartesianStop(self.stop.limits)
        self.command = CatchCommand()
        self.phase = _DISARMED
        self.f_t = 0.0
        self.abort_reason: str | None = None
        self.last_fault: tuple[float, str] | None = None
        self.gripper_commanded = _NONE
        self.tracking_error_m = [0.0, 0.0, 0.0]
        self.yaw_error_rad = 0.0
        self.p_t0_m = list(c.wait_position_m)     # P_T0: where the TCP waits in ARMED
        self.entry_point_m = [0.0, 0.0, 0.0]       # where the catch point enters T
        self._wait_target = [0.0, 0.0, 0.0]        # the ARMED target, moving toward P_T0
        self._wait_step_m = c.wait_speed_mps * self.period_s
        self._line_cut = [0.0, 0.0]                # ARMED back-off: T's range along its line
        self._carry_mps = [0.0, 0.0]               # ARMED back-off: the target moves with this
        self._approach_step_m = c.approach_speed_mps * self.period_s
        self._escape_step_m = c.escape_speed_mps * self.period_s
        self.latency_s = c.robot_latency_s
        self.gripper_contact_s = c.gripper_latency_s + \
            (1.0 - c.gripper_contact_position) * c.gripper_closing_time_s
        self.contact_horizon_s = c.capture_rise_s + c.robot_latency_s + self.gripper_contact_s
        self.grip_aim_offset_m = c.grip_offset_m + self.success.z_aim   # TCP below catch point
        self._wall_decel = c.wall_decel_mps2
        self._room_spread = c.capture_room_accel_mps2
        self._final_accel = c.capture_final_accel_mps2
        self._final_prev = [0.0, 0.0, 0.0, 0.0]   # last target's x, y, vx, vy (final latency)
        # (t, quintic s) over the rise, for the vertical room before CAPTURE.
        self._rise_samples = [(c.capture_rise_s * k / _RISE_SAMPLES,
                               _quintic(k / _RISE_SAMPLES)[0])
                              for k in range(_RISE_SAMPLES + 1)]
        self._follow_velocity = [0.0, 0.0, 0.0]
        self._follow_acceleration = [0.0, 0.0, 0.0]
        self._reason_tracking = f"tracking lost longer than {c.max_tracking_gap_s:g} s"
        self._reason_overrun = f"overrun streak of {c.max_overrun_streak} ticks"
        # Ring of the commanded targets (x, y, z, yaw), one per tick, for the tracking error.
        self._delay_ticks = max(0, round(c.robot_latency_s / self.period_s))
        self._ring_size = self._delay_ticks + 1
        self._ring = [[0.0] * 7 for _ in range(self._ring_size)]   # x y z yaw vx vy vz
        self.velocity_error_mps = [0.0, 0.0, 0.0]
        self.contact_speed_ok = False
        self._contact_speed = c.max_contact_speed_mps
        self._ring_index = 0
        self._follow_ticks = 0       # consecutive ticks whose command followed the aircraft
        self._shadowing = False      # ARMED, following the aircraft until the TCP converges
        self._escaping = False       # ARMED, below an aircraft that left T (_step_escape)
        self._converged_ticks = 0
        self._gap = [0.0, 0.0, 0.0]     # shadowing: target at its start less the follow target
        self._gap_closed_ticks = 0
        self._shadow_offset = c.sync_offset_m   # shadowing: the offset below the catch point
        self._escape_offset = c.sync_offset_m   # escaping: the offset below the catch point
        self._point = [0.0, 0.0, 0.0]
        self._target = [0.0, 0.0, 0.0]
        self._last_robot_fault: str | None = None
        self._last_gripper_fault: str | None = None
        self._abort_request: str | None = None
        self._hold_count = 0
        self._t_phase = 0.0
        self._offset_m = c.sync_offset_m      # current vertical offset of the target below
        self._offset_start_m = c.sync_offset_m
        self._capture_t0 = 0.0
        self._close_at_s = 0.0
        self._closed_at_s = -1.0
        self._decel_t0 = 0.0
        self._held = False                    # DECELERATE: the gripper has reported holding
        self._decel_at_contact = c.decel_at_contact
        self._hold_settled = False
        self._armed_yaw = 0.0
        self._abort_stage = 0     # 0 stopping, 1 retreating, 2 final stop
        self._retreat_from = [0.0, 0.0, 0.0]
        self._retreat_to = [0.0, 0.0, 0.0]
        self._retreat_yaw = 0.0
        self._retreat_s = 0.0

    # ---- lifecycle -------------------------------------------------------------------------

    def arm(self, inputs: CatchInputs) -> str | None:
        """Arm. Returns None when armed, else the refusal reason (module docstring)."""
        if self.phase != _DISARMED and self.phase != _FAULT:
            return f"already armed ({self.phase.name})"
        if inputs.not_ready is not None:
            return inputs.not_ready
        if not inputs.qtm_measuring:
            return REASON_QTM_NOT_MEASURING
        if inputs.robot_fault is not None:
            return f"robot fault: {inputs.robot_fault}"
        if inputs.gripper_fault is not None:
            return f"gripper fault: {inputs.gripper_fault}"
        if inputs.jaw_position < JAWS_OPEN_POSITION or inputs.gripper_holding:
            return REASON_JAWS_NOT_OPEN
        self.abort_reason = None
        self.last_fault = None
        self._abort_request = None
        self._armed_yaw = float(inputs.tcp_yaw_rad)
        self._follow_ticks = 0
        self._shadowing = False
        self._escaping = False
        self._start_waiting_from(inputs.tcp_position_m)
        self._enter(_ARMED, inputs.now_s)
        return None

    def request_abort(self, reason: str) -> None:
        """Abort at the next step (medportctl abort). Ignored while disarmed or in FAULT, and
        while an abort is already running (the first reason stays)."""
        if self.phase in (_DISARMED, _FAULT, _ABORT):
            return
        self._abort_request = str(reason)

    # ---- the tick ------------------------------------------------------------------------

    def step(self, inputs: CatchInputs) -> CatchCommand:
        """One tick: update the phase from the inputs and return the command."""
        now = inputs.now_s
        cmd = self.command
        cmd.gripper = _NONE
        cmd.exact = False
        self._update_f_t(inputs)
        phase = self.phase
        robot_fault = inputs.robot_fault
        gripper_fault = inputs.gripper_fault
        if phase == _DISARMED or phase == _FAULT:
            self._latch_device_faults(now, robot_fault, gripper_fault)
            if phase == _DISARMED:
                cmd.motion = _IDLE
                cmd.feed_forward = False
            else:
                cmd.motion = _STOP
            return self._finish(inputs)
        # From here the machine is commanding: faults first, in the table's order.
        if robot_fault is not None:
            self._last_robot_fault = robot_fault
            self._fault(now, f"robot fault: {robot_fault}", inputs)
            return self._finish(inputs)
        self._last_robot_fault = None
        if phase == _ABORT:
            self._step_abort(inputs)
            return self._finish(inputs)
        reason = None
        if gripper_fault is not None:
            reason = f"gripper fault: {gripper_fault}"
        elif inputs.overrun_streak >= self.config.max_overrun_streak:
            reason = self._reason_overrun
        elif self._abort_request is not None:
            reason = self._abort_request
        elif phase != _HOLD and inputs.ik_failed:
            reason = REASON_IK_FAILED
        elif phase != _HOLD and inputs.setpoint_refused:
            reason = REASON_SETPOINT_REFUSED
        elif phase == _SYNC or phase == _CAPTURE:
            if not inputs.qtm_measuring:
                reason = REASON_QTM_NOT_MEASURING
            elif not self._tracking_fresh(inputs):
                reason = self._reason_tracking
        if reason is not None:
            self._abort(now, reason, inputs)
            return self._finish(inputs)
        if phase == _ARMED:
            self._step_armed(inputs)
        elif phase == _SYNC:
            self._step_sync(inputs)
        elif phase == _CAPTURE:
            self._step_capture(inputs)
        elif phase == _DECELERATE:
            self._step_decelerate(inputs)
        else:
            self._step_hold(inputs)
        return self._finish(inputs)

    # ---- phases ----------------------------------------------------------------------------

    def _tracking_fresh(self, inputs: CatchInputs) -> bool:
        """A valid, finite estimate with QTM measuring and tracking younger than the limit."""
        if not (inputs.estimate_valid and inputs.qtm_measuring
                and inputs.tracking_age_s <= self.config.max_tracking_gap_s):
            return False
        p, v = inputs.catch_position_m, inputs.catch_velocity_mps
        return math.isfinite(p.item(0) + p.item(1) + p.item(2) + v.item(0) + v.item(1)
                             + v.item(2) + inputs.yaw_rad)

    def _target_in_t(self, inputs: CatchInputs, offset_m: float, z_slack_m: float = 0.0) -> bool:
        """Following the aircraft `offset_m` below its catch point keeps the TCP target in T
        (the region `medportd taskspace` analysed for reach): the SYNC target with
        the sync offset, the CAPTURE target with the rise profile's offset of the moment (and
        `catch.capture_z_slack_m`: the follow target is clipped onto T's floor or ceiling by
        up to that much before it counts as outside)."""
        p = inputs.catch_position_m
        return self.task_space.contains(p.item(0), p.item(1),
                                        self._clamp_z(p.item(2) - offset_m, z_slack_m))

    def _clamp_z(self, z: float, slack_m: float) -> float:
        """z onto T's floor or ceiling when it is outside by at most `slack_m`, else z."""
        lo, hi = self.task_space.lower_m[2], self.task_space.upper_m[2]
        if lo - slack_m <= z < lo:
            return lo
        if hi < z <= hi + slack_m:
            return hi
        return z

    def _step_armed(self, inputs: CatchInputs) -> None:
        c = self.config
        if self._escaping and self._step_escape(inputs):    # below an aircraft that left T
            return
        if self._tracking_fresh(inputs) and self._target_in_t(inputs, c.sync_offset_m):
            # Shadow: follow the aircraft as SYNC would, but enter SYNC only once the TCP has
            # converged on it (SYNC then starts with a small error, not the catch-up from P_T0).
            start = not self._shadowing
            if start:
                self._shadowing = True
                self._converged_ticks = 0
                self._gap_closed_ticks = 0
                gap, w = self._gap, self._wait_target     # the ARMED target so far
                gap[0], gap[1], gap[2] = w[0], w[1], w[2]
                self._shadow_offset = inputs.catch_position_m.item(2) - w[2]
            # Deeper at once, higher at most at approach_speed_mps: no rush at the fuselage.
            offset = self._sync_offset(self._aside_m(inputs))
            rise = self._shadow_offset - self._approach_step_m
            settled = offset >= rise
            self._shadow_offset = offset if settled else rise
            e = self.tracking_error_m
            converged = settled and self._follow_ticks > self._delay_ticks and \
                self._gap_closed_ticks > self._delay_ticks and \
                math.sqrt(e[0] * e[0] + e[1] * e[1]) <= c.sync_entry_error_m
            self._converged_ticks = self._converged_ticks + 1 if converged else 0
            if self._converged_ticks >= SYNC_ENTRY_TICKS:
                self._shadowing = False
                self._hold_count = 0
                self._enter(_SYNC, inputs.now_s)
                self._step_sync(inputs)
                return
            self._command_follow(inputs, self._shadow_offset, 0.0, 0.0)
            if start:         # the gap: where the target was, less the follow target
                gap, target = self._gap, self.command.target_position_m
                gap[0] -= target.item(0)
                gap[1] -= target.item(1)
                gap[2] -= target.item(2)
                if not math.isfinite(gap[0] + gap[1] + gap[2]):
                    gap[0] = gap[1] = gap[2] = 0.0
            self._close_gap()
            return
        if self._shadowing:
            self._shadowing = False
            if self._start_escape(inputs):     # the follow target left T: escape below it
                return
            self._start_waiting_from(self.command.target_position_m)
        self._command_wait(inputs)

    def _update_p_t0(self, inputs: CatchInputs) -> float:
        """P_T0 into `p_t0_m`: the waiting point below where the predicted trajectory enters T
        (or the configured one without a fresh estimate). Returns the yaw to wait with."""
        c = self.config
        entry = self.entry_point_m
        t0 = self.p_t0_m
        if self._tracking_fresh(inputs):
            p, v = inputs.catch_position_m, inputs.catch_velocity_mps
            px, py, pz = p.item(0), p.item(1), p.item(2)
            self.task_space.entry_point(px, py, pz, v.item(0), v.item(1), v.item(2),
                                        c.entry_horizon_s, c.wait_inset_m, entry)
            yaw = float(inputs.yaw_rad)
            # Below the aircraft where it is and where it enters T, whichever is lower: the
            # open jaws must not wait at the height of a fuselage that is still beside them.
            low = (entry[2] if entry[2] < pz else pz) - c.sync_offset_m
            self.task_space.clip_into(entry[0], entry[1], low, t0, 0.0)
            deficit = t0[2] - low            # > 0: T's floor keeps the jaws too high
            # Or will, where a sinking aircraft is `backoff_lookahead_s` from now: the jaws do
            # not go back under a fuselage that is coming down onto them (paper seed 52).
            ahead = self._sinking_deficit(pz, v.item(2))
            deficit = ahead if ahead > deficit else deficit
            if deficit > 0.0:
                tcp = inputs.tcp_position_m
                self._back_off(px, py, v.item(0), v.item(1), yaw, deficit, tcp.item(0),
                               tcp.item(1))
            return yaw
        w = c.wait_position_m
        entry[0], entry[1], entry[2] = w[0], w[1], w[2] + c.sync_offset_m
        self.task_space.clip_into(w[0], w[1], w[2], t0, 0.0)
        return self._armed_yaw

    def _back_off(self, px: float, py: float, vx: float, vy: float, yaw: float,
                  deficit: float, tcp_x: float, tcp_y: float) -> None:
        """P_T0 for an aircraft too low to wait under (T's floor keeps the jaws `deficit` higher
        than `sync_offset_m` below it), on T's floor, from where the ARMED target is, in the
        fuselage's frame (its axis: the aircraft's yaw through the catch point (px, py)):
        - `fuselage_clearance_m` or more across the axis: clear of its side; it stays;
        - `fuselage_reach_m` or more along it: beyond the nose or the tail, it may cross:
          out to `fuselage_clearance_m` across (on its side; right on the axis, the side with
          more room in T) and at least `wait_backoff_m` along;
        - more than `jaw_gap_m` across (the fuselage is not between the open jaws): outward
          to `fuselage_clearance_m` (the near jaw moves away from the fuselage's side);
        - else (the fuselage between the open jaws) it slides along the axis, never across it
          (a fuselage between the open jaws stays between them), to at least
          `wait_backoff_m` x min(1, deficit / `wait_backoff_ramp_m`) along, on the side it is
          on (right at the catch point: the side with more room in T).
        Along, as far as T shrunk by `wait_inset_m` allows on the line of that lateral offset.

        The aircraft moving across its axis (velocity (vx, vy)) carries the ARMED target with
        it (`_carry_mps`, the target's move toward P_T0 is then relative to the aircraft): with
        the fuselage between the open jaws always (P_T0 then centres it between them: a
        target fixed in the station frame let it drift onto a jaw, paper seed 77), beside it
        only while the aircraft closes in on the jaws' side, and the clearance across then
        grows by that closing speed x `backoff_lookahead_s` (paper seed 53). Beyond the
        fuselage's end means the target and the TCP (at (tcp_x, tcp_y), behind the target it
        follows) both are, by the aircraft's speed toward them along the axis x
        `backoff_lookahead_s` more (`rated` seed 19: the target crossed as it passed the tail,
        the TCP 30 mm short of it, and its jaw struck)."""
        c = self.config
        t0, w = self.p_t0_m, self._wait_target
        ux, uy = math.cos(yaw), math.sin(yaw)
        dx, dy = w[0] - px, w[1] - py
        along = dx * ux + dy * uy
        lateral = -dx * uy + dy * ux
        across = -vx * uy + vy * ux          # the aircraft's speed across its axis
        carry = self._carry_mps
        ts, inset = self.task_space, c.wait_inset_m
        centre = ts.center_m
        closing = across if lateral > 0.0 else -across     # > 0: toward the jaws' side
        clearance = c.fuselage_clearance_m
        if closing > 0.0 and abs(lateral) > c.jaw_gap_m:
            clearance += closing * c.backoff_lookahead_s
            carry[0], carry[1] = -across * uy, across * ux
        if abs(lateral) < clearance:
            tcp_along = (tcp_x - px) * ux + (tcp_y - py) * uy
            if tcp_along * along < 0.0:
                tcp_along = 0.0          # the TCP on the other side: not beyond
            ahead = vx * ux + vy * uy
            approaching = ahead if along > 0.0 else -ahead   # > 0: toward the target's side
            reach = c.fuselage_reach_m
            if approaching > 0.0:
                reach += approaching * c.backoff_lookahead_s
            beyond = abs(along) >= reach and abs(tcp_along) >= reach
            if beyond or abs(lateral) > c.jaw_gap_m:
                # Out across the axis: beyond the fuselage's end, or outward from its side
                # (the fuselage is not between the open jaws: the near jaw moves away from it).
                side = lateral
                if abs(side) < 1e-3:
                    side = -(centre[0] - px) * uy + (centre[1] - py) * ux
                lateral = clearance if side > 0.0 else -clearance
                want = c.wait_backoff_m if beyond else 0.0
            else:
                # Between the open jaws: centred there, moving across with the aircraft.
                lateral = 0.0
                carry[0], carry[1] = -across * uy, across * ux
                k = deficit / c.wait_backoff_ramp_m
                want = c.wait_backoff_m * (k if k < 1.0 else 1.0)
            if abs(along) < want:
                side = along
                if abs(side) < 1e-3:
                    side = (centre[0] - px) * ux + (centre[1] - py) * uy
                along = want if side > 0.0 else -want
        # The line of that lateral offset, cut with T shrunk (slab method on x and y).
        ox, oy = px - lateral * uy, py + lateral * ux      # the line's point at along 0
        cut = self._line_cut
        if ts.line_cut_xy(ox, oy, ux, uy, inset, cut):
            lo, hi = cut
            along = lo if along < lo else (hi if along > hi else along)
        z = t0[2]                    # T's floor itself, not the inset one: as low as T allows
        ts.clip_into(ox + along * ux, oy + along * uy, z, t0, inset)
        t0[2] = z

    def _command_wait(self, inputs: CatchInputs) -> None:
        """TRACK toward P_T0, a still target that moves at most `catch.wait_speed_mps` (P_T0
        follows the noisy velocity estimate; the TCP need not jump with it)."""
        carry = self._carry_mps
        carry[0] = carry[1] = 0.0
        yaw = self._update_p_t0(inputs)
        goal, w = self.p_t0_m, self._wait_target
        # Moving across with the aircraft (_back_off), never out through a face of T (the
        # last check refuses that: `paper` seed 17); there the aircraft's velocity is dropped.
        lo, hi = self.task_space.lower_m, self.task_space.upper_m
        for i in (0, 1):
            if carry[i] != 0.0:
                moved = w[i] + carry[i] * self.period_s
                if (carry[i] > 0.0 and moved > hi[i]) or (carry[i] < 0.0 and moved < lo[i]):
                    carry[i] = 0.0
                else:
                    w[i] = moved
        dx, dy, dz = goal[0] - w[0], goal[1] - w[1], goal[2] - w[2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        step = self._wait_step_m
        if dist <= step:
            w[0], w[1], w[2] = goal[0], goal[1], goal[2]
        else:
            k = step / dist
            w[0] += dx * k
            w[1] += dy * k
            w[2] += dz * k
        if self._tracking_fresh(inputs):
            # Never higher than sync_offset_m below the aircraft (as low as T allows), at once:
            # the speed limit is for following P_T0, not for getting out of the fuselage's way.
            cap = inputs.catch_position_m.item(2) - self.config.sync_offset_m
            floor = self.task_space.lower_m[2]
            cap = cap if cap > floor else floor
            if w[2] > cap:
                w[2] = cap
        cmd = self.command
        cmd.motion = _TRACK
        # Moving across with a low aircraft: its velocity across the axis fed forward (as a
        # still target the TCP trailed it by ~0.1 s, 60 mm at 0.6 m/s: `rated` seed 18).
        cmd.feed_forward = self.feed_forward and (carry[0] != 0.0 or carry[1] != 0.0)
        _set3(cmd.target_position_m, w[0], w[1], w[2])
        _set3(cmd.target_velocity_mps, carry[0], carry[1], 0.0)
        _set3(cmd.target_acceleration_mps2, 0.0, 0.0, 0.0)
        cmd.target_yaw_rad = yaw
        cmd.target_yaw_rate_radps = 0.0

    def _start_waiting_from(self, position) -> None:
        """The ARMED target starts here (a non-finite position: at P_T0 at once)."""
        w = self._wait_target
        x, y, z = position.item(0), position.item(1), position.item(2)
        if not math.isfinite(x + y + z):
            x, y, z = self.p_t0_m
        w[0], w[1], w[2] = x, y, z

    def _command_follow(self, inputs: CatchInputs, offset: float, offset_rate: float,
                        offset_accel: float) -> None:
        """TRACK the catch point less `offset` vertically, with the aircraft's motion: the
        position clipped into T, the outward velocity near a face limited so that a stop at
        `catch.wall_decel_mps2` ends inside T + `task_space.margin_m` (TaskSpace.limit_outward)."""
        cmd = self.command
        p, v, a = inputs.catch_position_m, inputs.catch_velocity_mps, \
            inputs.catch_acceleration_mps2
        t = self._target
        self.task_space.clip_into(p.item(0), p.item(1), p.item(2) - offset, t, 0.0)
        fv, fa = self._follow_velocity, self._follow_acceleration
        fv[0], fv[1], fv[2] = v.item(0), v.item(1), v.item(2) - offset_rate
        fa[0], fa[1], fa[2] = a.item(0), a.item(1), a.item(2) - offset_accel
        self.task_space.limit_outward(t, fv, fa, self._wall_decel)
        cmd.motion = _TRACK
        cmd.feed_forward = self.feed_forward
        _set3(cmd.target_position_m, t[0], t[1], t[2])
        _set3(cmd.target_velocity_mps, fv[0], fv[1], fv[2])
        _set3(cmd.target_acceleration_mps2, fa[0], fa[1], fa[2])
        cmd.target_yaw_rad = float(inputs.yaw_rad)
        cmd.target_yaw_rate_radps = float(inputs.yaw_rate_radps)
        self._offset_m = p.item(2) - t[2]

    def _step_sync(self, inputs: CatchInputs) -> None:
        if not self._target_in_t(inputs, self.config.sync_offset_m):
            self._shadowing = False
            self._enter(_ARMED, inputs.now_s)
            if self._start_escape(inputs):
                return
            self._start_waiting_from(self.command.target_position_m)
            self._command_wait(inputs)
            return
        if self.f_t >= self.config.f_t_threshold:
            self._hold_count += 1
        else:
            self._hold_count = 0
        if self._hold_count >= self.config.f_t_hold_ticks \
                and inputs.now_s - self._t_phase >= self.config.min_sync_s:
            self._start_capture(inputs)
            return
        self._command_follow(inputs, self._sync_offset(), 0.0, 0.0)

    def _start_escape(self, inputs: CatchInputs) -> bool:
        """The follow target has just left T (SYNC, or ARMED shadowing): escape below the
        aircraft instead of a still wait target (_step_escape). False when there is nothing to
        escape from this way (no fresh estimate, or it left through T's floor or is about to
        be that low: the ARMED wait and its back-off handle a low aircraft)."""
        if not self._tracking_fresh(inputs) or self._too_low_to_escape(inputs):
            return False
        c = self.config
        self._escaping = True
        offset = self._offset_m          # where the follow target was: no step
        self._escape_offset = offset if offset > c.sync_offset_m else c.sync_offset_m
        return self._step_escape(inputs)

    def _too_low_to_escape(self, inputs: CatchInputs) -> bool:
        """T's floor keeps the jaws less than `sync_offset_m` below the aircraft, now or, for a
        sinking aircraft, `backoff_lookahead_s` ahead (as the ARMED back-off counts it, which
        then needs that time: the escape handing a sinking aircraft over only once it was low
        left the jaws under it, a strike in the closed loop at 0.5 m/s out, 0.4 m/s down)."""
        return self._sinking_deficit(inputs.catch_position_m.item(2),
                                     inputs.catch_velocity_mps.item(2)) > 0.0

    def _sinking_deficit(self, z: float, vz: float) -> float:
        """How far T's floor keeps the open jaws short of `sync_offset_m` below a catch point at
        height `z` [m] (> 0: too low to wait under), for a sinking one (vz < 0) where it will
        be `backoff_lookahead_s` from now: the ARMED back-off and the escape count it alike."""
        c = self.config
        if vz < 0.0:
            z += vz * c.backoff_lookahead_s
        return self.task_space.lower_m[2] - (z - c.sync_offset_m)

    def _step_escape(self, inputs: CatchInputs) -> bool:
        """ARMED after the follow target left T: follow the aircraft as SYNC does (clipped
        into T, the wall braking near its faces, the aircraft's vertical motion fed forward)
        `_escape_offset` below it, until it is clear of the open jaws. False (and the escape
        over, the ARMED wait starting from this tick's target) once the follow target is back
        in T, the aircraft is `fuselage_clearance_m` across from the gripper's axis, it is too
        low (`_too_low_to_escape`), or the estimate is not fresh."""
        c = self.config
        ts = self.task_space
        p, v = inputs.catch_position_m, inputs.catch_velocity_mps
        done = not self._tracking_fresh(inputs) or self._target_in_t(inputs, c.sync_offset_m) \
            or self._too_low_to_escape(inputs)
        if not done:
            # The catch point now (the input is one latency ahead) across the gripper's axis.
            tcp = inputs.tcp_position_m
            lat = self.latency_s
            dx = p.item(0) - v.item(0) * lat - tcp.item(0)
            dy = p.item(1) - v.item(1) * lat - tcp.item(1)
            yaw = float(inputs.tcp_yaw_rad)
            done = abs(-dx * math.sin(yaw) + dy * math.cos(yaw)) >= c.fuselage_clearance_m
        if done:
            self._escaping = False
            self._start_waiting_from(self.command.target_position_m)
            return False
        deep = c.sync_offset_m + c.approach_offset_m
        offset, rate = self._escape_offset, 0.0
        if offset < deep:
            offset += self._escape_step_m
            rate = c.escape_speed_mps
            if offset >= deep:
                offset, rate = deep, 0.0
            self._escape_offset = offset
        # No deeper than `wait_inset_m` above T's floor (its corner under the robot's base is
        # just out of reach: rated seed 2), there standing still vertically.
        lowest = p.item(2) - ts.lower_m[2] - c.wait_inset_m
        if offset > lowest:
            if lowest > c.sync_offset_m:
                offset, rate = lowest, v.item(2)
            else:
                offset, rate = c.sync_offset_m, 0.0
        self._command_follow(inputs, offset, rate, 0.0)
        # Pinned on a side face the target stands still across it: no outward velocity.
        cmd = self.command
        lo, hi = ts.lower_m, ts.upper_m
        for axis in (0, 1):
            u = p.item(axis)
            w = cmd.target_velocity_mps.item(axis)
            if (u > hi[axis] and w > 0.0) or (u < lo[axis] and w < 0.0):
                cmd.target_velocity_mps[axis] = 0.0
                cmd.target_acceleration_mps2[axis] = 0.0
        return True

    def _aside_m(self, inputs: CatchInputs) -> float:
        """How far the TCP is off to the side of the aircraft now: the horizontal distance
        from the TCP to the catch point (the input is one latency ahead: taken back), or to
        the target while the gap toward it is still being closed, whichever is larger."""
        p, v = inputs.catch_position_m, inputs.catch_velocity_mps
        tcp = inputs.tcp_position_m
        lat = self.latency_s
        dx = tcp.item(0) - (p.item(0) - v.item(0) * lat)
        dy = tcp.item(1) - (p.item(1) - v.item(1) * lat)
        g = self._gap
        aside = math.sqrt(dx * dx + dy * dy)
        gap = math.sqrt(g[0] * g[0] + g[1] * g[1])
        return aside if aside > gap else gap

    def _close_gap(self) -> None:
        """Shadowing: the commanded follow target plus the gap left from where the target was
        when shadowing began, the gap shrinking at `approach_speed_mps` (its rate in the target
        velocity, the result clipped into T): the TCP closes in on the aircraft at that speed
        relative to it instead of a step of up to T's size (which the last check refuses)."""
        g = self._gap
        norm = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        if norm <= self._approach_step_m:
            g[0] = g[1] = g[2] = 0.0
            self._gap_closed_ticks += 1
            return
        self._gap_closed_ticks = 0
        k = (norm - self._approach_step_m) / norm
        g[0] *= k
        g[1] *= k
        g[2] *= k
        cmd = self.command
        p = cmd.target_position_m
        t = self._target
        self.task_space.clip_into(p.item(0) + g[0], p.item(1) + g[1], p.item(2) + g[2], t, 0.0)
        rate = self.config.approach_speed_mps / norm
        fv, fa = self._follow_velocity, self._follow_acceleration   # as _command_follow left them
        fv[0] -= g[0] * rate
        fv[1] -= g[1] * rate
        fv[2] -= g[2] * rate
        self.task_space.limit_outward(t, fv, fa, self._wall_decel)
        _set3(p, t[0], t[1], t[2])
        _set3(cmd.target_velocity_mps, fv[0], fv[1], fv[2])
        _set3(cmd.target_acceleration_mps2, fa[0], fa[1], fa[2])

    def _sync_offset(self, aside_m: float = 0.0) -> float:
        """The SYNC offset below the catch point, deeper while the TCP is off to the side:
        + `approach_offset_m` x a ramp from 0 at `approach_error_lo_m` horizontal tracking
        error (or `aside_m`, if larger) to 1 at `approach_error_hi_m` (open jaws moving in
        beside the fuselage pass under it, not into its side)."""
        c = self.config
        e = self.tracking_error_m
        horizontal = math.sqrt(e[0] * e[0] + e[1] * e[1])
        horizontal = horizontal if horizontal > aside_m else aside_m
        k = (horizontal - c.approach_error_lo_m) / (c.approach_error_hi_m - c.approach_error_lo_m)
        k = 0.0 if not k > 0.0 else (1.0 if k > 1.0 else k)
        return c.sync_offset_m + c.approach_offset_m * k

    def _start_capture(self, inputs: CatchInputs) -> None:
        now = inputs.now_s
        self._enter(_CAPTURE, now)
        self._capture_t0 = now
        self._offset_start_m = self._offset_m
        self._close_at_s = now + self.config.capture_rise_s + self.latency_s
        self._closed_at_s = -1.0
        self._step_capture(inputs)

    def _step_capture(self, inputs: CatchInputs) -> None:
        c = self.config
        now = inputs.now_s
        rise = c.capture_rise_s
        s, ds, dds = _quintic((now - self._capture_t0) / rise)
        span = self.grip_aim_offset_m - self._offset_start_m
        offset = self._offset_start_m + span * s
        if not self._target_in_t(inputs, offset, c.capture_z_slack_m):
            self._abort(now, REASON_LEFT_T, inputs)
            return
        final = self._closed_at_s >= 0.0 and \
            now >= self._closed_at_s + self.gripper_contact_s - self.latency_s
        if final:
            cmd = self.command          # still last tick's target: the limiter's start
            prev = self._final_prev
            tp, tv = cmd.target_position_m, cmd.target_velocity_mps
            prev[0], prev[1], prev[2], prev[3] = tp.item(0), tp.item(1), tv.item(0), tv.item(1)
        self._command_follow(inputs, offset, span * ds / rise, span * dds / (rise * rise))
        if final:
            self._limit_final_correction()
        if self._closed_at_s < 0.0:
            if now >= self._close_at_s:
                if self.f_t >= c.f_t_close_threshold:
                    self._closed_at_s = now
                    self.command.gripper = self.gripper_commanded = _CLOSE
                elif now > self._close_at_s + c.close_wait_s:
                    self._abort(now, REASON_WINDOW_LOST, inputs)
            return
        if inputs.gripper_holding or (self._decel_at_contact and now >= self._closed_at_s
                                      + self.gripper_contact_s - self.latency_s):
            self._start_deceleration(inputs)
            return
        self._check_jaws(inputs)

    def _limit_final_correction(self) -> None:
        """The last latency before the planned contact: what is commanded now is executed on
        the held aircraft, where the TCP's acceleration relative to the aircraft's is force on
        the fuselage (`paper` seed 15: the prediction's tick-to-tick jitter, 0.1-0.7 mm, made
        Ruckig command +5.8 m/s^2 lateral in CAPTURE's last ticks; the stop started from it and
        the held fuselage saw 39 N against 37.5). Horizontally the target moves on with the
        aircraft's predicted acceleration; its velocity approaches the fresh prediction's at
        most at `catch.capture_final_accel_mps2` beyond that, and its position the fresh
        prediction's at most by that x period^2 per tick (Δx, Δy budgets are tens of mm)."""
        cmd = self.command
        prev = self._final_prev
        dt = self.period_s
        limit_v = self._final_accel * dt
        limit_p = limit_v * dt
        tp, tv, ta = cmd.target_position_m, cmd.target_velocity_mps, \
            cmd.target_acceleration_mps2
        for axis in range(2):
            v_free = prev[2 + axis] + ta.item(axis) * dt       # with the aircraft
            dv = tv.item(axis) - v_free
            v = v_free + (limit_v if dv > limit_v else (-limit_v if dv < -limit_v else dv))
            p_free = prev[axis] + v * dt
            dp = tp.item(axis) - p_free
            tp[axis] = p_free + (limit_p if dp > limit_p else (-limit_p if dp < -limit_p else dp))
            tv[axis] = v

    def _check_jaws(self, inputs: CatchInputs) -> None:
        """Jaws closing, no hold yet: abort once they are past the fuselage or the hold is
        overdue (contact + `grip_confirm_s`)."""
        c = self.config
        now = inputs.now_s
        if inputs.jaw_position < c.jaws_missed_position or \
                now > self._closed_at_s + self.gripper_contact_s + c.grip_confirm_s:
            self._abort(now, REASON_JAWS_MISSED, inputs)

    def _start_deceleration(self, inputs: CatchInputs) -> None:
        """Plan the stop from the motion the robot has been commanded (`inputs.commanded_tcp`:
        the last sent setpoint's state, which is the profile at tau = 0, as the tick's target
        is the profile one cycle ahead), so that the stop continues the sent sequence. Planned
        from this tick's follow target instead, it starts where the prediction is now: at the
        hold the held aircraft's jolt reaches the prediction (seed 19 of the paper campaign:
        2.4 mm in one tick, the smoother 3.3 mm behind the profile's start), and the smoother
        catching up doubled the commanded speed in 40 ms, ~5 m/s^2 lateral (40-56 N on the
        fuselage) while the profile itself stayed inside its 4 m/s^2. Without a commanded
        state (None, or `update()` False) the follow target is used."""
        now = inputs.now_s
        commanded = inputs.commanded_tcp
        joints = None
        if commanded is not None and commanded.update():
            p, v, a = commanded.position_m, commanded.velocity_mps, commanded.acceleration_mps2
            yaw, yaw_rate = commanded.yaw_rad, commanded.yaw_rate_radps
            yaw_accel = commanded.yaw_acceleration_radps2
            # The joints' limits with the aircraft as payload (deceleration module docstring).
            if commanded.joint_map():
                joints = commanded
        else:
            cmd = self.command
            p, v, a = cmd.target_position_m, cmd.target_velocity_mps, \
                cmd.target_acceleration_mps2
            yaw, yaw_rate, yaw_accel = cmd.target_yaw_rad, cmd.target_yaw_rate_radps, 0.0
        self.stop.plan(p.item(0), p.item(1), p.item(2), v.item(0), v.item(1),
                       v.item(2), a.item(0), a.item(1), a.item(2), float(yaw), float(yaw_rate),
                       float(yaw_accel), joints)
        self._decel_t0 = now
        self._held = inputs.gripper_holding
        self._enter(_DECELERATE, now)
        self._step_decelerate(inputs)

    def _step_decelerate(self, inputs: CatchInputs) -> None:
        now = inputs.now_s
        if inputs.gripper_holding:
            self._held = True
        elif self._held:
            self._abort(now, REASON_HOLD_LOST, inputs)
            return
        else:                # started before the contact (decel_at_contact): the hold is due
            self._check_jaws(inputs)
            if self.phase != _DECELERATE:
                return
        stop = self.stop
        # The profile one command cycle ahead: the smoother takes one cycle toward its target,
        # so the setpoint it sends is the profile's state when the cycle ends (sampled at tau
        # itself, Ruckig re-plans a target it has already passed and finishes with joint
        # acceleration jumps of 10-20 rad/s^2: 41-64 N lateral on the held fuselage).
        tau = now - self._decel_t0 + self.period_s
        stop.sample(tau)
        cmd = self.command
        cmd.motion = _TRACK
        cmd.feed_forward = True
        cmd.exact = True
        p, v, a = stop.position_m, stop.velocity_mps, stop.acceleration_mps2
        _set3(cmd.target_position_m, p[0], p[1], p[2])
        _set3(cmd.target_velocity_mps, v[0], v[1], v[2])
        _set3(cmd.target_acceleration_mps2, a[0], a[1], a[2])
        cmd.target_yaw_rad = stop.yaw_rad
        cmd.target_yaw_rate_radps = stop.yaw_rate_radps
        if tau >= stop.duration_s:
            self._hold_settled = False
            self._enter(_HOLD, now)

    def _step_hold(self, inputs: CatchInputs) -> None:
        if inputs.gripper_holding:
            self._held = True
        elif self._held:
            self._abort(inputs.now_s, REASON_HOLD_LOST, inputs)
            return
        else:                # the stop began before the contact and is over: the hold is due
            self._check_jaws(inputs)
            if self.phase != _HOLD:
                return
        cmd = self.command
        _set3(cmd.target_velocity_mps, 0.0, 0.0, 0.0)
        _set3(cmd.target_acceleration_mps2, 0.0, 0.0, 0.0)
        cmd.target_yaw_rate_radps = 0.0
        if self._hold_settled:
            cmd.motion = _IDLE
            return
        # Keep tracking the profile's rest point until the TCP is at rest there: an IDLE now
        # would hand a still-moving smoother to the motion stage's (joint-limited) stop.
        rest = self.stop.final_position_m
        cmd.motion = _TRACK
        cmd.feed_forward = True
        cmd.exact = True
        _set3(cmd.target_position_m, rest[0], rest[1], rest[2])
        v = inputs.tcp_velocity_mps
        speed = math.sqrt(v.item(0) ** 2 + v.item(1) ** 2 + v.item(2) ** 2)
        if inputs.now_s - self._t_phase >= self.latency_s + 0.02 \
                and speed < self.config.rest_speed_mps:
            self._hold_settled = True

    def _step_abort(self, inputs: CatchInputs) -> None:
        c = self.config
        now = inputs.now_s
        cmd = self.command
        if self._abort_stage == 1:
            if inputs.ik_failed or inputs.setpoint_refused:
                self._abort_stage = 2
                self._t_phase = now
            else:
                self._command_retreat(now)
                tcp = inputs.tcp_position_m
                goal = self._retreat_to
                dist = math.sqrt((tcp.item(0) - goal[0]) ** 2 + (tcp.item(1) - goal[1]) ** 2
                                 + (tcp.item(2) - goal[2]) ** 2)
                elapsed = now - self._t_phase
                if (elapsed >= self._retreat_s and dist <= c.retreat_tolerance_m) \
                        or elapsed >= self._retreat_s + 2.0:
                    self._enter(_DISARMED, now)
                    cmd.motion = _IDLE
                return
        cmd.motion = _STOP
        cmd.feed_forward = False
        v = inputs.tcp_velocity_mps
        speed = math.sqrt(v.item(0) ** 2 + v.item(1) ** 2 + v.item(2) ** 2)
        if now - self._t_phase >= self.latency_s + 0.02 and speed < c.rest_speed_mps:
            if self._abort_stage == 2 or inputs.gripper_holding:
                self._enter(_DISARMED, now)
                cmd.motion = _IDLE
                return
            self._plan_retreat(inputs)

    def _plan_retreat(self, inputs: CatchInputs) -> None:
        c = self.config
        now = inputs.now_s
        tcp = inputs.tcp_position_m
        src, dst = self._retreat_from, self._retreat_to
        src[0], src[1], src[2] = tcp.item(0), tcp.item(1), tcp.item(2)
        self._retreat_yaw = self._update_p_t0(inputs)
        t = self.p_t0_m
        dst[0], dst[1], dst[2] = t[0], t[1], t[2]
        dist = math.sqrt((dst[0] - src[0]) ** 2 + (dst[1] - src[1]) ** 2
                         + (dst[2] - src[2]) ** 2)
        self._retreat_s = max(1.875 * dist / c.retreat_speed_mps, 0.2)  # quintic peak 1.875
        self._abort_stage = 1
        self._t_phase = now
        self._command_retreat(now)

    def _command_retreat(self, now: float) -> None:
        cmd = self.command
        duration = self._retreat_s
        s, ds, dds = _quintic((now - self._t_phase + self.period_s) / duration)
        src, dst = self._retreat_from, self._retreat_to
        cmd.motion = _TRACK
        cmd.feed_forward = True
        for axis in range(3):
            d = dst[axis] - src[axis]
            cmd.target_position_m[axis] = src[axis] + d * s
            cmd.target_velocity_mps[axis] = d * ds / duration
            cmd.target_acceleration_mps2[axis] = d * dds / (duration * duration)
        cmd.target_yaw_rad = self._retreat_yaw
        cmd.target_yaw_rate_radps = 0.0

    # ---- transitions -------------------------------------------------------------------------

    def _enter(self, phase: Phase, now: float) -> None:
        if phase != _ARMED:
            self._shadowing = False
            self._escaping = False
        self.phase = phase
        self._t_phase = now

    def _abort(self, now: float, reason: str, inputs: CatchInputs) -> None:
        self.abort_reason = reason
        self.last_fault = (now, reason)
        self._abort_request = None
        self._abort_stage = 0
        self._enter(_ABORT, now)
        cmd = self.command
        cmd.motion = _STOP
        cmd.feed_forward = False
        if not inputs.gripper_holding:
            cmd.gripper = self.gripper_commanded = _OPEN

    def _fault(self, now: float, reason: str, inputs: CatchInputs) -> None:
        self.abort_reason = reason
        self.last_fault = (now, reason)
        self._abort_request = None
        self._enter(_FAULT, now)
        cmd = self.command
        cmd.motion = _STOP
        cmd.feed_forward = False
        if not inputs.gripper_holding:
            cmd.gripper = self.gripper_commanded = _OPEN

    def _latch_device_faults(self, now: float, robot_fault, gripper_fault) -> None:
        """While disarmed: a robot or gripper fault that appears is latched into last_fault."""
        if robot_fault is not None and robot_fault != self._last_robot_fault:
            self.last_fault = (now, f"robot fault: {robot_fault}")
        if gripper_fault is not None and gripper_fault != self._last_gripper_fault:
            self.last_fault = (now, f"gripper fault: {gripper_fault}")
        self._last_robot_fault = robot_fault
        self._last_gripper_fault = gripper_fault

    # ---- F_t and the tracking error -----------------------------------------------------------

    def _update_f_t(self, inputs: CatchInputs) -> None:
        """Tracking error against the follow target commanded one latency ago (or, before the
        TCP has followed for one latency, against the sync target of now: a TCP still on its
        way from P_T0 has the error of where it is), then F_t (success.py)."""
        c = self.config
        p, v, a = inputs.catch_position_m, inputs.catch_velocity_mps, \
            inputs.catch_acceleration_mps2
        px, py, pz = p.item(0), p.item(1), p.item(2)
        vx, vy, vz = v.item(0), v.item(1), v.item(2)
        ax, ay, az = a.item(0), a.item(1), a.item(2)
        tcp = inputs.tcp_position_m
        tx, ty, tz = tcp.item(0), tcp.item(1), tcp.item(2)
        tyaw = float(inputs.tcp_yaw_rad)
        yaw = float(inputs.yaw_rad)
        err = self.tracking_error_m
        phase = self.phase
        if (phase == _SYNC or phase == _CAPTURE or self._shadowing) \
                and self._follow_ticks > self._delay_ticks:
            # The target commanded one latency ago was already a follow target.
            ref = self._ring[(self._ring_index - self._delay_ticks) % self._ring_size]
            err[0], err[1], err[2] = tx - ref[0], ty - ref[1], tz - ref[2]
            self.yaw_error_rad = wrap_pi(tyaw - ref[3])
            ref_vx, ref_vy, ref_vz = ref[4], ref[5], ref[6]
        else:
            # The catch point now (the input is one latency ahead), less the sync offset.
            lat = self.latency_s
            half = 0.5 * lat * lat
            err[0] = tx - (px - vx * lat + ax * half)
            err[1] = ty - (py - vy * lat + ay * half)
            err[2] = tz - (pz - vz * lat + az * half - c.sync_offset_m)
            self.yaw_error_rad = wrap_pi(tyaw - (yaw - float(inputs.yaw_rate_radps) * lat))
            ref_vx, ref_vy, ref_vz = vx - ax * lat, vy - ay * lat, vz - az * lat
        tv = inputs.tcp_velocity_mps
        ev = self.velocity_error_mps
        ev[0], ev[1], ev[2] = tv.item(0) - ref_vx, tv.item(1) - ref_vy, tv.item(2) - ref_vz
        if not (inputs.estimate_valid and inputs.qtm_measuring
                and inputs.tracking_age_s <= c.max_tracking_gap_s):
            self.success.reset()
            self.f_t = 0.0
            return
        rise = c.capture_rise_s
        if phase == _CAPTURE:
            horizon = self._capture_t0 + self.contact_horizon_s - inputs.now_s
            horizon = horizon if horizon > 0.0 else 0.0
            rise = self._capture_t0 + rise - inputs.now_s
            rise = rise if rise > 0.0 else 0.0
        else:
            horizon = self.contact_horizon_s
        dt = horizon - self.latency_s
        dt = dt if dt > 0.0 else 0.0
        half = 0.5 * dt * dt
        # Catch point and velocity at contact; the TCP there (grip aim + tracking error).
        cx, cy, cz = px + vx * dt + ax * half, py + vy * dt + ay * half, pz + vz * dt + az * half
        yaw_contact = yaw + float(inputs.yaw_rate_radps) * dt
        gripper_yaw = yaw_contact + self.yaw_error_rad
        # Room: the target at the end of the rise (the offset change is done) and the TCP at
        # contact inside T, and the stop from contact ending inside T; before CAPTURE with
        # `capture_clearance_m` to spare against the abort's box (the prediction is not exact).
        half_rise = 0.5 * rise * rise
        # The clearance is for starting a capture; once it runs, its own abort box counts.
        # In CAPTURE, the follow target clipped onto T's floor or ceiling by up to
        # `capture_z_slack_m` is inside (the Δz tolerance leaves room for that).
        if phase == _CAPTURE:
            grow = 0.0
            slack = self.config.capture_z_slack_m
            room = self.task_space.contains(
                px + vx * rise + ax * half_rise, py + vy * rise + ay * half_rise,
                self._clamp_z(pz + vz * rise + az * half_rise - self.grip_aim_offset_m, slack),
                grow)
        else:
            # Before CAPTURE: the whole path of the capture target to the contact, with the
            # clearance growing for the acceleration the prediction does not know.
            slack = 0.0
            grow = -(self.config.capture_clearance_m + 0.5 * self._room_spread * dt * dt)
            room = self._capture_path_inside(px, py, pz, vx, vy, vz, ax, ay, az, horizon)
        room = room \
            and self.task_space.room_to_decelerate(
                self._room_stop, cx + err[0], cy + err[1],
                self._clamp_z(cz - self.grip_aim_offset_m + err[2], slack),
                vx + ax * dt, vy + ay * dt, vz + az * dt, ax, ay, az, gripper_yaw, grow)
        # The jaws meet the fuselage at the TCP's velocity error: an impact on the foam.
        cg, sg = math.cos(gripper_yaw), math.sin(gripper_yaw)
        limit = self._contact_speed
        speed_ok = (abs(cg * ev[0] + sg * ev[1]) <= limit[0]
                    and abs(-sg * ev[0] + cg * ev[1]) <= limit[1] and abs(ev[2]) <= limit[2])
        self.contact_speed_ok = speed_ok
        self.f_t = self.success.evaluate(
            err[0], err[1], err[2], inputs.catch_position_cov, dt, inputs.catch_velocity_cov,
            gripper_yaw, float(inputs.roll_rad), float(inputs.pitch_rad), -self.yaw_error_rad,
            inputs.attitude_sigma_rad, room and speed_ok)

    def _capture_path_inside(self, px: float, py: float, pz: float, vx: float, vy: float,
                             vz: float, ax: float, ay: float, az: float,
                             horizon_s: float) -> bool:
        """F_t's room before CAPTURE: a capture started now keeps its target inside T, shrunk
        by `capture_clearance_m` + `capture_room_accel_mps2` t^2 / 2 at t ahead, from now to
        the contact (`horizon_s`): horizontally the catch point's path (exact per axis,
        `TaskSpace.path_inside`), vertically the catch point less the rise profile's offset
        (from the offset of now to the grip aim: sampled over the rise, exact after it)."""
        ts = self.task_space
        c = self.config.capture_clearance_m
        spread = self._room_spread
        if not (ts.path_inside(0, px, vx, ax, 0.0, horizon_s, c, spread)
                and ts.path_inside(1, py, vy, ay, 0.0, horizon_s, c, spread)):
            return False
        rise = self.config.capture_rise_s
        aim = self.grip_aim_offset_m
        if not ts.path_inside(2, pz - aim, vz, az, rise, horizon_s, c, spread):
            return False
        start = self._offset_m
        span = aim - start
        lo, hi = ts.lower_m[2], ts.upper_m[2]
        # The offset stays between its start and the aim: bounded by those, no sampling.
        deep, shallow = (start, aim) if start > aim else (aim, start)
        if ts.path_inside(2, pz - deep, vz, az, 0.0, rise, c, spread) \
                and ts.path_inside(2, pz - shallow, vz, az, 0.0, rise, c, spread):
            return True
        for t, s in self._rise_samples:
            z = pz + (vz + 0.5 * az * t) * t - start - span * s
            m = c + 0.5 * spread * t * t
            if not (lo + m <= z <= hi - m):
                return False
        return True

    def _finish(self, inputs: CatchInputs) -> CatchCommand:
        """Record this tick's commanded target in the ring (for the tracking error)."""
        cmd = self.command
        slot = self._ring[self._ring_index]
        tp = cmd.target_position_m
        tv = cmd.target_velocity_mps
        slot[0], slot[1], slot[2], slot[3] = tp.item(0), tp.item(1), tp.item(2), \
            cmd.target_yaw_rad
        slot[4], slot[5], slot[6] = tv.item(0), tv.item(1), tv.item(2)
        self._ring_index = (self._ring_index + 1) % self._ring_size
        phase = self.phase
        if phase == _SYNC or phase == _CAPTURE or (phase == _ARMED and self._shadowing):
            self._follow_ticks += 1
        else:
            self._follow_ticks = 0
        return cmd


def _set3(array, x: float, y: float, z: float) -> None:
    array[0] = x
    array[1] = y
    array[2] = z
