"""Bytes of the YRC1000 micro real-time interface (adv4ncr/motoman_ROS2), for client and simulator.

Source: `docs/yrc1000-rt-link.md` §2 "Ports" and §3 "Packets" (the § below are that page's).
Everything is little-endian, packed, float32 on the UDP wire, int32 in SimpleMessage. Decoders
never raise on untrusted bytes: they return None (or False) and the caller counts the drop.

- TCP 50243, SimpleMessage MOTION_CTRL request (68 bytes, `'<4i3i10f'`) and MOTION_REPLY
  (76 bytes, `'<4i5i10f'`).
- TCP 50241, ROBOT_STATUS (27 bytes, `'<4i2bi4bB'`).
- UDP 50244, command PC -> controller (44 bytes, `'<3Bx8f2f'`) and state controller -> PC
  (272 bytes, `'<3Bx64f8Bf'`).

Joint order on the wire: S L U R B T, then two unused slots (sent as 0).
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass

import numpy as np

# ---- constants ------------------------------------------------------------------------------

MOTION_PORT = 50243
STATUS_PORT = 50241
UDP_PORT = 50244

JOINTS = 6
WIRE_JOINTS = 8

MSG_ROBOT_STATUS = 13
MSG_MOTO_MOTION_CTRL = 2001
MSG_MOTO_MOTION_REPLY = 2002

COMM_TOPIC = 1
COMM_SERVICE_REQUEST = 2
COMM_SERVICE_REPLY = 3

REPLY_INVALID = 0
REPLY_SUCCESS = 1

CMD_START_RT_MODE = 200140
CMD_STOP_RT_MODE = 200141

SUBCODE_INVALID_MSGSIZE = 3001
SUBCODE_INVALID_MSGTYPE = 3003

PREFIX = struct.Struct("<i")
HEADER = struct.Struct("<3i")            # msgType, commType, replyType
MOTION_CTRL = struct.Struct("<4i3i10f")  # 68 bytes
MOTION_REPLY = struct.Struct("<4i5i10f")  # 76 bytes
ROBOT_STATUS = struct.Struct("<4i2bi4bB")  # 27 bytes
COMMAND = struct.Struct("<3Bx8f2f")      # 44 bytes
STATE = struct.Struct("<3Bx64f8Bf")      # 272 bytes

MOTION_CTRL_SIZE = MOTION_CTRL.size
MOTION_REPLY_SIZE = MOTION_REPLY.size
ROBOT_STATUS_SIZE = ROBOT_STATUS.size
COMMAND_SIZE = COMMAND.size
STATE_SIZE = STATE.size

# The longest SimpleMessage medportd accepts on TCP (a whole SimpleMsg is a few hundred bytes).
MAX_SIMPLE_MESSAGE_BYTES = 4096

assert (MOTION_CTRL_SIZE, MOTION_REPLY_SIZE, ROBOT_STATUS_SIZE, COMMAND_SIZE, STATE_SIZE) == \
    (68, 76, 27, 44, 272)


class RtMsgState(enum.IntEnum):
    """`msg_state` of the UDP header (§3). The controller sends only IDLE, RUN, RUN_STALL and
    RUN_OUT; INITIALIZE is sent only by the PC, in the hello."""
    UNDEFINED = 0
    INITIALIZE = 1
    START = 2
    IDLE = 3
    RUN = 4
    EXIT = 9
    RUN_STALL = 10
    RUN_OUT = 11
    RUN_IN = 12
    IO_OPERATION = 20
    ERROR_GENERAL = 100
    ERROR_CONTROLLER = 101
    ERROR_HOST = 102
    FINAL = 255


RT_MSG_STATE_VALUES = frozenset(int(s) for s in RtMsgState)


class RtMsgCode(enum.IntEnum):
    """`msg_code` of the UDP state header (§3)."""
    UNDEFINED = 0
    CONFIRM = 1
    MAX_INC_ERROR = 10
    MAX_ACC_ERROR = 11
    UNSPECIFIED = 100
    ALARM = 101
    ERROR = 102
    ESTOP = 103
    NOT_PLAY = 104
    NOT_REMOTE = 105
    SERVO_OFF = 106
    HOLD = 107
    NOT_STARTED = 108
    WAITING_ROS = 109
    SKILLSEND = 110
    PFL_ACTIVE = 111
    INC_MOVE_ERROR = 112


class SyncState(enum.IntEnum):
    """Per-axis `dbg_axs_sync_state` (§3, §6)."""
    INIT_0 = 0
    INIT_1 = 1
    OUT_OF_SYNC = 2
    SYNCHRONIZING = 3
    IN_SYNC = 4


class MotionResult(enum.IntEnum):
    """`result` of a MOTION_REPLY (§3)."""
    SUCCESS = 0
    BUSY = 1
    FAILURE = 2
    INVALID = 3
    ALARM = 4
    NOT_READY = 5
    MP_FAILURE = 6


# ---- SimpleMessage on TCP -------------------------------------------------------------------

@dataclass(frozen=True)
class MotionCtrl:
    """A decoded MOTION_CTRL request (what the controller reads of it)."""
    msg_type: int
    comm_type: int
    group_no: int
    sequence: int
    command: int


@dataclass(frozen=True)
class MotionReply:
    """A decoded MOTION_REPLY. On the real controller group_no and sequence are always -1 and
    command is 2001 (the echo quirk, §3); only `result` and `subcode` carry information."""
    msg_type: int
    comm_type: int
    reply_type: int
    group_no: int
    sequence: int
    command: int
    result: int
    subcode: int


@dataclass(frozen=True)
class RobotStatus:
    """A decoded ROBOT_STATUS (int8 fields in this fork, §3). mode: 0 REMOTE, 1 TEACH, 2 PLAY,
    -1 unknown."""
    drives_powered: int
    e_stopped: int
    error_code: int
    in_error: int
    in_motion: int
    mode: int
    motion_possible: int
    input_direct_in: int


def encode_motion_ctrl(command: int, comm_type: int = COMM_SERVICE_REQUEST,
                       sequence: int = 0) -> bytes:
    """MOTION_CTRL request (68 bytes, prefix.length 64). medportd sends only START/STOP."""
    return MOTION_CTRL.pack(MOTION_CTRL_SIZE - 4, MSG_MOTO_MOTION_CTRL, comm_type, 0, 0,
                            sequence, command, *([0.0] * 10))


def decode_motion_ctrl(data: bytes) -> MotionCtrl | None:
    """A MOTION_CTRL request, or None when shorter than 68 bytes (the server derives the size
    from msgType and never checks prefix.length)."""
    if len(data) < MOTION_CTRL_SIZE:
        return None
    fields = MOTION_CTRL.unpack_from(data)
    return MotionCtrl(msg_type=fields[1], comm_type=fields[2], group_no=fields[4],
                      sequence=fields[5], command=fields[6])


def encode_motion_reply(result: int, subcode: int = 0) -> bytes:
    """MOTION_REPLY as the controller really sends it: replyType 1 (SUCCESS) always, group and
    sequence -1, command 2001 (the request's msgType), whatever the result (§3 echo quirk)."""
    return MOTION_REPLY.pack(MOTION_REPLY_SIZE - 4, MSG_MOTO_MOTION_REPLY, COMM_SERVICE_REPLY,
                             REPLY_SUCCESS, -1, -1, MSG_MOTO_MOTION_CTRL, result, subcode,
                             *([0.0] * 10))


def decode_motion_reply(message: bytes) -> MotionReply | None:
    """A whole framed message (prefix included) -> MotionReply, or None if it is not one."""
    if len(message) != MOTION_REPLY_SIZE:
        return None
    fields = MOTION_REPLY.unpack(message)
    if fields[0] != MOTION_REPLY_SIZE - 4 or fields[1] != MSG_MOTO_MOTION_REPLY:
        return None
    return MotionReply(msg_type=fields[1], comm_type=fields[2], reply_type=fields[3],
                       group_no=fields[4], sequence=fields[5], command=fields[6],
                       result=fields[7], subcode=fields[8])


def encode_robot_status(status: RobotStatus) -> bytes:
    """ROBOT_STATUS (27 bytes, prefix.length 23)."""
    def i8(x):
        return max(-128, min(127, int(x)))
    return ROBOT_STATUS.pack(ROBOT_STATUS_SIZE - 4, MSG_ROBOT_STATUS, COMM_TOPIC, 0,
                             i8(status.drives_powered), i8(status.e_stopped),
                             int(status.error_code), i8(status.in_error), i8(status.in_motion),
                             i8(status.mode), i8(status.motion_possible),
                             int(status.input_direct_in) & 0xFF)


def decode_robot_status(message: bytes) -> RobotStatus | None:
    """A whole framed message -> RobotStatus, or None if it is not one."""
    if len(message) != ROBOT_STATUS_SIZE:
        return None
    f = ROBOT_STATUS.unpack(message)
    if f[0] != ROBOT_STATUS_SIZE - 4 or f[1] != MSG_ROBOT_STATUS:
        return None
    return RobotStatus(drives_powered=f[4], e_stopped=f[5], error_code=f[6], in_error=f[7],
                       in_motion=f[8], mode=f[9], motion_possible=f[10], input_direct_in=f[11])


class SimpleMessageReader:
    """Reassembles SimpleMessages from a TCP byte stream by their length prefix.

    `feed(bytes)` then `next_message()` -> one whole message (prefix included) or None. A length
    outside 12..MAX_SIMPLE_MESSAGE_BYTES cannot be resynchronised on a stream: the reader marks
    itself `broken` and the connection should be closed. Never raises.
    """

    def __init__(self, max_bytes: int = MAX_SIMPLE_MESSAGE_BYTES):
        self._buf = bytearray()
        self._max = max_bytes
        self.broken = False

    def feed(self, data: bytes) -> None:
        if not self.broken:
            self._buf += data

    def next_message(self) -> bytes | None:
        if self.broken or len(self._buf) < 4:
            return None
        (length,) = PREFIX.unpack_from(self._buf)
        if length < HEADER.size or length > self._max:
            self.broken = True
            return None
        if len(self._buf) < 4 + length:
            return None
        message = bytes(self._buf[:4 + length])
        del self._buf[:4 + length]
        return message


def message_type(message: bytes) -> int | None:
    """msgType of a framed message (byte 4), or None if too short."""
    if len(message) < 8:
        return None
    return struct.unpack_from("<i", message, 4)[0]


# ---- UDP 50244 --------------------------------------------------------------------------------

_ZERO_PAD = (0.0, 0.0)


def pack_command_into(buf, seq: int, state: int, positions_rad, inc_factor: float,
                      acc_factor: float) -> None:
    """Write a 44-byte command into `buf` (a preallocated bytearray/memoryview). `positions_rad`
    are 6 joint setpoints [rad]; the caller guarantees they are finite and in range."""
    p = positions_rad
    COMMAND.pack_into(buf, 0, state & 0xFF, 0, seq & 0xFF, p[0], p[1], p[2], p[3], p[4], p[5],
                      0.0, 0.0, inc_factor, acc_factor)


def encode_command(seq: int, state: int, positions_rad, inc_factor: float,
                   acc_factor: float) -> bytes:
    buf = bytearray(COMMAND_SIZE)
    pack_command_into(buf, seq, state, positions_rad, inc_factor, acc_factor)
    return bytes(buf)


def encode_hello() -> bytes:
    """The one start-up datagram: state INITIALIZE, seq 0, all positions and factors 0."""
    return encode_command(0, RtMsgState.INITIALIZE, (0.0,) * JOINTS, 0.0, 0.0)


@dataclass
class Command:
    """A command datagram as the controller reads it."""
    msg_state: int
    msg_code: int
    msg_sequence: int
    pos_rad: tuple           # 8 float32 values as Python floats (may be NaN/inf: untrusted)
    inc_factor: float
    acc_factor: float


def decode_command(data: bytes) -> Command:
    """The controller's reading of a datagram: received into a zeroed 44-byte buffer, so a short
    datagram leaves zeros and a long one is truncated (§3). Never raises, never refuses."""
    buf = bytes(data[:COMMAND_SIZE])
    if len(buf) < COMMAND_SIZE:
        buf = buf + bytes(COMMAND_SIZE - len(buf))
    f = COMMAND.unpack(buf)
    return Command(msg_state=f[0], msg_code=f[1], msg_sequence=f[2], pos_rad=f[3:11],
                   inc_factor=f[11], acc_factor=f[12])


@dataclass
class StateFields:
    """Values of one state packet to encode (simulator side). Arrays of 6 joints; rad, rad/s,
    rad/s^2; sync_state 6 ints."""
    msg_state: int
    msg_code: int
    msg_sequence: int
    pos_cmd: np.ndarray
    pos_set: np.ndarray
    pos_fb: np.ndarray
    vel_cmd: np.ndarray
    vel_set: np.ndarray
    vel_fb: np.ndarray
    acc_cmd: np.ndarray
    acc_set: np.ndarray
    sync_state: np.ndarray
    loop_time: float = 0.0


def _eight(values) -> list:
    return [float(v) for v in values[:JOINTS]] + [0.0, 0.0]


def encode_state(s: StateFields) -> bytes:
    """The 272-byte state packet."""
    sync = [int(v) & 0xFF for v in s.sync_state[:JOINTS]] + [0, 0]
    return STATE.pack(s.msg_state & 0xFF, s.msg_code & 0xFF, s.msg_sequence & 0xFF,
                      *_eight(s.pos_cmd), *_eight(s.pos_set), *_eight(s.pos_fb),
                      *_eight(s.vel_cmd), *_eight(s.vel_set), *_eight(s.vel_fb),
                      *_eight(s.acc_cmd), *_eight(s.acc_set), *sync, s.loop_time)


_FLOATS64 = struct.Struct("<64f")
MAX_PLAUSIBLE_RAD = 50.0       # a joint position beyond this is not from a controller
_IN_SYNC_ALL = bytes([4] * JOINTS)

# offsets of the eight-float fields in StateSample.values
POS_CMD, POS_SET, POS_FB, VEL_CMD, VEL_SET, VEL_FB, ACC_CMD, ACC_SET = range(0, 64, 8)


class StateSample:
    """One decoded state packet (6 joints, S L U R B T), in preallocated storage.

    seq: the controller's u8 sequence number; rx_ns: CLOCK_MONOTONIC receive time [ns];
    pos_cmd_rad / pos_set_rad / pos_fb_rad [rad] (pos_fb is the encoder: the measured position);
    vel_fb_rad_s: derived by the client from pos_fb differences [rad/s] (the wire's `vel_fb`,
    suspect, is kept as wire_vel_fb_rad_s); vel_cmd_rad_s / vel_set_rad_s [rad/s];
    acc_cmd_rad_s2 / acc_set_rad_s2 [rad/s^2]; msg_state, msg_code; sync_state (6,) uint8 of
    SyncState values (sync_bytes: the same as bytes). The arrays are views into `values`
    (the 64 floats of the packet as float64); `floats` is the same as a tuple.
    """

    __slots__ = ("seq", "rx_ns", "msg_state", "msg_code", "values", "floats", "sync_bytes",
                 "pos_cmd_rad", "pos_set_rad", "pos_fb_rad", "vel_cmd_rad_s", "vel_set_rad_s",
                 "wire_vel_fb_rad_s", "acc_cmd_rad_s2", "acc_set_rad_s2", "vel_fb_rad_s")

    def __init__(self):
        self.seq = 0
        self.rx_ns = 0
        self.msg_state = 0
        self.msg_code = 0
        self.values = np.zeros(64)
        self.floats = (0.0,) * 64
        self.sync_bytes = bytes(JOINTS)
        v = self.values
        self.pos_cmd_rad = v[POS_CMD:POS_CMD + JOINTS]
        self.pos_set_rad = v[POS_SET:POS_SET + JOINTS]
        self.pos_fb_rad = v[POS_FB:POS_FB + JOINTS]
        self.vel_cmd_rad_s = v[VEL_CMD:VEL_CMD + JOINTS]
        self.vel_set_rad_s = v[VEL_SET:VEL_SET + JOINTS]
        self.wire_vel_fb_rad_s = v[VEL_FB:VEL_FB + JOINTS]
        self.acc_cmd_rad_s2 = v[ACC_CMD:ACC_CMD + JOINTS]
        self.acc_set_rad_s2 = v[ACC_SET:ACC_SET + JOINTS]
        self.vel_fb_rad_s = np.zeros(JOINTS)

    @property
    def sync_state(self) -> np.ndarray:
        return np.frombuffer(self.sync_bytes, dtype=np.uint8)

    @property
    def all_in_sync(self) -> bool:
        return self.sync_bytes == _IN_SYNC_ALL

    def copy_from(self, other: "StateSample") -> None:
        self.seq = other.seq
        self.rx_ns = other.rx_ns
        self.msg_state = other.msg_state
        self.msg_code = other.msg_code
        self.values[:] = other.values
        self.floats = other.floats
        self.sync_bytes = other.sync_bytes
        self.vel_fb_rad_s[:] = other.vel_fb_rad_s


def decode_state_into(data, nbytes: int, sample: StateSample) -> bool:
    """Decode a datagram of `nbytes` into `sample`. False (sample untouched) unless it is exactly
    272 bytes, a defined msg_state, every float field finite and every position within
    +-MAX_PLAUSIBLE_RAD. Never raises."""
    if nbytes != STATE_SIZE:
        return False
    if data[0] not in RT_MSG_STATE_VALUES:
        return False
    floats = _FLOATS64.unpack_from(data, 4)
    if not math.isfinite(sum(floats)):       # NaN and inf propagate; float32s cannot overflow
        return False
    positions = floats[:24]
    if max(positions) > MAX_PLAUSIBLE_RAD or min(positions) < -MAX_PLAUSIBLE_RAD:
        return False
    sample.msg_state = data[0]
    sample.msg_code = data[1]
    sample.seq = data[2]
    sample.values[:] = floats
    sample.floats = floats
    sample.sync_bytes = bytes(data[260:266])
    return True
