"""The one configuration: YAML -> frozen dataclasses, every error naming the file, line and key.

A section is a frozen dataclass whose fields are declared with `setting(...)`: a default, a unit
and one line of meaning, and optional bounds (`lo`, `hi`), a choice list, or a fixed length for
tuples. The loader walks the YAML node tree (so it knows each key's line), rejects unknown keys,
wrong types and out-of-range values with `ConfigError("etc/medport.yaml:12: rt.priority: must be
1..98, got 120")`, and builds the dataclasses. `--set dotted.key=VALUE` overrides are parsed as
YAML and validated like the file; their errors name the override instead of a line.

A section may define `check(self) -> list[tuple[str, str]]` for cross-field rules; each returned
(field name, message) is reported at that field's line.

Numbers in any float notation (`1e-5`, `5e-3`, `1E+3`, `.5`) are numbers, in the file and in
`--set` (YAML 1.1, which PyYAML implements, wants a dot and a signed exponent and would read
`1e-5` as a string). A file with no settings at all (empty, or comments only) is refused: it
is far more likely the wrong file than a wish for every default. A relative path in a setting
declared with `path=True` is relative to the directory of the file that sets it (a `--set`
value: to the current directory), so that every program reading the same file finds the same
files.

Supported field types: bool, int, float, str, `X | None`, `tuple[T, ...]`, fixed-length
`tuple[T, T, T]`, and nested section dataclasses.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import types
import typing
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from medportd.errors import ConfigError

DEFAULT_CONFIG_PATH = Path("/etc/medport/medport.yaml")


def setting(default: Any, doc: str = "", *, unit: str = "", lo: float | None = None,
            hi: float | None = None, choices: tuple | None = None, length: int | None = None,
            path: bool = False):
    """Declare a config field. `lo`/`hi` bound numbers (and every element of a numeric tuple);
    `path=True` marks a file-system path (a relative one is relative to the config file)."""
    meta = {"doc": doc, "unit": unit, "lo": lo, "hi": hi, "choices": choices, "length": length,
            "path": path}
    if dataclasses.is_dataclass(default) or isinstance(default, type):
        factory = default if isinstance(default, type) else (lambda d=default: d)
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def section(cls):
    """Decorator: a frozen, keyword-only config section."""
    return dataclass(frozen=True, kw_only=True)(cls)


# --------------------------------------------------------------------------------------------
# Sections. Each one is owned by the subsystem that reads it; etc/medport.yaml documents them.
# --------------------------------------------------------------------------------------------

@section
class Pose:
    """A rigid transform parent <- child: translation then Z-Y-X Euler rotation."""
    xyz_m: tuple[float, float, float] = setting((0.0, 0.0, 0.0), "translation", unit="m", length=3)
    rpy_rad: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll))", unit="rad",
        length=3, lo=-2 * math.pi, hi=2 * math.pi)


@section
class RtConfig:
    priority: int = setting(80, "SCHED_FIFO priority of the loop", lo=1, hi=98)
    cpus: tuple[int, ...] = setting((1,), "CPU affinity of the process (empty: leave as is)",
                                    lo=0, hi=1023)
    lock_memory: bool = setting(True, "mlockall(MCL_CURRENT|MCL_FUTURE) at start-up")


@section
class LoopConfig:
    rate_hz: float = setting(250.0, "tick rate", unit="Hz", lo=1.0, hi=2000.0)
    watchdog_late_ticks: int = setting(
        25, "consecutive late ticks after which WATCHDOG=1 pings stop", lo=1, hi=100000)


@section
class RecorderConfig:
    path: str = setting("/run/medport/recorder.bin", "memory-mapped tick ring file", path=True)
    seconds: float = setting(60.0, "length of the ring", unit="s", lo=1.0, hi=3600.0)
    dump_dir: str = setting("/var/lib/medport/flights",
                            "where the flight recorder dumps the last seconds on abort or crash",
                            path=True)
    dump_seconds: float = setting(10.0, "how much history a dump holds; also the shortest "
                                  "interval between two dumps", unit="s", lo=0.1, hi=3600.0)
    max_dumps: int = setting(50, "dump files kept in dump_dir; the oldest are removed",
                             lo=1, hi=100000)

    def check(self):
        if self.dump_seconds > self.seconds:
            return [("dump_seconds", f"must not exceed recorder.seconds ({self.seconds:g})")]
        return []


@section
class ControlConfig:
    socket: str = setting("/run/medport/control.sock", "UNIX stream socket of medportctl",
                          path=True)
    mode: int = setting(0o660, "file mode of the socket", lo=0, hi=0o777)
    group: str | None = setting(None, "group that owns the socket (null: the daemon's group)")
    max_clients: int = setting(8, "connections served at once; more are closed", lo=1, hi=1024)
    max_line_bytes: int = setting(4096, "longest request line; longer closes the connection",
                                  unit="bytes", lo=64, hi=1 << 20)
    max_bytes_per_tick: int = setting(8192, "bytes read from all clients in one tick",
                                      unit="bytes", lo=64, hi=1 << 22)
    max_us_per_tick: float = setting(
        100.0, "time budget of the control socket's work in one tick (accept, read, answer, "
        "close); the rest waits for the next tick", unit="us", lo=10.0, hi=4000.0)


# ---- devices: each device module owns its subsection --------------------------------------

AXIS_CHOICES = ("+x", "-x", "+y", "-y", "+z", "-z")


def _axes_check(name: str, axes: tuple[str, str, str]) -> list[tuple[str, str]]:
    """A signed axis permutation must use each of x, y, z exactly once."""
    if sorted(a[1] for a in axes) != ["x", "y", "z"]:
        return [(name, "must name each of x, y, z exactly once (e.g. [+x, -y, -z])")]
    return []


@section
class QtmConfig:
    """The QTM RT link: TCP control channel, UDP 6D stream (medportd.devices.qtm)."""
    host: str = setting("127.0.0.1", "address of the QTM computer; UDP datagrams from any other "
                        "source address are dropped")
    port: int = setting(22223, "QTM's little-endian RT TCP port (base port + 1)", lo=1, hi=65535)
    body: str = setting("aircraft", "name of the rigid body (6D) to follow, as in QTM's 6D "
                        "parameters")
    protocol_versions: tuple[str, ...] = setting(
        ("1.25", "1.24", "1.23", "1.22", "1.21"),
        "RT protocol versions tried in order until QTM accepts one (>= 1.21 for the 6D XML)")
    udp_port: int = setting(0, "local UDP port QTM streams to (0: the OS picks one; it is sent "
                            "in StreamFrames)", lo=0, hi=65535)
    udp_bind_address: str = setting("0.0.0.0", "local address the UDP stream socket binds to")
    udp_rcvbuf_bytes: int = setting(65536, "SO_RCVBUF of the UDP stream socket", unit="bytes",
                                    lo=4096, hi=1 << 24)
    frequency_divisor: int = setting(1, "stream every n-th captured frame (1: AllFrames)", lo=1,
                                     hi=1000)
    connect_timeout_s: float = setting(0.5, "TCP connect timeout at set-up", unit="s", lo=0.01,
                                       hi=30.0)
    reply_timeout_s: float = setting(2.0, "wait for each set-up reply (welcome, version, "
                                     "parameters)", unit="s", lo=0.01, hi=30.0)
    stale_s: float = setting(0.1, "health STALE when no pose was accepted for this long",
                             unit="s", lo=0.004, hi=10.0)
    reconnect_interval_s: float = setting(1.0, "pause between reconnection attempts after the "
                                          "link is lost (attempts never block a tick)", unit="s",
                                          lo=0.01, hi=60.0)
    latency_s: float = setting(
        0.006, "known capture-to-read latency of a QTM frame, from commissioning (the shortest "
        "seen; it cannot be measured without a shared clock): the sample's age is this plus "
        "how much later than the fastest frame of the last seconds it arrived "
        "(medportd.estimation.sample_age)", unit="s", lo=0.0, hi=1.0)
    world_axes: tuple[str, str, str] = setting(
        ("+x", "+y", "+z"), "world x, y, z as signed QTM global axes (QTM set up with another "
        "AxisUpwards, e.g. [+x, -z, +y] for Y up)", length=3, choices=AXIS_CHOICES)
    body_axes: tuple[str, str, str] = setting(
        ("+x", "+y", "+z"), "aircraft body x (forward), y (left), z (up) as signed axes of the "
        "rigid body defined in QTM", length=3, choices=AXIS_CHOICES)

    def check(self):
        return _axes_check("world_axes", self.world_axes) + _axes_check("body_axes",
                                                                        self.body_axes)


@section
class ImuConfig:
    """The aircraft IMU over the radio modem (medportd.devices.imu; frame format in README)."""
    port: str = setting("/dev/ttyUSB0", "pyserial URL of the modem: a device path, a pty path "
                        "or socket://host:port")
    baudrate: int = setting(460800, "serial line rate (>= 230400 for 250 Hz of 39-byte frames)",
                            unit="bit/s", lo=1200, hi=12_000_000)
    body_axes: tuple[str, str, str] = setting(
        ("+x", "+y", "+z"), "body x (forward), y (left), z (up) as signed axes of the modem's "
        "IMU (an FRD-mounted IMU: [+x, -y, -z])", length=3, choices=AXIS_CHOICES)
    buffer_bytes: int = setting(4096, "preallocated receive buffer", unit="bytes", lo=256,
                                hi=1 << 20)
    stale_s: float = setting(0.05, "health STALE when no sample was accepted for this long",
                             unit="s", lo=0.004, hi=10.0)
    reopen_interval_s: float = setting(0.5, "pause between attempts to reopen a vanished port",
                                       unit="s", lo=0.01, hi=60.0)
    latency_s: float = setting(
        0.003, "known sampling-to-read latency of an IMU frame, from commissioning (the "
        "shortest seen; the paper's modem: < 4 ms) (medportd.estimation.sample_age)", unit="s",
        lo=0.0, hi=1.0)

    def check(self):
        return _axes_check("body_axes", self.body_axes)


@section
class YrcConfig:
    """YRC1000 micro real-time link (medportd.devices.yrc); the controller is the server."""
    host: str = setting("192.168.255.1", "controller IP address (TCP and UDP)")
    motion_port: int = setting(50243, "TCP port of START/STOP_RT_MODE (MOTION_CTRL)", lo=1,
                               hi=65535)
    status_port: int = setting(50241, "TCP port of ROBOT_STATUS (0: do not read the status)",
                               lo=0, hi=65535)
    udp_port: int = setting(50244, "UDP port of the real-time stream", lo=1, hi=65535)
    connect_timeout_s: float = setting(2.0, "TCP connect timeout", unit="s", lo=0.01, hi=60.0)
    reply_timeout_s: float = setting(1.0, "wait for a MOTION_REPLY", unit="s", lo=0.01, hi=60.0)
    busy_retries: int = setting(3, "START answered BUSY: STOP then START again, this many times",
                                lo=0, hi=20)
    hello_delay_s: float = setting(0.08, "delay between START's reply and the one UDP hello",
                                   unit="s", lo=0.0, hi=5.0)
    first_state_timeout_s: float = setting(
        30.0, "wait for the first IDLE state after the hello (controller start-up takes up to "
        "~20 s)", unit="s", lo=0.1, hi=120.0)
    status_timeout_s: float = setting(1.0, "wait for the first ROBOT_STATUS message", unit="s",
                                      lo=0.01, hi=30.0)
    require_motion_possible: bool = setting(
        True, "refuse to start when ROBOT_STATUS says motion_possible = 0 (DEMO_MODE)")
    restart_delay_s: float = setting(
        0.5, "maintain(): after a lost link, wait this long between closing the old connection "
        "and START_RT_MODE (the controller serves one motion connection and closes a second "
        "one at once until it has seen the old one close)", unit="s", lo=0.0, hi=60.0)
    restart_interval_s: float = setting(
        2.0, "maintain(): pause between restart attempts that failed", unit="s", lo=0.05,
        hi=600.0)
    link_timeout_s: float = setting(0.1, "no state packet for this long: health LINK_LOST",
                                    unit="s", lo=0.008, hi=10.0)
    sync_grace_cycles: int = setting(
        4, "cycles after (re)entering RUN before a not-IN_SYNC axis counts as OUT_OF_SYNC "
        "(the controller spends 3 on INIT_0, INIT_1, OUT_OF_SYNC)", lo=0, hi=1000)
    follow_tolerance_rad: float = setting(
        0.002, "feedback-follows-command check: allowed |pos_set - pos_fb| at rest", unit="rad",
        lo=1e-5, hi=1.0)
    follow_lag_s: float = setting(
        0.25, "feedback-follows-command check: allowed lag of pos_fb behind pos_set (adds "
        "lag * recent speed to the tolerance); at least the servo's dead time plus what its "
        "acceleration limit adds in a fast move (~40 ms + v / (2 a): up to ~0.18 s with the "
        "caught aircraft)", unit="s", lo=0.0, hi=2.0)
    follow_fault_s: float = setting(
        0.1, "feedback not following for this long: health FEEDBACK_NOT_FOLLOWING (DEMO_MODE)",
        unit="s", lo=0.004, hi=5.0)
    frozen_motion_rad: float = setting(
        3e-4, "frozen-encoder check (DEMO_MODE at any speed): pos_set moved this far while "
        "pos_fb stayed bit-identical", unit="rad", lo=1e-5, hi=0.1)
    frozen_s: float = setting(
        0.15, "frozen-encoder check: ... and for at least this long (more than the servo's "
        "dead time)", unit="s", lo=0.05, hi=5.0)
    stop_decel_radps2: float = setting(
        10.0, "deceleration cap of the stop ramp (also capped by ACC_MAX)", unit="rad/s^2",
        lo=0.1, hi=5000.0)
    stop_jerk_radps3: float = setting(200.0, "jerk cap of the stop ramp", unit="rad/s^3",
                                      lo=1.0, hi=1e6)
    stop_timeout_s: float = setting(
        3.0, "close(): longest ramp-and-settle before STOP_RT_MODE is sent anyway", unit="s",
        lo=0.01, hi=60.0)
    settle_cycles: int = setting(
        5, "cycles at rest (pos_set unchanged) before STOP_RT_MODE is sent", lo=0, hi=1000)


@section
class GripperConfig:
    """The 4-jaw servo gripper on its serial link (medportd.devices.gripper)."""
    port: str = setting("/dev/ttyUSB1", "serial device (or pyserial URL) of the gripper")
    baudrate: int = setting(115200, "serial speed", unit="baud", lo=1200, hi=4000000)
    feedback_timeout_s: float = setting(
        0.1, "no valid feedback frame for this long: health LINK_LOST", unit="s", lo=0.005,
        hi=10.0)
    reopen_interval_s: float = setting(0.5, "pause between attempts to reopen a vanished port",
                                       unit="s", lo=0.01, hi=60.0)
    close_torque: float = setting(
        0.6, "default torque limit of a close command, fraction of the servos' maximum",
        lo=0.01, hi=1.0)
    closed_load: float = setting(
        0.5, "a jaw counts as holding when its load reaches this fraction of the torque limit",
        lo=0.05, hi=1.0)


@section
class DevicesConfig:
    qtm: QtmConfig = setting(QtmConfig, "Qualisys Track Manager RT stream")
    imu: ImuConfig = setting(ImuConfig, "aircraft IMU over the radio modem")
    yrc: YrcConfig = setting(YrcConfig, "YRC1000 micro real-time interface")
    gripper: GripperConfig = setting(GripperConfig, "4-jaw servo gripper")


# ---- frames ---------------------------------------------------------------------------------

@section
class FramesConfig:
    station_from_world: Pose = setting(Pose, "QTM (world) frame expressed in the station frame")
    station_from_base: Pose = setting(
        Pose(xyz_m=(0.0, 0.0, 0.75)),
        "robot base (controller ROBOT frame) expressed in the station frame")


# ---- estimation -----------------------------------------------------------------------------

@section
class FilterConfig:
    """The two-stage Kalman filter (medportd.estimation). Noise defaults: the source paper."""
    qtm_position_sigma_m: float = setting(5e-3, "QTM position noise, 1 sigma per axis", unit="m",
                                          lo=1e-6, hi=1.0)
    qtm_attitude_sigma_rad: float = setting(5e-5, "QTM attitude noise, 1 sigma per Euler angle",
                                            unit="rad", lo=1e-7, hi=1.0)
    gyro_sigma_radps: float = setting(3e-3, "IMU angular-rate noise, 1 sigma per axis",
                                      unit="rad/s", lo=1e-6, hi=10.0)
    accel_sigma_mps2: float = setting(3e-2, "IMU specific-force noise, 1 sigma per axis",
                                      unit="m/s^2", lo=1e-5, hi=10.0)
    jerk_psd: float = setting(30.0, "process noise: white jerk driving the acceleration states",
                              unit="(m/s^3)^2/Hz", lo=1e-6, hi=1e6)
    angular_accel_psd: float = setting(
        1.0, "process noise: white angular acceleration driving the body-rate states",
        unit="(rad/s^2)^2/Hz", lo=1e-8, hi=1e6)
    offset_psd: float = setting(
        1e-5, "process noise: random walk of the acceleration offsets (gravity, QTM tilt, bias)",
        unit="(m/s^2)^2/Hz", lo=0.0, hi=10.0)
    accel_bias_window_s: float = setting(
        20.0, "time constant of the window over which the IMU's body-frame specific-force bias "
        "is fitted from the offsets and the attitude; 0 disables (the paper's world-frame "
        "offsets only)", unit="s", lo=0.0, hi=1e5)
    accel_bias_min_excursion_rad: float = setting(
        0.03, "RMS attitude excursion over the window below which a bias direction is left to "
        "the world-frame offsets (regularisation of the fit)", unit="rad", lo=0.0, hi=1.0)
    gravity_mps2: float = setting(9.80665, "initial z acceleration offset (gravity)",
                                  unit="m/s^2", lo=9.7, hi=9.9)
    initial_velocity_sigma_mps: float = setting(1.5, "1 sigma of the velocity at initialisation",
                                                unit="m/s", lo=1e-3, hi=100.0)
    initial_accel_sigma_mps2: float = setting(
        3.5, "1 sigma of the acceleration at initialisation", unit="m/s^2", lo=1e-3, hi=100.0)
    initial_offset_sigma_mps2: float = setting(
        0.5, "1 sigma of the acceleration offsets at initialisation", unit="m/s^2", lo=1e-4,
        hi=10.0)
    initial_rate_sigma_radps: float = setting(
        1.0, "1 sigma of the body rates at initialisation without a gyro sample", unit="rad/s",
        lo=1e-4, hi=100.0)
    qtm_gate_chi2: float = setting(
        21.11, "QTM gate: reject a position or attitude whose squared Mahalanobis distance "
        "exceeds this (3 dof; 21.11 = P 0.9999); 0 disables", lo=0.0, hi=1e6)
    imu_gate_chi2: float = setting(
        25.9, "IMU gate: the same for gyro and specific force (25.9 = P 0.99999); 0 disables",
        lo=0.0, hi=1e6)
    gate_reset_after: int = setting(
        12, "consecutive rejections of one measurement after which the filter resets those "
        "states to the measurement (a real jump, not an outlier)", lo=1, hi=100000)
    qtm_stale_s: float = setting(0.1, "health flag QTM_STALE when no QTM position was fused "
                                 "for longer than this", unit="s", lo=0.0, hi=60.0)
    imu_stale_s: float = setting(0.02, "health flag IMU_STALE when no IMU sample was fused for "
                                 "longer than this", unit="s", lo=0.0, hi=60.0)
    position_sigma_limit_m: float = setting(
        0.01, "health flag POSITION_UNCERTAIN when the position 1 sigma (largest axis) exceeds "
        "this", unit="m", lo=0.0, hi=10.0)


# ---- robot and motion -----------------------------------------------------------------------

@section
class IkConfig:
    """Damped-least-squares IK (medportd.motion.ik)."""
    max_iterations: int = setting(6, "Gauss-Newton steps per solve (per tick)", lo=1, hi=1000)
    position_tolerance_m: float = setting(1e-4, "converged when the TCP position error is "
                                          "below this", unit="m", lo=1e-9, hi=0.1)
    rotation_tolerance_rad: float = setting(1e-4, "converged when the TCP rotation error is "
                                            "below this", unit="rad", lo=1e-9, hi=0.1)
    damping: float = setting(1e-3, "base damping lambda0 of the least-squares step (added to "
                             "the error-dependent damping)", lo=0.0, hi=1.0)
    max_step_rad: float = setting(0.3, "largest joint step of one iteration", unit="rad",
                                  lo=1e-3, hi=3.0)
    max_condition: float = setting(60.0, "Jacobian condition number above which a solution "
                                   "is NEAR_SINGULAR", lo=1.0, hi=1e9)


HC10DTP_JOINTS = ("joint_1_s", "joint_2_l", "joint_3_u", "joint_4_r", "joint_5_b", "joint_6_t")


@section
class RobotConfig:
    joint_names: tuple[str, ...] = setting(HC10DTP_JOINTS, "URDF joint names, base to tool",
                                           length=6)
    joint_lower_rad: tuple[float, ...] = setting(
        (-3.66519, -3.14159, -5.06145, -3.66519, -3.14159, -3.66519),
        "lower joint limits (HC10DTP-B00 URDF)", unit="rad", length=6, lo=-7.0, hi=7.0)
    joint_upper_rad: tuple[float, ...] = setting(
        (3.66519, 3.14159, 5.06145, 3.66519, 3.14159, 3.66519),
        "upper joint limits (HC10DTP-B00 URDF)", unit="rad", length=6, lo=-7.0, hi=7.0)
    max_velocity_radps: tuple[float, ...] = setting(
        (2.26893, 2.26893, 3.14159, 3.14159, 4.36332, 4.36332),
        "joint speed limits (HC10DTP specification)", unit="rad/s", length=6, lo=0.0, hi=10.0)
    inc_factor: float = setting(
        1.0, "INC_FACTOR sent in every command: the controller's per-cycle increment cap is "
        "maxIncrement * inc_factor (medportd.hc10)", lo=1e-3, hi=1.0)
    acc_factor: float = setting(
        0.05, "ACC_FACTOR sent in every command: the cap on the change of increment per cycle "
        "is 2 * maxIncrement * acc_factor (medportd.hc10)", lo=1e-3, hi=1.0)
    max_acceleration_radps2: tuple[float, ...] = setting(
        (10.0, 10.0, 12.5, 21.3, 21.3, 25.7),
        "arm-side joint acceleration limits (Yaskawa publishes none): 92 % of the servo's torque "
        "limit with the gripper as payload (sim.robot servo model), so that commands stay inside "
        "the axis limits (DESIGN.md §3: beyond them the servo lags up to ~50 ms more); the "
        "smoother uses the smaller of these and the controller's ACC cap", unit="rad/s^2", length=6, lo=1.0,
        hi=1e4)
    held_max_acceleration_radps2: tuple[float, ...] = setting(
        (7.5, 7.5, 9.4, 16.8, 16.8, 20.5),
        "joint acceleration limits while the gripper holds the aircraft: 92 % (as "
        "max_acceleration_radps2) of the servo's torque limit with the gripper and the aircraft "
        "as payload (2 + 7.5 kg; sim.robot servo model: 1/a linear in the payload, 8.1, 8.1, "
        "10.2, 18.3, 18.3, 22.3 rad/s^2); the stop of the held aircraft is planned inside them "
        "(catch.decel_joint_use_fraction) and the last check refuses a setpoint beyond them "
        "once the gripper holds (measure on the robot)", unit="rad/s^2", length=6, lo=0.1,
        hi=1e4)
    follow_tilt_accel_radps2: float = setting(
        1.0, "a path sent as planned (the held aircraft's stop, MotionStage.follow) brakes the "
        "gripper's roll and pitch, which the smoother left moving (~1e-3 rad), to rest within "
        "this angular acceleration; the stop's joint fit reserves its joint accelerations "
        "(catching.deceleration; 5 asked U for ~3.6 rad/s^2 more than the fit planned, paper "
        "seed 45, which the held check refused)", unit="rad/s^2", lo=0.01, hi=1000.0)
    follow_tilt_jerk_radps3: float = setting(
        500.0, "... and this angular jerk (a sixth of the wrist joints' max_jerk_radps3, as "
        "catch.decel_yaw_recover_jerk_radps3)", unit="rad/s^3", lo=0.1, hi=1e5)
    max_jerk_radps3: tuple[float, ...] = setting(
        (3000.0, 3000.0, 3000.0, 3000.0, 3000.0, 3000.0),
        "joint jerk limits of the smoother (the controller has none): benchmarks/tracking.py "
        "with the 30 ms horizon through the simulated servo; at 10000 the plans still command "
        "bursts at the acceleration limit, at 3000 the commanded accelerations follow the "
        "target's", unit="rad/s^3", length=6, lo=1.0, hi=1e6)
    tracking_horizon_s: float = setting(
        0.03, "planning horizon of the smoother for a moving target: Ruckig plans to the target "
        "state extrapolated this far ahead and takes at least this long (medportd.motion."
        "smoothing); 0: the time-optimal one-cycle re-plan. 0.03 from benchmarks/tracking.py "
        "through the simulated servo: 12-30 ms track a consistent feed-forward best, >= 30 ms "
        "also absorbs a noisy one, > 30 ms makes SYNC converge too slowly "
        "(tests/test_catching_motion_loop.py)", unit="s", lo=0.0, hi=0.5)
    controller_cap_fraction: float = setting(
        0.95, "fraction of the controller's INC_MAX/ACC_MAX (after one and two pulses of "
        "rounding) that the smoother may use", lo=0.1, hi=1.0)
    flange_from_tcp: Pose = setting(
        Pose(xyz_m=(0.2, 0.0, 0.0), rpy_rad=(0.0, math.pi / 2, 0.0)),
        "gripper TCP expressed in the flange frame (TCP z along the flange x axis)")
    config_lower_rad: tuple[float, ...] = setting(
        (-2.0, -0.8, -1.45, -1.5, 0.3, -3.5),
        "configuration type: lower joint limits the IK keeps to (away from singularities; "
        "chosen by `medportd taskspace`)", unit="rad", length=6, lo=-7.0, hi=7.0)
    config_upper_rad: tuple[float, ...] = setting(
        (2.0, 1.4, 1.4, 1.5, 3.0, 3.5),
        "configuration type: upper joint limits the IK keeps to", unit="rad", length=6,
        lo=-7.0, hi=7.0)
    ik: IkConfig = setting(IkConfig, "inverse kinematics solver")

    def check(self):
        problems = []
        if any(upper <= lower for lower, upper in zip(self.joint_lower_rad, self.joint_upper_rad)):
            problems.append(("joint_upper_rad", "must exceed joint_lower_rad on every joint"))
        if any(upper <= lower for lower, upper in zip(self.config_lower_rad,
                                                      self.config_upper_rad)):
            problems.append(("config_upper_rad", "must exceed config_lower_rad on every joint"))
        if any(c < j for c, j in zip(self.config_lower_rad, self.joint_lower_rad)):
            problems.append(("config_lower_rad", "must not be below joint_lower_rad"))
        if any(c > j for c, j in zip(self.config_upper_rad, self.joint_upper_rad)):
            problems.append(("config_upper_rad", "must not exceed joint_upper_rad"))
        if any(h > a for h, a in zip(self.held_max_acceleration_radps2,
                                     self.max_acceleration_radps2)):
            problems.append(("held_max_acceleration_radps2", "must not exceed "
                             "max_acceleration_radps2 on any joint (the aircraft adds payload)"))
        return problems


# ---- the catch ------------------------------------------------------------------------------

@section
class TaskSpaceConfig:
    """The box T in the station frame where a catch may happen."""
    x_m: tuple[float, float] = setting((0.3, 0.9), "x range (min, max)", unit="m", lo=-5, hi=5)
    y_m: tuple[float, float] = setting((-0.5, 0.5), "y range (min, max)", unit="m", lo=-5, hi=5)
    z_m: tuple[float, float] = setting((1.3, 1.7), "z range (min, max)", unit="m", lo=-5, hi=5)
    margin_m: float = setting(0.05, "how far the TCP may stray outside T before a setpoint is "
                              "refused", unit="m", lo=0.0, hi=1.0)

    def check(self):
        return [(name, "must be (min, max) with min < max")
                for name in ("x_m", "y_m", "z_m") if getattr(self, name)[0] >= getattr(self, name)[1]]


_DEG = math.pi / 180.0
_GRAVITY_MPS2 = 9.80665


@section
class CatchConfig:
    """The catch state machine (medportd.catching): phases, F_t, tolerances, deceleration.

    Tolerances are in the gripper frame (x along the fuselage, y lateral, z up; DESIGN.md §2,
    source paper §2.3.5); the sign convention of each Δ is in the README ("The catch")."""
    task_space: TaskSpaceConfig = setting(TaskSpaceConfig, "task space T (station frame)")
    catch_point_body_m: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "the catch point in the aircraft body frame: where the closed jaws hold "
        "the fuselage, relative to the QTM rigid body's origin", unit="m", length=3, lo=-2.0,
        hi=2.0)
    robot_latency_s: float = setting(
        0.044, "setpoint-to-TCP latency the catch inputs are predicted across: the servo's "
        "~40 ms dead time (source paper) plus one 4 ms command cycle", unit="s", lo=0.0, hi=1.0)
    wait_position_m: tuple[float, float, float] = setting(
        (0.6, 0.0, 1.45), "TCP waiting point in ARMED while there is no estimate (inside T)",
        unit="m", length=3, lo=-5.0, hi=5.0)
    wait_inset_m: float = setting(
        0.05, "P_T0 (the waiting point on the predicted trajectory) keeps this far inside T's "
        "faces", unit="m", lo=0.0, hi=1.0)
    wait_speed_mps: float = setting(
        0.5, "ARMED: the TCP target moves toward P_T0 at most this fast (P_T0 follows the "
        "noisy velocity estimate)", unit="m/s", lo=0.01, hi=5.0)
    entry_horizon_s: float = setting(
        2.0, "how far ahead along the estimated velocity P_T0 looks for the entry into T",
        unit="s", lo=0.0, hi=60.0)
    sync_offset_m: float = setting(
        0.12, "SYNC: the TCP follows this far below the catch point (the open jaws clear the "
        "fuselage)", unit="m", lo=0.0, hi=1.0)
    fuselage_reach_m: float = setting(
        0.6, "ARMED: the fuselage reaches this far along its axis from the catch point, plus "
        "the open jaws' own reach (beyond it the jaws are past the nose or the tail)",
        unit="m", lo=0.0, hi=5.0)
    fuselage_clearance_m: float = setting(
        0.25, "ARMED: the open jaws are clear of the fuselage's side this far across its axis "
        "from the catch point (half its width plus an open jaw's distance from the gripper's "
        "axis plus a margin)", unit="m", lo=0.0, hi=5.0)
    jaw_gap_m: float = setting(
        0.05, "ARMED: the fuselage is between the open jaws while its catch point is at most "
        "this far across from the gripper's axis (an open jaw's distance from the axis less "
        "half the fuselage's width)", unit="m", lo=0.0, hi=1.0)
    wait_backoff_m: float = setting(
        0.7, "ARMED: an aircraft too low for the open jaws to wait sync_offset_m below it (T's "
        "floor) is waited for this far along its fuselage's axis from the catch point, as far "
        "as T allows (fuselage_reach_m plus a margin)", unit="m", lo=0.0, hi=5.0)
    wait_backoff_ramp_m: float = setting(
        0.02, "... the back-off grows from none at a vertical clearance of sync_offset_m to all "
        "of it at this much less (the jaw tips are under the fuselage up to "
        "sync_offset_m - half height - jaw tips, 0.02 m)", unit="m", lo=0.001, hi=1.0)
    backoff_lookahead_s: float = setting(
        0.3, "ARMED back-off: the aircraft's descent counts this far ahead for whether it is "
        "too low to wait under, and the clearance across its axis grows by its speed toward "
        "the jaws' side times this (latency plus the time the TCP needs to follow)",
        unit="s", lo=0.0, hi=5.0)
    approach_speed_mps: float = setting(
        0.5, "ARMED, following the aircraft in T: the target closes the gap from where it "
        "waited to the follow target at this speed relative to the aircraft, and the offset "
        "below the catch point rises at most this fast (a step of up to T's size is refused "
        "by the last check)", unit="m/s", lo=0.01, hi=10.0)
    approach_offset_m: float = setting(
        0.1, "SYNC: extra depth below the sync offset while the TCP is off to the side of the "
        "aircraft (the open jaws pass under the fuselage, not into its side)", unit="m",
        lo=0.0, hi=1.0)
    approach_error_lo_m: float = setting(
        0.01, "... none of it up to this horizontal tracking error", unit="m", lo=0.0, hi=1.0)
    approach_error_hi_m: float = setting(
        0.04, "... all of it from this horizontal tracking error on", unit="m", lo=0.001,
        hi=1.0)
    escape_speed_mps: float = setting(
        0.5, "ARMED, after the follow target left T (through a face or the ceiling) with the "
        "open jaws not yet clear of the fuselage: the TCP follows the aircraft's vertical "
        "motion, its offset below the catch point deepening at this speed relative to it to "
        "sync_offset_m + approach_offset_m (a step of that depth failed the IK at T's corners)",
        unit="m/s", lo=0.01, hi=10.0)
    sync_entry_error_m: float = setting(
        0.005, "ARMED -> SYNC: with the aircraft in T the TCP follows it (still ARMED) and SYNC "
        "starts once the horizontal tracking error stays at or below this for 5 ticks", unit="m", lo=0.0005, hi=1.0)
    grip_offset_m: float = setting(
        0.0, "the TCP's distance below the catch point when the fuselage sits in the closed "
        "jaws (Δz = 0)", unit="m", lo=-0.5, hi=0.5)
    capture_rise_s: float = setting(
        0.35, "CAPTURE: duration of the jerk-limited (quintic) rise from the sync offset to the "
        "grip height", unit="s", lo=0.02, hi=5.0)
    f_t_threshold: float = setting(
        0.9, "CAPTURE starts when F_t stays at or above this", lo=0.0, hi=1.0)
    f_t_hold_ticks: int = setting(5, "... for this many consecutive ticks", lo=1, hi=100000)
    min_sync_s: float = setting(
        0.5, "... and SYNC has lasted this long (the arm's transients from catching up with "
        "the aircraft settle before it is gripped: they would be force on the fuselage)",
        unit="s", lo=0.0, hi=60.0)
    f_t_close_threshold: float = setting(
        0.5, "the jaws close at the planned moment only if F_t (for the remaining time to "
        "contact) is at or above this", lo=0.0, hi=1.0)
    close_wait_s: float = setting(
        0.1, "how long past the planned moment the jaws may wait for F_t to recover before the "
        "capture aborts", unit="s", lo=0.0, hi=5.0)
    tolerance_x_m: tuple[float, float] = setting(
        (-0.06, 0.06), "Δx tolerance along the fuselage (source paper: ±60 mm)", unit="m",
        lo=-1.0, hi=1.0)
    tolerance_y_m: tuple[float, float] = setting(
        (-0.02, 0.02), "Δy tolerance, lateral (source paper: ±20 mm)", unit="m", lo=-1.0,
        hi=1.0)
    tolerance_z_m: tuple[float, float] = setting(
        (-0.045, 0.0), "Δz tolerance, up (source paper: -45...0 mm)", unit="m", lo=-1.0,
        hi=1.0)
    tolerance_roll_rad: tuple[float, float] = setting(
        (-20 * _DEG, 20 * _DEG), "Δroll tolerance (source paper: ±20 deg)", unit="rad",
        lo=-math.pi, hi=math.pi)
    tolerance_pitch_rad: tuple[float, float] = setting(
        (-5 * _DEG, 5 * _DEG), "Δpitch tolerance (source paper: ±5 deg)", unit="rad",
        lo=-math.pi, hi=math.pi)
    tolerance_yaw_rad: tuple[float, float] = setting(
        (-10 * _DEG, 10 * _DEG), "Δyaw tolerance (source paper: ±10 deg)", unit="rad",
        lo=-math.pi, hi=math.pi)
    wall_decel_mps2: float = setting(
        5.0, "SYNC/CAPTURE: near a face of T the target's outward velocity is limited so that "
        "a stop at this deceleration ends inside T + task_space.margin_m", unit="m/s^2",
        lo=0.1, hi=100.0)
    capture_z_slack_m: float = setting(
        0.015, "CAPTURE: the follow target may be clipped onto T's floor or ceiling by up to "
        "this much before the capture counts as leaving T (the Δz tolerance leaves 22.5 mm on "
        "either side of the grip aim)", unit="m", lo=0.0, hi=0.1)
    capture_clearance_m: float = setting(
        0.02, "F_t's room check before CAPTURE wants the capture's targets this far inside the "
        "box whose leaving aborts it (the prediction over the rise is not exact)", unit="m",
        lo=0.0, hi=0.5)
    capture_room_accel_mps2: float = setting(
        0.3, "F_t's room check before CAPTURE: the capture's path (the catch point "
        "extrapolated at constant acceleration, from now to the contact) must stay inside T "
        "by capture_clearance_m + this x t^2 / 2 at t ahead: the aircraft acceleration the "
        "prediction does not know (~1 sigma: the extrapolation error grows as sigma t^2 / 2)",
        unit="m/s^2", lo=0.0, hi=100.0)
    capture_final_accel_mps2: float = setting(
        1.0, "CAPTURE, the last robot latency before the planned contact (executed on the held "
        "aircraft): the target's horizontal velocity follows the aircraft's predicted "
        "acceleration and approaches the fresh prediction's at most at this much more, its "
        "position by at most this x period^2 per tick", unit="m/s^2", lo=0.0, hi=100.0)
    max_contact_speed_mps: tuple[float, float, float] = setting(
        (0.3, 0.15, 0.2), "F_t is 0 while the TCP's velocity error (against the target "
        "commanded one latency ago) exceeds this along gripper x, y, z: the jaws would meet the "
        "fuselage at that speed (with ~50 ms of foam: about max_force_n x 0.8)", unit="m/s",
        length=3, lo=0.001, hi=10.0)
    tracking_sigma_m: float = setting(
        0.003, "F_t: 1 sigma per axis of the TCP's following error at contact beyond the "
        "current tracking error (servo noise, unmodelled lag)", unit="m", lo=0.0, hi=1.0)
    max_tracking_gap_s: float = setting(
        0.308, "abort when no QTM position was fused for longer than this (source paper: the "
        "prediction reaches the 20 mm y tolerance after ~308 ms)", unit="s", lo=0.004, hi=10.0)
    aircraft_mass_kg: float = setting(7.5, "take-off mass (source paper)", unit="kg", lo=0.1,
                                      hi=100.0)
    max_force_n: tuple[float, float, float] = setting(
        (75.0, 37.5, 110.0), "permitted force of the gripper on the fuselage along gripper x "
        "(longitudinal), y (lateral, radial), z (vertical, radial, carries the weight); the "
        "paper gives no figures (README)", unit="N", length=3, lo=0.1, hi=10000.0)
    force_use_fraction: float = setting(
        0.8, "share of max_force_n the deceleration profile plans with (the rest is for the "
        "servo's following error)", lo=0.05, hi=1.0)
    weight_carried_fraction: float = setting(
        1.0, "share of the aircraft's weight the gripper carries once it holds (1: thrust cut "
        "at the catch; 0: the aircraft still hovers on its own thrust)", lo=0.0, hi=1.0)
    max_decel_mps2: float = setting(
        15.0, "robot side: largest TCP acceleration of the deceleration profile, per axis",
        unit="m/s^2", lo=0.1, hi=100.0)
    decel_jerk_mps3: float = setting(
        150.0, "jerk of the deceleration profile, per axis", unit="m/s^3", lo=1.0, hi=1e5)
    decel_yaw_accel_radps2: float = setting(
        5.0, "angular deceleration of the yaw rate after the catch", unit="rad/s^2", lo=0.01,
        hi=1000.0)
    decel_yaw_jerk_radps3: float = setting(
        100.0, "angular jerk of the yaw deceleration", unit="rad/s^3", lo=0.1, hi=1e5)
    decel_joint_use_fraction: float = setting(
        0.8, "share of robot.held_max_acceleration_radps2 the stop of the held aircraft plans "
        "its joint accelerations with (J^-1 at the stop's start; the rest covers the Jacobian's "
        "change over the stop and its falling velocity term; the last check refuses beyond "
        "the full limits)", lo=0.05, hi=1.0)
    decel_at_contact: bool = setting(
        True, "start the stop of the held aircraft one robot latency before the planned "
        "contact (every setpoint executed once the jaws hold is then the stop's: the capture's "
        "last tracking commands, up to -9 m/s^2 lateral from Ruckig, were executed on the held "
        "aircraft, paper seed 78: 44 N lateral), not when the gripper reports holding")
    decel_recover_jerk_mps3: float = setting(
        500.0, "jerk that brings a commanded acceleration beyond the force budget back inside "
        "at the start of the deceleration, per axis (about a third of the joints' "
        "robot.max_jerk_radps3 at the TCP's shortest lever in T)", unit="m/s^3", lo=1.0,
        hi=1e5)
    decel_yaw_recover_jerk_radps3: float = setting(
        500.0, "angular jerk that brings a commanded yaw acceleration beyond "
        "decel_yaw_accel_radps2 back inside at the start of the deceleration (a sixth of the "
        "T joint's robot.max_jerk_radps3)", unit="rad/s^3", lo=0.1, hi=1e5)
    max_overrun_streak: int = setting(
        5, "abort after this many consecutive overrun ticks", lo=1, hi=100000)
    gripper_closing_time_s: float = setting(
        0.15, "full open-to-closed travel time of the jaws (the gripper simulator's figure; "
        "measure on the gripper)", unit="s", lo=0.001, hi=10.0)
    gripper_contact_position: float = setting(
        0.35, "jaw position (1 open, 0 closed) where the jaws meet the fuselage", lo=0.0,
        hi=1.0)
    gripper_latency_s: float = setting(
        0.005, "from the CLOSE command to the jaws moving (serial link and servo)", unit="s",
        lo=0.0, hi=1.0)
    jaws_missed_position: float = setting(
        0.2, "jaws closed past this position without holding: the capture missed", lo=0.0,
        hi=1.0)
    grip_confirm_s: float = setting(
        0.1, "after the planned contact, how long the gripper may take to report holding",
        unit="s", lo=0.0, hi=5.0)
    rest_speed_mps: float = setting(
        0.01, "ABORT: the TCP counts as at rest below this speed", unit="m/s", lo=1e-4, hi=1.0)
    retreat_speed_mps: float = setting(
        0.25, "ABORT: peak TCP speed of the retreat to P_T0", unit="m/s", lo=0.01, hi=2.0)
    retreat_tolerance_m: float = setting(
        0.02, "ABORT: the retreat is done when the TCP is this close to P_T0", unit="m",
        lo=1e-4, hi=1.0)

    def check(self):
        problems = []
        for name in ("tolerance_x_m", "tolerance_y_m", "tolerance_z_m", "tolerance_roll_rad",
                     "tolerance_pitch_rad", "tolerance_yaw_rad"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                problems.append((name, "must be (min, max) with min < max"))
        if self.sync_offset_m <= self.grip_offset_m:
            problems.append(("sync_offset_m", f"must exceed grip_offset_m "
                             f"({self.grip_offset_m:g})"))
        weight_n = self.weight_carried_fraction * self.aircraft_mass_kg * _GRAVITY_MPS2
        if self.force_use_fraction * self.max_force_n[2] <= weight_n:
            problems.append(("max_force_n", f"force_use_fraction x z force must exceed the "
                             f"carried weight ({weight_n:.1f} N)"))
        half_z = 0.5 * (self.tolerance_z_m[1] - self.tolerance_z_m[0])
        if self.capture_z_slack_m >= half_z:
            problems.append(("capture_z_slack_m", f"must be below half the Δz tolerance "
                             f"({half_z * 1e3:g} mm): the fuselage must stay in the jaws"))
        if self.jaw_gap_m >= self.fuselage_clearance_m:
            problems.append(("jaw_gap_m", "must be below fuselage_clearance_m"))
        if self.wait_backoff_m < self.fuselage_reach_m:
            problems.append(("wait_backoff_m", "must be at least fuselage_reach_m (the jaws "
                             "wait beyond the fuselage's end)"))
        if self.approach_error_hi_m <= self.approach_error_lo_m:
            problems.append(("approach_error_hi_m", "must exceed approach_error_lo_m"))
        if self.jaws_missed_position >= self.gripper_contact_position:
            problems.append(("jaws_missed_position", "must be below gripper_contact_position"))
        t = self.task_space
        inside = all(lo <= p <= hi for p, (lo, hi) in
                     zip(self.wait_position_m, (t.x_m, t.y_m, t.z_m)))
        if not inside:
            problems.append(("wait_position_m", "must lie inside catch.task_space"))
        return problems



# ---- the tick handler -----------------------------------------------------------------------

@section
class StationConfig:
    """The daemon's tick handler (medportd/station.py)."""
    jerk_time_constant_s: float = setting(
        0.02, "low-pass time constant of the jerk estimate (rate of change of the filtered "
        "acceleration) that makes the prediction constant-jerk (0: no low-pass)", unit="s",
        lo=0.0, hi=1.0)
    qtm_min_rate_hz: float = setting(
        100.0, "QTM frames arriving slower than this over 0.5 s (or No-More-Data): 'QTM not "
        "measuring'", unit="Hz", lo=0.0, hi=2000.0)
    stall_streak_ticks: int = setting(
        5, "consecutive RUN_STALL states that count as a robot link fault", lo=1, hi=10000)


# ---- simulated station ----------------------------------------------------------------------

@section
class SimAircraftConfig:
    """The hover-flight model (medportd.sim.aircraft). Deviation defaults: the source paper."""
    setpoint_m: tuple[float, float, float] = setting(
        (0.6, 0.0, 1.6), "hover setpoint in the world (QTM) frame", unit="m", length=3,
        lo=-100.0, hi=100.0)
    heading_rad: float = setting(0.0, "yaw setpoint", unit="rad", lo=-math.pi, hi=math.pi)
    wind_mps: float = setting(5.8, "mean wind; scales every deviation by 0.3 + 0.7 wind/5.8 "
                              "(5.8 m/s: the paper's data; rated limit 10 m/s)", unit="m/s",
                              lo=0.0, hi=15.0)
    horizontal_sigma_m: float = setting(0.2, "per-axis x/y deviation at 5.8 m/s wind", unit="m",
                                        lo=0.0, hi=5.0)
    vertical_sigma_m: float = setting(0.1, "z deviation at 5.8 m/s wind", unit="m", lo=0.0,
                                      hi=5.0)
    roll_3sigma_rad: float = setting(0.07, "3 sigma roll deviation", unit="rad", lo=0.0, hi=1.0)
    pitch_3sigma_rad: float = setting(0.03, "3 sigma pitch deviation", unit="rad", lo=0.0,
                                      hi=1.0)
    yaw_3sigma_rad: float = setting(0.31, "3 sigma yaw deviation", unit="rad", lo=0.0, hi=3.0)
    approach_from_m: tuple[float, float, float] = setting(
        (3.0, 0.0, 1.0), "start of the approach relative to the setpoint (outside the task "
        "space)", unit="m", length=3, lo=-100.0, hi=100.0)
    approach_duration_s: float = setting(
        8.0, "minimum-jerk approach from the start to the setpoint over [0, this]; 0: hover "
        "from the start", unit="s", lo=0.0, hi=600.0)


@section
class SimQtmConfig:
    """QTM RT server simulator (medportd.sim.qtm_server); probabilities are per frame."""
    host: str = setting("127.0.0.1", "address the simulator listens on")
    port: int = setting(22223, "TCP port of the simulator (0: the OS picks one)", lo=0,
                        hi=65535)
    bodies: tuple[str, ...] = setting(("aircraft",), "rigid bodies defined (6D order); the "
                                      "first follows the truth source, the others are untracked")
    frequency_hz: float = setting(250.0, "capture rate", unit="Hz", lo=1.0, hi=2000.0)
    position_sigma_m: float = setting(5e-3, "pose noise: position, per axis", unit="m", lo=0.0,
                                      hi=1.0)
    rotation_sigma_rad: float = setting(5e-5, "pose noise: rotation, per axis", unit="rad",
                                        lo=0.0, hi=1.0)
    outlier_probability: float = setting(0.0, "chance of an outlier (position jump)", lo=0.0,
                                         hi=1.0)
    outlier_m: float = setting(0.1, "size of an outlier's position jump", unit="m", lo=0.0,
                               hi=10.0)
    gap_probability: float = setting(0.0, "chance a detection gap (NaN body) starts", lo=0.0,
                                     hi=1.0)
    gap_s: float = setting(0.1, "length of a detection gap", unit="s", lo=0.0, hi=60.0)
    gap_s_range: tuple[float, float] | None = setting(
        None, "each gap's length uniform in [min, max] instead of gap_s (null: gap_s)",
        unit="s", lo=0.0, hi=60.0)
    drop_probability: float = setting(0.0, "chance a UDP datagram is not sent", lo=0.0, hi=1.0)
    duplicate_probability: float = setting(0.0, "chance a UDP datagram is sent twice", lo=0.0,
                                           hi=1.0)
    reorder_probability: float = setting(0.0, "chance a UDP datagram is held back and sent "
                                         "after the next one", lo=0.0, hi=1.0)
    jitter_s: float = setting(0.0, "UDP send delay, uniform in [0, jitter_s]", unit="s",
                              lo=0.0, hi=1.0)
    reset_period_s: float = setting(0.0, "frame number resets to 1 every this long (an RT-from-"
                                    "file loop; 0: never)", unit="s", lo=0.0, hi=1e6)
    latency_s: float = setting(
        0.006, "capture-to-datagram latency (Qualisys reports under 6 ms at 160 Hz; 6-7 ms "
        "were measured at 200 Hz)", unit="s", lo=0.0, hi=1.0)
    clock_offset_s: float = setting(
        12.5, "QTM's timestamp clock at the simulation's t = 0 (QTM counts from its measurement "
        "start: any value; the receiver must not rely on it)", unit="s", lo=0.0, hi=1e6)
    clock_drift_ppm: float = setting(
        0.0, "rate error of QTM's timestamp clock against the host's", unit="ppm", lo=-1000.0,
        hi=1000.0)

    def check(self):
        if self.gap_s_range is not None and self.gap_s_range[0] > self.gap_s_range[1]:
            return [("gap_s_range", "must be (min, max) with min <= max")]
        return []


@section
class SimImuConfig:
    """IMU radio modem simulator (medportd.sim.imu_modem); probabilities are per frame."""
    rate_hz: float = setting(250.0, "frame rate", unit="Hz", lo=1.0, hi=2000.0)
    gyro_sigma_radps: float = setting(3e-3, "angular-rate noise, per axis", unit="rad/s",
                                      lo=0.0, hi=10.0)
    accel_sigma_mps2: float = setting(3e-2, "specific-force noise, per axis", unit="m/s^2",
                                      lo=0.0, hi=100.0)
    gyro_bias_radps: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "constant angular-rate bias", unit="rad/s", length=3, lo=-10, hi=10)
    accel_bias_mps2: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), "constant specific-force bias", unit="m/s^2", length=3, lo=-100,
        hi=100)
    dropout_probability: float = setting(0.0, "chance a dropout (frames lost) starts", lo=0.0,
                                         hi=1.0)
    dropout_s: float = setting(0.05, "length of a dropout", unit="s", lo=0.0, hi=60.0)
    corrupt_probability: float = setting(0.0, "chance one byte of a frame is flipped", lo=0.0,
                                         hi=1.0)
    byte_loss_probability: float = setting(0.0, "chance one byte of a frame is lost", lo=0.0,
                                           hi=1.0)
    burst_probability: float = setting(0.0, "chance a burst of random bytes precedes a frame",
                                       lo=0.0, hi=1.0)
    burst_max_bytes: int = setting(64, "longest burst of random bytes", unit="bytes", lo=1,
                                   hi=65536)
    stall_probability: float = setting(0.0, "chance the port stalls (frames held, then "
                                       "delivered at once)", lo=0.0, hi=1.0)
    stall_s: float = setting(0.05, "length of a stall", unit="s", lo=0.0, hi=60.0)
    link_path: str | None = setting(None, "keep a symlink to the simulator's pty here (point "
                                    "devices.imu.port at it); null: use the pty path itself")
    latency_s: float = setting(
        0.003, "sampling-to-serial latency of the radio modem (the paper: < 4 ms)", unit="s",
        lo=0.0, hi=1.0)
    clock_offset_s: float = setting(
        47.0, "the aircraft clock at the simulation's t = 0 (it runs since the aircraft booted)",
        unit="s", lo=0.0, hi=4294.0)
    clock_drift_ppm: float = setting(
        20.0, "rate error of the aircraft clock against the host's (a crystal's tolerance, "
        "typically 10-50 ppm)", unit="ppm", lo=-1000.0, hi=1000.0)


@section
class SimRobotConfig:
    """YRC1000 micro controller simulator (medportd.sim.yrc_controller)."""
    startup_delay_s: float = setting(
        0.5, "StartTrajMode time between the hello and the first IDLE state (real: up to ~20 s)",
        unit="s", lo=0.0, hi=60.0)
    hello_timeout_s: float = setting(10.0, "the RT task exits if no hello arrives in this time",
                                     unit="s", lo=0.01, hi=60.0)
    initial_joint_rad: tuple[float, ...] = setting(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), "joint position at simulator start (S L U R B T)",
        unit="rad", length=6, lo=-7.0, hi=7.0)
    initial_sequence: int = setting(
        0, "value of the controller's u8 sequence counter at boot (it persists across "
        "START/STOP)", lo=0, hi=255)
    servo_dead_time_s: float = setting(
        0.036, "dead time from pos_set to pos_fb (with the 4 ms cycle: the >= 40 ms chain)",
        unit="s", lo=0.0, hi=1.0)
    servo_lag_s: float = setting(0.004, "first-order lag of pos_fb after the dead time: the "
                                 "servo's following error (v * lag in steady motion)",
                                 unit="s", lo=0.0, hi=1.0)
    servo_acceleration_radps2: tuple[float, ...] = setting(
        (12.0, 12.0, 15.0, 25.0, 25.0, 30.0),
        "joint acceleration the servos reach with no payload (torque limit); Yaskawa publishes "
        "none: chosen so that maxSpeed is reached in ~0.15-0.2 s (typical of 10 kg arms) and "
        "the paper's 'up to ~50 ms' extra lag holds for a step to the hover's top speed "
        "(~1 rad/s) with the gripper as payload", unit="rad/s^2", length=6, lo=0.1, hi=1e9)
    servo_rated_payload_acceleration_radps2: tuple[float, ...] = setting(
        (8.0, 8.0, 10.0, 18.0, 18.0, 22.0),
        "joint acceleration at the rated payload (assumed, as above: ~0.3 s to maxSpeed on "
        "S/L); between the two, 1/a is linear in the payload mass (rigid-body torque model, "
        "medportd.sim.yrc_servo)", unit="rad/s^2", length=6, lo=0.1, hi=1e9)
    rated_payload_kg: float = setting(10.0, "rated payload of the arm (HC10DT P: 10 kg)",
                                      unit="kg", lo=0.1, hi=1000.0)
    payload_kg: float = setting(
        2.0, "payload at the TCP at start: the gripper (the paper gives no mass: assumed); the "
        "simulated world adds the aircraft (7.5 kg) after a catch with set_payload()",
        unit="kg", lo=0.0, hi=1000.0)
    speed_feedback: bool = setting(
        True, "speed-feedback registers available (false: vel_fb, acc_* and dbg_* are zero)")
    vel_fb_sign_quirk: bool = setting(
        True, "report vel_fb without its sign (the unsigned join of the speed registers)")
    demo_mode: bool = setting(
        False, "start-up fails (e.g. not REMOTE): the protocol runs, nothing moves, pos_set "
        "reports the integrator; ROBOT_STATUS says motion_possible = 0")
    alarm_code: int = setting(
        0, "an active alarm from start-up on (0: none): start-up fails as in demo_mode and "
        "ROBOT_STATUS reports in_error and error_code", lo=0, hi=9999)
    alarm_after_s: float | None = setting(
        None, "raise alarm 4321 this long after the loop starts: motion stops (null: never)",
        unit="s", lo=0.0, hi=1e6)
    drop_state_probability: float = setting(
        0.0, "probability that a state packet is not sent (the cycle still runs)", lo=0.0,
        hi=1.0)
    delay_state_probability: float = setting(
        0.0, "probability that a state packet is sent late by delay_state_s", lo=0.0, hi=1.0)
    delay_state_s: float = setting(0.003, "delay of a delayed state packet", unit="s", lo=0.0,
                                   hi=1.0)
    silent_after_s: float | None = setting(
        None, "stop sending state packets this long after the loop starts (null: never)",
        unit="s", lo=0.0, hi=1e6)
    silent_for_s: float | None = setting(
        None, "how long the silence lasts (null: for good)", unit="s", lo=0.0, hi=1e6)
    status_server: bool = setting(True, "serve ROBOT_STATUS on the status port")

    def check(self):
        if any(r > e for e, r in zip(self.servo_acceleration_radps2,
                                     self.servo_rated_payload_acceleration_radps2)):
            return [("servo_rated_payload_acceleration_radps2",
                     "must not exceed servo_acceleration_radps2 on any joint (a payload never "
                     "speeds an axis up)")]
        return []


@section
class SimGripperConfig:
    """Gripper simulator over a pty (medportd.sim.gripper)."""
    closing_time_s: float = setting(0.15, "full open-to-closed travel time of the jaws",
                                    unit="s", lo=0.001, hi=10.0)
    opening_time_s: float = setting(0.15, "full closed-to-open travel time of the jaws",
                                    unit="s", lo=0.001, hi=10.0)
    contact_position: float = setting(
        0.35, "jaw position (1 = open, 0 = closed) where the jaws meet the fuselage", lo=0.0,
        hi=1.0)
    feedback_rate_hz: float = setting(200.0, "feedback frames per second", unit="Hz", lo=1.0,
                                      hi=2000.0)


@section
class SimWorldConfig:
    """The world of `medportd sim` (medportd.sim.world): who starts where, the geometry of the
    fuselage and the gripper (contact and capture), the cameras (occlusion), the held aircraft
    and the run. The paper gives the tolerances and the mass, not the dimensions: the dimensions
    below are assumptions, stated as such in etc/medport.yaml. The judge's tolerances, grip
    point and force limit are the station's own (catch.tolerance_*, catch.catch_point_body_m,
    catch.grip_offset_m, catch.max_force_n); the truth here may differ from the station's
    belief (mass, thrust)."""
    robot_start_tcp_m: tuple[float, float, float] | None = setting(
        (0.6, 0.0, 1.35), "the arm starts with its TCP here (station frame; IK from the middle "
        "of the configuration type); null: start at sim.robot.initial_joint_rad", unit="m",
        length=3, lo=-5.0, hi=5.0)
    robot_start_yaw_rad: float = setting(0.0, "TCP yaw of the start pose", unit="rad",
                                         lo=-math.pi, hi=math.pi)
    aircraft_mass_kg: float = setting(7.5, "mass of the aircraft (source paper)", unit="kg",
                                      lo=0.1, hi=100.0)
    thrust_after_capture: float = setting(
        0.0, "fraction of the hover thrust left once the jaws hold the aircraft (0: cut)",
        lo=0.0, hi=1.0)
    thrust_cut_s: float = setting(0.3, "time the thrust takes to fall to that fraction",
                                  unit="s", lo=0.0, hi=10.0)
    impact_s: float = setting(
        0.05, "the foam of the jaws absorbs the relative velocity at the catch over this time "
        "(impact force = mass * relative velocity / impact_s)", unit="s", lo=0.001, hi=1.0)
    fuselage_half_width_m: float = setting(0.06, "half the fuselage's width at the catch "
                                           "point (elliptic cross-section)", unit="m", lo=0.005,
                                           hi=1.0)
    fuselage_half_height_m: float = setting(0.06, "half the fuselage's height there",
                                            unit="m", lo=0.005, hi=1.0)
    fuselage_half_length_m: float = setting(
        0.55, "the fuselage reaches this far fore and aft of the catch point (along the "
        "gripper's x; the strike test's length)", unit="m", lo=0.005, hi=5.0)
    jaw_half_length_m: float = setting(
        0.05, "the open jaws and the cradle reach this far fore and aft of the jaws' grip "
        "centre (along the gripper's x)", unit="m", lo=0.0, hi=1.0)
    jaw_open_half_width_m: float = setting(
        0.11, "lateral distance of an open jaw from the gripper axis (y)", unit="m", lo=0.01,
        hi=1.0)
    jaw_height_m: float = setting(
        0.04, "height of the open jaws' tips above the jaws' grip centre (TCP + "
        "catch.grip_offset_m); with catch.sync_offset_m it sets the clearance under the "
        "fuselage in SYNC", unit="m", lo=0.0, hi=1.0)
    palm_clearance_m: float = setting(
        0.005, "how far the cradle (b + 45 mm below the grip centre) may push into the "
        "fuselage's underside (foam) before it counts as a strike", unit="m", lo=0.0, hi=0.1)
    occlusion: bool = setting(True, "the gripper and the arm hide markers from the cameras")
    camera_center_m: tuple[float, float] = setting(
        (0.3, 0.0), "centre of the square of four cameras (station x, y)", unit="m", length=2,
        lo=-50.0, hi=50.0)
    camera_square_m: float = setting(4.0, "edge of the camera square (source paper: 4 m)",
                                     unit="m", lo=0.5, hi=100.0)
    camera_height_m: float = setting(1.2, "height of the cameras (station z)", unit="m",
                                     lo=0.0, hi=20.0)
    min_markers: int = setting(3, "QTM tracks the rigid body with at least this many markers, "
                               "each seen by two cameras", lo=1, hi=10)
    gripper_radius_m: float = setting(
        0.10, "the gripper hides what passes within this distance of its axis (from the "
        "cradle to the jaw tips)", unit="m", lo=0.0, hi=1.0)
    arm_radius_m: float = setting(0.07, "the arm hides what passes within this distance of "
                                  "it (elbow to wrist to cradle)", unit="m", lo=0.0, hi=1.0)
    arm_after_s: float = setting(0.5, "first arm request this long after the start (repeated "
                                 "every 0.1 s until accepted)", unit="s", lo=0.0, hi=600.0)
    settle_s: float = setting(1.0, "the run goes on this long after its outcome (when "
                              "--seconds is not given)", unit="s", lo=0.0, hi=600.0)
    max_seconds: float = setting(40.0, "longest run when --seconds is not given (then: "
                                 "timeout)", unit="s", lo=1.0, hi=3600.0)

    def check(self):
        if self.jaw_open_half_width_m <= self.fuselage_half_width_m:
            return [("jaw_open_half_width_m", "must exceed fuselage_half_width_m (the open "
                     "jaws must pass the fuselage)")]
        return []


@section
class SimConfig:
    seed: int = setting(1, "seed of every random process in the simulated station", lo=0,
                        hi=2**63 - 1)
    aircraft: SimAircraftConfig = setting(SimAircraftConfig, "hover-flight model")
    qtm: SimQtmConfig = setting(SimQtmConfig, "QTM server simulator")
    imu: SimImuConfig = setting(SimImuConfig, "IMU radio modem simulator")
    robot: SimRobotConfig = setting(SimRobotConfig, "YRC1000 micro controller simulator")
    gripper: SimGripperConfig = setting(SimGripperConfig, "gripper simulator")
    world: SimWorldConfig = setting(SimWorldConfig, "the world of `medportd sim`")


@section
class Config:
    rt: RtConfig = setting(RtConfig, "real-time scheduling and memory")
    loop: LoopConfig = setting(LoopConfig, "the tick loop")
    recorder: RecorderConfig = setting(RecorderConfig, "tick ring and flight recorder")
    control: ControlConfig = setting(ControlConfig, "control socket for medportctl")
    devices: DevicesConfig = setting(DevicesConfig, "device links")
    frames: FramesConfig = setting(FramesConfig, "fixed transforms from calibration")
    filter: FilterConfig = setting(FilterConfig, "two-stage Kalman filter")
    robot: RobotConfig = setting(RobotConfig, "robot model and limits")
    catch: CatchConfig = setting(CatchConfig, "catch state machine")
    station: StationConfig = setting(StationConfig, "the daemon's tick handler")
    sim: SimConfig = setting(SimConfig, "simulated station")

    @property
    def period_ns(self) -> int:
        """The tick period in integer nanoseconds."""
        return round(1e9 / self.loop.rate_hz)


# --------------------------------------------------------------------------------------------
# Loader
# --------------------------------------------------------------------------------------------

class _Node:
    """A YAML value with where it came from: `where` is 'file:line' or '--set key=value';
    `base` is the directory relative paths are relative to (None: as given)."""
    __slots__ = ("value", "where", "base")

    def __init__(self, value, where, base: Path | None = None):
        self.value = value
        self.where = where
        self.base = base


_FLOAT_TAG = "tag:yaml.org,2002:float"


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with one change: every float notation is a float (`1e-5`, `1E+3`,
    `.5`, as in YAML 1.2 and Python), not only YAML 1.1's `1.0e-5`."""


_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != _FLOAT_TAG]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver(_FLOAT_TAG, re.compile(r"""^(?:
     [-+]?[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
    |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X), list("-+0123456789."))


_PLAIN_TAGS = {f"tag:yaml.org,2002:{t}" for t in
               ("str", "int", "float", "bool", "null", "map", "seq", "timestamp")}


def _convert(node: yaml.Node, path: str, dotted: str = "", base: Path | None = None) -> _Node:
    """YAML node tree -> _Node tree, each value with its 'file:line'. Explicit tags other than
    the plain YAML types are refused, and values YAML cannot build are ConfigErrors naming
    the line and key."""
    where = f"{path}:{node.start_mark.line + 1}"
    name = dotted or "(top level)"
    if node.tag not in _PLAIN_TAGS:
        raise ConfigError(f"{where}: {name}: the YAML tag {node.tag} is not allowed here")
    if isinstance(node, yaml.MappingNode):
        out: dict[str, _Node] = {}
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
            key_where = f"{path}:{key_node.start_mark.line + 1}"
            if not isinstance(key, str) or key_node.tag != "tag:yaml.org,2002:str":
                raise ConfigError(f"{key_where}: {name}: keys must be plain strings")
            child = f"{dotted}.{key}" if dotted else key
            if key in out:
                raise ConfigError(f"{key_where}: {child}: duplicate key")
            out[key] = _convert(value_node, path, child, base)
        return _Node(out, where, base)
    if isinstance(node, yaml.SequenceNode):
        return _Node([_convert(item, path, f"{dotted}[{i}]", base)
                      for i, item in enumerate(node.value)], where, base)
    try:
        value = _SCALAR_LOADER.construct_object(node, deep=True)
    except (yaml.YAMLError, ValueError, OverflowError) as exc:
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{where}: {name}: cannot read the value: {problem}") from None
    return _Node(value, where, base)


_SCALAR_LOADER = _Loader("")


def _plain(value: Any, where: str) -> _Node:
    if isinstance(value, dict):
        return _Node({str(k): _plain(v, where) for k, v in value.items()}, where)
    if isinstance(value, list):
        return _Node([_plain(v, where) for v in value], where)
    return _Node(value, where)


def _describe(value: Any) -> str:
    if isinstance(value, _Node):
        value = value.value
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return repr(value) if isinstance(value, str) else str(value)


def _fail(node: _Node, key: str, message: str):
    raise ConfigError(f"{node.where}: {key}: {message}")


def _check_number(node: _Node, key: str, value, meta):
    lo, hi = meta.get("lo"), meta.get("hi")
    if isinstance(value, float) and not math.isfinite(value):
        _fail(node, key, f"must be a finite number, got {value}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        lo_s = "" if lo is None else _fmt_bound(lo)
        hi_s = "" if hi is None else _fmt_bound(hi)
        _fail(node, key, f"must be {lo_s}..{hi_s}, got {value}")


def _fmt_bound(bound) -> str:
    return str(int(bound)) if float(bound).is_integer() and abs(bound) < 1e15 else f"{bound:g}"


def _build_value(tp, node: _Node, key: str, meta):
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if node.value is None:
            return None
        return _build_value(members[0], node, key, meta)
    if dataclasses.is_dataclass(tp):
        return _build_section(tp, node, key)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(node.value, list):
            _fail(node, key, f"must be a list, got {_describe(node)}")
        items = node.value
        if len(args) == 2 and args[1] is Ellipsis:
            item_types = [args[0]] * len(items)
            length = meta.get("length")
        else:
            item_types = list(args)
            length = len(args)
        if length is not None and len(items) != length:
            _fail(node, key, f"must have {length} elements, got {len(items)}")
        return tuple(_build_value(t, item, f"{key}[{i}]", meta)
                     for i, (t, item) in enumerate(zip(item_types, items)))
    value = node.value
    if tp is bool:
        if not isinstance(value, bool):
            _fail(node, key, f"must be true or false, got {_describe(value)}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(node, key, f"must be an integer, got {_describe(value)}")
        _check_number(node, key, value, meta)
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(node, key, f"must be a number, got {_describe(value)}")
        value = float(value)
        _check_number(node, key, value, meta)
    elif tp is str:
        if not isinstance(value, str):
            _fail(node, key, f"must be a string, got {_describe(value)}")
        if meta.get("path") and node.base is not None and value and not os.path.isabs(value):
            value = os.path.normpath(node.base / value)
    else:  # pragma: no cover - a schema bug, not a config error
        raise TypeError(f"unsupported config type {tp!r} at {key}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        _fail(node, key, f"must be one of {', '.join(map(str, choices))}, got {_describe(value)}")
    return value


def _build_section(cls, node: _Node, prefix: str):
    if node.value is None:
        node = _Node({}, node.where)
    if not isinstance(node.value, dict):
        _fail(node, prefix or "(top level)", f"must be a mapping, got {_describe(node)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, child in node.value.items():
        if key not in fields:
            dotted = f"{prefix}.{key}" if prefix else key
            known = ", ".join(fields) or "none"
            _fail(child, dotted, f"unknown key (known here: {known})")
    kwargs = {}
    for name, f in fields.items():
        if name in node.value:
            dotted = f"{prefix}.{name}" if prefix else name
            kwargs[name] = _build_value(hints[name], node.value[name], dotted, f.metadata)
    instance = cls(**kwargs)
    check = getattr(instance, "check", None)
    if check is not None:
        for name, message in check():
            child = node.value.get(name, node)
            _fail(child, f"{prefix}.{name}" if prefix else name, message)
    return instance


def _apply_override(root: _Node, override: str, origin: str = "--set"):
    if "=" not in override:
        raise ConfigError(f"{origin} {override}: expected dotted.key=VALUE")
    dotted, text = override.split("=", 1)
    dotted = dotted.strip()
    where = f"{origin} {override}"
    try:
        value = yaml.load(text, Loader=_Loader) if text.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: {dotted}: value is not valid YAML ({exc.problem})") from None
    parts = dotted.split(".")
    if not all(parts):
        raise ConfigError(f"{where}: {dotted}: empty key segment")
    node = root
    for part in parts[:-1]:
        child = node.value.get(part)
        if child is None or not isinstance(child.value, dict):
            child = _Node({}, where)
            node.value[part] = child
        node = child
    node.value[parts[-1]] = _plain(value, where)


def replace_checked(instance, prefix: str, changes: dict[str, tuple[Any, str]]):
    """`dataclasses.replace(instance, ...)` with every new value validated like the file.

    `changes` maps a field name to (value, where); `where` names the source in the error
    (a command-line flag: `"--frequency -100"`), `prefix` is the section's dotted key
    (`"sim.qtm"`). Raises ConfigError `--frequency -100: sim.qtm.frequency_hz: must be
    1..2000, got -100.0`; the section's cross-field check runs on the result."""
    hints = typing.get_type_hints(type(instance))
    fields = {f.name: f for f in dataclasses.fields(instance)}
    built = {}
    for name, (value, where) in changes.items():
        if isinstance(value, tuple):
            value = list(value)
        built[name] = _build_value(hints[name], _plain(value, where), f"{prefix}.{name}",
                                   fields[name].metadata)
    result = dataclasses.replace(instance, **built)
    check = getattr(result, "check", None)
    if check is not None:
        for name, message in check():
            where = changes[name][1] if name in changes else "the configuration"
            raise ConfigError(f"{where}: {prefix}.{name}: {message}")
    return result


def packaged_config_path() -> Path:
    """The copy of etc/medport.yaml shipped inside the package."""
    return Path(str(resources.files("medportd") / "data" / "medport.yaml"))


def resolve_config_path(path: str | os.PathLike | None) -> tuple[Path, str | None]:
    """Return (path to read, note). With no explicit path, the default is
    /etc/medport/medport.yaml, falling back to the packaged copy with a note saying so."""
    if path is not None:
        return Path(path), None
    if DEFAULT_CONFIG_PATH.exists():
        return DEFAULT_CONFIG_PATH, None
    packaged = packaged_config_path()
    return packaged, (f"{DEFAULT_CONFIG_PATH} not found; using the packaged default "
                      f"configuration {packaged}")


def parse_config(text: str, source: str, overrides: typing.Sequence[str] = (), *,
                 base_dir: str | os.PathLike | None = None, allow_empty: bool = True) -> Config:
    """Parse YAML text (named `source` in messages) plus overrides into a Config. Relative
    `path=True` settings of the text are made relative to `base_dir` (None: left as given);
    `allow_empty=False` refuses a text with no settings (ConfigError)."""
    try:
        document = yaml.compose(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{source}{line}: not valid YAML: {problem}") from None
    if document is None and not allow_empty:
        raise ConfigError(f"{source}: the configuration is empty (no settings, only comments or "
                          f"blank lines); give the station's config file")
    base = None if base_dir is None else Path(base_dir)
    root = (_convert(document, source, base=base) if document is not None
            else _Node({}, f"{source}:1"))
    if not isinstance(root.value, dict):
        raise ConfigError(f"{root.where}: the top level must be a mapping")
    for override in overrides:
        _apply_override(root, override)
    return _build_section(Config, root, "")


def load_config(path: str | os.PathLike, overrides: typing.Sequence[str] = ()) -> Config:
    """Read and validate a config file. Raises ConfigError naming file, line and key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the config file: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: the config file is not UTF-8 text") from None
    return parse_config(text, str(path), overrides, base_dir=path.absolute().parent,
                        allow_empty=False)


def apply_overrides(config: Config, overrides: typing.Sequence[str],
                    origin: str = "--set") -> Config:
    """A copy of `config` with `dotted.key=VALUE` overrides applied and validated like the
    file's; errors name `origin override: dotted.key` (e.g. `--set sim.x=1: sim.x: ...`)."""
    if not overrides:
        return config
    root = _plain(config_as_dict(config), "(configuration)")
    for override in overrides:
        _apply_override(root, override, origin)
    return _build_section(Config, root, "")


def config_as_dict(config) -> dict:
    """The effective configuration as plain data (for logging it at start-up)."""
    def plain(value):
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value
    return plain(config)


def iter_settings(cls=Config, prefix: str = ""):
    """Yield (dotted key, field) for every leaf setting: for documentation and tests."""
    for f in dataclasses.fields(cls):
        dotted = f"{prefix}.{f.name}" if prefix else f.name
        tp = typing.get_type_hints(cls)[f.name]
        if dataclasses.is_dataclass(tp):
            yield from iter_settings(tp, dotted)
        else:
            yield dotted, f
