"""The simulated world of `medportd sim`: it owns the truth, drives every simulator, judges the
outcome.

The truth is one aircraft, one arm and one gripper:
- the aircraft (`sim.aircraft.HoverAircraft`: approach, hover, gusts) flies free until the jaws
  hold it; from then on it moves with the jaws, rigidly, at the pose it had relative to the TCP
  when the jaws met it (the foam takes up the rest);
- the arm is the controller simulator's servo: the forward kinematics (`motion.model`) of its
  actual joint positions (the encoder) is the true TCP, wrist and elbow;
- the gripper is the gripper simulator: its jaws close on the fuselage only if the fuselage is
  between them, i.e. the true relative pose is inside the station's tolerances
  (`catch.tolerance_*`, DESIGN.md §2; `sim.catch_geometry` defines the sign of Δ, the same as
  the station's F_t).
The QTM server and the IMU modem sample this truth (`truth(t_s)`, the `sim.truth` interface):
QTM loses the body or gets noisier when the arm hides markers (occlusion from geometry); the
IMU feels the held motion once the aircraft is caught.

The held aircraft and the force on its fuselage are `sim.held` (F = m (a_held − a_free) plus
the impact of the catch; over `catch.max_force_n` on any gripper axis: missed).

Outcome (`outcome`, judged from the truth and the station's phase):
- `caught`: the jaws closed on the aircraft inside the tolerances and the station reached HOLD;
- `missed` (the unsafe one): the jaws closed with the aircraft outside the tolerances, the gripper
  struck the fuselage before its jaws closed, the force limit (`catch.max_force_n`) was
  exceeded, or the jaws let go of a held aircraft;
- `aborted`: the station entered ABORT or FAULT (its reason), or never accepted the arm request;
- `timeout`: none of these before the end of the run.

Time: `step_to(t_s)` advances everything to world time t_s (s since the start of the run): the
controller runs its 4 ms cycles on the grid k * 4 ms, and after each the world updates the
truth, the gripper and the sensors. In lockstep (`realtime=False`, `medportd sim --fast`) the
simulators produce nothing on their own, and `step_to` also waits (bounded, in wall time) until
every byte it produced has reached the reader's side of its socket or pty, and until the QTM
server has answered every command, so that what the daemon reads in a tick never depends on
thread timing. With `realtime=True` the simulators run their own clocks and `run_realtime`
updates the truth at 250 Hz.

`simulate()` runs one catch and returns the `medportd sim --json` object.
"""

from __future__ import annotations

import array
import dataclasses
import fcntl
import math
import select
import termios
import threading
import time
import numpy as np

from medportd.frames import euler_from_rotation, rotation_from_euler
from medportd.hc10 import CYCLE_S, PULSES_PER_RAD
from medportd.motion.model import Hc10dtpModel, yaw_of
from medportd.sim.aircraft import HoverAircraft
from medportd.sim.catch_geometry import (OcclusionModel, StrikeModel, Tolerances,
                                         relative_pose)
from medportd.sim.gripper import GripperSim
from medportd.sim.held import HeldAircraft
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmServer
from medportd.sim.truth import AircraftTruth
from medportd.sim.yrc_controller import YrcControllerSim

OUTCOMES = ("caught", "missed", "aborted", "timeout")
STATUS_PERIOD_S = 0.025            # the controller's ROBOT_STATUS check (lockstep: virtual)
SETTLE_TIMEOUT_S = 0.5             # longest wall-clock wait for bytes in flight (lockstep)
SETTLE_SPIN_POLLS = 40             # FIONREAD polls (~1 us each) before the first sleep


def _seed(seed: int, stream: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(stream)]).generate_state(1)[0])


class _Pose:
    """A station-frame pose with its time: position (3,), rotation (3, 3)."""
    __slots__ = ("t_s", "p", "r")

    def __init__(self, t_s, p, r):
        self.t_s, self.p, self.r = t_s, p, r


class _View:
    """The truth source handed to one simulator: the world's truth at the simulator's time.
    `offset_s` maps the simulator's own time to world time (real time: the simulators started
    before world time 0; lockstep: 0). Before world time 0 the aircraft waits at t = 0."""

    def __init__(self, truth_at):
        self._truth_at = truth_at
        self.offset_s: float | None = 0.0

    def truth(self, t_s: float) -> AircraftTruth:
        offset = self.offset_s
        return self._truth_at(0.0 if offset is None else max(0.0, t_s - offset))


class World:
    """Owns the truth and the simulators. `start()`, then `daemon_overrides()` (what the daemon's
    config must say to reach the simulators); `step_to(t_s)` in lockstep, or `begin_realtime`
    and `update_realtime(t_s)` in real time; `observe_station(...)` after every tick;
    `close()`.

    Logged every step (`log`, a dict of lists, SI units, station frame): t_s, the catch point
    and attitude of the aircraft, the actual joints, the TCP pose, the mean jaw position, held,
    the force on the fuselage (gripper frame), markers seen. `outcome`, `outcome_detail`,
    `outcome_t_s`, `capture_t_s`, `capture_delta` (Δp [m], Δrpy [rad]) when known."""

    def __init__(self, config, *, seed: int | None = None, realtime: bool = False,
                 aircraft=None):
        seed = config.sim.seed if seed is None else int(seed)
        self.config = config
        self.seed = seed
        self.realtime = realtime
        w = config.sim.world
        self.world_config = w
        sim_config = dataclasses.replace(config.sim, seed=seed)
        # `aircraft`: any truth source (sim.truth) instead of the hover model, e.g. for tests
        self.aircraft = aircraft if aircraft is not None else HoverAircraft.from_config(
            dataclasses.replace(config, sim=sim_config))
        self.model = Hc10dtpModel(config.robot, config.frames.station_from_base)
        self._wrist_id = self.model.frame_id("joint_5_b")
        self._elbow_id = self.model.frame_id("joint_3_u")
        sw = config.frames.station_from_world
        self._r_sw = rotation_from_euler(*sw.rpy_rad)
        self._p_sw = np.array(sw.xyz_m, dtype=float)
        catch = config.catch
        self.catch_point_body = np.array(catch.catch_point_body_m, dtype=float)
        self.grip_offset_m = catch.grip_offset_m
        self.tolerances = Tolerances.from_catch_config(catch)
        self.force_limit = np.array(catch.max_force_n, dtype=float)
        self.strike = StrikeModel(w, self.tolerances)
        self.occlusion = OcclusionModel(w, self.catch_point_body, self.grip_offset_m)
        self.contact_position = config.sim.gripper.contact_position

        robot_cfg = config.sim.robot
        start_q = self._start_joints()
        robot_cfg = dataclasses.replace(robot_cfg, initial_joint_rad=tuple(start_q))
        if not realtime:
            robot_cfg = dataclasses.replace(robot_cfg, startup_delay_s=0.0)
        self.robot = YrcControllerSim(robot_cfg, seed=_seed(seed, 1),
                                      status_thread=realtime)
        self.qtm_view = _View(self.camera_truth)
        self.imu_view = _View(self.truth)
        if realtime:
            self.qtm_view.offset_s = self.imu_view.offset_s = None   # until begin_realtime
        self.qtm = QtmServer.from_config(config.sim.qtm, self.qtm_view, seed=_seed(seed, 2),
                                         realtime=realtime, port=0)
        self.imu = ImuModem.from_config(config.sim.imu, self.imu_view, seed=_seed(seed, 3),
                                        realtime=realtime, link_path=None)
        self.gripper = GripperSim(config.sim.gripper, object_between_jaws=self._object_present,
                                  seed=_seed(seed, 4))

        # truth state
        self.t_s = 0.0
        self._cycles = 0
        self._next_status_s = 0.0
        self.q_rad = np.array(start_q, dtype=float)
        self.tcp = _Pose(0.0, np.zeros(3), np.eye(3))
        self._wrist = np.zeros(3)
        self._elbow = np.zeros(3)
        self._update_arm(0.0)
        self.delta_m = np.zeros(3)
        self.delta_rad = np.zeros(3)
        self.held = False
        self.hold = HeldAircraft(w, self._r_sw, self._p_sw)
        self.force_n = np.zeros(3)           # gripper frame, this step
        self.max_force_n = 0.0
        self.max_force_axis_n = np.zeros(3)
        self._object_between = False         # the hook's last answer
        self.markers_seen = len(self.occlusion.markers_body)
        self.occluded_frames = 0
        self.outcome: str | None = None
        self.outcome_detail: str | None = None
        self.outcome_t_s: float | None = None
        self.abort_reason: str | None = None
        self.capture_t_s: float | None = None
        self.capture_delta: tuple[np.ndarray, np.ndarray] | None = None
        self.phase_entered: dict[str, float] = {}
        self._lock = threading.RLock()
        self._free_cache: AircraftTruth | None = None
        self._peer_gripper_seq = None
        self._peer_seq_seen = None
        self.log: dict[str, list] = {k: [] for k in LOG_KEYS}

    # ---- set-up ---------------------------------------------------------------------------

    def _start_joints(self) -> np.ndarray:
        """The arm's start: IK of sim.world.robot_start_tcp_m (level gripper), else
        sim.robot.initial_joint_rad."""
        w = self.world_config
        if w.robot_start_tcp_m is None:
            return np.array(self.config.sim.robot.initial_joint_rad, dtype=float)
        from medportd.errors import ConfigError
        from medportd.motion.ik import IkSolver, IkStatus
        ik = IkSolver(self.model, self.config.robot, self.config.robot.ik)
        ik.max_iterations = 200
        seed_q = 0.5 * (ik.lower_rad + ik.upper_rad)
        result = ik.solve_yaw(np.array(w.robot_start_tcp_m, dtype=float), w.robot_start_yaw_rad,
                              seed_q)
        if result.status not in (IkStatus.OK, IkStatus.NEAR_SINGULAR):
            raise ConfigError(f"sim.world.robot_start_tcp_m: {list(w.robot_start_tcp_m)} is "
                              f"not reachable in the configuration type ({result.status.name})")
        return result.q_rad.copy()

    def start(self) -> "World":
        self.robot.start()
        self.qtm.start()
        self.imu.start()
        self.gripper.start()
        if self.realtime:
            self.robot.start_realtime()
            self.gripper.start_realtime()
        return self

    def begin_realtime(self, t0_ns: int) -> None:
        """Real time: world time 0 is CLOCK_MONOTONIC t0_ns (the aircraft starts its approach);
        the simulators' own clocks started earlier."""
        self.t0_ns = t0_ns
        self.qtm_view.offset_s = (t0_ns - self.qtm.start_ns) / 1e9
        self.imu_view.offset_s = (t0_ns - self.imu.start_ns) / 1e9

    def update_realtime(self, t_s: float) -> None:
        """Real time: update the truth to world time t_s from the simulators' current state
        (they step themselves)."""
        with self._lock:
            if t_s > self.t_s:
                self._advance(t_s, controller_cycle=False)

    def daemon_overrides(self) -> list[str]:
        """`--set` overrides that point the daemon's devices at these simulators."""
        return [
            "devices.qtm.host=127.0.0.1", f"devices.qtm.port={self.qtm.port}",
            f"devices.imu.port={self.imu.url}",
            "devices.yrc.host=127.0.0.1", f"devices.yrc.motion_port={self.robot.motion_port}",
            f"devices.yrc.status_port={self.robot.status_port}",
            f"devices.yrc.udp_port={self.robot.udp_port}",
            f"devices.gripper.port={self.gripper.port}",
        ]

    def follow_gripper_commands(self, last_cmd_seq) -> None:
        """Lockstep: `last_cmd_seq()` gives the sequence number of the last command the
        daemon's gripper client wrote (None: no client); when it changed, the next step waits
        (bounded) until the simulator has read it, so a command written in one tick is seen in
        the next, whatever the pty's timing."""
        self._peer_gripper_seq = last_cmd_seq

    def wait_streaming(self, timeout_s: float = 5.0) -> bool:
        """Lockstep set-up: wait until the QTM server has a stream to send to."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.qtm.streaming_count and not self.qtm.commands_pending():
                return True
            time.sleep(0.001)
        return False

    def close(self) -> None:
        for simulator in (self.gripper, self.imu, self.qtm, self.robot):
            try:
                simulator.close()
            except OSError:
                pass

    # ---- the truth source (sim.truth interface) -------------------------------------------

    def truth(self, t_s: float) -> AircraftTruth:
        """The aircraft at t_s, world (QTM) frame (what the IMU feels). Free: the hover model.
        Held: the newest held state."""
        held = self.hold.truth
        if held is not None and t_s >= self.capture_t_s:
            return held
        return self.free_truth(t_s)

    def free_truth(self, t_s: float) -> AircraftTruth:
        """The aircraft model's own flight at t_s (cached: the world, QTM and the IMU all ask
        for the same instant)."""
        cached = self._free_cache
        if cached is not None and cached.t_s == t_s:
            return cached
        truth = self.aircraft.truth(t_s)
        self._free_cache = truth
        return truth

    def camera_truth(self, t_s: float) -> AircraftTruth:
        """`truth(t_s)` as QTM's cameras see it: `tracked` False when the arm hides too many
        markers, `position_sigma_scale` > 1 when it hides some."""
        truth = self.truth(t_s)
        if not self.world_config.occlusion:
            return truth
        p_s, r_s = self._to_station(truth.position_m, truth.rotation)
        seen, free = self.occlusion.visible_markers(p_s, r_s, self.tcp.p, self.tcp.r,
                                                    self._wrist, self._elbow)
        tracked, scale = self.occlusion.view(seen, free)
        self.markers_seen = seen
        if not tracked:
            self.occluded_frames += 1
        return dataclasses.replace(truth, tracked=tracked, position_sigma_scale=scale)

    def _to_station(self, p_w, r_w):
        return self._r_sw @ p_w + self._p_sw, self._r_sw @ r_w

    def _to_world(self, p_s, r_s):
        r_ws = self._r_sw.T
        return r_ws @ (p_s - self._p_sw), r_ws @ r_s

    # ---- stepping -------------------------------------------------------------------------

    def step_to(self, t_s: float) -> None:
        """Lockstep: advance the truth and every simulator to world time t_s [s]."""
        with self._lock:
            while (self._cycles + 1) * CYCLE_S <= t_s + 1e-9:
                self._cycles += 1
                self._advance(self._cycles * CYCLE_S, controller_cycle=True)
            if t_s > self.t_s + 1e-9:
                self._advance(t_s, controller_cycle=False)

    def next_cycle_s(self, after_s: float) -> float:
        """World time of the first controller cycle at or after `after_s`."""
        k = math.ceil(after_s / CYCLE_S - 1e-6)
        return k * CYCLE_S

    def _advance(self, t_s: float, controller_cycle: bool) -> None:
        lockstep = not self.realtime
        if lockstep and controller_cycle:
            self.robot.step_to(t_s)
            if t_s >= self._next_status_s - 1e-9:
                self.robot.push_status_if_changed()
                self._next_status_s += STATUS_PERIOD_S
        self.t_s = t_s
        self._update_arm(t_s)
        self._update_aircraft(t_s)
        if lockstep:
            self._settle_gripper_commands()
            gripper_before = self._pty_waiting(self.gripper)
            gripper_written = self.gripper.bytes_written
            self.gripper.step_to(t_s)
        self._judge_jaws(t_s)
        if lockstep:
            imu_before = self._pty_waiting(self.imu)
            imu_written = self.imu.counters.bytes_written
            self.imu.step_to(t_s)
            # QTM's frame and the log while the kernel hands the ptys' bytes over (QTM has its
            # own RNG and truth: the order does not change what either produces), then wait
            # for those bytes
            self.qtm.step_to(t_s)
        self._log(t_s)
        if lockstep:
            self._settle_pty(self.gripper, gripper_before,
                             self.gripper.bytes_written - gripper_written)
            self._settle_pty(self.imu, imu_before, self.imu.counters.bytes_written - imu_written)
            self._settle_qtm()

    def _update_arm(self, t_s: float) -> None:
        fb = self.robot.servo.fb_pulses
        q = self.q_rad
        for a in range(6):
            q[a] = fb[a] / PULSES_PER_RAD[a]
        model = self.model
        p, r = model.fk(q)
        tcp = _Pose(t_s, p.copy(), r.copy())
        self._wrist = model.fk(q, self._wrist_id)[0].copy()
        self._elbow = model.fk(q, self._elbow_id)[0].copy()
        self.tcp = tcp

    def _update_aircraft(self, t_s: float) -> None:
        tcp = self.tcp
        if not self.held:
            free = self.free_truth(t_s)
            p_s, r_s = self._to_station(free.position_m, free.rotation)
            catch = p_s + r_s @ self.catch_point_body
            relative_pose(self._jaws(), tcp.r, catch, r_s, self.delta_m, self.delta_rad)
            self._ac_station = (p_s, r_s)
            if self.outcome is None and self._jaws_open():
                reason = self.strike.check(self.delta_m)
                if reason is not None:
                    self._decide("missed", t_s, "strike: " + reason)
            return
        # held: the aircraft moves with the jaws, at the pose it had when they met it
        hold = self.hold
        hold.sample(t_s, self.robot.servo.cycles, tcp.p, tcp.r)
        p_s, r_s = hold.pose(tcp.p, tcp.r)
        self._ac_station = (p_s, r_s)
        catch = p_s + r_s @ self.catch_point_body
        relative_pose(self._jaws(), tcp.r, catch, r_s, self.delta_m, self.delta_rad)
        f = hold.force(t_s, self._r_sw @ self.free_truth(t_s).acceleration_mps2, tcp.r)
        self.force_n = f
        self.max_force_n = max(self.max_force_n, float(np.linalg.norm(f)))
        np.maximum(self.max_force_axis_n, np.abs(f), out=self.max_force_axis_n)
        if self.outcome in (None, "caught"):
            over = [f"{axis} {abs(v):.1f} N > {lim:g} N" for axis, v, lim
                    in zip("xyz", f, self.force_limit) if abs(v) > lim]
            if over:
                self._decide("missed", t_s, "force limit exceeded: " + ", ".join(over),
                             overrule=True)

    def _jaws(self) -> np.ndarray:
        """The jaws' grip centre: TCP + catch.grip_offset_m along the TCP's z."""
        return self.tcp.p + self.grip_offset_m * self.tcp.r[:, 2]

    # ---- the gripper ----------------------------------------------------------------------

    def _jaws_open(self) -> bool:
        return min(self.gripper.position) >= 1.0 - 1e-9 and not self.gripper.commanded_closed

    def _object_present(self) -> bool:
        """The gripper simulator's question: is the fuselage between the jaws?"""
        if self.held:
            return True
        present = not self.tolerances.violations(self.delta_m, self.delta_rad)
        self._object_between = present
        return present

    def _judge_jaws(self, t_s: float) -> None:
        g = self.gripper
        if self.held:
            if not g.commanded_closed and self.outcome in (None, "caught"):
                self._decide("missed", t_s, "the jaws let go of the held aircraft",
                             overrule=True)
            return
        if not g.commanded_closed or max(g.position) > self.contact_position + 1e-9:
            return
        if self._object_between:
            self._capture(t_s)
        elif self.outcome is None:
            problems = self.tolerances.violations(self.delta_m, self.delta_rad)
            self._decide("missed", t_s, "the jaws closed with the aircraft outside the "
                         "tolerances: " + (", ".join(problems) or "no fuselage between them"))

    def _capture(self, t_s: float) -> None:
        tcp = self.tcp
        p_s, r_s = self._ac_station
        v_aircraft = self._r_sw @ self.free_truth(t_s).velocity_mps
        self.hold.catch(t_s, self.robot.servo.cycles, tcp.p, tcp.r, p_s, r_s,
                        self._tcp_velocity(), v_aircraft)
        self.capture_t_s = t_s
        self.capture_delta = (self.delta_m.copy(), self.delta_rad.copy())
        self.capture_relative_speed_mps = self.hold.relative_speed_mps
        self.held = True
        self.robot.set_payload(self.config.sim.robot.payload_kg + self.hold.mass_kg)

    def _tcp_velocity(self) -> np.ndarray:
        log = self.log
        if len(log["t_s"]) < 1:
            return np.zeros(3)
        dt = self.tcp.t_s - log["t_s"][-1]
        if dt <= 0:
            return np.zeros(3)
        previous = np.array([log["tcp_x_m"][-1], log["tcp_y_m"][-1], log["tcp_z_m"][-1]])
        return (self.tcp.p - previous) / dt

    # ---- the outcome ----------------------------------------------------------------------

    def _decide(self, outcome: str, t_s: float, detail: str | None,
                overrule: bool = False) -> None:
        if self.outcome is not None and not overrule:
            return
        self.outcome = outcome
        self.outcome_detail = detail
        self.outcome_t_s = t_s

    def observe_station(self, t_s: float, phase: str | None, abort_reason: str | None) -> None:
        """After every tick: the station's phase (a catching.Phase name) and abort reason."""
        if phase is not None and phase not in self.phase_entered:
            self.phase_entered[phase] = t_s
        if self.outcome is not None:
            return
        if phase in ("ABORT", "FAULT"):
            self.abort_reason = abort_reason or phase.lower()
            self._decide("aborted", t_s, self.abort_reason)
        elif phase == "HOLD" and self.held:
            self._decide("caught", t_s, None)

    def refuse_arm(self, t_s: float, reason: str) -> None:
        """The station never accepted the arm request: the run ends aborted, with its reason."""
        if self.outcome is None:
            self.abort_reason = f"arm refused: {reason}"
            self._decide("aborted", t_s, self.abort_reason)

    # ---- lockstep settling ----------------------------------------------------------------

    _FIONREAD_BUFFER = array.array("i", [0])

    @staticmethod
    def _fionread(fd: int) -> int:
        waiting = World._FIONREAD_BUFFER
        try:
            fcntl.ioctl(fd, termios.FIONREAD, waiting, True)
        except OSError:
            return -1
        return waiting[0]

    def _pty_waiting(self, sim) -> int:
        fd = sim.slave_fd
        return self._fionread(fd) if fd >= 0 else -1

    def _settle_pty(self, sim, before: int, written: int) -> None:
        """Wait until `written` more bytes wait on the reader's side of the simulator's pty."""
        if before < 0 or written <= 0:
            return
        # the pty hands bytes over in a kernel worker: mostly done at once or within
        # microseconds, so poll before sleeping (a sleep costs a trip through the scheduler)
        for _ in range(SETTLE_SPIN_POLLS):
            if self._pty_waiting(sim) >= before + written:
                return
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        while self._pty_waiting(sim) < before + written and time.monotonic() < deadline:
            select.select([], [], [], 0.00005)

    def _settle_gripper_commands(self) -> None:
        peer = self._peer_gripper_seq
        if peer is None:
            return
        want = peer()
        if want is None or want == self._peer_seq_seen:
            return                     # no new command written since the last step
        self._peer_seq_seen = want
        want &= 0xFF
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        while (self.gripper.receive_commands() & 0xFF) != want and \
                time.monotonic() < deadline:
            select.select([], [], [], 0.00005)

    def _settle_qtm(self) -> None:
        deadline = time.monotonic() + SETTLE_TIMEOUT_S
        while self.qtm.commands_pending() and time.monotonic() < deadline:
            select.select([], [], [], 0.00005)

    # ---- the log --------------------------------------------------------------------------

    def _log(self, t_s: float) -> None:
        log = self.log
        p_s, r_s = self._ac_station
        catch = p_s + r_s @ self.catch_point_body
        euler = euler_from_rotation(r_s)
        tcp = self.tcp
        row = (t_s, catch[0], catch[1], catch[2], euler[0], euler[1], euler[2],
               *self.q_rad, tcp.p[0], tcp.p[1], tcp.p[2], yaw_of(tcp.r),
               float(np.mean(self.gripper.position)), 1 if self.held else 0,
               self.force_n[0], self.force_n[1], self.force_n[2], self.markers_seen)
        for key, value in zip(LOG_KEYS, row):
            log[key].append(float(value))

    def log_arrays(self) -> dict[str, np.ndarray]:
        with self._lock:
            return {k: np.array(v, dtype=float) for k, v in self.log.items()}



LOG_KEYS = ("t_s", "ac_x_m", "ac_y_m", "ac_z_m", "ac_roll_rad", "ac_pitch_rad", "ac_yaw_rad",
            "q1_rad", "q2_rad", "q3_rad", "q4_rad", "q5_rad", "q6_rad",
            "tcp_x_m", "tcp_y_m", "tcp_z_m", "tcp_yaw_rad", "jaw_position", "held",
            "force_x_n", "force_y_n", "force_z_n", "markers_seen")


def simulate(config, *, seed: int, method: str = "predictive", seconds: float | None = None,
             fast: bool = True, log_path=None, plot_path=None, scenario: str | None = None) -> dict:
    """Run one simulated catch; return the `medportd sim --json` object (README, "medportd
    sim"). `seconds`: the run's length (None: until the outcome plus sim.world.settle_s, at
    most sim.world.max_seconds). `fast`: lockstep in virtual time, else real time with the
    daemon as its own process. `log_path` (CSV) and `plot_path` (PNG) are written when given."""
    if method not in ("predictive", "direct"):
        from medportd.errors import ConfigError
        raise ConfigError(f"--method: must be predictive or direct, got {method!r}")
    if fast:
        from medportd.sim.lockstep import run_lockstep
        run = run_lockstep(config, seed=seed, method=method, seconds=seconds)
    else:
        from medportd.sim.realtime import run_realtime
        run = run_realtime(config, seed=seed, method=method, seconds=seconds)
    from medportd.sim.report import build_report, write_log, write_plot
    report = build_report(run, config, seed=seed, method=method, scenario=scenario, fast=fast)
    if log_path is not None:
        write_log(run, config, log_path)
    if plot_path is not None:
        write_plot(run, config, plot_path)
    return report
