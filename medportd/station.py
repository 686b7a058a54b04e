"""The tick handler: devices -> filter -> catch state machine -> motion -> robot and gripper.

`Station` is the `TickLoop` handler (read -> update -> write, DESIGN.md §1, §5). One tick:

read    poll every device without blocking: QTM (newest pose), IMU (newest sample), the robot
        link (newest state packet: its arrival paces the tick, `wake_fds()` is the link's
        descriptor), gripper feedback, and the control socket (requests are answered here, so
        `arm`/`abort` act on this tick). Ages and fresh-sample flags go into the record.
update  the filter tick (QTM pose in the world frame, IMU gyro and specific force); the
        estimate into the station frame and to the aircraft's catch point, predicted
        `catch.robot_latency_s` ahead with a constant-jerk term (`CatchPointPredictor`);
        the TCP feedback pose by FK of the robot's pos_fb; `not_ready` / `robot_fault` /
        `gripper_fault` from the devices' health; fill `CatchInputs`, step the
        `CatchStateMachine` (with `commanded_tcp`, the motion stage's sent state, read by the
        machine only when it plans the stop of the held aircraft), and turn its `CatchCommand`
        into `MotionStage.track()` / `follow()` (an `exact` target: that stop, sent as
        planned) / `stop()` and a gripper request.
write   answer the robot's state packet (every state gets exactly one command: the motion
        stage's validated setpoint while it runs; otherwise the hold of the last commanded
        position, so the RT link keeps streaming while DISARMED -- starting RT mode takes up to
        20 s on the controller), the gripper command (on a change of request), the record, the
        control replies, the flight dump chunk and the systemd watchdog.

After the tick (`after_tick`, called by the loop outside the three timed phases but inside the
period): `maintain()` of every device (reconnection work, each client's docstring says how),
ROBOT_STATUS, QTM's effective frame rate, the device descriptor set for the next wait, and the
operator log. Log lines (arm, abort with its reason,
phase changes, device health changes, flight dumps written) are never written inside a phase:
the tick puts a bounded event (kind, time, text: preexisting strings only) into a preallocated
ring, and `after_tick` formats and logs what is queued -- on the rare ticks that have events.
A full ring drops events and counts them (`events_dropped`).

Methods: "predictive" (the default) feeds the motion stage the catch point predicted
`catch.robot_latency_s` ahead with its velocity and acceleration; "direct" is the paper's
baseline: IK of the current filtered pose, no prediction, no velocity or acceleration
feed-forward.

Device loss: the state machine sees it through `robot_fault` (link lost, RUN_OUT, a stall
streak, DEMO_MODE / FEEDBACK_NOT_FOLLOWING, controller code, protective stop), `gripper_fault`
and `tracking_age_s` / `qtm_measuring`, and goes to its defined safe state (abort or fault);
the devices reconnect on their own in `maintain()`. `arm` is refused while any input is stale
or unhealthy; the reason names the controller's own not-ready condition (not in REMOTE, servo
off, E-stop, alarm code, HOLD / protective stop) where ROBOT_STATUS gives one.

Real-time discipline: every array is preallocated here; a tick allocates only transient
Python floats, small tuples and (rarely) strings, none of which survive it (the steady-state
test in tests/test_station.py checks 0 collections and no growth while ARMED and tracking).
"""

from __future__ import annotations

import enum
import logging
import math
import os

import numpy as np

from medportd.catching.phases import (CatchInputs, CatchStateMachine, GripperRequest,
                                      MotionRequest, Phase)
from medportd.devices.base import DeviceHealth
from medportd.devices.control import ControlServer
from medportd.devices.gripper import GripperClient
from medportd.devices.imu import ImuReader
from medportd.devices.qtm import QtmClient
from medportd.devices.yrc import RESPOND_RING, CommandStatus, YrcClient, YrcHealth
from medportd.estimation.catch_point import CatchPointPredictor
from medportd.estimation.filter import HealthFlag, TwoStageFilter
from medportd.estimation.sample_age import SampleAge
from medportd.flight_dumps import FlightDumps
from medportd.motion.commanded import CommandedTcp
from medportd.motion.ik import IkStatus
from medportd.motion.limits import ValidationStatus
from medportd.motion.model import yaw_of
from medportd.motion.stage import MotionStage, MotionStatus
from medportd.rt.recorder import Field

log = logging.getLogger("medportd")

METHODS = ("predictive", "direct")
EVENT_RING = 64
DEVICE_LOG_INTERVAL_NS = 1_000_000_000


class State(enum.IntEnum):
    """Lifecycle of the daemon (recorder field `state`); the catch phase is `Station.phase`."""
    STARTING = 0
    RUNNING = 1
    STOPPING = 2


class Event(enum.IntEnum):
    ARMED = 1
    ARM_REFUSED = 2
    ABORT = 3
    PHASE = 4
    DUMP = 5
    DEVICE = 6
    FAULT = 7


_TRACK = MotionRequest.TRACK
_STOP = MotionRequest.STOP
_IDLE = MotionRequest.IDLE
_G_OPEN = GripperRequest.OPEN
_G_CLOSE = GripperRequest.CLOSE
_G_NONE = GripperRequest.NONE
_SYNC = Phase.SYNC
_CAPTURE = Phase.CAPTURE
_ARMED = Phase.ARMED
_ABORT = Phase.ABORT
_FAULT = Phase.FAULT
_OK = DeviceHealth.OK
_DOWN = DeviceHealth.DOWN
_FAULT_H = DeviceHealth.FAULT
_MOTION_STOPPED = MotionStatus.STOPPED
_MOTION_HOLD = MotionStatus.HOLD
_IK_OK = IkStatus.OK
_IK_NEAR = IkStatus.NEAR_SINGULAR
_VALID_OK = ValidationStatus.OK
_NAN = math.nan
_YRC_STALL = YrcHealth.STALL
_SENT = CommandStatus.SENT
_RESPOND_MASK = RESPOND_RING - 1
_ROBOT_FAULT_TEXT = {
    YrcHealth.LINK_LOST: "robot link lost",
    YrcHealth.RUN_OUT: "robot link RUN_OUT (commands missed, controller braked)",
    YrcHealth.CONTROLLER_CODE: "robot controller error code",
    YrcHealth.FEEDBACK_NOT_FOLLOWING: "robot DEMO_MODE (feedback not following)",
    YrcHealth.RESTARTING: "robot link down (restarting RT mode)",
    YrcHealth.STOPPED: "robot link stopped",
}
_QTM_STALE = int(HealthFlag.QTM_STALE)
_IMU_STALE = int(HealthFlag.IMU_STALE)
_POSITION_UNCERTAIN = int(HealthFlag.POSITION_UNCERTAIN)


def build_devices(config, clock) -> dict:
    """name -> Device for every device of config.devices (not opened), on `clock`."""
    d = config.devices
    return {
        "qtm": QtmClient(d.qtm, clock),
        "imu": ImuReader(d.imu, clock),
        "robot": YrcClient(d.yrc, config.robot, clock),
        "gripper": GripperClient(d.gripper, clock),
    }


class FrameRateWatch:
    """QTM's effective frame rate over windows of `window_s` (it drops when markers crowd the
    volume): `measuring` is False below `min_rate_hz`. Updated outside the timed phases."""

    def __init__(self, min_rate_hz: float, window_s: float = 0.5):
        self.min_rate_hz = float(min_rate_hz)
        self.window_ns = int(window_s * 1e9)
        self.rate_hz = math.nan
        self.measuring = False
        self._start_ns = 0
        self._frames = 0

    def update(self, frames: int, now_ns: int) -> None:
        if now_ns - self._start_ns < self.window_ns:
            return
        if self._start_ns:
            self.rate_hz = (frames - self._frames) / ((now_ns - self._start_ns) * 1e-9)
            self.measuring = self.rate_hz >= self.min_rate_hz
        self._start_ns = now_ns
        self._frames = frames


def controller_not_ready(status) -> str | None:
    """The controller's own not-ready condition from a ROBOT_STATUS (None: ready or unknown).
    Order: what the operator must fix first."""
    if status is None:
        return None
    if status.e_stopped:
        return "controller E-stop pressed (release it and reset)"
    if status.in_error:
        return f"controller alarm {status.error_code} (reset it on the pendant)"
    if status.mode != 0:
        mode = {1: "TEACH", 2: "PLAY"}.get(status.mode, f"mode {status.mode}")
        return f"controller not in REMOTE ({mode}): set the mode key to REMOTE"
    if not status.drives_powered:
        return "controller servo off (servo power on)"
    if not status.motion_possible:
        return "controller HOLD or protective stop (motion not possible: check the scanners)"
    return None


class Station:
    """The TickLoop handler. See the module docstring.

    `config`: a medportd Config; `clock`: the loop's clock (`now_ns()`), shared with the device
    clients; `recorder`: the tick ring; `notifier`: sd_notify (None: none); `devices_enabled`:
    False runs the bare loop (host qualification, `--no-devices`); `realtime`: reported in
    status; `method`: "predictive" or "direct"; `devices`: name -> Device to use instead of
    the clients built from config.devices (tests, other backends)."""

    def __init__(self, config, clock, recorder, notifier=None, *, devices_enabled: bool = True,
                 realtime: bool = False, method: str = "predictive", devices: dict | None = None):
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        self.config = config
        self.clock = clock
        self.recorder = recorder
        self.notifier = notifier
        self.devices_enabled = devices_enabled
        self.realtime = realtime
        self.method = method
        self.state = State.STARTING
        self.loop = None
        period_s = 1.0 / config.loop.rate_hz
        self.filter = TwoStageFilter.from_config(config)
        self.motion = MotionStage(config)
        self.commanded_tcp = CommandedTcp(self.motion)   # evaluated only when the stop is planned
        self.predictor = CatchPointPredictor(config.frames.station_from_world,
                                             config.catch.catch_point_body_m,
                                             period_s, config.station.jerk_time_constant_s)
        self.catch = _build_catch(config, method)
        self.qtm_rate = FrameRateWatch(config.station.qtm_min_rate_hz)
        self.qtm_age = SampleAge(config.devices.qtm.latency_s)
        self.imu_age = SampleAge(config.devices.imu.latency_s)
        self.qtm_age_s = 0.0
        self.imu_age_s = 0.0
        self.inputs = CatchInputs()
        self.inputs.not_ready = "starting"
        if devices is None:
            devices = build_devices(config, clock) if devices_enabled else {}
        self.devices = devices
        self._qtm = devices.get("qtm")
        self._imu = devices.get("imu")
        self._robot = devices.get("robot")
        self._gripper = devices.get("gripper")
        self._device_list = tuple(devices.values())
        self._health = {name: DeviceHealth.CLOSED for name in devices}
        self.control = ControlServer(config.control, self.handle_request)
        self.dumps = FlightDumps(config, recorder)
        self._horizon_s = config.catch.robot_latency_s if method == "predictive" else 0.0
        self._stall_limit = config.station.stall_streak_ticks
        self._wake_fds: tuple[int, ...] = ()
        self._next_watchdog_ns = 0
        # per-tick samples (the clients own the objects; None when nothing new)
        self._pose = None
        self._imu_sample = None
        self._robot_state = None
        self._gripper_fb = None
        self._qtm_arg = None
        self._last_tracked_ns = 0
        self._body_unseen = ("QTM does not see the body " + repr(config.devices.qtm.body)
                             + " (untracked frames: markers hidden or out of the volume)")
        self._tracked_fresh_ns = int(config.filter.qtm_stale_s * 1e9)
        self._qtm_arg_of = None
        self._imu_arg = None
        self._imu_arg_of = None
        # motion
        self._engaged = False            # the motion stage owns the setpoint
        self._commanding = False         # this tick's command comes from the motion stage
        self._gripper_request = _G_NONE
        self._stall_streak = 0
        self._last_tcp = np.full(3, _NAN)
        self._last_tcp_ns = 0
        self.tcp_position_m = np.full(3, _NAN)
        self.tcp_yaw_rad = _NAN
        self.tracking_error_m = np.full(3, _NAN)
        self.tracking_error_mm = _NAN
        self._phase = self.catch.phase
        self.respond_ns = -1
        # the event ring (single producer: the tick; single consumer: after_tick)
        self._ev_kind = [0] * EVENT_RING
        self._ev_ns = [0] * EVENT_RING
        self._ev_text = [""] * EVENT_RING
        self._ev_head = 0                # next slot to write
        self._ev_tail = 0                # next slot to log
        self.events_dropped = 0
        self._device_logged_ns: dict[str, int] = {}
        self._device_unlogged: dict[str, int] = {}
        self.not_ready_reason: str | None = "starting"

    # ---- devices ----------------------------------------------------------------------------

    def open_devices(self) -> None:
        """Open every device (bounded; a peer that is not there leaves it DOWN and maintain()
        retries). Raises DeviceError only for what a retry cannot fix (a config value)."""
        for name, device in self.devices.items():
            device.open()
            self._health[name] = device.health()
            log.info("device %s: %s", name, device.health_detail())
        self._refresh_wake_fds()

    def close_devices(self) -> None:
        for device in self._device_list:
            try:
                device.close()
            except Exception as exc:     # shutdown must go on
                log.warning("closing %s: %s", device.name, exc)

    def _refresh_wake_fds(self) -> None:
        robot = self._robot
        fd = robot.fileno() if robot is not None else -1
        if fd < 0:
            if self._wake_fds:
                self._wake_fds = ()
        elif self._wake_fds != (fd,):
            self._wake_fds = (fd,)

    # ---- the tick ---------------------------------------------------------------------------

    def wake_fds(self) -> tuple[int, ...]:
        return self._wake_fds       # the robot's state packet paces the tick (never control)

    @property
    def phase(self):
        return self.catch.phase

    def read(self, loop) -> None:
        self.loop = loop
        rec_i = self.recorder.scratch_i
        rec_i[Field.state] = self.state
        now = loop.wake_ns
        qtm, imu, robot, gripper = self._qtm, self._imu, self._robot, self._gripper
        if qtm is not None:
            pose = self._pose = qtm.poll()
            if qtm.last_sample_ns:
                rec_i[Field.qtm_age_ns] = now - qtm.last_sample_ns
            if pose is not None:
                if pose.tracked:
                    rec_i[Field.qtm_fresh] = 1
                    self._last_tracked_ns = now
                else:
                    rec_i[Field.qtm_fresh] = 2
        if imu is not None:
            self._imu_sample = sample = imu.poll()
            if imu.last_sample_ns:
                rec_i[Field.imu_age_ns] = now - imu.last_sample_ns
            rec_i[Field.imu_fresh] = 1 if sample is not None else 0
        if robot is not None:
            self._robot_state = state = robot.poll()
            if robot.last_sample_ns:
                rec_i[Field.robot_age_ns] = now - robot.last_sample_ns
            rec_i[Field.robot_fresh] = 1 if state is not None else 0
        if gripper is not None:
            self._gripper_fb = fb = gripper.poll()
            if gripper.last_sample_ns:
                rec_i[Field.gripper_age_ns] = now - gripper.last_sample_ns
            rec_i[Field.gripper_fresh] = 1 if fb is not None else 0
        self.control.receive(now)

    def update(self, loop) -> None:
        now = loop.wake_ns
        now_s = now * 1e-9
        rec_f = self.recorder.scratch_f
        rec_i = self.recorder.scratch_i
        # ---- filter: world frame
        pose = self._pose
        qtm_arg = None
        if pose is not None and pose.tracked:
            if self._qtm_arg_of is not pose:     # the client's one pose object: one tuple
                self._qtm_arg = (pose.position_m, pose.rotation)
                self._qtm_arg_of = pose
            qtm_arg = self._qtm_arg
            self.qtm_age_s = self.qtm_age.age_s(pose.timestamp_us, pose.rx_ns, now)
            rec_f[Field.qtm_position_m:Field.qtm_position_m + 3] = pose.position_m
        sample = self._imu_sample
        imu_arg = None
        if sample is not None:
            if self._imu_arg_of is not sample:
                self._imu_arg = (sample.gyro_radps, sample.accel_mps2)
                self._imu_arg_of = sample
            imu_arg = self._imu_arg
            self.imu_age_s = self.imu_age.age_s(sample.timestamp_us, sample.rx_ns, now)
            rec_f[Field.imu_gyro_radps:Field.imu_gyro_radps + 3] = sample.gyro_radps
            rec_f[Field.imu_accel_mps2:Field.imu_accel_mps2 + 3] = sample.accel_mps2
        filt = self.filter
        if self.devices_enabled:
            filt.tick(now_s, qtm_arg, imu_arg, self.qtm_age_s, self.imu_age_s)
        predictor = self.predictor
        valid = predictor.update(filt, self._horizon_s, jerk_on=True) \
            if self.devices_enabled else False

        # ---- TCP feedback: FK of pos_fb
        state = self._robot_state
        if state is not None:
            position, rotation = self.motion.model.fk(state.pos_fb_rad)
            tcp = self.tcp_position_m
            last = self._last_tcp
            dt = (state.rx_ns - self._last_tcp_ns) * 1e-9
            inputs = self.inputs
            vel = inputs.tcp_velocity_mps
            if self._last_tcp_ns and 0.0 < dt < 0.05:
                inv = 1.0 / dt
                for i in range(3):
                    p = float(position[i])
                    vel[i] = (p - last[i]) * inv
                    last[i] = p
                    tcp[i] = p
            else:
                for i in range(3):
                    p = float(position[i])
                    vel[i] = 0.0
                    last[i] = p
                    tcp[i] = p
            self._last_tcp_ns = state.rx_ns
            self.tcp_yaw_rad = yaw_of(rotation)
            inputs.tcp_position_m[:] = tcp
            inputs.tcp_yaw_rad = self.tcp_yaw_rad

        # ---- inputs of the state machine
        inputs = self.inputs
        inputs.now_s = now_s
        inputs.estimate_valid = valid
        if valid:
            inputs.catch_position_m[:] = predictor.position_m
            inputs.catch_velocity_mps[:] = predictor.velocity_mps
            inputs.catch_acceleration_mps2[:] = predictor.acceleration_mps2
            inputs.catch_position_cov[:] = predictor.position_cov
            euler = predictor.euler_rad
            inputs.roll_rad = float(euler[0])
            inputs.pitch_rad = float(euler[1])
            inputs.yaw_rad = float(euler[2])
            inputs.yaw_rate_radps = predictor.yaw_rate_radps
            inputs.attitude_sigma_rad[:] = predictor.attitude_sigma_rad
            rec_f[Field.est_position_m:Field.est_position_m + 3] = predictor.body_position_m
            rec_f[Field.est_velocity_mps:Field.est_velocity_mps + 3] = \
                predictor.body_velocity_mps
            rec_f[Field.est_euler_rad:Field.est_euler_rad + 3] = euler
            rec_f[Field.est_sigma_m:Field.est_sigma_m + 3] = predictor.position_sigma_m
            rec_f[Field.catch_position_m:Field.catch_position_m + 3] = predictor.position_m
        health = filt.health
        inputs.tracking_age_s = health.qtm_position_age_s
        qtm = self._qtm
        inputs.qtm_measuring = qtm is not None and qtm.measuring and self.qtm_rate.measuring
        self._device_faults(inputs)
        inputs.not_ready = self.not_ready_reason = self._not_ready(inputs, valid)
        motion = self.motion
        ik = motion.ik_status
        inputs.ik_failed = self._engaged and ik is not _IK_OK and ik is not _IK_NEAR
        inputs.setpoint_refused = self._engaged and motion.validation_status != _VALID_OK
        inputs.overrun_streak = loop.late_streak
        # What the robot has been commanded: the motion stage's sent state while it owns the
        # setpoint (the state machine plans the stop of the held aircraft from it).
        inputs.commanded_tcp = self.commanded_tcp if self._engaged else None

        # ---- the state machine, then motion
        catch = self.catch
        cmd = catch.step(inputs)
        phase = catch.phase
        if phase is not self._phase:
            self._phase_changed(phase, now)
        request = cmd.motion
        self._commanding = False
        # Carrying the aircraft: the joints' limits with it as payload (`MotionStage.carry`).
        motion.carry(inputs.gripper_holding)
        robot = self._robot
        if self._engaged and (robot is None or not robot.streaming):
            self._engaged = False      # the link went down: restart from the new seed
        if request == _TRACK:
            if self._engage():
                if cmd.exact:     # the stop of the held aircraft: sent as planned (both methods)
                    motion.follow(cmd.target_position_m, cmd.target_yaw_rad)
                elif self.method == "predictive" and cmd.feed_forward:
                    # intercept the aircraft while following it; the machine's own profiles
                    # (the retreat) come to rest: planned as given
                    motion.track(cmd.target_position_m, cmd.target_yaw_rad,
                                 cmd.target_velocity_mps, cmd.target_yaw_rate_radps,
                                 cmd.target_acceleration_mps2, 0.0,
                                 phase == _ARMED or phase == _SYNC or phase == _CAPTURE)
                else:
                    motion.track(cmd.target_position_m, cmd.target_yaw_rad)
                self._commanding = True
        elif self._engaged:
            if request == _STOP or motion.status is not _MOTION_STOPPED:
                motion.stop()
                self._commanding = True
            else:
                self._engaged = False      # at rest: hold the last commanded position
        if cmd.gripper != _G_NONE:
            self._gripper_request = cmd.gripper

        # ---- tracking error (the state machine's: the TCP feedback minus the target it was
        # commanded one robot latency ago), while following the aircraft
        err = self.tracking_error_m
        if phase == _SYNC or phase == _CAPTURE:
            e0, e1, e2 = catch.tracking_error_m
            err[0] = e0
            err[1] = e1
            err[2] = e2
            self.tracking_error_mm = 1e3 * math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            rec_f[Field.tracking_error_m:Field.tracking_error_m + 3] = err
        else:
            err[:] = _NAN
            self.tracking_error_mm = _NAN
        rec_i[Field.phase] = phase
        rec_i[Field.motion_request] = request
        rec_f[Field.f_t] = catch.f_t
        if request == _TRACK:
            rec_f[Field.target_position_m:Field.target_position_m + 3] = cmd.target_position_m
            rec_f[Field.target_yaw_rad] = cmd.target_yaw_rad
        rec_f[Field.tcp_position_m:Field.tcp_position_m + 3] = self.tcp_position_m
        rec_f[Field.tcp_yaw_rad] = self.tcp_yaw_rad

    def _engage(self) -> bool:
        """Hand the setpoint to the motion stage, starting at rest from what the robot was
        last commanded. False while the robot link is not streaming."""
        if self._engaged:
            return True
        robot = self._robot
        if robot is None or not robot.streaming or robot.latest is None:
            return False
        self.motion.reset(robot.guard.out_rad)
        self._engaged = True
        return True

    def _device_faults(self, inputs) -> None:
        robot = self._robot
        fault = None
        if robot is not None:
            h = self._health["robot"]
            link = robot.link_health
            if h == _FAULT_H or h == _DOWN:
                fault = _ROBOT_FAULT_TEXT.get(robot.fault if robot.fault is not None else link,
                                              "robot link down")
            if link == _YRC_STALL:
                self._stall_streak += 1
                if self._stall_streak >= self._stall_limit and fault is None:
                    fault = "robot link stall streak"
            else:
                self._stall_streak = 0
            status = robot.robot_status
            if fault is None and status is not None and robot.streaming and \
                    (not status.motion_possible or status.e_stopped):
                fault = "protective stop" if not status.e_stopped else "E-stop"
        inputs.robot_fault = fault
        gripper = self._gripper
        gfault = None
        fb = None
        if gripper is not None:
            h = self._health["gripper"]
            if h == _FAULT_H:
                gfault = "gripper fault"
            elif h == _DOWN:
                gfault = "gripper link lost"
            fb = gripper.latest if gripper.last_sample_ns else None
        inputs.gripper_fault = gfault
        if fb is not None:
            inputs.gripper_holding = fb.holding
            pos = fb.position
            inputs.jaw_position = 0.25 * (float(pos[0]) + float(pos[1]) + float(pos[2])
                                          + float(pos[3]))

    def _not_ready(self, inputs, valid: bool) -> str | None:
        """None when every input is fresh and healthy and the link is in sync; else the
        reason, the controller's own condition first."""
        if not self.devices_enabled:
            return "--no-devices runs the bare loop; there is nothing to command"
        robot = self._robot
        if robot is not None and robot.streaming:
            reason = controller_not_ready(robot.robot_status)
            if reason is not None:
                return reason
        health = self._health          # as after the last tick (after_tick keeps it)
        for device in self._device_list:
            h = health[device.name]
            if h != _OK:
                return device.name + " " + h.name.lower() + ": " + device.health_detail()
        rate = self.qtm_rate
        qtm = self._qtm
        if qtm is not None and not rate.measuring:
            return ("QTM frame rate not measured yet" if rate.rate_hz != rate.rate_hz else
                    "QTM not measuring (" + format(rate.rate_hz, ".0f") + " Hz < "
                    + format(rate.min_rate_hz, "g") + " Hz)")
        if qtm is not None and self.loop is not None and \
                self.loop.wake_ns - self._last_tracked_ns > self._tracked_fresh_ns:
            return self._body_unseen
        if not valid:
            return "filter not initialised (no QTM pose fused yet)"
        flags = self.filter.health.flags
        if flags & _QTM_STALE:
            return "filter: QTM position stale"
        if flags & _IMU_STALE:
            return "filter: IMU stale"
        if flags & _POSITION_UNCERTAIN:
            return "filter: position too uncertain"
        if inputs.robot_fault is not None:
            return inputs.robot_fault
        if inputs.gripper_fault is not None:
            return inputs.gripper_fault
        return None

    def write(self, loop) -> None:
        rec_i = self.recorder.scratch_i
        rec_f = self.recorder.scratch_f
        rec_i[Field.state] = self.state
        robot = self._robot
        self.respond_ns = -1
        if robot is not None and self._robot_state is not None:
            # the state this tick read gets its one answer
            if self._commanding:
                sent = robot.command(self.motion.q_setpoint)
                rec_i[Field.setpoint_status] = self.motion.validation_status
            else:
                sent = robot.command(robot.guard.out_rad)   # hold: streaming, nothing moves
            if sent == _SENT:
                rec_f[Field.q_setpoint_rad:Field.q_setpoint_rad + 6] = robot.guard.out_rad
                self.respond_ns = int(robot.respond_ns[(robot.respond_count - 1)
                                                       & _RESPOND_MASK])
                rec_i[Field.respond_ns] = self.respond_ns
        if robot is not None:
            state = self._robot_state
            if state is not None:
                rec_f[Field.q_feedback_rad:Field.q_feedback_rad + 6] = state.pos_fb_rad
        gripper = self._gripper
        if gripper is not None:
            request = self._gripper_request
            if request != _G_NONE:
                if request == _G_OPEN:
                    gripper.open_jaws()
                else:
                    gripper.close_on()
                self._gripper_request = _G_NONE
            rec_f[Field.jaw_position] = self.inputs.jaw_position
        rec_i[Field.motion_status] = self.motion.status if self._engaged else -1
        self.control.flush()
        done = self.dumps.step()
        if done is not None:
            self._event(Event.DUMP, loop.wake_ns, done)
        notifier = self.notifier
        if notifier is not None and notifier.enabled and \
                loop.late_streak < self.config.loop.watchdog_late_ticks:
            if loop.wake_ns >= self._next_watchdog_ns:
                notifier.watchdog()
                self._next_watchdog_ns = loop.wake_ns + (notifier.watchdog_interval_ns
                                                         or 1_000_000_000)

    def after_tick(self, loop) -> None:
        """Outside the timed phases: device maintenance, the wake set, the operator log."""
        now = self.clock.now_ns()
        qtm = self._qtm
        if qtm is not None:
            self.qtm_rate.update(qtm.counters.frames, now)
        robot = self._robot
        if robot is not None and robot.streaming:
            robot.poll_status()          # ROBOT_STATUS, pushed on change (non-blocking)
        health = self._health
        for device in self._device_list:
            device.maintain(now)
            h = device.health()
            if h != health[device.name]:
                health[device.name] = h
                self._event(Event.DEVICE, now, device.name)
        self._refresh_wake_fds()
        if self._ev_head != self._ev_tail:
            self._log_events()
        if self._device_unlogged:
            self._log_settled_devices(now)

    def on_fault(self, loop, exc: BaseException) -> None:
        self.abort("fault: " + type(exc).__name__)

    # ---- events and the operator log -----------------------------------------------------

    def _event(self, kind: int, t_ns: int, text: str) -> None:
        head = self._ev_head
        if head - self._ev_tail >= EVENT_RING:
            self.events_dropped += 1
            return
        i = head % EVENT_RING
        self._ev_kind[i] = kind
        self._ev_ns[i] = t_ns
        self._ev_text[i] = text
        self._ev_head = head + 1

    def _log_events(self) -> None:
        while self._ev_tail != self._ev_head:
            i = self._ev_tail % EVENT_RING
            kind, text = self._ev_kind[i], self._ev_text[i]
            self._ev_text[i] = ""
            self._ev_tail += 1
            if kind == Event.PHASE:
                reason = self.catch.abort_reason
                if text in ("ABORT", "FAULT") and reason:
                    log.warning("phase %s (%s)", text, reason)
                else:
                    log.info("phase %s", text)
            elif kind == Event.ARMED:
                log.info("armed")
            elif kind == Event.ARM_REFUSED:
                log.info("arm %s", text)
            elif kind == Event.ABORT:
                log.warning("abort requested: %s", text)
            elif kind == Event.DUMP:
                log.info("flight dump written: %s", text)
            elif kind == Event.DEVICE:
                # A link that flaps (a stall, recovered within ticks) logs at most once per
                # DEVICE_LOG_INTERVAL_NS, saying how many changes it left out.
                t_ns = self._ev_ns[i]
                if t_ns - self._device_logged_ns.get(text, -DEVICE_LOG_INTERVAL_NS) < \
                        DEVICE_LOG_INTERVAL_NS:
                    self._device_unlogged[text] = self._device_unlogged.get(text, 0) + 1
                    continue
                self._device_logged_ns[text] = t_ns
                skipped = self._device_unlogged.pop(text, 0)
                device = self.devices[text]
                log.info("device %s: %s (%s)%s", text, self._health[text].name,
                         device.health_detail(),
                         f" [{skipped} earlier changes within 1 s not logged]" if skipped
                         else "")
            elif kind == Event.FAULT:
                log.error("tick fault: %s", text)
        if self.events_dropped:
            log.warning("%d operator log events dropped (ring full)", self.events_dropped)
            self.events_dropped = 0

    def _log_settled_devices(self, now_ns: int) -> None:
        """A device whose last changes were left out of the log: its state now, once the
        interval has passed (so the log never ends on a state the device has left)."""
        for name in list(self._device_unlogged):
            if now_ns - self._device_logged_ns.get(name, 0) >= DEVICE_LOG_INTERVAL_NS:
                skipped = self._device_unlogged.pop(name)
                self._device_logged_ns[name] = now_ns
                log.info("device %s: %s (%s) [%d changes within 1 s not logged]", name,
                         self._health[name].name, self.devices[name].health_detail(), skipped)

    def _phase_changed(self, phase, now_ns: int) -> None:
        self._phase = phase
        self._event(Event.PHASE, now_ns, phase.name)
        if phase == _ABORT or phase == _FAULT:
            reason = self.catch.abort_reason or phase.name.lower()
            self.dumps.start(reason, now_ns)

    # ---- lifecycle (control protocol) ------------------------------------------------------

    def arm(self) -> str | None:
        """None: armed; else the refusal reason."""
        now = self.loop.wake_ns if self.loop is not None else self.clock.now_ns()
        if not self.devices_enabled:
            reason = "refused: --no-devices runs the bare loop; there is nothing to command"
        else:
            reason = self.catch.arm(self.inputs)
            if reason is not None:
                reason = "refused: " + reason
        if reason is None:
            self._event(Event.ARMED, now, "")
            if self.catch.phase is not self._phase:
                self._phase_changed(self.catch.phase, now)
        else:
            self._event(Event.ARM_REFUSED, now, reason)
        return reason

    def abort(self, reason: str) -> None:
        """Abort whatever runs (the state machine's jerk-limited stop, then retreat) and dump
        the flight recorder."""
        now = self.loop.wake_ns if self.loop is not None else self.clock.now_ns()
        self.catch.request_abort(reason)
        self._event(Event.ABORT, now, reason)
        self.dumps.start(reason, now)

    def start_dump(self, reason: str, rate_limited: bool = True) -> None:
        self.dumps.start(reason, self.clock.now_ns(), rate_limited)

    def finish_dump(self) -> None:
        path = self.dumps.finish()
        if path is not None:
            log.info("flight dump written: %s", path)

    def handle_request(self, request: dict) -> dict:
        cmd = request["cmd"]
        if cmd == "status":
            return self.status()
        if cmd == "arm":
            reason = self.arm()
            if reason is not None:
                return {"ok": False, "cmd": "arm", "error": reason,
                        "state": self.state_name(), "phase": self.catch.phase.name.lower()}
            return {"ok": True, "cmd": "arm", "state": self.state_name(),
                    "phase": self.catch.phase.name.lower()}
        if cmd == "abort":
            self.abort("abort command")
            return {"ok": True, "cmd": "abort", "state": self.state_name(),
                    "phase": self.catch.phase.name.lower()}
        return {"ok": False, "cmd": cmd, "error": f"unknown command {cmd!r} "
                "(known: status, arm, abort)"}

    def state_name(self) -> str:
        """`starting` / `stopping` around the loop; while it runs, the catch phase."""
        if self.state is State.RUNNING:
            return self.catch.phase.name.lower()
        return self.state.name.lower()

    def status(self) -> dict:
        """What `medportctl status --json` prints (allocates: outside the hot path)."""
        loop = self.loop
        now = self.clock.now_ns()
        catch = self.catch
        devices = {}
        for name, device in self.devices.items():
            age = device.sample_age_s(now)
            devices[name] = {
                "health": device.health().name.lower(),
                "detail": device.health_detail(),
                "age_s": age if math.isfinite(age) else None,
                "last_error": device.last_error,
            }
        if self._qtm is not None:
            rate = self.qtm_rate.rate_hz
            devices["qtm"]["frame_rate_hz"] = rate if rate == rate else None
            devices["qtm"]["measuring"] = self._qtm.measuring and self.qtm_rate.measuring
        last_fault = catch.last_fault
        err = self.tracking_error_mm
        f_t = catch.f_t
        return {
            "ok": True, "cmd": "status",
            "state": self.state_name(),
            "phase": catch.phase.name.lower(),
            "method": self.method,
            "armable": self.not_ready_reason is None,
            "not_ready": self.not_ready_reason,
            "abort_reason": catch.abort_reason,
            "last_fault": ({"time_s": last_fault[0], "reason": last_fault[1]}
                           if last_fault is not None else None),
            "f_t": f_t if f_t == f_t else None,
            "tracking_error_mm": err if err == err else None,
            "devices": devices,
            "ticks": loop.tick + 1 if loop is not None else 0,
            "overruns": loop.overruns if loop is not None else 0,
            "faults": loop.faults if loop is not None else 0,
            "device_misses": loop.device_misses if loop is not None else 0,
            "gc_collections": loop.gc_collections if loop is not None else 0,
            "period_us": self.config.period_ns / 1000,
            "uptime_s": (now - loop.start_ns) / 1e9 if loop is not None else 0.0,
            "realtime": self.realtime,
            "devices_enabled": self.devices_enabled,
            "pid": os.getpid(),
            "recorder": str(self.recorder.path),
            "dumps": list(self.dumps.written),
            "dump_counts": dict(self.dumps.counts),
            "control": dict(vars(self.control.counters)),
            "filter": self.filter.health.as_dict() if self.devices_enabled else None,
        }


def _build_catch(config, method: str):
    return CatchStateMachine(config.catch, None, period_s=1.0 / config.loop.rate_hz,
                             feed_forward=method == "predictive")
