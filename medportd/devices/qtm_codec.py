"""QTM real-time (RT) protocol codec: the one place where QTM bytes are built and parsed.

Used by the client (`medportd.devices.qtm`), the simulator (`medportd.sim.qtm_server`) and the
commissioning tools. Byte order is little-endian throughout (QTM's port base + 1, 22223 by
default). Layouts follow the RT protocol reference (packet header, data frame header, component
headers, 6D/6D-residual bodies, NaN bodies, events, NUL-terminated strings).

Units on the wire: position and residual in millimetres, Euler angles in degrees, the rotation
matrix as 9 float32 in *column-major* order (R[row][col] = m[3 * col + row]), timestamp in
microseconds of QTM's clock. Conversion to SI happens in the client, not here, so that the
simulator and the SDK cross-checks see exactly the wire values.

Decoding untrusted bytes never raises: `decode_pose` and `decode_data` return a `Reject` code
for anything malformed. Only the set-up helpers (`parse_parameters`) raise, with `ProtocolError`.

Pose layouts (`decode_pose`, `PoseDecoder`): any number of components in any order (timecode,
3D, analog, unknown types: skipped by their size fields); the body is taken from the best 6DOF
component present, 6D residual > 6D > 6D-Euler residual > 6D-Euler (a matrix before angles,
which depend on the QTM project's Euler setting). Euler angles are converted to the matrix with
QTM's default "Qualisys standard" convention (R = Rx(roll) Ry(pitch) Rz(yaw), degrees, reference
§9.2); a custom convention set in the QTM project is not detected (the client streams 6DRes).
A component without a residual gives a NaN residual. The frame number and timestamp always come
from the data header.
"""

from __future__ import annotations

import math
import struct
import xml.etree.ElementTree as ET
from xml.sax.saxutils import escape as _xml_escape
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Iterator, Sequence

from medportd.errors import ProtocolError

HEADER = struct.Struct("<II")                 # size (incl. these 8 bytes), packet type
DATA_HEADER = struct.Struct("<qII")           # timestamp_us, frame number, component count
COMPONENT_HEADER = struct.Struct("<II")       # component size (incl. header), component type
SIX_D_INFO = struct.Struct("<IHH")            # body count, 2D drop rate, 2D out-of-sync rate
BODY_6D = struct.Struct("<12f")               # x y z (mm), 9-float matrix (column-major)
BODY_6D_RES = struct.Struct("<13f")           # ... + residual (mm)
BODY_6D_EULER = struct.Struct("<6f")          # x y z (mm), 3 angles (deg)
BODY_6D_EULER_RES = struct.Struct("<7f")      # ... + residual (mm)

DATA_OFFSET = HEADER.size + DATA_HEADER.size  # first component starts at byte 24
NAN_FLOAT32 = b"\xff\xff\xff\xff"             # what QTM writes for an untracked body's floats
MAX_TCP_PACKET_BYTES = 1 << 22                # a larger size field means the stream is garbage
WELCOME_TEXT = "QTM RT Interface connected"


class PacketType(IntEnum):
    ERROR = 0
    COMMAND = 1
    XML = 2
    DATA = 3
    NO_MORE_DATA = 4
    C3D_FILE = 5
    EVENT = 6
    DISCOVER = 7
    QTM_FILE = 8


class ComponentType(IntEnum):
    C3D = 1
    C3D_NO_LABELS = 2
    ANALOG = 3
    FORCE = 4
    C6D = 5
    C6D_EULER = 6
    C2D = 7
    C2D_LINEARIZED = 8
    C3D_RESIDUAL = 9
    C3D_NO_LABELS_RESIDUAL = 10
    C6D_RESIDUAL = 11
    C6D_EULER_RESIDUAL = 12
    ANALOG_SINGLE = 13
    IMAGE = 14
    FORCE_SINGLE = 15
    GAZE_VECTOR = 16
    TIMECODE = 17
    SKELETON = 18
    EYE_TRACKER = 19


class Event(IntEnum):
    CONNECTED = 1
    CONNECTION_CLOSED = 2
    CAPTURE_STARTED = 3
    CAPTURE_STOPPED = 4
    CALIBRATION_STARTED = 6
    CALIBRATION_STOPPED = 7
    RT_FROM_FILE_STARTED = 8
    RT_FROM_FILE_STOPPED = 9
    WAITING_FOR_TRIGGER = 10
    CAMERA_SETTINGS_CHANGED = 11
    QTM_SHUTTING_DOWN = 12
    CAPTURE_SAVED = 13
    TRIGGER = 16


# Component name (as in StreamFrames / GetCurrentFrame, case-insensitive) -> type id.
COMPONENT_NAMES = {
    "3d": ComponentType.C3D, "3dnolabels": ComponentType.C3D_NO_LABELS,
    "analog": ComponentType.ANALOG, "force": ComponentType.FORCE, "6d": ComponentType.C6D,
    "6deuler": ComponentType.C6D_EULER, "2d": ComponentType.C2D,
    "2dlin": ComponentType.C2D_LINEARIZED, "3dres": ComponentType.C3D_RESIDUAL,
    "3dnolabelsres": ComponentType.C3D_NO_LABELS_RESIDUAL, "6dres": ComponentType.C6D_RESIDUAL,
    "6deulerres": ComponentType.C6D_EULER_RESIDUAL, "analogsingle": ComponentType.ANALOG_SINGLE,
    "image": ComponentType.IMAGE, "forcesingle": ComponentType.FORCE_SINGLE,
    "gazevector": ComponentType.GAZE_VECTOR, "timecode": ComponentType.TIMECODE,
    "skeleton": ComponentType.SKELETON, "eyetracker": ComponentType.EYE_TRACKER,
}

_SIX_D_STRIDE = {ComponentType.C6D: 48, ComponentType.C6D_RESIDUAL: 52,
                 ComponentType.C6D_EULER: 24, ComponentType.C6D_EULER_RESIDUAL: 28}


class Reject(IntEnum):
    """Why a datagram or packet was not accepted as a pose. OK means accepted."""
    OK = 0
    TOO_SHORT = 1         # fewer bytes than a data packet header
    BAD_SIZE = 2          # the size field disagrees with the bytes received
    NOT_DATA = 3          # a valid packet, but not a data packet (type != 3)
    BAD_COMPONENT = 4     # a component size field is < 8 or runs past the packet
    NO_6D = 5             # no 6D or 6D-residual component in the packet
    BAD_BODY_COUNT = 6    # the 6D component's size does not match its body count
    NO_BODY = 7           # the configured body index is beyond the body count
    BODY_COUNT_CHANGED = 8  # the body count differs from QTM's 6D parameters (indices shifted)


# ---- building packets ---------------------------------------------------------------------

def pack_packet(packet_type: int, payload: bytes = b"") -> bytes:
    """One RT packet: the 8-byte header (size includes it) followed by the payload."""
    return HEADER.pack(HEADER.size + len(payload), int(packet_type)) + payload


def pack_string(packet_type: int, text: str) -> bytes:
    """A command, error or XML packet: ASCII text plus the NUL terminator QTM always sends."""
    return pack_packet(packet_type, text.encode("utf-8") + b"\0")


def pack_command(text: str) -> bytes:
    return pack_string(PacketType.COMMAND, text)


def pack_error(text: str) -> bytes:
    return pack_string(PacketType.ERROR, text)


def pack_xml(text: str) -> bytes:
    return pack_string(PacketType.XML, text)


def pack_event(event_id: int) -> bytes:
    """An event packet: exactly one payload byte (Size = 9)."""
    return pack_packet(PacketType.EVENT, bytes((int(event_id) & 0xFF,)))


def pack_no_more_data() -> bytes:
    return pack_packet(PacketType.NO_MORE_DATA)


def pack_component(component_type: int, body: bytes) -> bytes:
    """A component: its 8-byte header (size includes it) followed by its body bytes."""
    return COMPONENT_HEADER.pack(COMPONENT_HEADER.size + len(body), int(component_type)) + body


def pack_data(timestamp_us: int, frame: int, components: Sequence[bytes]) -> bytes:
    """A data packet (type 3) from already packed components."""
    payload = DATA_HEADER.pack(int(timestamp_us), int(frame) & 0xFFFFFFFF, len(components))
    return pack_packet(PacketType.DATA, payload + b"".join(components))


@dataclass
class Body6D:
    """One rigid body as QTM sends it (wire units: mm, column-major matrix, mm).
    `None` in a body list stands for an untracked body (all floats NaN, bytes FF FF FF FF)."""
    position_mm: Sequence[float]
    matrix_colmajor: Sequence[float] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    residual_mm: float = 0.0


@dataclass
class BodyEuler:
    position_mm: Sequence[float]
    angles_deg: Sequence[float] = (0.0, 0.0, 0.0)
    residual_mm: float = 0.0


def pack_6d(bodies: Sequence[Body6D | None], *, residual: bool = False, drop_rate: int = 0,
            out_of_sync_rate: int = 0) -> bytes:
    """A 6D (type 5) or, with `residual`, a 6D-residual (type 11) component."""
    body_struct = BODY_6D_RES if residual else BODY_6D
    parts = [SIX_D_INFO.pack(len(bodies), drop_rate, out_of_sync_rate)]
    for body in bodies:
        if body is None:
            parts.append(NAN_FLOAT32 * (body_struct.size // 4))
        else:
            values = [*body.position_mm, *body.matrix_colmajor]
            if residual:
                values.append(body.residual_mm)
            parts.append(body_struct.pack(*values))
    ctype = ComponentType.C6D_RESIDUAL if residual else ComponentType.C6D
    return pack_component(ctype, b"".join(parts))


def pack_6d_euler(bodies: Sequence[BodyEuler | None], *, residual: bool = False,
                  drop_rate: int = 0, out_of_sync_rate: int = 0) -> bytes:
    """A 6D-Euler (type 6) or 6D-Euler-residual (type 12) component."""
    body_struct = BODY_6D_EULER_RES if residual else BODY_6D_EULER
    parts = [SIX_D_INFO.pack(len(bodies), drop_rate, out_of_sync_rate)]
    for body in bodies:
        if body is None:
            parts.append(NAN_FLOAT32 * (body_struct.size // 4))
        else:
            values = [*body.position_mm, *body.angles_deg]
            if residual:
                values.append(body.residual_mm)
            parts.append(body_struct.pack(*values))
    ctype = ComponentType.C6D_EULER_RESIDUAL if residual else ComponentType.C6D_EULER
    return pack_component(ctype, b"".join(parts))


def pack_timecode(entries: Sequence[tuple[int, int, int]]) -> bytes:
    """A timecode component (type 17): entries of (type, hi, lo); type 2 is camera time."""
    body = struct.pack("<i", len(entries)) + b"".join(struct.pack("<iII", *e) for e in entries)
    return pack_component(ComponentType.TIMECODE, body)


def matrix_to_wire(rotation) -> tuple[float, ...]:
    """A 3x3 rotation (nested rows or ndarray) as the 9 column-major wire floats."""
    return tuple(float(rotation[row][col]) for col in range(3) for row in range(3))


# ---- decoding data packets (hot path) -----------------------------------------------------

# The hot path compares plain ints and returns pre-bound members: enum class attribute access
# costs more than the whole struct work.
(_OK, _TOO_SHORT, _BAD_SIZE, _NOT_DATA, _BAD_COMPONENT, _NO_6D, _BAD_BODY_COUNT, _NO_BODY,
 _BODY_COUNT_CHANGED) = Reject
_DATA = int(PacketType.DATA)
_C6D = int(ComponentType.C6D)
_C6D_RES = int(ComponentType.C6D_RESIDUAL)
_C6D_EULER = int(ComponentType.C6D_EULER)
_C6D_EULER_RES = int(ComponentType.C6D_EULER_RESIDUAL)
_NAN_RESIDUAL = (math.nan,)
# which 6DOF component a pose is taken from when several are present: the highest rank
_RANK = {_C6D_RES: 4, _C6D: 3, _C6D_EULER_RES: 2, _C6D_EULER: 1}
_STRIDE = {int(k): v for k, v in _SIX_D_STRIDE.items()}
_DEG = math.pi / 180.0
_NAN_MATRIX = (math.nan,) * 9


def euler_to_wire(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, ...]:
    """QTM's default Euler angles ("Qualisys standard": R = Rx(roll) Ry(pitch) Rz(yaw), in
    degrees, reference §9.2) as the 9 column-major matrix floats of a 6D record. Non-finite
    angles (an untracked body: NaN) give a NaN matrix. Never raises."""
    if not math.isfinite(roll_deg + pitch_deg + yaw_deg):
        return _NAN_MATRIX
    cr, sr = math.cos(roll_deg * _DEG), math.sin(roll_deg * _DEG)
    cp, sp = math.cos(pitch_deg * _DEG), math.sin(pitch_deg * _DEG)
    cy, sy = math.cos(yaw_deg * _DEG), math.sin(yaw_deg * _DEG)
    return (cp * cy, sr * sp * cy + cr * sy, -cr * sp * cy + sr * sy,      # column 1
            -cp * sy, -sr * sp * sy + cr * cy, cr * sp * sy + sr * cy,     # column 2
            sp, -sr * cp, cr * cp)                                         # column 3


def locate_6d(buf, n: int) -> tuple[int, int, int, int, int]:
    """Walk a data packet held in `buf[:n]` and find its 6D body data.

    Returns (reject, timestamp_us, frame, offset, component type). `offset` is the byte offset
    of the best 6DOF component (6D residual, else 6D, else 6D-Euler residual, else 6D-Euler);
    every other component, known or not, is skipped by its size field. Never raises.
    """
    if n < DATA_OFFSET:
        if n >= 8:
            size, packet_type = HEADER.unpack_from(buf, 0)
            if size == n and packet_type != _DATA:
                return _NOT_DATA, 0, 0, 0, 0
        return _TOO_SHORT, 0, 0, 0, 0
    size, packet_type = HEADER.unpack_from(buf, 0)
    if size != n:
        return _BAD_SIZE, 0, 0, 0, 0
    if packet_type != _DATA:
        return _NOT_DATA, 0, 0, 0, 0
    timestamp_us, frame, count = DATA_HEADER.unpack_from(buf, 8)
    pos = DATA_OFFSET
    found_offset = 0
    found_type = 0
    found_rank = 0
    unpack_component = COMPONENT_HEADER.unpack_from
    rank_of = _RANK.get
    for _ in range(count):
        if pos + 8 > n:
            return _BAD_COMPONENT, timestamp_us, frame, 0, 0
        csize, ctype = unpack_component(buf, pos)
        if csize < 8 or pos + csize > n:
            return _BAD_COMPONENT, timestamp_us, frame, 0, 0
        rank = rank_of(ctype, 0)
        if rank > found_rank:
            if csize < 16:
                return _BAD_BODY_COUNT, timestamp_us, frame, 0, 0
            found_offset = pos
            found_type = ctype
            found_rank = rank
        pos += csize
    if pos != n:
        return _BAD_SIZE, timestamp_us, frame, 0, 0
    if not found_type:
        return _NO_6D, timestamp_us, frame, 0, 0
    return _OK, timestamp_us, frame, found_offset, found_type


def decode_pose(buf, n: int, body_index: int, body_count_expected: int = -1):
    """Decode one body of a data packet in `buf[:n]` (wire units).

    Returns (reject, timestamp_us, frame, values): `values` is a tuple of 13 floats — x, y, z
    (mm), the 9 column-major matrix entries (from the angles for a 6D-Euler component), the
    residual (mm; NaN for a component without one) — or None when rejected. An untracked body is accepted; its values are NaN. With
    `body_count_expected` >= 0, a packet with another body count is rejected
    (BODY_COUNT_CHANGED): the body indices from the parameters no longer hold. Never raises.
    """
    if n >= 40:     # fast path: QTM's usual datagram, one 6D-residual component
        size, packet_type, timestamp_us, frame, count, csize, ctype, body_count = \
            _FAST_6D_RES.unpack_from(buf, 0)
        if size == n and packet_type == _DATA and count == 1 and ctype == _C6D_RES and \
                csize == n - DATA_OFFSET and csize == 16 + body_count * 52:
            if body_count_expected >= 0 and body_count != body_count_expected:
                return _BODY_COUNT_CHANGED, timestamp_us, frame, None
            if 0 <= body_index < body_count:
                return _OK, timestamp_us, frame, BODY_6D_RES.unpack_from(buf, 40 + body_index * 52)
            return _NO_BODY, timestamp_us, frame, None
    reject, timestamp_us, frame, offset, ctype = locate_6d(buf, n)
    if reject:
        return reject, timestamp_us, frame, None
    csize, _, body_count = _COMPONENT_AND_COUNT.unpack_from(buf, offset)
    stride = _STRIDE[ctype]
    if csize != 16 + body_count * stride:
        return _BAD_BODY_COUNT, timestamp_us, frame, None
    if body_count_expected >= 0 and body_count != body_count_expected:
        return _BODY_COUNT_CHANGED, timestamp_us, frame, None
    if not 0 <= body_index < body_count:
        return _NO_BODY, timestamp_us, frame, None
    at = offset + 16 + body_index * stride
    if ctype == _C6D_RES:
        return _OK, timestamp_us, frame, BODY_6D_RES.unpack_from(buf, at)
    if ctype == _C6D:
        return _OK, timestamp_us, frame, BODY_6D.unpack_from(buf, at) + _NAN_RESIDUAL
    if ctype == _C6D_EULER_RES:
        x, y, z, a1, a2, a3, residual = BODY_6D_EULER_RES.unpack_from(buf, at)
    else:
        x, y, z, a1, a2, a3 = BODY_6D_EULER.unpack_from(buf, at)
        residual = math.nan
    return _OK, timestamp_us, frame, (x, y, z) + euler_to_wire(a1, a2, a3) + (residual,)


_COMPONENT_AND_COUNT = struct.Struct("<IIIxxxx")  # component size, type, body count, rates
_FAST_6D_RES = struct.Struct("<IIqIIIIIxxxx")     # headers through the 6D body count (40 B)

# The record PoseDecoder.decode returns (the fast unpack's layout, whatever the path).
FIELD_TIMESTAMP_US = 2
FIELD_FRAME = 3
FIELD_VALUES = 8                  # [8:21]: x, y, z (mm), 9 column-major floats, residual (mm)


class PoseDecoder:
    """Decodes one body (index `body_index` of `body_count`, from QTM's 6D parameters) from
    data datagrams, as the client's poll() needs it: QTM's usual datagram — exactly one
    6D-residual component with the expected body count — by one unpack of headers and body
    together; any other layout `decode_pose` allows through decode_pose.

    `decode(buf, n)` returns one tuple laid out as the fast unpack lays it out, whichever path
    decoded it: [FIELD_TIMESTAMP_US], [FIELD_FRAME], and the 13 values at [FIELD_VALUES:]
    (decode_pose's order and units). On a reject it returns None and sets `reject` (a Reject).
    A decoder without a body (the default, before the parameters) rejects everything as
    NO_BODY. Never raises."""

    __slots__ = ("body_index", "body_count", "reject", "_fast", "_fast_bytes")

    def __init__(self, body_index: int = -1, body_count: int = -1):
        self.body_index = body_index
        self.body_count = body_count
        self.reject = _OK
        if body_index >= 0:
            layout = struct.Struct(_FAST_6D_RES.format + f"{52 * body_index}x"
                                   + BODY_6D_RES.format.lstrip("<"))
            self._fast = layout.unpack_from
            self._fast_bytes = layout.size
        else:
            self._fast = None
            self._fast_bytes = 1 << 62            # no datagram is this long

    def decode(self, buf, n: int):
        if n >= self._fast_bytes:
            fields = self._fast(buf)
            if fields[0] == n and fields[1] == _DATA and fields[4] == 1 and \
                    fields[6] == _C6D_RES and fields[5] == n - DATA_OFFSET and \
                    fields[7] == self.body_count and fields[5] == 16 + 52 * fields[7]:
                return fields
        if self.body_index < 0:
            self.reject = _NO_BODY
            return None
        reject, timestamp_us, frame, values = decode_pose(buf, n, self.body_index,
                                                          self.body_count)
        if reject:
            self.reject = reject
            return None
        return (n, _DATA, timestamp_us, frame, 0, 0, 0, self.body_count) + values


# ---- decoding data packets (complete; for tools, tests, the simulator) --------------------

@dataclass
class SixDComponent:
    component_type: int
    body_count: int
    drop_rate: int
    out_of_sync_rate: int
    bodies: list[tuple[float, ...]]       # per body: the record's floats in wire order


@dataclass
class DataFrame:
    timestamp_us: int
    frame: int
    component_types: list[int] = field(default_factory=list)   # in packet order, unknown too
    six_d: dict[int, SixDComponent] = field(default_factory=dict)  # types 5, 6, 11, 12


def decode_data(packet) -> DataFrame | Reject:
    """Decode a whole data packet (header included): every 6DOF component, every body.
    Components of other types are listed by type and skipped by size. Never raises."""
    n = len(packet)
    if n < DATA_OFFSET:
        return Reject.TOO_SHORT
    size, packet_type = HEADER.unpack_from(packet, 0)
    if size != n:
        return Reject.BAD_SIZE
    if packet_type != PacketType.DATA:
        return Reject.NOT_DATA
    timestamp_us, frame, count = DATA_HEADER.unpack_from(packet, HEADER.size)
    result = DataFrame(timestamp_us, frame)
    pos = DATA_OFFSET
    for _ in range(count):
        if pos + 8 > n:
            return Reject.BAD_COMPONENT
        csize, ctype = COMPONENT_HEADER.unpack_from(packet, pos)
        if csize < 8 or pos + csize > n:
            return Reject.BAD_COMPONENT
        result.component_types.append(ctype)
        stride = _SIX_D_STRIDE.get(ctype)
        if stride is not None:
            if csize < 16:
                return Reject.BAD_BODY_COUNT
            body_count, drop, oos = SIX_D_INFO.unpack_from(packet, pos + 8)
            if csize != 16 + body_count * stride:
                return Reject.BAD_BODY_COUNT
            record = struct.Struct(f"<{stride // 4}f")
            bodies = [record.unpack_from(packet, pos + 16 + i * stride) for i in range(body_count)]
            result.six_d[ctype] = SixDComponent(ctype, body_count, drop, oos, bodies)
        pos += csize
    if pos != n:
        return Reject.BAD_SIZE
    return result


# ---- the TCP byte stream ------------------------------------------------------------------

class PacketStream:
    """Reassembles RT packets from a TCP byte stream (a packet may span reads, a read may hold
    several packets). A size field below 8 or above MAX_TCP_PACKET_BYTES marks the stream as
    `corrupt`: framing is lost and the connection must be dropped."""

    def __init__(self, max_packet_bytes: int = MAX_TCP_PACKET_BYTES):
        self._buffer = bytearray()
        self._max = max_packet_bytes
        self.corrupt = False

    def feed(self, data: bytes) -> None:
        self._buffer += data

    def clear(self) -> None:
        self._buffer.clear()
        self.corrupt = False

    def packets(self) -> Iterator[tuple[int, bytes]]:
        """Yield (packet type, whole packet bytes including the header) for every complete
        packet buffered so far."""
        buffer = self._buffer
        while not self.corrupt and len(buffer) >= HEADER.size:
            size, packet_type = HEADER.unpack_from(buffer, 0)
            if size < HEADER.size or size > self._max:
                self.corrupt = True
                return
            if len(buffer) < size:
                return
            packet = bytes(buffer[:size])
            del buffer[:size]
            yield packet_type, packet


def packet_text(packet: bytes) -> str:
    """The text of a command, error or XML packet (header stripped, trailing NUL dropped)."""
    payload = packet[HEADER.size:]
    if payload.endswith(b"\0"):
        payload = payload[:-1]
    return payload.decode("utf-8", errors="replace")


def packet_event(packet: bytes) -> int | None:
    """The event id of an event packet, or None if it is not exactly 9 bytes."""
    return packet[8] if len(packet) == 9 else None


# ---- parameters XML -----------------------------------------------------------------------

@dataclass
class Parameters:
    """What the client needs from `GetParameters General 6D`."""
    frequency_hz: float | None
    body_names: list[str]


def parse_parameters(xml_text: str) -> Parameters:
    """Parse QTM's parameter XML (any root version). Body index = position of `<Body>` in
    `The_6D`. Raises ProtocolError if the text is not XML or carries no 6D section."""
    try:
        root = ET.fromstring(xml_text)
    except ET.ParseError as exc:
        raise ProtocolError(f"QTM parameters are not valid XML: {exc}") from None
    frequency = None
    general = root.find("General")
    if general is not None:
        text = (general.findtext("Frequency") or "").strip()
        try:
            frequency = float(text)
        except ValueError:
            frequency = None
    six_d = root.find("The_6D")
    if six_d is None:
        raise ProtocolError("QTM parameters have no The_6D section (is 6D tracking enabled in "
                            "the QTM project?)")
    names = [(body.findtext("Name") or "").strip() for body in six_d.findall("Body")]
    return Parameters(frequency, names)


def build_parameters_xml(version: str, groups: Sequence[str], body_names: Sequence[str],
                         frequency_hz: float) -> str:
    """QTM-shaped parameter XML for the requested groups ("general", "3d", "6d"; "all" means all
    three), 6D shaped for protocol >= 1.21 (what the C++ and Python SDKs accept)."""
    wanted = {g.lower() for g in groups}
    if "all" in wanted:
        wanted = {"general", "3d", "6d"}
    parts = [f"<QTM_Parameters_Ver_{version}>"]
    if "general" in wanted:
        parts.append(
            "<General>"
            f"<Frequency>{frequency_hz:g}</Frequency>"
            "<Capture_Time>10.000</Capture_Time>"
            "<Start_On_External_Trigger>False</Start_On_External_Trigger>"
            '<EulerAngles First="Roll" Second="Pitch" Third="Yaw"/>'
            "</General>")
    if "3d" in wanted:
        parts.append("<The_3D><AxisUpwards>+Z</AxisUpwards><CalibrationTime>2026-01-01 "
                     "00:00:00</CalibrationTime><Labels>0</Labels></The_3D>")
    if "6d" in wanted:
        parts.append("<The_6D>")
        for name in map(_xml_escape, body_names):
            parts.append(
                f"<Body><Name>{name}</Name><Enabled>true</Enabled>"
                '<Color R="255" G="0" B="0"/>'
                "<MaximumResidual>10.000000</MaximumResidual>"
                "<MinimumMarkersInBody>3</MinimumMarkersInBody>"
                "<BoneLengthTolerance>10.000000</BoneLengthTolerance>"
                '<Filter Preset="No filter"/>'
                "<Points>"
                + "".join(f'<Point X="{x:g}" Y="{y:g}" Z="{z:g}" Virtual="0" PhysicalId="0" '
                          f'Name="{name} - {i + 1}"/>'
                          for i, (x, y, z) in enumerate(((300, 0, 0), (-300, 0, 0), (0, 400, 0),
                                                         (0, -400, 0), (0, 0, 80))))
                + "</Points>"
                '<Data_origin X="0" Y="0" Z="0" Relative_body="1">0</Data_origin>'
                '<Data_orientation R11="1" R12="0" R13="0" R21="0" R22="1" R23="0" R31="0" '
                'R32="0" R33="1" Relative_body="1">0</Data_orientation>'
                "</Body>")
        parts.append("</The_6D>")
    parts.append(f"</QTM_Parameters_Ver_{version}>")
    return "".join(parts)
