"""The tick recorder: a preallocated ring of fixed-size records in a memory-mapped file.

The loop writes one record per tick without locks or allocation; any other process may read
the file at any time (`medportctl latency`, `medportd export-log`) without disturbing the
writer. The same file format serves as the flight recorder: on abort or crash the daemon dumps
the last seconds into a file of the same format.

File layout (little-endian):

    offset 0     header, HEADER_SIZE bytes
      0  8s  magic b"MEDPREC1"
      8  u32 format version (1)
     12  u32 header size
     16  u32 record size [bytes]
     20  u32 capacity [records]
     24  i64 tick period [ns]
     32  i64 loop start time, CLOCK_MONOTONIC [ns]
     40  u64 records written so far (the newest record is number written-1)
     48  i64 pid of the writer
     56  u32 length of the schema JSON
     64  ... the schema: JSON list of [name, kind, count], kind "i" (int64) or "f" (float64)
    offset HEADER_SIZE: capacity records of `record size` bytes; record n sits in slot n % capacity

Every record field is 8 bytes. The first field, `seq`, is a per-record sequence lock: the writer
sets it to 2n+1 before writing record n and to 2n+2 after; a reader keeps a record only if `seq`
was even and equal before and after its copy (and matches the record number it expects).

Record fields (see `FIELDS`; -1 / NaN where a value is not known):

| field | kind | meaning |
|---|---|---|
| seq | i | sequence lock (above) |
| tick | i | tick index since the loop started |
| scheduled_ns | i | the absolute deadline this tick was scheduled for (CLOCK_MONOTONIC) |
| wake_ns | i | when the loop actually woke (wake latency = wake_ns - scheduled_ns; negative when a device woke it early) |
| read_ns, update_ns, write_ns | i | duration of each phase [ns] |
| overruns | i | periods missed since the loop started (cumulative) |
| woken_by | i | 0: the deadline, 1: a device became readable |
| state | i | lifecycle state (station.State: 0 starting, 1 running, 2 stopping) |
| phase | i | catch phase (catching issue; -1 until then) |
| faults | i | exceptions caught at the tick wall (cumulative) |
| gc_collections | i | garbage collections seen since the loop started (cumulative) |
| qtm_age_ns, imu_age_ns, robot_age_ns | i | age of the newest sample of each input at read time |
| qtm_fresh | i | 1 if a new QTM pose arrived this tick (0 none, 2 untracked frame) |
| qtm_position_m | f x3 | that pose's position, world frame |
| qtm_euler_rad | f x3 | that pose's roll, pitch, yaw |
| imu_fresh | i | 1 if a new IMU sample arrived this tick |
| imu_gyro_radps | f x3 | body rates p, q, r |
| imu_accel_mps2 | f x3 | body specific force |
| est_position_m, est_velocity_mps, est_euler_rad, est_sigma_m | f x3 | filter output (the aircraft body origin, station frame) |
| q_setpoint_rad | f x6 | joint setpoint sent this tick |
| q_feedback_rad | f x6 | measured joint position (pos_fb) |
| setpoint_status | i | validation status of this tick's setpoint |
| robot_fresh, gripper_fresh | i | 1 if a new robot state / gripper feedback arrived this tick |
| gripper_age_ns | i | age of the newest gripper feedback at read time |
| respond_ns | i | robot state arrival -> command sent [ns] this tick (-1: no command) |
| motion_request | i | the state machine's MotionRequest (0 idle, 1 track, 2 stop) |
| motion_status | i | the motion stage's MotionStatus (-1: not engaged, the link holds) |
| f_t | f | F_t, the probability that a capture started now succeeds |
| catch_position_m | f x3 | the aircraft's catch point, predicted, station frame |
| target_position_m, target_yaw_rad | f x3, f | the TCP target of the state machine (station frame) |
| tcp_position_m, tcp_yaw_rad | f x3, f | TCP feedback pose, FK of pos_fb (station frame) |
| tracking_error_m | f x3 | TCP minus the target's current position, in SYNC and CAPTURE |
| jaw_position | f | mean jaw position, 1 open ... 0 closed |
| reserved | i x8 | room for later fields without changing the record size |
"""

from __future__ import annotations

import fcntl
import json
import mmap
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from medportd.errors import MedportError

MAGIC = b"MEDPREC1"
VERSION = 1
HEADER_SIZE = 4096
_HEADER = struct.Struct("<8sIIIIqqQqI")
_WRITTEN_OFFSET = 40

FIELDS: tuple[tuple[str, str, int], ...] = (
    ("seq", "i", 1), ("tick", "i", 1), ("scheduled_ns", "i", 1), ("wake_ns", "i", 1),
    ("read_ns", "i", 1), ("update_ns", "i", 1), ("write_ns", "i", 1), ("overruns", "i", 1),
    ("woken_by", "i", 1), ("state", "i", 1), ("phase", "i", 1), ("faults", "i", 1),
    ("gc_collections", "i", 1),
    ("qtm_age_ns", "i", 1), ("imu_age_ns", "i", 1), ("robot_age_ns", "i", 1),
    ("qtm_fresh", "i", 1), ("qtm_position_m", "f", 3), ("qtm_euler_rad", "f", 3),
    ("imu_fresh", "i", 1), ("imu_gyro_radps", "f", 3), ("imu_accel_mps2", "f", 3),
    ("est_position_m", "f", 3), ("est_velocity_mps", "f", 3), ("est_euler_rad", "f", 3),
    ("est_sigma_m", "f", 3),
    ("q_setpoint_rad", "f", 6), ("q_feedback_rad", "f", 6), ("setpoint_status", "i", 1),
    # the wired station (medportd/station.py)
    ("robot_fresh", "i", 1), ("gripper_fresh", "i", 1), ("gripper_age_ns", "i", 1),
    ("respond_ns", "i", 1), ("motion_request", "i", 1), ("motion_status", "i", 1),
    ("f_t", "f", 1), ("catch_position_m", "f", 3), ("target_position_m", "f", 3),
    ("target_yaw_rad", "f", 1), ("tcp_position_m", "f", 3), ("tcp_yaw_rad", "f", 1),
    ("tracking_error_m", "f", 3), ("jaw_position", "f", 1),
    ("reserved", "i", 8),
)


def _layout(fields):
    offsets, at = {}, 0
    for name, kind, count in fields:
        offsets[name] = (at, kind, count)
        at += count
    return offsets, at


OFFSETS, WORDS = _layout(FIELDS)
RECORD_SIZE = WORDS * 8


class Field:
    """Word indices of each field in a record, for writers: `scratch_i[Field.tick] = n`,
    `scratch_f[Field.qtm_position_m:Field.qtm_position_m + 3] = p`."""


for _name, (_at, _kind, _count) in OFFSETS.items():
    setattr(Field, _name, _at)


def _dtype(fields):
    return np.dtype([(name, "<i8" if kind == "i" else "<f8", (count,) if count > 1 else ())
                     for name, kind, count in fields])


def _unset_record() -> np.ndarray:
    words = np.zeros(WORDS, dtype=np.int64)
    as_float = words.view(np.float64)
    for name, (at, kind, count) in OFFSETS.items():
        if kind == "f":
            as_float[at:at + count] = np.nan
        elif name.endswith("_ns") and name not in ("scheduled_ns", "wake_ns", "read_ns",
                                                   "update_ns", "write_ns"):
            words[at] = -1
    words[Field.phase] = -1
    return words


def _write_header(buf, capacity: int, period_ns: int, start_ns: int, written: int,
                  schema: bytes):
    _HEADER.pack_into(buf, 0, MAGIC, VERSION, HEADER_SIZE, RECORD_SIZE, capacity, period_ns,
                      start_ns, written, os.getpid(), len(schema))
    buf[64:64 + len(schema)] = schema


_SCHEMA = json.dumps([list(f) for f in FIELDS]).encode()
assert 64 + len(_SCHEMA) <= HEADER_SIZE


class Recorder:
    """The writer side. Create it during set-up (it sizes and maps the file); in the tick, fill
    `scratch_i` / `scratch_f` (two views of one preallocated record) and call `commit()`."""

    def __init__(self, path: str | os.PathLike, capacity: int, period_ns: int):
        self.path = Path(path)
        self.capacity = int(capacity)
        self.period_ns = int(period_ns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        size = HEADER_SIZE + self.capacity * RECORD_SIZE
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            # One writer per file: a second daemon on the same path must not truncate the ring
            # under the first one's mapping (that would SIGBUS it). The lock lives with the fd.
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise RecorderBusyError(
                    f"{self.path} is in use by another medportd (pid {_writer_pid(fd)})"
                ) from None
            os.ftruncate(fd, 0)
            os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        except BaseException:
            os.close(fd)
            raise
        self._lock_fd = fd
        _write_header(self._map, self.capacity, self.period_ns, 0, 0, _SCHEMA)
        self._ring = np.frombuffer(self._map, dtype=np.int64, offset=HEADER_SIZE,
                                   count=self.capacity * WORDS).reshape(self.capacity, WORDS)
        self._ring[:, 0] = 0
        self._written_word = np.frombuffer(self._map, dtype=np.uint64, offset=_WRITTEN_OFFSET,
                                           count=1)
        self._start_word = np.frombuffer(self._map, dtype=np.int64, offset=32, count=1)
        self._unset = _unset_record()
        self.scratch_i = self._unset.copy()
        self.scratch_f = self.scratch_i.view(np.float64)
        self.written = 0

    def set_start(self, start_ns: int) -> None:
        self._start_word[0] = start_ns

    def clear_scratch(self) -> None:
        """Reset the scratch record to 'unknown' values (start of a tick)."""
        np.copyto(self.scratch_i, self._unset)

    def commit(self) -> None:
        """Publish the scratch record as the next record of the ring."""
        n = self.written
        row = self._ring[n % self.capacity]
        row[0] = 2 * n + 1
        row[1:] = self.scratch_i[1:]
        row[0] = 2 * n + 2
        self.written = n + 1
        self._written_word[0] = self.written

    def dump(self, path: str | os.PathLike, records: int) -> Path:
        """Write the newest `records` records to a file of the same format, at once (crash
        path, tests). Dumped records are renumbered 0..records-1; `tick` keeps the original."""
        return FlightDump(self, path, records).finish()

    def close(self) -> None:
        if self._map is not None:
            self._ring = None
            self._written_word = None
            self._start_word = None
            self._map.close()
            self._map = None
            os.close(self._lock_fd)


@dataclass
class RecorderHeader:
    capacity: int
    record_size: int
    period_ns: int
    start_ns: int
    written: int
    pid: int
    fields: tuple[tuple[str, str, int], ...]


class RecorderBusyError(OSError):
    """Another process holds the recorder file's writer lock."""


def _writer_pid(fd: int) -> str:
    try:
        head = os.pread(fd, _HEADER.size, 0)
        return str(_HEADER.unpack(head)[8]) if head[:8] == MAGIC else "unknown"
    except (OSError, struct.error):
        return "unknown"


class RecorderFormatError(Exception):
    """The file is not a medportd recorder file (or of another format version)."""


def _read_header(buf) -> RecorderHeader:
    if len(buf) < HEADER_SIZE:
        raise RecorderFormatError("file too short for a recorder header")
    (magic, version, header_size, record_size, capacity, period_ns, start_ns, written, pid,
     schema_len) = _HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise RecorderFormatError("not a medportd recorder file (bad magic)")
    if version != VERSION or header_size != HEADER_SIZE:
        raise RecorderFormatError(f"recorder format version {version} is not supported")
    fields = tuple((n, k, c) for n, k, c in json.loads(bytes(buf[64:64 + schema_len])))
    return RecorderHeader(capacity, record_size, period_ns, start_ns, written, pid, fields)


def read_records(path: str | os.PathLike) -> tuple[RecorderHeader, np.ndarray]:
    """A consistent snapshot of a recorder file (live ring or dump): the header and a structured
    array of the complete records in tick order, oldest first. Records the writer was changing
    during the copy are left out. Never writes to the file."""
    with open(path, "rb") as f:
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            header = _read_header(buf)
            dtype = _dtype(header.fields)
            if dtype.itemsize != header.record_size:
                raise RecorderFormatError("record size does not match the schema")
            count = header.capacity
            if len(buf) < HEADER_SIZE + count * header.record_size:
                raise RecorderFormatError("file shorter than its header says")
            words = header.record_size // 8
            ring = np.frombuffer(buf, dtype=np.int64, offset=HEADER_SIZE,
                                 count=count * words).reshape(count, words)
            written = int(np.frombuffer(buf, dtype=np.uint64, offset=_WRITTEN_OFFSET,
                                        count=1)[0])
            seq_before = ring[:, 0].copy()
            data = ring.copy()
            seq_after = ring[:, 0].copy()
            del ring
    header.written = written
    first = max(0, written - count)
    numbers = np.arange(first, written, dtype=np.int64)
    slots = numbers % count
    ok = ((seq_before[slots] == seq_after[slots]) & (seq_before[slots] == 2 * numbers + 2))
    rows = data[slots[ok]]
    return header, rows.view(dtype).reshape(-1)


class FlightDump:
    """Writes the newest records of a live ring to a dump file in bounded chunks, so that a dump
    triggered inside a tick (abort) costs each tick only a little I/O. The records to dump are
    fixed when the dump starts; the ring must hold more than the dump (it does: the ring is
    `recorder.seconds` long, a dump `recorder.dump_seconds`)."""

    def __init__(self, recorder: Recorder, path: str | os.PathLike, records: int):
        self.recorder = recorder
        self.path = Path(path)
        records = max(0, min(int(records), recorder.written, recorder.capacity))
        self._next = recorder.written - records
        self._end = recorder.written
        self.records = records
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        self._file = open(self._tmp, "wb")
        header = bytearray(HEADER_SIZE)
        _write_header(header, max(records, 1), recorder.period_ns,
                      int(recorder._start_word[0]), records, _SCHEMA)
        self._file.write(header)
        if records == 0:
            self._file.write(bytes(RECORD_SIZE))

        self.error: OSError | None = None

    @property
    def done(self) -> bool:
        return self._file is None

    def step(self, max_records: int = 100) -> bool:
        """Write up to `max_records` more records; True when the dump is over (complete, or
        abandoned after an I/O error, which is then in `error`). Never raises OSError."""
        if self._file is None:
            return True
        try:
            stop = min(self._end, self._next + max_records)
            if stop > self._next:
                first_index = self._end - self.records
                numbers = np.arange(self._next, stop, dtype=np.int64)
                rows = self.recorder._ring[numbers % self.recorder.capacity].copy()
                rows[:, 0] = 2 * (numbers - first_index) + 2
                self._file.write(rows.tobytes())
                self._next = stop
            if self._next >= self._end:
                self._file.close()
                self._file = None
                os.replace(self._tmp, self.path)
            return self._file is None
        except OSError as exc:
            self.abandon(exc)
            return True

    def abandon(self, error: OSError | None = None) -> None:
        """Give the dump up: close and remove the partial file."""
        self.error = error
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass
            self._file = None
        try:
            os.unlink(self._tmp)
        except OSError:
            pass

    def finish(self) -> Path:
        """Complete the dump at once (outside a tick). Raises the I/O error if it failed."""
        while not self.step(10_000):
            pass
        if self.error is not None:
            raise self.error
        return self.path


class RecorderUnreadable(MedportError):
    """A recorder file that a report or export cannot use; the message says why."""


def load_records(path: str | os.PathLike, last_s: float | None = None):
    """`read_records` for the command-line readers: the newest `last_s` seconds only (all when
    None), and every failure as RecorderUnreadable with a message for the operator."""
    try:
        header, records = read_records(path)
    except FileNotFoundError:
        raise RecorderUnreadable(f"no recorder file at {path} (has the daemon run?)") from None
    except (RecorderFormatError, ValueError, OSError) as exc:
        raise RecorderUnreadable(f"{path}: {exc}") from None
    if last_s is not None:
        records = records[-max(1, int(round(last_s * 1e9 / header.period_ns))):]
    return header, records
