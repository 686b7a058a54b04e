"""The 4-jaw servo gripper client: non-blocking, over its own serial link.

Wire format: `medportd.devices.gripper_codec` (framed, CRC-16 checked). Set-up outside the tick:
`start()` opens the port (raises DeviceError saying which port and what to check). In the tick:
`fileno()`, `poll()` (drains the port, returns the newest valid GripperFeedback or None; never
raises; bad bytes, CRC errors and malformed frames are dropped and counted), `open_jaws()` and
`close_on(torque_fraction)` (one frame each, written without blocking; False and counted if the
port would block). `close()` is idempotent.

Feedback: each jaw's position (1 = open, 0 = closed) and load (fraction of the servos' maximum
torque), the gripper's own "closed on object" flag, and `holding`: the client's cross-check
(commanded closed, not moving, every jaw's load at least devices.gripper.closed_load of the
commanded torque limit).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, fields

import numpy as np

from medportd.config import GripperConfig
from medportd.devices import gripper_codec as codec
from medportd.errors import DeviceError

JAWS = codec.JAWS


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

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class GripperClient:
    def __init__(self, config: GripperConfig, clock_ns=time.monotonic_ns, port: str | None = None):
        self.config = config
        self.port_name = port or config.port
        self.clock_ns = clock_ns
        self.counters = GripperCounters()
        self.latest = GripperFeedback()
        self._have = False
        self._serial = None
        self._parser = codec.FrameParser()
        self._cmd_seq = 0
        self._torque = config.close_torque
        self._closed = False
        self._started_ns = 0

    def start(self) -> None:
        import serial
        try:
            self._serial = serial.serial_for_url(self.port_name, baudrate=self.config.baudrate,
                                                 timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DeviceError(f"cannot open the gripper port {self.port_name!r}: {exc}; check "
                              f"devices.gripper.port and that this user may open it "
                              f"(group dialout)") from None
        self._started_ns = self.clock_ns()

    def fileno(self) -> int:
        return self._serial.fileno() if self._serial is not None else -1

    def poll(self) -> GripperFeedback | None:
        if self._serial is None:
            return None
        c = self.counters
        try:
            n = self._serial.in_waiting
            data = self._serial.read(n) if n else b""
        except (OSError, Exception):            # pyserial raises SerialException on I/O errors
            c.read_errors += 1
            data = b""
        newest = None
        if data:
            p = self._parser
            p.feed(data)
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
        s.rx_ns = self.clock_ns()
        s.last_cmd_seq = fb.last_cmd_seq
        s.position[:] = fb.position
        s.load[:] = fb.load
        s.closed_on_object = fb.closed_on_object
        s.moving = fb.moving
        s.commanded_closed = fb.commanded_closed
        s.fault = fb.fault
        s.holding = bool(fb.commanded_closed and not fb.moving and
                         (s.load >= self.config.closed_load * self._torque).all())
        self._have = True
        self.counters.feedback += 1

    @property
    def health(self) -> GripperHealth:
        if self._serial is None:
            return GripperHealth.CLOSED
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
        if self._closed:
            return
        self._closed = True
        if self._serial is not None:
            try:
                self._serial.close()
            except Exception:
                pass
            self._serial = None
