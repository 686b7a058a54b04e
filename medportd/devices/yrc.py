"""YRC1000 micro real-time client (the adv4ncr/motoman_ROS2 MotoPlus server on the controller).

Reference: `docs/yrc1000-rt-link.md` (§4 "Start-up and stop", §5 "The cycle and the sequence
rule", §8 "DEMO_MODE", §9 "Losing the link"; the controller quirks it describes are guarded
against here). The controller is the server on every port and its 4 ms clock is the master: it
sends one 272-byte state per cycle and executes the one 44-byte command that echoes that state's
sequence number.

Set-up, outside the tick (`open()` / `start()`; bounded waits):
  TCP :50243 START_RT_MODE (BUSY = a stale loop: STOP, then START again), replies read by their
  length prefix (the reference client's 72-of-76-byte bug is not repeated); one UDP hello after
  `hello_delay_s` (never again: any datagram accepted in RUN is executed); wait up to
  `first_state_timeout_s` for the first IDLE state (on timeout: STOP, then raise); seed the
  setpoint from `pos_set` (no step of even a few pulses); read ROBOT_STATUS on :50241 when it
  answers and refuse to go on when `motion_possible` is 0 (DEMO_MODE). Last, the newest IDLE
  state is made fresh: if the one in hand is older than `FRESH_IDLE_NS` (the status read took
  time), the next one is awaited. In IDLE the controller waits up to one cycle for an answer
  before it sends the next IDLE state; a caller that answers the state open() returns at once
  (command() right after open()) gets the first RUN state within one cycle, and counts its
  first deadline from that state's `rx_ns`, not from when open() returned. (Answering a state
  that is several ms old was the cause of robot-check's spurious "missed 1, superseded 1".)
  Unanswered IDLE states before the first command are not counted as superseded: IDLE needs
  no answer, the controller just waits.
  `start()` raises DeviceError, ProtocolError or DeviceTimeout with what to do and returns the
  state; `open()` (the device contract) raises only for what a retry cannot fix (an
  unresolvable host) and otherwise leaves the link DOWN with `last_error`, for maintain().

Reconnection (`maintain(now_ns)`, outside the read phase, never inside poll): when the link is
lost (LINK_LOST: no state for link_timeout_s), the controller ran out (RUN_OUT: > 100 misses,
it braked and holds) or open() could not start it, maintain() restarts it in steps, each
bounded by the config's timeouts and none waiting for the controller's start-up:
  1. STOP_RT_MODE on the old connection if it still answers (bounded by reply_timeout_s), close
     every socket (DOWN, `link_health` RESTARTING);
  2. wait `restart_delay_s`: the controller serves one motion connection and closes a second
     one at once until it has seen the old one close;
  3. connect and START_RT_MODE (BUSY: STOP, START again), bind the UDP socket; a connection
     refused, closed at once or not answered fails the attempt: back to 2 after
     `restart_interval_s` (`counters.restart_failures`, `last_error` says why);
  4. after hello_delay_s the one hello; 5. each maintain() call then looks (without waiting)
     for the first IDLE state, for at most first_state_timeout_s; 6. the same checks and seed
     as open(), the status read (bounded by status_timeout_s), streaming again
     (`counters.restarts`). The station's next tick answers the newest IDLE state.
A latched FEEDBACK_NOT_FOLLOWING or CONTROLLER_CODE is not restarted: the stream still flows,
and the operator must see the fault (close() and open() clear it).

In the tick:
  `fileno()` is the UDP socket for the loop's select (the state's arrival paces the loop);
  `poll()` drains it, drops and counts datagrams from any other address, of the wrong length,
  malformed, duplicate or stale, and returns the newest state (a StateSample, valid until the
  next poll) or None; it never raises. `command(q_setpoint_rad)` sends exactly one command
  answering the newest unanswered state (echoing its msg_sequence and msg_state, code 0,
  factors from robot.inc_factor / robot.acc_factor) through the wire clamp (`IncrementClamp`:
  finite, in range, within INC_MAX / ACC_MAX of the controller's own trajectory); it never
  raises either. The clamp is not the last check before write: that is the motion stage's
  `SetpointValidator` (README, "Safety: who checks what before write").

Health (`health`, `fault`): RUN vs RUN_STALL / RUN_OUT, msg_code, dbg_axs_sync_state all IN_SYNC
after a grace, link loss, and feedback-follows-command: pos_fb must follow pos_set within
tolerance + lag * recent speed; the controller's DEMO_MODE (start-up failed; pos_set moves,
nothing else does) is reported as FEEDBACK_NOT_FOLLOWING, latched.

Stopping: `ramp_command()` (in the tick) brings the velocity to zero with a jerk-limited stop
planned by the one planner of stops (`motion.brake.JerkLimitedBrake`, in pulses) and reports
when the robot is at rest; `close()` (outside the tick) finishes the ramp itself if
needed, sends STOP_RT_MODE and closes everything; idempotent. The stream then just ends.

After any interruption of the stream (RUN_STALL, RUN_OUT, lost states) the guard rebases onto
the controller's set trajectory (pos_set, vel_set), so the next commands stay inside the
controller's limits relative to where the axis really is, and the controller rejoins at once.
"""

from __future__ import annotations

import enum
import math
import select
import socket
import time
from dataclasses import dataclass, fields

import numpy as np

from medportd.config import RobotConfig, YrcConfig
from medportd.devices import yrc_codec as codec
from medportd.devices.base import Device, DeviceHealth
from medportd.devices.yrc_codec import (POS_CMD, POS_FB, POS_SET, VEL_CMD, MotionResult,
                                        RtMsgState, StateSample)
from medportd.devices.yrc_guard import IncrementClamp
from medportd.errors import DeviceError, DeviceTimeout, ProtocolError
from medportd.hc10 import CYCLE_S, PULSES_PER_RAD, increment_limits, rad_to_pulses
from medportd.motion.brake import JerkLimitedBrake
from medportd.rt.clock import as_clock

JOINTS = 6
START_HOLD_COMMANDS = 3       # the IDLE trigger and the two INIT cycles: hold the seed
RESPOND_RING = 1 << 16
FRESH_IDLE_NS = 1_000_000     # open() returns an IDLE state at most this old (client clock)
WAITING_NOTICE_S = 2.0        # start(waiting=...) says what it waits for after this long
IP_RECVERR = getattr(socket, "IP_RECVERR", 11)     # Linux


class YrcHealth(enum.IntEnum):
    """Link health, worst first in `FAULTS`. Faults are latched in `fault` until a new start."""
    OK = 0
    STARTING = 1                 # started, not yet streaming IN_SYNC in RUN
    OUT_OF_SYNC = 2              # an axis is not IN_SYNC after the grace (the controller chases)
    STALL = 3                    # the controller reported RUN_STALL (a command was missed)
    RUN_OUT = 4                  # > 100 misses: the controller braked and holds; restart needed
    CONTROLLER_CODE = 5          # msg_code != 0 (factor rejected, or a controller error code)
    FEEDBACK_NOT_FOLLOWING = 6   # pos_fb does not follow pos_set: DEMO_MODE, alarm, servo off
    LINK_LOST = 7                # no state packet for link_timeout_s
    STOPPED = 8                  # STOP_RT_MODE sent / closed
    RESTARTING = 9               # maintain() is restarting a lost link (or one open() could
                                 # not start): last_error says why it is down


_DEVICE_HEALTH = {
    YrcHealth.OK: DeviceHealth.OK, YrcHealth.STARTING: DeviceHealth.STARTING,
    YrcHealth.OUT_OF_SYNC: DeviceHealth.STALE, YrcHealth.STALL: DeviceHealth.STALE,
    YrcHealth.RUN_OUT: DeviceHealth.FAULT, YrcHealth.CONTROLLER_CODE: DeviceHealth.FAULT,
    YrcHealth.FEEDBACK_NOT_FOLLOWING: DeviceHealth.FAULT, YrcHealth.LINK_LOST: DeviceHealth.DOWN,
    YrcHealth.STOPPED: DeviceHealth.CLOSED, YrcHealth.RESTARTING: DeviceHealth.DOWN}
RESTART_ON = frozenset({YrcHealth.LINK_LOST, YrcHealth.RUN_OUT})

# maintain()'s restart steps
_IDLE, _WAIT, _HELLO, _FIRST_STATE = range(4)


FAULTS = frozenset({YrcHealth.RUN_OUT, YrcHealth.CONTROLLER_CODE,
                    YrcHealth.FEEDBACK_NOT_FOLLOWING, YrcHealth.LINK_LOST})


class CommandStatus(enum.IntEnum):
    SENT = 0
    NO_STATE = 1          # nothing to answer: the newest state was answered already
    NOT_STREAMING = 2     # not started, or stopped
    SEND_FAILED = 3


# After this long without an accepted state the 8-bit sequence counter may have moved on by
# more than half its range (128 cycles = 0.512 s), so "older" no longer means stale.
RESYNC_AFTER_S = 0.4
RESYNC_AFTER_NS = int(RESYNC_AFTER_S * 1e9)


@dataclass
class YrcCounters:
    """Everything counted by the client (all integers, monotonically increasing)."""
    states: int = 0                # valid state packets accepted
    commands: int = 0              # commands sent
    hellos: int = 0                # hello datagrams sent (exactly one per start)
    bad_source: int = 0            # datagrams from another address than the controller's
    bad_length: int = 0            # datagrams that are not 272 bytes
    malformed: int = 0             # 272 bytes but an undefined msg_state or non-finite floats
    duplicate: int = 0             # the same sequence number again
    stale: int = 0                 # an older sequence number (reordered)
    resyncs: int = 0               # after a silence of > RESYNC_AFTER_S any sequence is taken
    lost_states: int = 0           # gaps in the sequence
    superseded: int = 0            # valid states drained but not the newest (not answered)
    no_state: int = 0              # command() calls with nothing to answer (not sent)
    stall_states: int = 0          # states reporting RUN_STALL
    run_out_states: int = 0        # states reporting RUN_OUT
    out_of_sync_states: int = 0    # RUN states after the grace with an axis not IN_SYNC
    code_states: int = 0           # states with msg_code != 0
    cmd_mismatch: int = 0          # pos_cmd reported differs from what was sent (rebased)
    rebases: int = 0               # guard rebased onto the controller's set trajectory
    guard_nonfinite: int = 0       # setpoints with a NaN/inf target (held)
    guard_limited: int = 0         # setpoints changed by the range / increment limits
    send_errors: int = 0
    recv_errors: int = 0
    link_lost: int = 0             # link-timeout events
    restarts: int = 0              # maintain() brought the link back (streaming again)
    restart_failures: int = 0      # maintain() restart attempts that failed (retried)
    idle_unanswered: int = 0       # IDLE states drained before the first command (need none)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _describe_result(result: int) -> str:
    try:
        return MotionResult(result).name
    except ValueError:
        return f"unknown result {result}"


class YrcClient(Device):
    """The real-time link to one controller. See the module docstring for the protocol.

    `yrc`: devices.yrc settings; `robot`: joint ranges and INC/ACC factors; `clock`: an object
    with now_ns() (medportd.rt.clock; default CLOCK_MONOTONIC; a VirtualClock in lockstep
    runs); `clock_ns`: the deprecated callable form."""

    name = "robot"

    def __init__(self, yrc: YrcConfig, robot: RobotConfig, clock=None, *, clock_ns=None):
        if not (0.0 < robot.inc_factor <= 1.0 and 0.0 < robot.acc_factor <= 1.0):
            raise DeviceError(f"robot.inc_factor/acc_factor must be in (0, 1], got "
                              f"{robot.inc_factor}, {robot.acc_factor}")
        self.yrc = yrc
        self.robot = robot
        self.clock = as_clock(clock, clock_ns)
        self.clock_ns = self.clock.now_ns
        self.last_error: str | None = None
        self.last_sample_ns = 0
        self.first_state: StateSample | None = None   # a copy of the first IDLE state seen
        self.busy_restarts = 0
        self._phase = _IDLE
        self._phase_at_ns = 0
        self._errors_at_hello = 0
        self.inc_factor = float(robot.inc_factor)
        self.acc_factor = float(robot.acc_factor)
        self.limits = increment_limits(self.inc_factor, self.acc_factor)
        self.guard = IncrementClamp(robot.joint_lower_rad, robot.joint_upper_rad, self.limits)
        self.counters = YrcCounters()
        self.robot_status: codec.RobotStatus | None = None
        self.status_available = False
        self.stop_result: MotionResult | None = None
        self.fault: YrcHealth | None = None
        self.faults_seen: set[YrcHealth] = set()    # every fault raised since the last start
        self._health = YrcHealth.STOPPED
        self._tcp: socket.socket | None = None
        self._status: socket.socket | None = None
        self._status_reader = codec.SimpleMessageReader()
        self._udp: socket.socket | None = None
        self._udp_more = None
        self._peer = None
        self._rxbuf = bytearray(2048)
        self._rxview = memoryview(self._rxbuf)
        self._txbuf = bytearray(codec.COMMAND_SIZE)
        self._latest = StateSample()
        self._scratch = StateSample()
        self._prev_fb = (0.0,) * JOINTS             # pos_fb of the last state
        self._prev_set = (0.0,) * JOINTS
        self._ppr = [float(p) for p in PULSES_PER_RAD]
        self._vel_peak = [0.0] * JOINTS
        self._fb_last = [math.nan] * JOINTS       # frozen-encoder check: pos_fb last seen,
        self._set_at_fb = [0.0] * JOINTS          # pos_set when it last changed,
        self._moving_since_ns = [-1] * JOINTS     # and since when pos_set moved away from
                                                  # that while pos_fb stood still (-1: not)
        # the peak hold falls to 1/e over follow_lag_s
        self._peak_decay = math.exp(-CYCLE_S / max(yrc.follow_lag_s, CYCLE_S))
        self._have_state = False
        self._unanswered = False
        self._rebase_pending = False
        self._prev_state_run = False
        self._hold_commands = 0
        self._run_cycles = 0
        self._last_rx_ns = 0
        self._streaming = False
        self._closed = False
        self._commanded = False
        self._follow_bad_since_ns: int | None = None
        self.respond_ns = np.zeros(RESPOND_RING, dtype=np.int64)
        self.respond_count = 0
        self._ramp = None                 # the stop's brake while a stop ramp runs
        self._ramp_history = None         # its last three planned setpoints [pulse]
        self._settled = 0
        self._set_p_prev = [0] * JOINTS

    # ---- set-up ---------------------------------------------------------------------------
    def open(self, strict: bool = False) -> None:
        """The device contract's set-up: start() (bounded as it is). A controller that is not
        there, refuses or fails the start-up checks leaves the link DOWN (link_health
        RESTARTING, the reason in `last_error`) and maintain() tries again; an unresolvable
        host raises DeviceError (a retry cannot fix it). With `strict`, as start()."""
        if strict:
            self.start()
            return
        try:
            socket.gethostbyname(self.yrc.host)
        except OSError as exc:
            raise DeviceError(f"cannot resolve devices.yrc.host {self.yrc.host!r}: {exc}") \
                from None
        try:
            self.start()
        except (DeviceError, OSError) as exc:
            self.last_error = str(exc)
            self._schedule_restart(self.clock_ns(), self.yrc.restart_interval_s)

    def start(self, waiting=None) -> StateSample:
        """Start RT mode and wait for the first IDLE state; returns the newest IDLE state (the
        seed, fresh: see the module docstring; answer it at once). Bounded by
        connect_timeout_s, reply_timeout_s, hello_delay_s, first_state_timeout_s and
        status_timeout_s. On any failure part-way, RT mode is stopped again (if it was
        started) and every socket closed, so a retry with a new start() is clean. `waiting`
        (optional, text -> None) hears once, after WAITING_NOTICE_S without a first state, what
        the client waits for."""
        if self._tcp is not None:
            raise DeviceError("this YrcClient is already started")
        self._closed = False
        self._phase = _IDLE
        try:
            self._begin_start()
            time.sleep(self.yrc.hello_delay_s)
            self._send_hello()
            first = self._wait_first_state(self.yrc.first_state_timeout_s, waiting)
            self._finish_start(first)
            return self._fresh_idle()
        except BaseException:
            self._stop_quietly()
            raise

    def _begin_start(self) -> None:
        """Connect, START_RT_MODE (BUSY: STOP, START again), bind the UDP socket."""
        y = self.yrc
        where = f"{y.host}:{y.motion_port}"
        self._have_state = False
        self._unanswered = False
        self._streaming = False
        self._commanded = False
        self.robot_status = None
        self.status_available = False
        try:
            self._tcp = socket.create_connection((y.host, y.motion_port),
                                                 timeout=y.connect_timeout_s)
        except socket.timeout:
            raise DeviceTimeout(f"no answer from the YRC1000 at {where} within "
                                f"{y.connect_timeout_s} s: check devices.yrc.host, the cable "
                                f"and that the controller is on") from None
        except OSError as exc:
            raise DeviceError(f"cannot connect to the YRC1000 at {where}: {exc.strerror or exc}; "
                              f"check devices.yrc.host/motion_port and that the MotoPlus "
                              f"real-time application runs on the controller") from None
        self._tcp.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._tcp_reader = codec.SimpleMessageReader()
        result = self._motion_request(codec.CMD_START_RT_MODE)
        retries = 0
        while result == MotionResult.BUSY and retries < y.busy_retries:
            # A stale real-time loop runs (an earlier client vanished): stop it, start again.
            retries += 1
            self._motion_request(codec.CMD_STOP_RT_MODE)
            time.sleep(0.05)
            result = self._motion_request(codec.CMD_START_RT_MODE)
        self.busy_restarts = retries
        if result != MotionResult.SUCCESS:
            self._close_sockets()
            hint = ("a real-time loop is still running and STOP_RT_MODE did not end it; "
                    "restart the controller's MotoPlus application"
                    if result == MotionResult.BUSY else
                    "the controller could not create the real-time task (alarm 8004?); "
                    "reset alarms on the pendant")
            raise DeviceError(f"START_RT_MODE at {where} answered {_describe_result(result)}: "
                              f"{hint}")
        try:
            peer_ip = socket.gethostbyname(y.host)
        except OSError as exc:
            raise DeviceError(f"cannot resolve devices.yrc.host {y.host!r}: {exc}") from None
        self._peer = (peer_ip, y.udp_port)
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind(("0.0.0.0" if peer_ip != "127.0.0.1" else "127.0.0.1", 0))
        self._udp.setblocking(False)
        poller = select.poll()
        poller.register(self._udp.fileno(), select.POLLIN)
        self._udp_more = poller.poll           # poll(0): does another datagram wait?
        # Until the first state: hear ICMP port-unreachable for the hello (an unconnected UDP
        # socket reports it only with IP_RECVERR), so a wrong udp_port is said at once.
        self._report_icmp(True)

    def _report_icmp(self, on: bool) -> None:
        try:
            self._udp.setsockopt(socket.IPPROTO_IP, IP_RECVERR, 1 if on else 0)
        except OSError:           # not Linux: the first-state timeout says it, later
            pass

    def _send_hello(self) -> None:
        try:
            self._udp.sendto(codec.encode_hello(), self._peer)
        except OSError as exc:
            raise DeviceError(f"cannot send the UDP hello to {self._peer[0]}:{self._peer[1]}: "
                              f"{exc.strerror or exc}") from None
        self.counters.hellos += 1

    def _finish_start(self, first: StateSample) -> None:
        """The start-up checks on the first state, the seed, the status read."""
        y = self.yrc
        peer_ip = self._peer[0]
        if first.msg_state != RtMsgState.IDLE:
            raise ProtocolError(f"first state packet from {peer_ip}:{y.udp_port} has msg_state "
                                f"{first.msg_state}, expected IDLE (3); restart RT mode")
        if self.first_state is None:
            self.first_state = StateSample()
        self.first_state.copy_from(first)
        gap = float(np.max(np.abs(first.pos_set_rad - first.pos_fb_rad)))
        if gap > max(self.yrc.follow_tolerance_rad, 1e-3):
            raise DeviceError(
                f"the first state's pos_set and pos_fb differ by {gap:.4f} rad: the controller "
                f"is in DEMO_MODE (start-up failed: not REMOTE, E-stop, HOLD, alarm, servo off "
                f"or no INIT_ROS job) or still moving; fix it on the pendant, then start again")
        if not self.guard.in_range(first.pos_set_rad):
            raise DeviceError(
                f"the robot stands at {np.round(first.pos_set_rad, 4).tolist()} rad, outside "
                f"robot.joint_lower_rad/joint_upper_rad; jog it inside the ranges first")
        self._report_icmp(False)            # (0 also purges the socket's error queue)
        self.guard.rebase(first.pos_set_rad, None)
        self._set_p_prev[:] = [int(p) for p in rad_to_pulses(first.pos_set_rad)]
        self._read_status_at_start()
        if self.robot_status is not None and self.robot_status.motion_possible == 0 \
                and y.require_motion_possible:
            st = self.robot_status
            raise DeviceError(
                "the controller reports motion_possible = 0 (it would run in DEMO_MODE and not "
                f"move): mode={st.mode} (0 = REMOTE needed), e_stopped={st.e_stopped}, "
                f"in_error={st.in_error} (alarm {st.error_code}), drives_powered="
                f"{st.drives_powered}; set REMOTE, release E-stop/HOLD, reset alarms, check the "
                f"INIT_ROS job, then start again")
        self._streaming = True
        self._health = YrcHealth.STARTING
        self.fault = None
        self.faults_seen.clear()
        self.last_error = None
        self._phase = _IDLE
        self._hold_commands = START_HOLD_COMMANDS
        self._prev_state_run = False
        self._run_cycles = 0
        self._follow_bad_since_ns = None
        self._fb_last[:] = [math.nan] * JOINTS
        self._moving_since_ns[:] = [-1] * JOINTS
        self._vel_peak[:] = [0.0] * JOINTS
        self._last_rx_ns = self.clock_ns()

    def _fresh_idle(self) -> StateSample:
        """The newest IDLE state, at most FRESH_IDLE_NS old on the client's clock: drain, and
        if the newest is older (the status read took time), wait for the next one (the
        controller sends one per cycle while it waits for an answer). Bounded by a few cycles;
        a virtual clock does not advance here, so in lockstep the state in hand is fresh."""
        self.poll()
        deadline = time.monotonic() + 4 * CYCLE_S
        while self.clock_ns() - self._latest.rx_ns > FRESH_IDLE_NS:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            select.select([self._udp], [], [], remaining)
            self.poll()
        return self._latest

    def _schedule_restart(self, now_ns: int, delay_s: float) -> None:
        self._phase = _WAIT
        self._phase_at_ns = now_ns + int(delay_s * 1e9)
        self._streaming = False
        self._health = YrcHealth.RESTARTING

    def maintain(self, now_ns: int) -> None:
        """Outside the read phase: restart a lost link in bounded steps (module docstring).
        Never raises; does nothing while the link is healthy or the client is closed."""
        try:
            self._maintain(now_ns)
        except Exception as exc:              # the wall: a failed step is retried later
            self._restart_failed(now_ns, f"robot link restart failed: {exc}")

    def _restart_failed(self, now_ns: int, reason: str) -> None:
        """A restart attempt failed: say why, stop RT mode if it was started, try again after
        restart_interval_s."""
        self.last_error = reason
        self.counters.restart_failures += 1
        self._stop_quietly()
        self._schedule_restart(now_ns, self.yrc.restart_interval_s)

    def _maintain(self, now_ns: int) -> None:
        y = self.yrc
        phase = self._phase
        if phase == _IDLE:
            if self._closed or not self._streaming or self._health not in RESTART_ON:
                return
            self.last_error = f"robot link {self._health.name}: restarting RT mode"
            self._streaming = False
            self._stop_quietly()
            self._schedule_restart(now_ns, y.restart_delay_s)
            return
        if phase == _WAIT:
            if now_ns < self._phase_at_ns:
                return
            try:
                self._begin_start()
            except (DeviceError, OSError) as exc:
                self._restart_failed(now_ns, str(exc))
                return
            self._phase = _HELLO
            self._phase_at_ns = now_ns + int(y.hello_delay_s * 1e9)
            return
        if phase == _HELLO:
            if now_ns < self._phase_at_ns:
                return
            self._errors_at_hello = self.counters.recv_errors
            self._send_hello()
            self._phase = _FIRST_STATE
            self._phase_at_ns = now_ns + int(y.first_state_timeout_s * 1e9)
            return
        if phase == _FIRST_STATE:
            if not self._have_state:
                self.poll()            # the station's read phase may have drained it already
            if self._have_state:
                try:
                    self._finish_start(self._latest)
                except (DeviceError, OSError) as exc:
                    self._restart_failed(now_ns, str(exc))
                    return
                self.counters.restarts += 1
                return
            if self.counters.recv_errors > self._errors_at_hello:
                self._restart_failed(now_ns, f"the UDP hello to {self._peer[0]}:{self._peer[1]} "
                                     "was refused (ICMP port unreachable): check "
                                     "devices.yrc.udp_port")
            elif now_ns >= self._phase_at_ns:
                self._restart_failed(now_ns, f"no state packet from {self._peer[0]}:"
                                     f"{self._peer[1]} within {y.first_state_timeout_s} s of "
                                     "the hello")

    def health(self) -> DeviceHealth:
        return _DEVICE_HEALTH[self._health]

    def health_detail(self) -> str:
        """The YrcHealth name; while down, with the reason."""
        if self._health in (YrcHealth.RESTARTING, YrcHealth.LINK_LOST) and self.last_error:
            return f"{self._health.name}: {self.last_error}"
        return self._health.name

    def _motion_request(self, command: int) -> int:
        y = self.yrc
        try:
            self._tcp.sendall(codec.encode_motion_ctrl(command))
        except OSError as exc:
            raise DeviceError(f"MOTION_CTRL to {y.host}:{y.motion_port} failed: "
                              f"{exc.strerror or exc}") from None
        deadline = time.monotonic() + y.reply_timeout_s
        while True:
            message = self._tcp_reader.next_message()
            if message is not None:
                reply = codec.decode_motion_reply(message)
                if reply is None:
                    continue                 # not a MOTION_REPLY: skip it by its length
                return reply.result
            if self._tcp_reader.broken:
                raise ProtocolError(f"{y.host}:{y.motion_port} sent a SimpleMessage with an "
                                    f"impossible length; is this the real-time server port?")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceTimeout(f"no MOTION_REPLY from {y.host}:{y.motion_port} within "
                                    f"{y.reply_timeout_s} s (devices.yrc.reply_timeout_s)")
            self._tcp.settimeout(remaining)
            try:
                data = self._tcp.recv(4096)
            except socket.timeout:
                continue
            except OSError as exc:
                raise DeviceError(f"the controller closed the motion connection: "
                                  f"{exc.strerror or exc}") from None
            if not data:
                raise DeviceError(f"{y.host}:{y.motion_port} closed the connection (a second "
                                  f"client? only one connection is served)")
            self._tcp_reader.feed(data)

    def _wait_first_state(self, timeout_s: float, waiting=None) -> StateSample:
        """Wait (bounded) for the first state. An ICMP port-unreachable answer to the hello
        (nothing listens on the UDP port: a wrong port) raises at once; `waiting(text)` is
        called once after WAITING_NOTICE_S saying what is awaited."""
        now = time.monotonic()
        deadline = now + timeout_s
        notice_at = now + WAITING_NOTICE_S
        errors_before = self.counters.recv_errors
        y = self.yrc
        while True:
            now = time.monotonic()
            if waiting is not None and now >= notice_at:
                local = self._udp.getsockname()
                waiting(f"waiting for the first state packet from {self._peer[0]}:{self._peer[1]} "
                        f"(UDP, devices.yrc.udp_port) to {local[0]}:{local[1]}; START_RT_MODE was "
                        f"answered and the hello sent; giving up after {timeout_s:g} s "
                        f"(devices.yrc.first_state_timeout_s). No state: a wrong UDP port, a "
                        f"firewall, or a controller still starting (up to ~20 s)")
                waiting = None
            remaining = min(deadline, notice_at if waiting is not None else deadline) - now
            if deadline - now <= 0:
                raise DeviceTimeout(
                    f"no state packet from {self._peer[0]}:{self._peer[1]} within {timeout_s} s "
                    f"of START_RT_MODE and the hello: the controller may be starting servos or "
                    f"the INIT_ROS job (up to ~20 s), a firewall may drop UDP "
                    f"{self.yrc.udp_port}; RT mode was stopped, start again")
            ready, _, _ = select.select([self._udp], [], [], max(0.0, remaining))
            if not ready:
                continue
            sample = self.poll()
            if sample is not None:
                return sample
            if self.counters.recv_errors > errors_before:
                raise DeviceError(
                    f"the UDP hello to {self._peer[0]}:{self._peer[1]} was refused (ICMP port "
                    f"unreachable): nothing listens on UDP port {y.udp_port} there; check "
                    f"devices.yrc.udp_port (robot-check --udp-port), or raise "
                    f"devices.yrc.hello_delay_s if the controller's task starts late")

    def _read_status_at_start(self) -> None:
        y = self.yrc
        if y.status_port == 0:
            return
        try:
            self._status = socket.create_connection((y.host, y.status_port),
                                                    timeout=y.status_timeout_s)
        except OSError:
            self._status = None           # not served: DEMO_MODE only by the follow check
            return
        deadline = time.monotonic() + y.status_timeout_s
        while self.robot_status is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            self._status.settimeout(remaining)
            try:
                data = self._status.recv(1024)
            except (socket.timeout, OSError):
                break
            if not data:
                break
            self._feed_status(data)
        self.status_available = self.robot_status is not None
        self._status.setblocking(False)

    def _feed_status(self, data: bytes) -> None:
        self._status_reader.feed(data)
        while True:
            message = self._status_reader.next_message()
            if message is None:
                return
            status = codec.decode_robot_status(message)
            if status is not None:
                self.robot_status = status

    def poll_status(self) -> codec.RobotStatus | None:
        """Non-blocking: read ROBOT_STATUS updates (pushed on change); the newest or None."""
        if self._status is None:
            return self.robot_status
        try:
            while True:
                data = self._status.recv(4096)
                if not data:
                    self._status.close()
                    self._status = None
                    break
                self._feed_status(data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            pass
        return self.robot_status

    # ---- in the tick --------------------------------------------------------------------
    def fileno(self) -> int:
        """The UDP socket, for select/poll with a timeout to the tick's absolute deadline."""
        return self._udp.fileno() if self._udp is not None else -1

    def poll(self) -> StateSample | None:
        """Drain the socket; the newest valid state (valid until the next poll) or None."""
        udp = self._udp
        if udp is None:
            return None
        c = self.counters
        newest = None
        more = self._udp_more
        received = False
        while True:
            # After a datagram, poll(0) says whether another waits: cheaper than the
            # would-block exception of one more recvfrom (as the QTM client drains).
            if received and not more(0):
                break
            received = True
            try:
                nbytes, addr = udp.recvfrom_into(self._rxbuf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                c.recv_errors += 1
                break
            rx_ns = self.clock_ns()
            if addr != self._peer:
                c.bad_source += 1
                continue
            if nbytes != codec.STATE_SIZE:
                c.bad_length += 1
                continue
            sample = self._scratch
            if not codec.decode_state_into(self._rxview, nbytes, sample):
                c.malformed += 1
                continue
            if self._have_state:
                dseq = (sample.seq - self._latest.seq) & 0xFF
                if dseq == 0:
                    c.duplicate += 1
                    continue
                if dseq > 128:
                    # An older sequence number is stale, unless the link was silent so long
                    # that the 8-bit counter may have wrapped: then resynchronise on it.
                    if rx_ns - self._last_rx_ns <= RESYNC_AFTER_NS:
                        c.stale += 1
                        continue
                    c.resyncs += 1
                    dseq = 1
            else:
                dseq = 1
            sample.rx_ns = rx_ns
            if newest is not None or self._unanswered:
                if self._commanded:
                    c.superseded += 1
                else:
                    c.idle_unanswered += 1
            self._accept(sample, dseq)
            self._scratch, self._latest = self._latest, sample
            newest = sample
        if newest is None:
            if self._streaming and self.clock_ns() - self._last_rx_ns > \
                    self.yrc.link_timeout_s * 1e9:
                if self._health != YrcHealth.LINK_LOST:
                    c.link_lost += 1
                self._set_fault(YrcHealth.LINK_LOST)
        return newest

    def _accept(self, s: StateSample, dseq: int) -> None:
        c = self.counters
        c.states += 1
        had_state = self._have_state
        self._have_state = True
        self._unanswered = True
        self._last_rx_ns = self.last_sample_ns = s.rx_ns
        if had_state and dseq > 1:
            c.lost_states += dseq - 1
        dt = dseq * CYCLE_S
        f = s.floats
        # pos_fb differences in Python floats from the packet's tuple (the same float64
        # arithmetic as numpy's subtract and in-place multiply, one array write instead of three
        # ufunc calls, each of which costs more than the six subtractions when cold)
        fb = f[POS_FB:POS_FB + JOINTS]
        if had_state:
            inv = 1.0 / dt
            p0, p1, p2, p3, p4, p5 = self._prev_fb
            b0, b1, b2, b3, b4, b5 = fb
            s.vel_fb_rad_s[:] = ((b0 - p0) * inv, (b1 - p1) * inv, (b2 - p2) * inv,
                                 (b3 - p3) * inv, (b4 - p4) * inv, (b5 - p5) * inv)
        else:
            s.vel_fb_rad_s[:] = 0.0
        self._prev_fb = fb
        if not self._streaming:
            self._prev_set = f[POS_SET:POS_SET + JOINTS]
            return
        state = s.msg_state
        is_run = state == RtMsgState.RUN
        # rebase the guard whenever the controller may have moved on its own
        if not is_run or not self._prev_state_run or dseq != 1:
            self._rebase_pending = True
        elif not self._rebase_pending and c.commands > 0 and self._hold_commands == 0:
            sent = self.guard.pos_p
            ppr = self._ppr
            for a in range(JOINTS):
                if math.floor(f[POS_CMD + a] * ppr[a] + 0.5) != sent[a]:
                    c.cmd_mismatch += 1
                    self._rebase_pending = True
                    break
        self._prev_state_run = is_run
        health = YrcHealth.OK
        if state == RtMsgState.RUN_STALL:
            c.stall_states += 1
            health = YrcHealth.STALL
            self._run_cycles = 0
        elif state == RtMsgState.RUN_OUT:
            c.run_out_states += 1
            self._set_fault(YrcHealth.RUN_OUT)
            self._run_cycles = 0
        elif is_run:
            self._run_cycles += 1
            if self._run_cycles > self.yrc.sync_grace_cycles:
                # all zero: no speed-feedback feature, the sync state is unknown
                if not s.all_in_sync and any(s.sync_bytes):
                    c.out_of_sync_states += 1
                    health = YrcHealth.OUT_OF_SYNC
            else:
                health = YrcHealth.STARTING
        else:
            health = YrcHealth.STARTING
        if s.msg_code != 0:
            c.code_states += 1
            self._set_fault(YrcHealth.CONTROLLER_CODE)
        self._check_following(s, f, dt)
        if self.fault is None:
            self._health = health
        if self._ramp is not None:
            # settle detection for the stop: pos_set unchanged in pulses
            ppr = self._ppr
            same = True
            for a in range(JOINTS):
                p = math.floor(f[POS_SET + a] * ppr[a] + 0.5)
                if p != self._set_p_prev[a]:
                    self._set_p_prev[a] = p
                    same = False
            self._settled = self._settled + 1 if same else 0

    def _check_following(self, s: StateSample, f: tuple, dt: float) -> None:
        """The robot must follow the command: pos_fb must follow pos_set (DEMO_MODE: pos_set is
        an integrator and the encoder stands still), and in the loop's states pos_set must
        follow pos_cmd (an alarm, HOLD or servo-off: increments are no longer executed), each
        within tol + lag * recent peak speed (a peak hold decaying over follow_lag_s), for
        longer than follow_fault_s. Slow motion stays inside that tolerance for long, so a
        second check catches DEMO_MODE at any speed: pos_fb bit-identical for frozen_s *since
        pos_set began to move* while pos_set moved more than frozen_motion_rad. The time at
        rest before the motion does not count: the encoder answers a start of motion only after
        the servo's dead time (~40 ms), during which pos_set may well move frozen_motion_rad
        (robot-check's --probe-rad 0.05 did, and was reported as DEMO_MODE). Scalar Python:
        six axes."""
        y = self.yrc
        tol, lag = y.follow_tolerance_rad, y.follow_lag_s
        prev = self._prev_set
        peak = self._vel_peak
        decay = self._peak_decay
        check_cmd = s.msg_state != RtMsgState.IDLE      # IDLE's pos_cmd is stale or zero
        bad = False
        fb_last, set_at_fb, moving_since = self._fb_last, self._set_at_fb, self._moving_since_ns
        rx_ns = s.rx_ns
        for a in range(JOINTS):
            pset = f[POS_SET + a]
            v = abs(pset - prev[a]) / dt
            vc = abs(f[VEL_CMD + a])
            if vc > v:
                v = vc
            pk = peak[a] * decay
            pk = v if v > pk else pk
            peak[a] = pk
            allow = tol + lag * pk
            fb = f[POS_FB + a]
            if abs(pset - fb) > allow or \
                    (check_cmd and abs(f[POS_CMD + a] - pset) > allow):
                bad = True
            # DEMO_MODE at any speed: the encoder stands bit-still while pos_set moves on.
            if fb != fb_last[a]:
                fb_last[a] = fb
                set_at_fb[a] = pset
                moving_since[a] = -1
            elif moving_since[a] < 0:
                if pset != set_at_fb[a]:
                    moving_since[a] = rx_ns      # pos_set starts to move
            elif abs(pset - set_at_fb[a]) > y.frozen_motion_rad and \
                    rx_ns - moving_since[a] >= y.frozen_s * 1e9:
                self._set_fault(YrcHealth.FEEDBACK_NOT_FOLLOWING)
        self._prev_set = f[POS_SET:POS_SET + JOINTS]
        if bad:
            if self._follow_bad_since_ns is None:
                self._follow_bad_since_ns = s.rx_ns
            elif s.rx_ns - self._follow_bad_since_ns >= y.follow_fault_s * 1e9:
                self._set_fault(YrcHealth.FEEDBACK_NOT_FOLLOWING)
        else:
            self._follow_bad_since_ns = None

    def _set_fault(self, health: YrcHealth) -> None:
        if self.fault is None:
            self.fault = health
        self.faults_seen.add(health)       # every fault since the start, not only the first
        self._health = health

    @property
    def link_health(self) -> YrcHealth:
        """The link's own health; a fault stays latched in `fault` (a restart clears it)."""
        return self._health

    @property
    def latest(self) -> StateSample | None:
        return self._latest if self._have_state else None

    @property
    def local_address(self):
        """(ip, port) of the client's UDP socket (where the controller sends states)."""
        return self._udp.getsockname() if self._udp is not None else None

    @property
    def streaming(self) -> bool:
        return self._streaming

    def command(self, q_setpoint_rad) -> CommandStatus:
        """Answer the newest unanswered state with one command (after the guard)."""
        if not self._streaming:
            return CommandStatus.NOT_STREAMING
        if not self._unanswered:
            self.counters.no_state += 1
            return CommandStatus.NO_STATE
        s = self._latest
        guard = self.guard
        if self._rebase_pending:
            guard.rebase(s.pos_set_rad, s.vel_set_rad_s)
            self.counters.rebases += 1
            self._rebase_pending = False
        nonfinite, limited = guard.nonfinite, guard.limited
        if self._hold_commands > 0:
            self._hold_commands -= 1
            out = guard.hold()
        else:
            out = guard.next(q_setpoint_rad)
        self.counters.guard_nonfinite += guard.nonfinite - nonfinite
        self.counters.guard_limited += guard.limited - limited
        return self._send(out, s)

    def _send(self, positions_rad, s: StateSample) -> CommandStatus:
        codec.pack_command_into(self._txbuf, s.seq, s.msg_state, positions_rad,
                                self.inc_factor, self.acc_factor)
        try:
            self._udp.sendto(self._txbuf, self._peer)
        except OSError:
            self.counters.send_errors += 1
            return CommandStatus.SEND_FAILED
        self._unanswered = False
        self._commanded = True
        self.counters.commands += 1
        i = self.respond_count & (RESPOND_RING - 1)
        self.respond_ns[i] = self.clock_ns() - s.rx_ns
        self.respond_count += 1
        return CommandStatus.SENT

    def respond_samples_ns(self) -> np.ndarray:
        """State-arrival-to-command-sent times [ns] of the last up to 65536 commands."""
        n = min(self.respond_count, RESPOND_RING)
        return self.respond_ns[:n].copy()

    # ---- stopping -----------------------------------------------------------------------
    def _stop_brake(self) -> JerkLimitedBrake:
        """The stop ramp's planner: the one jerk-limited brake (medportd.motion.brake), in
        pulses per cycle: deceleration stop_decel_radps2 (at most ACC_MAX), less one pulse of
        the up to two that rounding to whole pulses adds; jerk stop_jerk_radps3."""
        y = self.yrc
        acc = np.maximum(np.minimum(y.stop_decel_radps2 * PULSES_PER_RAD * CYCLE_S ** 2,
                                    self.limits.acc_max_pulses) - 1.0, 0.5)
        jerk = y.stop_jerk_radps3 * PULSES_PER_RAD * CYCLE_S ** 3
        return JerkLimitedBrake.from_steps(acc.tolist(), jerk.tolist())

    def ramp_command(self) -> bool:
        """In the tick, instead of command(): one step of the jerk-limited stop ramp, braked
        from what the controller was sent (after a stall: from its own trajectory). True once
        the robot is at rest (velocity zero and pos_set unchanged for settle_cycles)."""
        if not self._streaming:
            return True
        if self._ramp is None:
            self._ramp = self._stop_brake()
            self._ramp_history = None
        g = self.guard
        if self._unanswered:
            if self._rebase_pending:
                # The controller moved on its own (a stall): brake from its trajectory.
                g.rebase(self._latest.pos_set_rad, self._latest.vel_set_rad_s)
                self.counters.rebases += 1
                self._rebase_pending = False
                self._ramp_history = None
            if self._ramp_history is None:
                # The brake plans in exact (fractional) pulses from the clamp's last three
                # setpoints; only the wire rounds, so rounding never feeds back into the plan.
                q1 = [float(p) for p in g.pos_p]
                q2 = [q1[a] - g.inc_p[a] for a in range(JOINTS)]
                q3 = [q2[a] - g.prev_inc_p[a] for a in range(JOINTS)]
                self._ramp_history = (q1, q2, q3)
            q1, q2, q3 = self._ramp_history
            pulses = self._ramp.next(q1, q2, q3)
            if self.command([p / ppr for p, ppr in zip(pulses, self._ppr)]) == \
                    CommandStatus.SENT:
                self._ramp_history = (pulses, q1, q2)
        return g.at_rest and self._settled >= self.yrc.settle_cycles

    def close(self) -> None:
        """Ramp to rest (bounded by stop_timeout_s), STOP_RT_MODE, close the sockets.
        Idempotent; never raises."""
        self._phase = _IDLE
        if self._closed:
            return
        self._closed = True
        try:
            if self._streaming and self._tcp is not None:
                deadline = time.monotonic() + self.yrc.stop_timeout_s
                while not self.ramp_command() and time.monotonic() < deadline:
                    if not self._unanswered:
                        select.select([self._udp], [], [], 0.02)
                    self.poll()
                self._streaming = False
                self._send_stop()
            elif self._tcp is not None:       # a restart half-way: RT mode may be started
                self._send_stop()
        finally:
            self._streaming = False
            self._health = YrcHealth.STOPPED
            self._close_sockets()

    def _send_stop(self, attempts: int = 3) -> None:
        """STOP_RT_MODE. FAILURE means the loop had not ended within the controller's 20 ms
        check (its stop flag stays set, so it ends at its next cycle): ask again to know."""
        self.stop_result = None
        for attempt in range(attempts):
            try:
                self.stop_result = MotionResult(self._motion_request(codec.CMD_STOP_RT_MODE))
            except (DeviceError, ValueError):
                self.stop_result = None
                return
            if self.stop_result != MotionResult.FAILURE:
                return
            time.sleep(0.05)

    def _stop_quietly(self) -> None:
        if self._tcp is not None:
            self._send_stop()
        self._close_sockets()

    def _close_sockets(self) -> None:
        for name in ("_tcp", "_status", "_udp"):
            s = getattr(self, name)
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
                setattr(self, name, None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
