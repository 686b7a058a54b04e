"""The 4-jaw servo gripper client: non-blocking, over its own serial link.

Wire format: `medportd.devices.gripper_codec` (framed, CRC-16 checked). Set-up outside the tick:
`open()` opens the port; a port that cannot be opened leaves the client DOWN (`last_error` says
which port and what to check) and `maintain()` retries every reopen_interval_s, as it does after
the port vanishes; `open(strict=True)` (or `start()`, the old name) raises DeviceError. In the tick:
`fileno()`, `poll()` (drains the port, returns the newest valid GripperFeedback or None; never
raises; bad bytes, CRC errors and malformed frames are dropped and counted), `open_jaws()` and
`close_on(torque_fraction)` (one frame each, written without blocking; False and counted if the
port would block). `close()` is idempotent.

Feedback: each jaw's position (1 = open, 0 = closed) and load (fraction of the servos' maximum
torque), the gripper's own "closed on object" flag, and `holding`: the client's cross-check
(commanded closed, not moving, every jaw's load at least devices.gripper.closed_load of the
commanded torque limit).

Device contract (`medportd.devices.base`): `health()` is CLOSED, DOWN (port lost or absent, or
no valid feedback for feedback_timeout_s: LINK_LOST), STARTING (no feedback yet), FAULT (the
gripper reports a fault), OK; `health_detail()` names the GripperHealth.
"""

from __future__ import annotations

import array
import enum
from dataclasses import dataclass, fields
from fcntl import ioctl
from termios import FIONREAD

import numpy as np

from medportd.config import GripperConfig
from medportd.devices import gripper_codec as codec
from medportd.devices.base import Device, DeviceHealth, reopen_when_due
from medportd.devices.serial_fd import descriptor_reader
from medportd.errors import DeviceError
from medportd.rt.clock import as_clock

JAWS = codec.JAWS
RX_CHUNK = 4096


class GripperHealth(enum.IntEnum):
    OK = 0
    STARTING = 1      # no feedback yet
    FAULT = 2         # the gripper reports a fault
    LINK_LOST = 3     # no valid feedback for feedback_timeout_s
    CLOSED = 4


class GripperFeedback:
    """Newest feedback, preallocated. position (4,) 1 = open; load (4,) fraction of max torque;
    rx_ns CLOCK_MONOTONIC [ns]."""
    __slots__ = ("seq", "rx_ns", "last_cmd_seq", "position", "load", "closed_on_object",
                 "moving", "commanded_closed", "fault", "holding")

    def __init__(self):
        self.seq = 0
        self.rx_ns = 0
        self.last_cmd_seq = 0
        self.position = np.ones(JAWS)
        self.load = np.zeros(JAWS)
        self.closed_on_object = False
        self.moving = False
        self.commanded_closed = False
        self.fault = False
        self.holding = False


@dataclass
class GripperCounters:
    feedback: int = 0          # valid feedback frames
    commands: int = 0          # command frames written
    write_blocked: int = 0     # commands not written (port would block / error)
    crc_errors: int = 0
    bad_length: int = 0
    skipped_bytes: int = 0
    malformed: int = 0         # CRC-valid frames of an unknown type or bad payload
    lost_feedback: int = 0     # gaps in the feedback sequence
    superseded: int = 0        # valid frames drained but not the newest
    read_errors: int = 0
    port_lost: int = 0         # times the port vanished (read error)
    reopens: int = 0           # successful reopens after a loss
    reopen_failures: int = 0

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


_DEVICE_HEALTH = {GripperHealth.OK: DeviceHealth.OK, GripperHealth.STARTING: DeviceHealth.STARTING,
                  GripperHealth.FAULT: DeviceHealth.FAULT,
                  GripperHealth.LINK_LOST: DeviceHealth.DOWN,
                  GripperHealth.CLOSED: DeviceHealth.CLOSED}


class GripperClient(Device):
    """The gripper device. `clock`: an object with now_ns() (medportd.rt.clock; default
    CLOCK_MONOTONIC); `clock_ns`: the deprecated callable form; `port` overrides config.port."""

    name = "gripper"

    def __init__(self, config: GripperConfig, clock=None, port: str | None = None, *,
                 clock_ns=None):
        self.config = config
        self.port_name = port or config.port
        self.clock = as_clock(clock, clock_ns)
        self.clock_ns = self.clock.now_ns
        self.counters = GripperCounters()
        self.last_error: str | None = None
        self.last_sample_ns = 0
        self.lost = False
        self._next_reopen_ns = 0
        self.latest = GripperFeedback()
        self._have = False
        self._serial = None
        self._fd = -1
        self._readinto = None              # the descriptor's readinto while a tty is open
        self._rx = memoryview(bytearray(RX_CHUNK))
        self._inq = array.array("i", [0])  # FIONREAD's answer, preallocated
        self._parser = codec.FrameParser()
        self._cmd_seq = 0
        self._torque = config.close_torque
        self._closed = False
        self._started_ns = 0

    def open(self, strict: bool = False) -> None:
        """Open the port (one open() call: bounded). Failure: DOWN with `last_error`, and
        maintain() retries; with `strict`, DeviceError naming the port and what to check."""
        if self._serial is not None:
            return
        import serial
        self._closed = False
        try:
            self._serial = serial.serial_for_url(self.port_name, baudrate=self.config.baudrate,
                                                 timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            error = DeviceError(f"cannot open the gripper port {self.port_name!r}: {exc}; check "
                                f"devices.gripper.port and that this user may open it "
                                f"(group dialout)")
            if strict:
                raise error from None
            self.last_error = str(error)
            self.lost = True
            self._next_reopen_ns = self.clock_ns() + int(self.config.reopen_interval_s * 1e9)
            return
        self.lost = False
        self._fd, self._readinto = descriptor_reader(self._serial)
        self._parser = codec.FrameParser()
        self._started_ns = self.clock_ns()

    def start(self) -> None:
        """The old name of `open(strict=True)`."""
        self.open(strict=True)

    def maintain(self, now_ns: int) -> None:
        """Outside the tick: reopen a lost port, at most once per reopen_interval_s."""
        reopen_when_due(self, now_ns, self.config.reopen_interval_s)

    def fileno(self) -> int:
        return self._serial.fileno() if self._serial is not None else -1

    def poll(self) -> GripperFeedback | None:
        if self._serial is None:
            return None
        c = self.counters
        p = self._parser
        readinto = self._readinto
        try:
            if readinto is not None:
                # The usual case (a tty): straight from the descriptor, see serial_fd. Read only
                # what FIONREAD says the line discipline holds (never waits).
                ioctl(self._fd, FIONREAD, self._inq, True)
                waiting = self._inq[0]
                if not waiting:
                    return None
                rx = self._rx
                while waiting > 0:
                    n = readinto(rx)
                    if n is None:
                        break
                    if n == 0:
                        raise OSError("end of file: the port hung up")
                    p.feed(rx[:n])
                    waiting -= n
                data = True
            else:
                n = self._serial.in_waiting
                data = self._serial.read(n) if n else b""
                if data:
                    p.feed(data)
        except (OSError, Exception) as exc:     # pyserial raises SerialException on I/O errors
            c.read_errors += 1
            self._mark_lost(exc)
            return None
        newest = None
        if data:
            while True:
                frame = p.next_frame()
                if frame is None:
                    break
                frame_type, payload = frame
                fb = codec.decode_feedback(payload) if frame_type == codec.FrameType.FEEDBACK \
                    else None
                if fb is None:
                    c.malformed += 1
                    continue
                if newest is not None:
                    c.superseded += 1
                newest = fb
                if self._have:
                    gap = (fb.fb_seq - self.latest.seq) & 0xFF
                    if gap > 1:
                        c.lost_feedback += gap - 1
                self._store(fb)
            c.crc_errors, c.bad_length, c.skipped_bytes = p.crc_errors, p.bad_length, \
                p.skipped_bytes
        return self.latest if newest is not None else None

    def _store(self, fb: codec.Feedback) -> None:
        s = self.latest
        s.seq = fb.fb_seq
        s.rx_ns = self.last_sample_ns = self.clock_ns()
        s.last_cmd_seq = fb.last_cmd_seq
        # Scalar writes: cheaper, cold, than numpy's conversion of the codec's tuples.
        position, load = s.position, s.load
        position[0], position[1], position[2], position[3] = fb.position
        load[0], load[1], load[2], load[3] = fb.load
        s.closed_on_object = fb.closed_on_object
        s.moving = fb.moving
        s.commanded_closed = fb.commanded_closed
        s.fault = fb.fault
        # Four float comparisons in Python: a numpy reduction over four elements costs more.
        least = self.config.closed_load * self._torque
        l0, l1, l2, l3 = fb.load       # JAWS = 4
        s.holding = bool(fb.commanded_closed and not fb.moving and l0 >= least and
                         l1 >= least and l2 >= least and l3 >= least)
        self._have = True
        self.counters.feedback += 1

    def _mark_lost(self, exc: BaseException) -> None:
        self.counters.port_lost += 1
        self.last_error = f"gripper port {self.port_name!r} lost: {exc}"
        self.lost = True
        self._next_reopen_ns = self.clock_ns() + int(self.config.reopen_interval_s * 1e9)
        self._release()

    def health(self) -> DeviceHealth:
        return _DEVICE_HEALTH[self.link_health]

    def health_detail(self) -> str:
        return self.link_health.name

    @property
    def link_health(self) -> GripperHealth:
        """The gripper's own health (GripperHealth)."""
        if self._serial is None:
            return GripperHealth.LINK_LOST if self.lost else GripperHealth.CLOSED
        now = self.clock_ns()
        if not self._have:
            if now - self._started_ns > self.config.feedback_timeout_s * 1e9:
                return GripperHealth.LINK_LOST
            return GripperHealth.STARTING
        if now - self.latest.rx_ns > self.config.feedback_timeout_s * 1e9:
            return GripperHealth.LINK_LOST
        return GripperHealth.FAULT if self.latest.fault else GripperHealth.OK

    def _write(self, frame: bytes) -> bool:
        if self._serial is None:
            return False
        try:
            written = self._serial.write(frame)
        except Exception:                       # SerialTimeoutException with write_timeout=0
            written = 0
        if written != len(frame):
            self.counters.write_blocked += 1
            return False
        self.counters.commands += 1
        return True

    def open_jaws(self) -> bool:
        """Command the jaws open. True if the frame was written."""
        self._cmd_seq = (self._cmd_seq + 1) & 0xFF
        return self._write(codec.encode_open(self._cmd_seq))

    def close_on(self, torque_fraction: float | None = None) -> bool:
        """Command the jaws closed, pushing with at most `torque_fraction` of the maximum torque
        (default devices.gripper.close_torque; clamped to 0.001..1)."""
        torque = self.config.close_torque if torque_fraction is None else torque_fraction
        if not np.isfinite(torque):
            torque = self.config.close_torque
        self._torque = min(1.0, max(0.001, float(torque)))
        self._cmd_seq = (self._cmd_seq + 1) & 0xFF
        return self._write(codec.encode_close(self._cmd_seq, self._torque))

    @property
    def last_cmd_seq(self) -> int:
        return self._cmd_seq

    def close(self) -> None:
        """Close the port; idempotent (a closed client is CLOSED: maintain() leaves it)."""
        self._closed = True
        self.lost = False
        self._release()

    def _release(self) -> None:
        self._fd = -1
        self._readinto = None
        if self._serial is not None:
            try:
                self._serial.close()
            except Exception:
                pass
            self._serial = None
