"""Wire format of the 4-jaw gripper's serial link, shared by the client and the simulator.

Frame (all little-endian):

    0xA5 0x5A | type u8 | length u8 | payload (length bytes, <= 64) | crc16 u16

crc16 is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) over type,
length and payload. Types:

- 0x01 OPEN      PC -> gripper  payload: cmd_seq u8
- 0x02 CLOSE     PC -> gripper  payload: cmd_seq u8, torque_permille u16 (1..1000 of the servos'
                                maximum torque; the jaws stop pushing at that torque)
- 0x81 FEEDBACK  gripper -> PC  payload (19 bytes): fb_seq u8, last_cmd_seq u8, flags u8
                                (bit0 closed_on_object, bit1 moving, bit2 commanded_closed,
                                bit3 fault), then per jaw 0..3: position_permille u16 (1000 =
                                fully open, 0 = fully closed), load_permille i16 (signed,
                                of the maximum torque)

The parser resynchronises on the two sync bytes after any garbage and never raises; every
dropped byte or frame is counted.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from medportd.devices.crc import crc16

SYNC = b"\xA5\x5A"
MAX_PAYLOAD = 64
JAWS = 4


class FrameType(enum.IntEnum):
    OPEN = 0x01
    CLOSE = 0x02
    FEEDBACK = 0x81


PAYLOAD_LENGTHS = {FrameType.OPEN: 1, FrameType.CLOSE: 3, FrameType.FEEDBACK: 3 + 4 * JAWS}

FLAG_CLOSED_ON_OBJECT = 0x01
FLAG_MOVING = 0x02
FLAG_COMMANDED_CLOSED = 0x04
FLAG_FAULT = 0x08

_FEEDBACK = struct.Struct("<3B" + "Hh" * JAWS)
_CLOSE = struct.Struct("<BH")


def encode_frame(frame_type: int, payload: bytes) -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError("payload too long")
    body = bytes((frame_type & 0xFF, len(payload))) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


def encode_open(cmd_seq: int) -> bytes:
    return encode_frame(FrameType.OPEN, bytes((cmd_seq & 0xFF,)))


def encode_close(cmd_seq: int, torque_fraction: float) -> bytes:
    permille = max(1, min(1000, int(round(torque_fraction * 1000))))
    return encode_frame(FrameType.CLOSE, _CLOSE.pack(cmd_seq & 0xFF, permille))


@dataclass
class Feedback:
    """One feedback frame decoded. position: 1 = open, 0 = closed; load: fraction of the
    maximum torque (signed)."""
    fb_seq: int
    last_cmd_seq: int
    flags: int
    position: tuple
    load: tuple

    @property
    def closed_on_object(self) -> bool:
        return bool(self.flags & FLAG_CLOSED_ON_OBJECT)

    @property
    def moving(self) -> bool:
        return bool(self.flags & FLAG_MOVING)

    @property
    def commanded_closed(self) -> bool:
        return bool(self.flags & FLAG_COMMANDED_CLOSED)

    @property
    def fault(self) -> bool:
        return bool(self.flags & FLAG_FAULT)


def encode_feedback(fb_seq: int, last_cmd_seq: int, flags: int, position, load) -> bytes:
    values = []
    for p, q in zip(position, load):
        values.append(max(0, min(1000, int(round(p * 1000)))))
        values.append(max(-1000, min(1000, int(round(q * 1000)))))
    return encode_frame(FrameType.FEEDBACK,
                        _FEEDBACK.pack(fb_seq & 0xFF, last_cmd_seq & 0xFF, flags & 0xFF, *values))


def decode_feedback(payload: bytes) -> Feedback | None:
    if len(payload) != PAYLOAD_LENGTHS[FrameType.FEEDBACK]:
        return None
    f = _FEEDBACK.unpack(payload)
    if f[2] & 0xF0:
        return None                         # undefined flag bits
    pos = tuple(v / 1000.0 for v in f[3::2])
    load = tuple(v / 1000.0 for v in f[4::2])
    if any(v > 1.0 for v in pos) or any(abs(v) > 1.0 for v in load):
        return None
    return Feedback(f[0], f[1], f[2], pos, load)


@dataclass
class GripperCommand:
    kind: FrameType
    cmd_seq: int
    torque_fraction: float = 0.0


def decode_command(frame_type: int, payload: bytes) -> GripperCommand | None:
    if frame_type == FrameType.OPEN and len(payload) == 1:
        return GripperCommand(FrameType.OPEN, payload[0])
    if frame_type == FrameType.CLOSE and len(payload) == 3:
        seq, permille = _CLOSE.unpack(payload)
        if not 1 <= permille <= 1000:
            return None
        return GripperCommand(FrameType.CLOSE, seq, permille / 1000.0)
    return None


class FrameParser:
    """Stream -> frames. `feed(bytes)`; `next_frame()` -> (type, payload) or None.

    Counters: `crc_errors`, `bad_length` (a length above MAX_PAYLOAD), `skipped_bytes` (garbage
    before a sync), `frames`. Never raises; the buffer is bounded."""

    def __init__(self, max_buffer: int = 4096):
        self._buf = bytearray()
        self._max = max_buffer
        self.crc_errors = 0
        self.bad_length = 0
        self.skipped_bytes = 0
        self.frames = 0
        self.overflow_bytes = 0

    def feed(self, data: bytes) -> None:
        self._buf += data
        if len(self._buf) > self._max:
            excess = len(self._buf) - self._max
            del self._buf[:excess]
            self.overflow_bytes += excess

    def next_frame(self):
        buf = self._buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                keep = 1 if buf[-1:] == SYNC[:1] else 0
                self.skipped_bytes += len(buf) - keep
                del buf[:len(buf) - keep]
                return None
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < 4:
                return None
            length = buf[3]
            if length > MAX_PAYLOAD:
                self.bad_length += 1
                self.skipped_bytes += 1
                del buf[:1]
                continue
            total = 4 + length + 2
            if len(buf) < total:
                return None
            body = bytes(buf[2:4 + length])
            (crc,) = struct.unpack_from("<H", buf, 4 + length)
            if crc16(body) != crc:
                self.crc_errors += 1
                self.skipped_bytes += 1
                del buf[:1]                 # resync inside: a sync may hide in the frame
                continue
            del buf[:total]
            self.frames += 1
            return body[0], body[2:]
