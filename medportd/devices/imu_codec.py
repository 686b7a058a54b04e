"""IMU radio-modem frame format (format 1): the one place where these bytes are built and
parsed, shared by the reader (`medportd.devices.imu`) and the modem simulator.

A frame is 39 bytes, all multi-byte fields little-endian, floats IEEE-754 binary32:

    offset size type     field
    0      2    u8[2]    sync word A5 5A
    2      1    u8       payload length N = 34 (bytes 3..36)
    3      1    u8       format = 1
    4      4    u32      sequence number (+1 per frame, wraps at 2^32)
    8      4    u32      aircraft timestamp, microseconds (free-running, wraps at 2^32)
    12     12   f32[3]   angular rate p, q, r about body x, y, z [rad/s]
    24     12   f32[3]   specific force along body x, y, z [m/s^2] (+9.81 on z, level at rest)
    36     1    u8       status flags (STATUS_*; 0 = all good)
    37     2    u16      CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final
                         XOR; check value 0x29B1 for "123456789") over bytes 2..36

Body frame: x forward, y left, z up (DESIGN.md §6); a modem mounted otherwise is mapped by
`devices.imu.body_axes`. Framing: the receiver hunts for A5 5A, checks N and the format, then
the CRC; on any mismatch it moves on by one byte, so it resynchronises on the next intact frame
after garbage or a lost byte. At 250 Hz a frame stream is 9750 bytes/s (97.5 kbit/s at 8N1):
run the line at 230400 baud or more.

`FrameDecoder` never raises on untrusted bytes; it counts what it discards.
"""

from __future__ import annotations

import binascii
import struct

from medportd.devices.crc import crc16

SYNC = b"\xa5\x5a"
PAYLOAD_BYTES = 34
FORMAT = 1
FRAME_BYTES = 2 + 1 + PAYLOAD_BYTES + 2       # 39
_CRC_START = 2                                 # CRC covers the length byte ...
_CRC_END = 3 + PAYLOAD_BYTES                   # ... through the status byte (exclusive end 37)
FIELDS = struct.Struct("<BII6fB")              # format, seq, timestamp, 6 floats, status
FIELDS_AND_CRC = struct.Struct("<BII6fBH")     # ... and the CRC: what FrameDecoder returns
_CRC = struct.Struct("<H")
_HEAD = struct.Struct("<I")
_HEAD_VALUE = 0xA5 | 0x5A << 8 | PAYLOAD_BYTES << 16 | FORMAT << 24   # A5 5A 22 01

STATUS_GYRO_SATURATED = 0x01     # an angular rate hit the sensor's range
STATUS_ACCEL_SATURATED = 0x02    # a specific force hit the sensor's range
STATUS_SENSOR_FAULT = 0x04       # the IMU failed a read or self-test: the values are not valid
STATUS_CLOCK_JUMP = 0x08         # the aircraft clock was adjusted since the previous frame


def pack_frame(seq: int, timestamp_us: int, gyro_radps, accel_mps2, status: int = 0) -> bytes:
    """One frame. `seq` and `timestamp_us` are taken modulo 2^32."""
    body = bytes((PAYLOAD_BYTES,)) + FIELDS.pack(
        FORMAT, seq & 0xFFFFFFFF, timestamp_us & 0xFFFFFFFF, *gyro_radps, *accel_mps2,
        status & 0xFF)
    return SYNC + body + _CRC.pack(crc16(body))


class FrameDecoder:
    """Frame extraction from a byte stream, with a preallocated buffer.

    Write received bytes into `space()` and `commit(n)` them (or `feed(data)`), then call
    `next()` until it returns None. Counters: `frames` (valid frames), `crc_errors` (a sync
    word and header whose CRC failed), `resyncs` (times bytes were discarded before the next
    valid frame), `garbage_bytes` (bytes discarded).
    """

    def __init__(self, capacity: int = 4096):
        if capacity < 2 * FRAME_BYTES:
            raise ValueError("capacity must hold two frames")
        self.buffer = bytearray(capacity)
        self._view = memoryview(self.buffer)
        self._crc_span_at_0 = self._view[_CRC_START:_CRC_END]   # a frame at the buffer start
        self.start = 0
        self.end = 0
        self.frames = 0
        self.crc_errors = 0
        self.resyncs = 0
        self.garbage_bytes = 0
        self._discarding = False

    def space(self) -> memoryview:
        """The free tail of the buffer (compacted first), to read into."""
        if self.start:
            remaining = self.end - self.start
            if remaining:
                self.buffer[:remaining] = self._view[self.start:self.end]
            self.start = 0
            self.end = remaining
        if not self.end:
            return self._view             # the usual case: an empty buffer, no new view
        return self._view[self.end:]

    def commit(self, n: int) -> None:
        self.end += n

    def feed(self, data) -> int:
        """Copy as much of `data` as fits; returns how many bytes were taken."""
        space = self.space()
        n = min(len(space), len(data))
        space[:n] = data[:n]
        self.end += n
        return n

    def reset(self) -> None:
        self.start = self.end = 0
        self._discarding = False

    def _discard(self, n: int) -> None:
        self.garbage_bytes += n
        self._discarding = True

    def next(self):
        """The next valid frame's fields (format, seq, timestamp_us, gx, gy, gz, ax, ay, az,
        status, crc) as a tuple, or None when no complete frame is buffered."""
        pos = self.start
        # Fast path: an intact frame right at the start (one header compare, one unpack).
        if self.end - pos >= FRAME_BYTES and _HEAD.unpack_from(self.buffer, pos)[0] == _HEAD_VALUE:
            fields = FIELDS_AND_CRC.unpack_from(self.buffer, pos + 3)
            span = self._crc_span_at_0 if not pos else self._view[pos + _CRC_START:pos + _CRC_END]
            if binascii.crc_hqx(span, 0xFFFF) == fields[10]:
                self.start = pos + FRAME_BYTES
                self.frames += 1
                if self._discarding:
                    self.resyncs += 1
                    self._discarding = False
                return fields
        return self._hunt()

    def _hunt(self):
        """The general case: discard garbage up to the next valid frame."""
        buf = self.buffer
        pos = self.start
        end = self.end
        while True:
            available = end - pos
            if available <= 0:
                self.start = self.end = 0
                return None
            if buf[pos] != 0xA5 or (available >= 2 and buf[pos + 1] != 0x5A):
                found = buf.find(SYNC, pos, end)
                if found < 0:       # keep a trailing A5: it may be the first half of a sync
                    keep = end - 1 if buf[end - 1] == 0xA5 else end
                else:
                    keep = found
                self._discard(keep - pos)
                pos = keep
                continue
            if available >= 4 and (buf[pos + 2] != PAYLOAD_BYTES or buf[pos + 3] != FORMAT):
                self._discard(1)
                pos += 1
                continue
            if available < FRAME_BYTES:
                self.start = pos
                return None
            wire_crc = buf[pos + 37] | (buf[pos + 38] << 8)
            if binascii.crc_hqx(self._view[pos + _CRC_START:pos + _CRC_END], 0xFFFF) != wire_crc:
                self.crc_errors += 1
                self._discard(1)
                pos += 1
                continue
            fields = FIELDS_AND_CRC.unpack_from(buf, pos + 3)
            self.start = pos + FRAME_BYTES
            self.frames += 1
            if self._discarding:
                self.resyncs += 1
                self._discarding = False
            return fields
