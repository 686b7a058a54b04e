"""A faithful YRC1000 micro controller running the adv4ncr/motoman_ROS2 real-time server.

Speaks the real bytes over real sockets (`docs/yrc1000-rt-link.md`, §2-§9):

- TCP motion server (START/STOP_RT_MODE): one connection at a time (a second one is closed at
  once); replies with the -1/-1/2001 echo and replyType 1 whatever the result; START answers
  SUCCESS as soon as the RT task exists (BUSY while one runs) and the task starts
  asynchronously; STOP sets the stop flag and reports SUCCESS if the task ended within
  20 x 1 ms, else FAILURE; another msgType gives INVALID/3003, a short message INVALID/3001;
  an unhandled command gets the stale reply buffer (or uninitialised bytes the first time).
- The RT task: waits up to 10 s for any datagram (the hello) and adopts its sender; start-up
  delay (StartTrajMode); DEMO_MODE if start-up fails (the protocol runs, nothing moves, pos_set
  shows the integrator); the first IDLE packet with zeroed cmd/vel/acc; then one cycle per 4 ms:
  at most one datagram consumed, the last sender's address adopted on every datagram, the u8
  sequence counter incremented before every send (it persists across restarts), the sequence
  check on entering RUN only (with the drain of up to 255 reads and the task exit), STALL
  extrapolation, RUN_OUT after more than 100 misses that never returns to IDLE, the factor
  fall-backs and LIFO code queue, and the synchronisation algorithm of `yrc_sync` in pulses.
  STOP halts increments at once and no final packet is sent.
- ROBOT_STATUS server (TCP 50241): one message on connect, then on change (checked every 25 ms);
  the update flag is shared, so with several clients only one receives each update.
- The servo and encoder of `yrc_servo`: dead time, following error (lag), and the joint
  acceleration (torque) limits with the payload at the TCP (`set_payload(kg)`), so commands
  outside the limits cost extra lag; `pos_fb` is the encoder of the limited axis.
- Fault injection (config `sim.robot.*`, or attributes of `faults` at run time): DEMO_MODE,
  dropped or delayed state packets, going silent, an alarm, lost commands, a stalled clock.

Clocks: `start_realtime()` runs the controller's own 4 ms clock in a thread (absolute
deadlines by clock_nanosleep, whole periods skipped when late, its own lateness recorded in
`clock_lateness`). The program takes SCHED_FIFO for the whole process (every thread: no GIL
handed to a thread of lower priority) on the CPUs outside `rt.cpus` when allowed, as a real
controller's RT task has the top priority on its own CPU. For lockstep runs (a virtual clock drives the
world faster than real time over the same sockets) leave it off and call `step_to(t_s)`: every
4 ms controller cycle due by simulated time t_s (cycle k at t = k * 4 ms, k = 1, 2, ...),
receiving without waiting (loopback delivers a datagram within `sendto`); `step()` is one such
cycle. The servo keeps its own time in every cycle, also while no RT task runs (a robot
stopped mid-motion still plays out its dead time).
The RT task's pre-loop (hello wait, start-up delay, first IDLE packet) always runs in its own
thread, as it blocks on the real controller too.

Run it as a program: `python -m medportd.sim.yrc_controller --help`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import random
import select
import socket
import sys
import threading
import time

import numpy as np

from medportd.config import SimRobotConfig
from medportd.devices import yrc_codec as codec
from medportd.devices.yrc_codec import MotionResult, RtMsgState
from medportd.hc10 import CYCLE_S, PULSES_PER_RAD, rad_to_pulses
from medportd.rt.clock import MonotonicClock
from medportd.rt.scheduling import apply_realtime_when_allowed
from medportd.sim.run import run_until_stopped
from medportd.sim.simulator import Simulator
from medportd.sim.yrc_servo import ServoModel
from medportd.sim.yrc_sync import (CodeQueue, MotionFactors, MotionSync, MotionType,
                                   wire_rad_to_pulses)

JOINTS = 6
MOTION_STOP_TIMEOUT = 20          # checks, 1 ms apart
SEQUENCE_DRAIN_READS = 255
RUN_OUT_AFTER_MISSES = 100        # timeoutCounter > 100
STATUS_PERIOD_S = 0.025
ALARM_MID_RUN = 4321
CLOCK_PRIORITY = 90               # the program's SCHED_FIFO priority (the daemon's is 80)


@dataclasses.dataclass
class Faults:
    """Run-time fault switches (initialised from SimRobotConfig; tests may change them)."""
    drop_state_probability: float = 0.0
    delay_state_probability: float = 0.0
    delay_state_s: float = 0.003
    silent_after_s: float | None = None
    silent_for_s: float | None = None
    drop_next_states: int = 0          # drop exactly this many next state packets
    ignore_next_commands: int = 0      # the socket eats this many datagrams unseen
    lose_command_probability: float = 0.0   # in the loop: a command is lost on the way
    stall_after_s: float | None = None  # real-time clock: once the loop has run this long,
    stall_for_s: float = 0.0            # the next cycle starts this much late (a stalled
                                        # controller: no states, no sequence numbers used)


def command_window_end(tick_ns: int, state_sent_ns: int, period_ns: int) -> int:
    """Until when the cycle of `tick_ns` waits for the command answering the last state (sent
    at `state_sent_ns`): a cycle after its tick, and never less than a cycle after that state.
    The controller sends a state before its next tick and then selects for up to 4 ms, so a
    client always has a cycle to answer; a simulator thread that woke late must not shorten
    that window (it made RUN_STALLs that a real controller would not)."""
    return max(tick_ns, state_sent_ns) + period_ns


class ClockLateness:
    """How late the controller's own clock woke for each cycle (wake time - tick time):
    a histogram in 100 us bins up to 50 ms (the last bin holds anything later), the maximum,
    and the ticks skipped after a cycle that ended more than a period late. Preallocated,
    O(1) per cycle. A real controller's clock is hardware; on a shared PC this says whether the
    simulated controller itself was late."""

    BIN_NS = 100_000
    BINS = 501

    def __init__(self):
        self.hist = np.zeros(self.BINS, dtype=np.int64)
        self.cycles = 0
        self.max_ns = 0
        self.skipped_ticks = 0

    def add(self, late_ns: int) -> None:
        late_ns = max(0, late_ns)
        self.hist[min(late_ns // self.BIN_NS, self.BINS - 1)] += 1
        self.cycles += 1
        if late_ns > self.max_ns:
            self.max_ns = late_ns

    def percentile_us(self, q: float) -> int:
        """The upper edge of the bin holding the q-th percentile [us] (0 without cycles)."""
        if self.cycles == 0:
            return 0
        rank = max(1, math.ceil(q * self.cycles / 100.0 - 1e-9))   # at least q % at or below
        i = int(np.searchsorted(np.cumsum(self.hist), rank, side="left"))
        return min((i + 1) * self.BIN_NS, max(self.max_ns, self.BIN_NS)) // 1000

    def over(self, late_ns: int) -> int:
        """Cycles that woke at least `late_ns` late (bin resolution: a multiple of 100 us)."""
        return int(self.hist[late_ns // self.BIN_NS:].sum())

    def summary(self) -> dict:
        return {"clock_cycles": self.cycles, "clock_late_p50_us": self.percentile_us(50),
                "clock_late_p99_us": self.percentile_us(99),
                "clock_late_p999_us": self.percentile_us(99.9),
                "clock_late_max_us": self.max_ns // 1000,
                "clock_late_over_2ms": self.over(2_000_000),
                "clock_ticks_skipped": self.skipped_ticks}


@dataclasses.dataclass(frozen=True)
class CycleRecord:
    """One controller cycle, recorded when `record=True` (for tests and analysis)."""
    cycle: int
    rt_state: int                 # state after this cycle's transition (as sent)
    sync_state: tuple             # per-axis SyncState after the cycle
    increments: tuple             # pulse increments computed this cycle (0 if no motion call)
    applied: bool                 # handed to the servo (motion ready, not stopped)
    pos_cmd_pulses: tuple         # prevPosCmd after the cycle
    pos_set_pulses: tuple         # prevPosSet after the cycle
    received: bool                # a datagram was consumed this cycle


class _RtTask:
    """`IncMoveLoopStart`: one run of the real-time task, START to exit."""

    def __init__(self, sim: "YrcControllerSim"):
        self.sim = sim
        self.in_loop = False
        self.ended = False
        self.rt_state = RtMsgState.INITIALIZE
        self.state_entry = True
        self.timeout_counter = 0
        self.cycles = 0
        self.demo_mode = False
        self.motion_ready = False
        self.client_addr = None
        self.log = None                   # _update_log_msg_data copy; None: still empty
        self.ready = threading.Event()    # the first IDLE packet was sent (or the task ended)
        self.recv = codec.decode_command(b"")
        self.motion_called = False
        self.applied = False
        self.drain_left = 0
        self.drain_received = False

    # -- pre-loop -------------------------------------------------------------------------
    def pre_loop(self) -> None:
        sim = self.sim
        try:
            sim.sync.reset()
            sim.codes.clear()
            sim._drain_udp()                       # the port was closed before this task
            if not self._get_udp(sim.config.hello_timeout_s):
                sim.events.append("failed to receive client information")
                return self._exit()
            sim.stop_flag = False
            if sim.config.startup_delay_s > 0:
                time.sleep(sim.config.startup_delay_s)
            success = not sim.config.demo_mode and sim.alarm_code == 0
            self.demo_mode = not success
            self.motion_ready = success
            if self.demo_mode:
                sim.events.append("DEMO_MODE activated")
            sim._status_changed()
            self.rt_state = RtMsgState.IDLE
            self.state_entry = True
            self.in_loop = True
            self._send_state()                     # no sequence++ before the first packet
        finally:
            self.ready.set()

    def _exit(self) -> None:
        sim = self.sim
        self.in_loop = False
        self.motion_ready = False
        self.ended = True
        self.ready.set()
        sim.events.append("RT task deleted")
        sim._status_changed()

    # -- UDP ------------------------------------------------------------------------------
    def _get_udp(self, timeout_s: float) -> bool:
        """_Ros_RealTimeMotionServer_GetUdpMsg: zero the buffer, select, one recvfrom."""
        sim = self.sim
        self.recv = codec.decode_command(b"")
        while True:
            try:
                ready, _, _ = select.select([sim.udp], [], [], max(0.0, timeout_s))
            except (ValueError, OSError):          # closed meanwhile (close() while waiting)
                return False
            if not ready:
                return False
            try:
                data, addr = sim.udp.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError:
                return False
            if sim.faults.ignore_next_commands > 0:
                sim.faults.ignore_next_commands -= 1
                timeout_s = 0.0
                continue
            if self.in_loop and sim.faults.lose_command_probability > 0 and \
                    sim.rng.random() < sim.faults.lose_command_probability:
                sim.commands_lost += 1
                timeout_s = 0.0
                continue
            self.client_addr = addr                # the last sender is adopted every time
            self.recv = codec.decode_command(data)
            sim.datagrams_received += 1
            if self.recv.msg_state == RtMsgState.INITIALIZE:
                sim.hello_datagrams += 1
            if sim.record:
                sim.command_log.append(bytes(data))
            return True

    def _send_state(self) -> None:
        sim = self.sim
        packet = self._state_packet()
        sim.states_built += 1
        f = sim.faults
        t = self.cycles * CYCLE_S
        if f.silent_after_s is not None and t >= f.silent_after_s and (
                f.silent_for_s is None or t < f.silent_after_s + f.silent_for_s):
            sim.states_dropped += 1
            return
        if f.drop_next_states > 0:
            f.drop_next_states -= 1
            sim.states_dropped += 1
            return
        if f.drop_state_probability > 0 and sim.rng.random() < f.drop_state_probability:
            sim.states_dropped += 1
            return
        if f.delay_state_probability > 0 and sim.rng.random() < f.delay_state_probability:
            sim.states_delayed += 1
            sim._send_later(packet, self.client_addr, f.delay_state_s)
            return
        sim._sendto(packet, self.client_addr)

    def _state_packet(self) -> bytes:
        sim = self.sim
        d = sim.sync.data
        ppr = PULSES_PER_RAD
        code = sim.codes.pop()
        if self.log is None:
            zeros = np.zeros(JOINTS)
            pos_cmd = vel_cmd = vel_set = acc_cmd = acc_set = zeros
            log_pos_set = zeros
            sync_state = np.array(d.state)
        else:
            pos_cmd, log_pos_set, vel_cmd, vel_set, acc_cmd, acc_set, sync_state = self.log
        pos_set = log_pos_set if self.demo_mode else np.array(sim.servo.pulse_pos) / ppr
        pos_fb = np.array(sim.servo.fb_pulses) / ppr
        if sim.config.speed_feedback:
            vel_fb = np.array(sim.servo.reported_speed_pulses_s()) / ppr
        else:                      # the function returns early: vel_fb, acc_*, dbg_* stay 0
            vel_fb = np.zeros(JOINTS)
            acc_cmd = acc_set = np.zeros(JOINTS)
            sync_state = np.zeros(JOINTS, dtype=np.uint8)
        return codec.encode_state(codec.StateFields(
            msg_state=int(self.rt_state), msg_code=int(code), msg_sequence=sim.sequence,
            pos_cmd=pos_cmd, pos_set=pos_set, pos_fb=pos_fb, vel_cmd=vel_cmd, vel_set=vel_set,
            vel_fb=vel_fb, acc_cmd=acc_cmd, acc_set=acc_set, sync_state=sync_state))

    def _update_log(self) -> None:
        d = self.sim.sync.data
        ppr = PULSES_PER_RAD
        self.log = (np.array(d.prev_pos_cmd) / ppr, np.array(d.prev_pos_set) / ppr,
                    np.array(d.prev_inc_cmd) * 250 / ppr, np.array(d.prev_inc_set) * 250 / ppr,
                    np.array(d.prev_acc_cmd) * 250 * 250 / ppr,
                    np.array(d.prev_acc_set) * 250 * 250 / ppr,
                    np.array([int(s) for s in d.state], dtype=np.uint8))

    # -- one cycle ------------------------------------------------------------------------
    def _set_state(self, state: RtMsgState) -> None:
        self.rt_state = state
        self.state_entry = True

    def _set_motion(self, mode: MotionType) -> MotionType:
        sim = self.sim
        if mode == MotionType.SYNC:
            pulses = [wire_rad_to_pulses(self.recv.pos_rad[a], float(PULSES_PER_RAD[a]))
                      for a in range(JOINTS)]
            ret = sim.sync.set_motion(mode, pulses, self.recv.inc_factor, self.recv.acc_factor)
        else:
            ret = sim.sync.set_motion(mode)
        applied = self.motion_ready and not sim.stop_flag
        if applied:
            sim.servo.apply_increments(sim.sync.increments)
        self.motion_called = True
        self.applied = applied
        return ret

    def cycle(self, recv_timeout_s: float) -> None:
        """One pass of the main loop (after mpClkAnnounce)."""
        sim = self.sim
        if sim.stop_flag or not self.in_loop:
            return self._exit()
        if self.drain_left:
            return self._drain_step()
        received = self._get_udp(recv_timeout_s)
        if not received:
            self.timeout_counter += 1
        else:
            self.timeout_counter = 0
        state = self.rt_state
        if state == RtMsgState.IDLE:
            if self.state_entry:
                sim.sync.set_initial_position(sim.servo.pulse_pos)
                self.state_entry = False
            if received:
                self._set_state(RtMsgState.RUN)
        elif state == RtMsgState.RUN:
            if self.state_entry:
                if self.recv.msg_sequence != sim.sequence:
                    sim.sequence_fixes += 1
                    if sim.realtime_clock is None:
                        # Lockstep: each drain read takes one step (4 ms of controller time,
                        # no state sent), so the client can still answer meanwhile.
                        self.drain_left = SEQUENCE_DRAIN_READS
                        self.drain_received = received
                        return self._drain_step()
                    for i in range(SEQUENCE_DRAIN_READS):
                        self._get_udp(CYCLE_S)
                        if self.recv.msg_sequence == sim.sequence:
                            break
                        if i == SEQUENCE_DRAIN_READS - 1:
                            sim.events.append("failed to get latest message")
                            return self._exit()
                self.state_entry = False
            self._run_motion(received)
            return self._finish_cycle(received)
        elif state == RtMsgState.RUN_STALL:
            self.state_entry = False
            self._set_motion(MotionType.STALL)
            if received:
                self._set_state(RtMsgState.RUN)
            elif self.timeout_counter > RUN_OUT_AFTER_MISSES:
                self._set_state(RtMsgState.RUN_OUT)
        elif state == RtMsgState.RUN_OUT:
            self.state_entry = False
            ret = self._set_motion(MotionType.STOP)
            if received:
                self._set_state(RtMsgState.RUN)
            elif ret == MotionType.STOP:          # never true (see yrc_sync)
                self._set_state(RtMsgState.IDLE)
        else:
            sim.events.append(f"UNDEFINED STATE {int(state)}. EXIT.")
            return self._exit()
        return self._finish_cycle(received)

    def _run_motion(self, received: bool) -> None:
        sim = self.sim
        if not received:
            self._set_motion(MotionType.STALL)
            self._set_state(RtMsgState.RUN_STALL)
        else:
            if self.recv.msg_sequence != sim.sequence:
                sim.echo_mismatches += 1           # not checked by the controller in RUN
            self._set_motion(MotionType.SYNC)

    def _drain_step(self) -> None:
        """Lockstep: the RUN-entry sequence drain. Datagrams already queued are read at once;
        a read that finds nothing stands for one 4 ms timeout, i.e. one step (no state sent).
        As in the C code, a timed-out read leaves a zeroed buffer (seq 0), which matches when
        the counter is 0."""
        sim = self.sim
        while True:
            got = self._get_udp(0.0)
            self.drain_left -= 1
            if self.recv.msg_sequence == sim.sequence:
                self.drain_left = 0
                self.state_entry = False
                self._run_motion(self.drain_received)
                return self._finish_cycle(self.drain_received)
            if self.drain_left <= 0:
                sim.events.append("failed to get latest message")
                return self._exit()
            if not got:
                sim.servo.step()                   # the arm keeps its own time meanwhile
                return

    def _finish_cycle(self, received: bool) -> None:
        sim = self.sim
        sim.servo.step()
        self.cycles += 1
        if sim.record:
            d = sim.sync.data
            sim.cycle_log.append(CycleRecord(
                self.cycles, int(self.rt_state), tuple(int(x) for x in d.state),
                tuple(sim.sync.increments) if self.motion_called else (0,) * JOINTS,
                bool(self.motion_called and self.applied), tuple(d.prev_pos_cmd),
                tuple(d.prev_pos_set), received))
        self.motion_called = False
        sim._cycle_faults(self)
        self._update_log()
        sim.sequence = (sim.sequence + 1) & 0xFF
        self._send_state()


class YrcControllerSim(Simulator):
    """The simulated controller. Construct, `start()` (binds the sockets; port 0 = ephemeral,
    read back `motion_port`, `status_port`, `udp_port`), then either `start_realtime()` or drive
    `step()` yourself; `close()` is idempotent; a `with` block starts it unless started and
    closes it (`sim.simulator`). Units: rad, s."""

    def __init__(self, config: SimRobotConfig | None = None, host: str = "127.0.0.1",
                 motion_port: int = 0, status_port: int = 0, udp_port: int = 0,
                 seed: int = 1, record: bool = False, status_thread: bool = True):
        self.config = config or SimRobotConfig()
        self.status_thread = status_thread
        self.host = host
        self._req_ports = (motion_port, status_port, udp_port)
        self.rng = random.Random(seed)
        self.faults = Faults(
            drop_state_probability=self.config.drop_state_probability,
            delay_state_probability=self.config.delay_state_probability,
            delay_state_s=self.config.delay_state_s,
            silent_after_s=self.config.silent_after_s, silent_for_s=self.config.silent_for_s)
        self.alarm_code = self.config.alarm_code
        self.sequence = self.config.initial_sequence & 0xFF   # static: persists across tasks
        self.codes = CodeQueue()
        self.factors = MotionFactors()                        # static: persists across tasks
        self.sync = MotionSync(self.factors, self.codes)
        self.servo = ServoModel(
            rad_to_pulses(self.config.initial_joint_rad), self.config.servo_dead_time_s,
            self.config.servo_lag_s, self.config.vel_fb_sign_quirk,
            acceleration_radps2=self.config.servo_acceleration_radps2,
            rated_payload_acceleration_radps2=self.config.servo_rated_payload_acceleration_radps2,
            rated_payload_kg=self.config.rated_payload_kg, payload_kg=self.config.payload_kg)
        self.sim_time_s = 0.0          # lockstep: the time of the last cycle run by step_to
        self.stop_flag = False
        self.task: _RtTask | None = None
        self.lock = threading.RLock()
        self.events: list[str] = []
        self.realtime_clock: threading.Thread | None = None
        self.clock_lateness = ClockLateness()
        self.lockstep = True
        self._closed = False
        self._threads: list[threading.Thread] = []
        self._last_reply: bytes | None = None
        self._status_flag = threading.Event()
        self._status_last: codec.RobotStatus | None = None
        self._status_clients: list[socket.socket] = []
        self._motion_conn: socket.socket | None = None
        self._delayed: list = []
        self.record = record
        self.command_log: list[bytes] = []          # raw datagrams received (record=True)
        self.cycle_log: list[CycleRecord] = []      # (record=True)
        # counters
        self.hello_datagrams = 0
        self.echo_mismatches = 0
        self.datagrams_received = 0
        self.states_built = 0
        self.states_sent = 0
        self.states_dropped = 0
        self.states_delayed = 0
        self.commands_lost = 0
        self.sequence_fixes = 0
        self.motion_requests: list[int] = []
        self.second_connections_refused = 0
        self.sent_to: list = []

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> "YrcControllerSim":
        mp, sp, up = self._req_ports
        self.motion_srv = socket.create_server((self.host, mp))
        self.motion_port = self.motion_srv.getsockname()[1]
        self.status_srv = None
        self.status_port = 0
        if self.config.status_server:
            self.status_srv = socket.create_server((self.host, sp))
            self.status_port = self.status_srv.getsockname()[1]
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind((self.host, up))
        self.udp.setblocking(False)
        self.udp_port = self.udp.getsockname()[1]
        self._spawn(self._motion_accept_loop, "yrc-sim-motion")
        self._status_last = self.robot_status()
        if self.status_srv is not None:
            self._spawn(self._status_accept_loop, "yrc-sim-status-accept")
            if self.status_thread:
                self._spawn(self._status_push_loop, "yrc-sim-status")
        self._mark_started()
        return self

    def start_realtime(self) -> None:
        """Run the controller's own 4 ms interpolation clock in a thread."""
        self.lockstep = False
        self.realtime_clock = self._spawn(self._realtime_loop, "yrc-sim-clock")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.stop_flag = True
        for s in [self.motion_srv, self.status_srv, self._motion_conn, self.udp,
                  *self._status_clients]:
            if s is not None:
                try:
                    s.shutdown(socket.SHUT_RDWR)      # wakes a thread blocked in accept/recv
                except OSError:
                    pass
                try:
                    s.close()
                except OSError:
                    pass
        deadline = time.monotonic() + 1.0
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=max(0.0, deadline - time.monotonic()))

    def _spawn(self, target, name) -> threading.Thread:
        t = threading.Thread(target=target, name=name, daemon=True)
        t.start()
        self._threads.append(t)
        return t

    # -- the clock ------------------------------------------------------------------------
    @property
    def in_loop(self) -> bool:
        return self.task is not None and self.task.in_loop

    def step(self) -> bool:
        """Lockstep: one controller cycle (no wait for the datagram). False if no RT task is in
        its loop (the servo still advances one cycle)."""
        with self.lock:
            if self._closed:
                return False
            task = self.task
            if task is None or not task.in_loop:
                self.servo.step()
                return False
            self._flush_delayed()
            servo_cycles = self.servo.cycles
            task.cycle(0.0)
            if self.servo.cycles == servo_cycles:       # the task exited this cycle
                self.servo.step()
            return True

    def step_to(self, t_s: float) -> int:
        """Lockstep: run every controller cycle due by simulated time t_s [s] (cycle k at
        k * 4 ms); returns how many ran. A time not later than the last cycle runs none.
        Raises RuntimeError while the real-time clock runs (it steps the controller itself)."""
        if self.realtime_clock is not None:
            raise RuntimeError("step_to() is for lockstep; start_realtime() runs the clock")
        n = 0
        while self.sim_time_s + CYCLE_S <= t_s + 1e-9:
            self.sim_time_s += CYCLE_S
            self.step()
            n += 1
        return n

    def set_payload(self, payload_kg: float) -> None:
        """The mass at the TCP [kg] (gripper; gripper and aircraft after a catch): lowers the
        servos' acceleration limits (`yrc_servo`). Raises ValueError for a negative mass."""
        with self.lock:
            self.servo.set_payload(payload_kg)

    @property
    def payload_kg(self) -> float:
        return self.servo.payload_kg

    def wait_ready(self, timeout_s: float = 5.0) -> bool:
        """Wait until the current RT task has sent its first IDLE packet (or ended)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            task = self.task
            if task is not None and task.ready.wait(0.01):
                return task.in_loop
        return False

    def _realtime_loop(self) -> None:
        """The controller's interpolation clock: absolute deadlines on CLOCK_MONOTONIC
        (clock_nanosleep TIMER_ABSTIME), one cycle per 4 ms tick. How late each wake-up came is
        recorded in `clock_lateness` (against the first tick due, also when ticks were
        skipped). A cycle that ends more than a period late skips the ticks that passed: no
        cycle runs for them, so there is no burst of states and no sequence number is skipped
        (every state sent carries the next sequence); the skipped ticks are counted."""
        clock = MonotonicClock()
        period_ns = int(CYCLE_S * 1e9)
        next_tick = due = clock.now_ns() + period_ns
        lateness = self.clock_lateness
        state_sent = 0
        while not self._closed:
            clock.sleep_until(next_tick)
            lateness.add(clock.now_ns() - due)       # late against the first tick now due
            f = self.faults
            task = self.task
            if f.stall_for_s > 0 and f.stall_after_s is not None and task is not None and \
                    task.cycles * CYCLE_S >= f.stall_after_s:
                stall_ns, f.stall_for_s = int(f.stall_for_s * 1e9), 0.0    # once
                clock.sleep_until(clock.now_ns() + stall_ns)
            window_end = command_window_end(next_tick, state_sent, period_ns)
            with self.lock:
                task = self.task
                if task is not None and task.in_loop:
                    timeout = max(0.0, (window_end - clock.now_ns()) / 1e9)
                    servo_cycles = self.servo.cycles
                    try:
                        task.cycle(min(CYCLE_S, timeout))
                    except OSError:
                        if self._closed:
                            return
                        raise
                    if self.servo.cycles == servo_cycles:
                        self.servo.step()
                    state_sent = clock.now_ns()
                else:
                    self.servo.step()             # the arm keeps its own time
            next_tick += period_ns
            due = next_tick
            now = clock.now_ns()
            if now >= next_tick + period_ns:               # late: skip whole periods
                skipped = (now - next_tick) // period_ns
                next_tick += skipped * period_ns
                lateness.skipped_ticks += skipped

    def _cycle_faults(self, task: _RtTask) -> None:
        t = task.cycles * CYCLE_S
        if (self.config.alarm_after_s is not None and t >= self.config.alarm_after_s
                and self.alarm_code == 0):
            self.raise_alarm(ALARM_MID_RUN)

    def raise_alarm(self, code: int) -> None:
        """An alarm: the INIT_ROS job stops, motion is no longer ready (increments stop while
        the internal integrator keeps going); ROBOT_STATUS reports it."""
        self.alarm_code = code
        if self.task is not None:
            self.task.motion_ready = False
        self._status_changed()

    # -- UDP helpers ----------------------------------------------------------------------
    def _drain_udp(self) -> None:
        while True:
            try:
                self.udp.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return

    def _sendto(self, packet: bytes, addr) -> None:
        if addr is None:
            return
        try:
            self.udp.sendto(packet, addr)
            self.states_sent += 1
            if len(self.sent_to) < 64 and addr not in self.sent_to:
                self.sent_to.append(addr)
        except OSError:
            pass

    def _send_later(self, packet: bytes, addr, delay_s: float) -> None:
        if self.lockstep:
            self._delayed.append((packet, addr))
            return
        timer = threading.Timer(delay_s, self._sendto, args=(packet, addr))
        timer.daemon = True
        timer.start()

    def _flush_delayed(self) -> None:
        if self._delayed:
            pending, self._delayed = self._delayed, []
            for packet, addr in pending:
                self._sendto(packet, addr)

    # -- TCP 50243 ------------------------------------------------------------------------
    @property
    def motion_connected(self) -> bool:
        """A client holds the one motion connection (a second one would be closed at once)."""
        return self._motion_conn is not None

    def _motion_accept_loop(self) -> None:
        while not self._closed:
            try:
                conn, _ = self.motion_srv.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._motion_conn is not None:               # MAX_MOTION_CONNECTIONS 1
                self.second_connections_refused += 1
                conn.close()
                continue
            self._motion_conn = conn
            self._spawn(lambda c=conn: self._serve_motion(c), "yrc-sim-motion-conn")

    def _serve_motion(self, conn: socket.socket) -> None:
        try:
            while not self._closed:
                try:
                    data = conn.recv(1024)          # one recv is one message, as on the robot
                except OSError:
                    return
                if not data:
                    return
                reply = self._handle_motion_message(data)
                if reply is not None:
                    try:
                        conn.sendall(reply)
                    except OSError:
                        return
        finally:
            try:
                conn.close()
            except OSError:
                pass
            if self._motion_conn is conn:
                self._motion_conn = None            # only the TCP task ends; UDP runs on

    def _handle_motion_message(self, data: bytes) -> bytes:
        msg_type = codec.message_type(data)
        if msg_type is None:
            reply = codec.encode_motion_reply(MotionResult.INVALID,
                                              codec.SUBCODE_INVALID_MSGSIZE)
        elif msg_type != codec.MSG_MOTO_MOTION_CTRL:
            reply = codec.encode_motion_reply(MotionResult.INVALID,
                                              codec.SUBCODE_INVALID_MSGTYPE)
        else:
            request = codec.decode_motion_ctrl(data)
            if request is None:
                reply = codec.encode_motion_reply(MotionResult.INVALID,
                                                  codec.SUBCODE_INVALID_MSGSIZE)
            else:
                self.motion_requests.append(request.command)
                if request.command == codec.CMD_START_RT_MODE:
                    reply = codec.encode_motion_reply(self._start_rt_mode())
                elif request.command == codec.CMD_STOP_RT_MODE:
                    reply = codec.encode_motion_reply(self._stop_rt_mode())
                else:
                    # No reply is built: the task sends whatever its buffer holds.
                    if self._last_reply is not None:
                        return self._last_reply
                    return bytes(self.rng.getrandbits(8) for _ in range(codec.MOTION_REPLY_SIZE))
        self._last_reply = reply
        return reply

    def _start_rt_mode(self) -> MotionResult:
        with self.lock:
            if self.task is not None and not self.task.ended:
                return MotionResult.BUSY
            self.task = _RtTask(self)
            task = self.task
        self._spawn(task.pre_loop, "yrc-sim-rt-task")
        return MotionResult.SUCCESS

    def _stop_rt_mode(self) -> MotionResult:
        self.stop_flag = True
        task = self.task
        for _ in range(MOTION_STOP_TIMEOUT):
            if task is None or task.ended:
                self.stop_flag = False
                return MotionResult.SUCCESS
            if self.lockstep and task.in_loop and self.lock.acquire(timeout=0.001):
                # Lockstep: virtual time is frozen between steps; the loop condition at the top
                # of the next cycle sees the flag before any further increment.
                try:
                    task.cycle(0.0)
                finally:
                    self.lock.release()
                continue
            time.sleep(0.001)
        return MotionResult.FAILURE

    # -- TCP 50241 ------------------------------------------------------------------------
    def robot_status(self) -> codec.RobotStatus:
        task = self.task
        running = task is not None and task.in_loop and not task.ended
        ready = running and task.motion_ready and self.alarm_code == 0
        return codec.RobotStatus(
            drives_powered=1 if (not self.config.demo_mode and self.alarm_code == 0) else 0,
            e_stopped=0, error_code=self.alarm_code, in_error=1 if self.alarm_code else 0,
            in_motion=1 if self.servo.in_motion() else 0,
            mode=1 if self.config.demo_mode else 0, motion_possible=1 if ready else 0,
            input_direct_in=0)

    def _status_changed(self) -> None:
        self._status_flag.set()

    def _status_accept_loop(self) -> None:
        while not self._closed:
            try:
                conn, _ = self.status_srv.accept()
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if len(self._status_clients) >= 4:
                conn.close()
                continue
            try:
                conn.sendall(codec.encode_robot_status(self.robot_status()))
            except OSError:
                conn.close()
                continue
            self._status_clients.append(conn)

    def _status_push_loop(self) -> None:
        while not self._closed:
            time.sleep(STATUS_PERIOD_S)
            self.push_status_if_changed()

    def push_status_if_changed(self) -> None:
        """One ROBOT_STATUS check (every 25 ms: the thread, or a lockstep driver in virtual
        time when built with status_thread=False): send the status if it changed."""
        status = self.robot_status()
        if status != self._status_last or self._status_flag.is_set():
            self._status_flag.clear()
            self._status_last = status
            # One shared update flag: only one client receives each update.
            for conn in list(self._status_clients):
                try:
                    conn.sendall(codec.encode_robot_status(status))
                    break
                except OSError:
                    self._status_clients.remove(conn)


# ---- program --------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    from medportd.cli import args as types
    p = types.ArgumentParser(prog="python -m medportd.sim.yrc_controller",
                             description="Simulated YRC1000 micro running the adv4ncr "
                             "real-time server (real bytes over real sockets).")
    types.add_config_arguments(p)
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--motion-port", type=types.port_or_zero, default=codec.MOTION_PORT,
                   help="TCP START/STOP port (default 50243; 0: ephemeral)")
    p.add_argument("--status-port", type=types.port_or_zero, default=codec.STATUS_PORT,
                   help="TCP ROBOT_STATUS port (default 50241; 0: ephemeral)")
    p.add_argument("--udp-port", type=types.port_or_zero, default=codec.UDP_PORT,
                   help="UDP real-time port (default 50244; 0: ephemeral)")
    p.add_argument("--seed", type=types.non_negative_int, default=None,
                   help="fault RNG seed (default sim.seed)")
    p.add_argument("--demo-mode", action="store_true", default=None,
                   help="start-up fails: DEMO_MODE")
    p.add_argument("--alarm", type=types.integer, metavar="CODE",
                   help="an active alarm from start-up on")
    p.add_argument("--alarm-after", type=types.finite_float, metavar="S",
                   help="raise an alarm S seconds after the loop starts")
    p.add_argument("--drop", type=types.finite_float, metavar="P",
                   help="drop each state packet with P")
    p.add_argument("--delay", type=types.finite_float, metavar="P",
                   help="delay each state packet with P")
    p.add_argument("--delay-s", type=types.finite_float, metavar="S",
                   help="delay of a delayed packet")
    p.add_argument("--silent-after", type=types.finite_float, metavar="S",
                   help="stop sending states S seconds after the loop starts")
    p.add_argument("--silent-for", type=types.finite_float, metavar="S",
                   help="length of the silence")
    p.add_argument("--startup-delay", type=types.finite_float, metavar="S",
                   help="StartTrajMode time")
    p.add_argument("--initial-sequence", type=types.integer, metavar="N",
                   help="u8 sequence at boot")
    p.add_argument("--lose-commands", type=types.probability, default=0.0, metavar="P",
                   help="lose each command datagram in the loop with P (it never arrives)")
    p.add_argument("--stall-after", type=types.non_negative_float, metavar="S",
                   help="the controller's clock stops once the loop has run S seconds ...")
    p.add_argument("--stall-for", type=types.non_negative_float, default=0.0, metavar="S",
                   help="... for S seconds, then goes on (no states meanwhile, no sequence "
                        "number skipped; default 0: never)")
    p.add_argument("--rt-priority", type=types.integer, default=CLOCK_PRIORITY, metavar="P",
                   help=f"SCHED_FIFO priority of the simulator (all its threads: no GIL "
                        f"handover to a thread of lower priority), when allowed (default "
                        f"{CLOCK_PRIORITY}, above the daemon's rt.priority)")
    p.add_argument("--cpu", type=types.non_negative_int, metavar="N",
                   help="pin the simulator to CPU N (default: the CPUs outside rt.cpus, "
                        "the daemon's and robot-check's, when the machine has any)")
    p.add_argument("--no-rt", action="store_true",
                   help="run at normal priority, unpinned, memory not locked")
    return p


def clock_cpus(rt_cpus, available) -> tuple[int, ...]:
    """The CPUs for the simulated controller: those of `available` outside `rt_cpus` (where the
    daemon or robot-check runs), or none (leave as is) when that leaves nothing."""
    apart = tuple(sorted(set(available) - set(rt_cpus)))
    return apart if apart and len(apart) < len(set(available)) else ()


# argparse dest -> (flag, sim.robot field)
_FLAGS = {"demo_mode": ("demo-mode", "demo_mode"), "alarm": ("alarm", "alarm_code"),
          "alarm_after": ("alarm-after", "alarm_after_s"),
          "drop": ("drop", "drop_state_probability"),
          "delay": ("delay", "delay_state_probability"), "delay_s": ("delay-s", "delay_state_s"),
          "silent_after": ("silent-after", "silent_after_s"),
          "silent_for": ("silent-for", "silent_for_s"),
          "startup_delay": ("startup-delay", "startup_delay_s"),
          "initial_sequence": ("initial-sequence", "initial_sequence")}


def main(argv: list[str] | None = None) -> int:
    from medportd.cli.args import bind_failure, fail, simulator_config
    from medportd.errors import ConfigError
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config, cfg = simulator_config(
            args, "robot", {dest: flag for dest, (flag, _) in _FLAGS.items()},
            rename={dest: field for dest, (_, field) in _FLAGS.items()})
    except ConfigError as exc:
        return fail(parser.prog, str(exc))
    if not 1 <= args.rt_priority <= 99:
        return fail(parser.prog, f"--rt-priority must be 1..99, got {args.rt_priority}")
    if args.cpu is not None and args.cpu not in os.sched_getaffinity(0):
        return fail(parser.prog, f"--cpu {args.cpu}: this process may use CPUs "
                                 f"{sorted(os.sched_getaffinity(0))}")
    if args.no_rt:
        clock = "normal priority (--no-rt)"
    else:
        # The real controller's RT task runs at the highest priority on its own CPU; here the
        # whole process (set before any thread starts: they inherit it) when allowed.
        cpus = (args.cpu,) if args.cpu is not None else clock_cpus(config.rt.cpus,
                                                                   os.sched_getaffinity(0))
        report, refused = apply_realtime_when_allowed(args.rt_priority, cpus)
        clock = report.describe_scheduling()
        for line in refused:
            print(f"{parser.prog}: not applied: {line}", file=sys.stderr, flush=True)
    sim = YrcControllerSim(cfg, host=args.host, motion_port=args.motion_port,
                           status_port=args.status_port, udp_port=args.udp_port,
                           seed=config.sim.seed if args.seed is None else args.seed)
    try:
        sim.start()
    except OSError as exc:
        for name in ("motion_srv", "status_srv", "udp"):     # what start() bound before failing
            bound = getattr(sim, name, None)
            if bound is not None:
                bound.close()
        ports = [("--motion-port", args.motion_port, "tcp"),
                 ("--status-port", args.status_port if cfg.status_server else 0, "tcp"),
                 ("--udp-port", args.udp_port, "udp")]
        return fail(parser.prog, bind_failure(exc, args.host, ports))
    sim.faults.stall_after_s, sim.faults.stall_for_s = args.stall_after, args.stall_for
    sim.faults.lose_command_probability = args.lose_commands
    sim.start_realtime()
    print(f"yrc_controller: motion_port={sim.motion_port} status_port={sim.status_port} "
          f"udp_port={sim.udp_port} clock: {clock}", flush=True)
    run_until_stopped(sim.close)
    clock_figures = " ".join(f"{k}={v}" for k, v in sim.clock_lateness.summary().items())
    print(f"yrc_controller: datagrams_received={sim.datagrams_received} "
          f"hello_datagrams={sim.hello_datagrams} states_sent={sim.states_sent} "
          f"states_dropped={sim.states_dropped} states_delayed={sim.states_delayed} "
          f"commands_lost={sim.commands_lost} "
          f"sequence_fixes={sim.sequence_fixes} echo_mismatches={sim.echo_mismatches} "
          f"{clock_figures}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
