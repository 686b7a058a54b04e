"""IMU radio-modem reader: frames (format in `imu_codec`) from a serial port, polled without
blocking.

The port is opened with `serial.serial_for_url(url, baudrate, timeout=0)`, so a device path
(`/dev/ttyUSB0`), a pty path and `socket://host:port` all work. Reads go straight to the file
descriptor (or, for `socket://`, the handler's socket) into the decoder's preallocated buffer:
for a descriptor, one `readinto` of an unbuffered `io.FileIO` on it (no copy, no allocation,
and None rather than an exception when nothing waits), only after FIONREAD says bytes wait (a
read of an empty tty waits for the tty layer's pending hand-over: `devices/serial_fd`);
pyserial's `in_waiting` and `read` are not used in the tick.

`poll()` returns the newest valid sample per tick; the estimation stage runs one IMU correction
per tick at 250 Hz (decided with the estimation issue). Every frame is still checked, counted and
sequence-tracked; `counters.samples_since_last_poll` says how many valid samples the last poll()
consumed (0: none new; >1: the tick fell behind the modem).

Sequence rules: +1 is normal; a jump forward by d counts d - 1 `seq_gaps`; the same number, or a
step back of at most `STALE_WINDOW`, is a `duplicate` (dropped); a larger step back is an
aircraft restart (`seq_resets`, accepted). The 32-bit aircraft timestamp is unwrapped into a
monotonic integer (restarted on a sequence reset).

A vanished port (USB unplug, pty closed, socket closed) is noticed in poll() (`counters.port_lost`,
`lost` becomes True) and reopened by `maintain()`, which the daemon calls outside the tick's read
phase; it tries at most once per `reopen_interval_s` and an attempt costs one open() of the port.

Device contract (`medportd.devices.base`): `open()` leaves the reader DOWN (reason in
`last_error`) when the port cannot be opened, and `maintain()` keeps trying; `open(strict=True)`
(the commissioning tools) raises instead. `health()`: CLOSED, DOWN (port lost or absent),
STARTING (no sample yet), STALE (none for `stale_s`), OK.
"""

from __future__ import annotations

import array
import dataclasses
import struct
from dataclasses import dataclass
from fcntl import ioctl
from termios import FIONREAD

import numpy as np

from medportd.config import ImuConfig
from medportd.devices import imu_codec
from medportd.devices.axes import axes_matrix, is_identity
from medportd.devices.base import Device, DeviceHealth, reopen_when_due
from medportd.devices.imu_codec import FrameDecoder
from medportd.devices.serial_fd import descriptor_reader
from medportd.errors import DeviceError
from medportd.rt.clock import as_clock

STALE_WINDOW = 64       # a sequence number this far behind the last one is a stale duplicate
_SAMPLE_VALUES = struct.Struct("=6d")     # gyro, accel: native float64


@dataclass
class ImuCounters:
    """Monotonic counts since construction (samples_since_last_poll: of the last poll)."""
    bytes: int = 0                    # bytes read from the port
    frames: int = 0                   # frames with a valid CRC
    samples: int = 0                  # frames accepted as samples (frames - duplicates)
    crc_errors: int = 0               # candidate frames (sync + header) with a bad CRC
    resyncs: int = 0                  # times bytes were discarded before the next valid frame
    garbage_bytes: int = 0            # bytes discarded while hunting for a frame
    seq_gaps: int = 0                 # frames missing from gaps in the sequence numbers
    duplicates: int = 0               # repeated or stale sequence numbers (dropped)
    seq_resets: int = 0               # sequence number restarted (aircraft reboot)
    flagged: int = 0                  # accepted samples with a non-zero status byte
    samples_since_last_poll: int = 0  # valid samples consumed by the last poll()
    port_lost: int = 0                # times the port vanished
    reopens: int = 0                  # successful reopens after a loss
    reopen_failures: int = 0          # failed reopen attempts

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class ImuSample:
    """One IMU sample in the body frame (x forward, y left, z up), SI units. The reader owns
    one instance and overwrites it in place on every poll() that returns it.

    seq           the frame's sequence number (int, as sent)
    timestamp_us  aircraft clock, microseconds, unwrapped to a monotonic int
    rx_ns         host CLOCK_MONOTONIC (or the reader's clock) when the bytes were read
    gyro_radps    (3,) angular rate p, q, r [rad/s]
    accel_mps2    (3,) specific force [m/s^2]; +9.81 on z when level at rest
    status        the frame's status flags (imu_codec.STATUS_*)
    """
    __slots__ = ("seq", "timestamp_us", "rx_ns", "gyro_radps", "accel_mps2", "status",
                 "_storage")

    def __init__(self):
        self.seq = -1
        self.timestamp_us = 0
        self.rx_ns = 0
        # Both arrays view one buffer, so a single struct.pack_into fills them.
        self._storage = bytearray(6 * 8)
        self.gyro_radps = np.frombuffer(self._storage, dtype=np.float64, count=3)
        self.accel_mps2 = np.frombuffer(self._storage, dtype=np.float64, count=3, offset=24)
        _SAMPLE_VALUES.pack_into(self._storage, 0, *(float("nan"),) * 6)
        self.status = 0


class ImuReader(Device):
    """The IMU device. `open()` at set-up, `poll()` in the tick, `maintain()` outside it.

    `clock`: an object with now_ns() (medportd.rt.clock; default CLOCK_MONOTONIC); `clock_ns`:
    the deprecated callable form."""

    name = "imu"

    def __init__(self, config: ImuConfig, clock=None, *, clock_ns=None):
        self.config = config
        self.counters = ImuCounters()
        self.lost = False
        self.last_error: str | None = None
        self.last_sample_ns = 0
        self.clock = as_clock(clock, clock_ns)
        self._clock_ns = self.clock.now_ns
        self._stale_ns = int(config.stale_s * 1e9)
        self._decoder = FrameDecoder(config.buffer_bytes)
        self._sample = ImuSample()
        self._axes = None if is_identity(config.body_axes) else axes_matrix(config.body_axes)
        self._scratch = np.zeros(3)
        self._port = None
        self._fd = -1
        self._readinto = None             # io.FileIO(fd).readinto while a descriptor is open
        self._inq = array.array("i", [0])  # FIONREAD's answer, preallocated
        self._socket = None
        self._last_seq = -1
        self._last_timestamp_low = 0
        self._timestamp_epoch = 0
        self._next_reopen_ns = 0

    # ---- set-up -----------------------------------------------------------------------------

    def open(self, strict: bool = False) -> None:
        """Open the port (one open() call: bounded). A port that cannot be opened leaves the
        reader DOWN, lost, with `last_error` saying why, and maintain() keeps trying every
        reopen_interval_s; with `strict` it raises DeviceError naming the port and what to
        check."""
        if self._port is not None:
            return
        import serial
        cfg = self.config
        try:
            port = serial.serial_for_url(cfg.port, baudrate=cfg.baudrate, timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            error = DeviceError(f"cannot open the IMU modem port {cfg.port!r}: {exc}; check "
                                "devices.imu.port, the cable and the dialout group")
            if strict:
                raise error from None
            self.last_error = str(error)
            self.lost = True
            self._next_reopen_ns = self._clock_ns() + int(cfg.reopen_interval_s * 1e9)
            return
        self._port = port
        self._socket = getattr(port, "_socket", None)     # socket:// has no fd of its own
        # a tty: O_NONBLOCK and VMIN = 1, so no data is EAGAIN, an empty read or EIO a
        # vanished port (devices/serial_fd)
        self._fd, self._readinto = descriptor_reader(port)
        self._decoder.reset()
        self.lost = False

    def fileno(self) -> int:
        """The port's file descriptor for the loop's select(), or -1 while lost/closed."""
        if self._socket is not None:
            return self._socket.fileno()
        return self._fd

    def close(self) -> None:
        """Close the port (a closed reader is CLOSED, not lost: maintain() leaves it). Idempotent."""
        self.lost = False
        self._release()

    def _release(self) -> None:
        port, self._port = self._port, None
        self._fd = -1
        self._readinto = None
        self._socket = None
        if port is not None:
            try:
                port.close()
            except Exception:
                pass

    def health(self) -> DeviceHealth:
        if self._port is None:
            return DeviceHealth.DOWN if self.lost else DeviceHealth.CLOSED
        if not self.last_sample_ns:
            return DeviceHealth.STARTING
        if self._clock_ns() - self.last_sample_ns > self._stale_ns:
            return DeviceHealth.STALE
        return DeviceHealth.OK

    def health_detail(self) -> str:
        """PORT_LOST, CLOSED, NO_SAMPLE_YET, STALE or OK."""
        if self._port is None:
            return "PORT_LOST" if self.lost else "CLOSED"
        health = self.health()
        return "NO_SAMPLE_YET" if health == DeviceHealth.STARTING else health.name

    def maintain(self, now_ns: int | None = None) -> bool:
        """Outside the tick: reopen a lost port, at most once per reopen_interval_s. Returns
        True if the port is open afterwards. Never raises."""
        if not self.lost:
            return self._port is not None
        now_ns = self._clock_ns() if now_ns is None else now_ns
        return reopen_when_due(self, now_ns, self.config.reopen_interval_s)

    # ---- the tick ---------------------------------------------------------------------------

    def poll(self):
        """Read everything waiting, without blocking; return the newest valid sample or None.

        The returned ImuSample is the reader's one preallocated instance, overwritten in place
        by the next poll() that returns it. Never raises: bad bytes are dropped and counted; a
        vanished port sets `lost` and counts `port_lost`."""
        counters = self.counters
        counters.samples_since_last_poll = 0
        if self._port is None:
            return None
        # The drain, inlined (this runs cache-cold once per tick: every call and attribute
        # look-up saved shows).
        try:
            decoder = self._decoder
            best = None
            accepted = 0
            readinto = self._readinto
            inq = self._inq
            while True:
                if decoder.start == decoder.end:     # the usual case: everything consumed
                    decoder.start = decoder.end = 0
                    space = decoder._view
                else:
                    space = decoder.space()
                if readinto is not None:    # the usual case, inlined: a tty descriptor
                    # FIONREAD first: a read that finds the line discipline empty would wait for
                    # the tty layer's pending hand-over (devices/serial_fd); the ioctl never does
                    ioctl(self._fd, FIONREAD, inq, True)
                    if not inq[0]:
                        break
                    n = readinto(space)
                    if n is None:           # EAGAIN: nothing (more) waiting
                        break
                    if n == 0:
                        raise OSError("end of file: the port hung up")
                else:
                    n = self._read_into(space)
                    if n == 0:
                        break
                decoder.end += n
                counters.bytes += n
                next_frame = decoder.next         # the codec owns the fast path
                while decoder.end > decoder.start:
                    fields = next_frame()
                    if fields is None:
                        break
                    seq = fields[1]
                    last = self._last_seq
                    if last >= 0:
                        step = (seq - last) & 0xFFFFFFFF
                        if step == 0 or step >= 0x100000000 - STALE_WINDOW:
                            counters.duplicates += 1
                            continue
                        if step < 0x80000000:
                            if step != 1:
                                counters.seq_gaps += step - 1
                        else:
                            counters.seq_resets += 1
                            self._timestamp_epoch = 0
                            self._last_timestamp_low = 0
                    timestamp_low = fields[2]
                    if timestamp_low < self._last_timestamp_low and \
                            self._last_timestamp_low - timestamp_low > 0x80000000:
                        self._timestamp_epoch += 1
                    self._last_timestamp_low = timestamp_low
                    self._last_seq = seq
                    if fields[9]:
                        counters.flagged += 1
                    accepted += 1
                    best = fields
                if n < len(space):
                    break
            counters.frames = decoder.frames
            # crc_errors and garbage_bytes only change together (a bad CRC discards a byte);
            # resyncs only after garbage: usually none of the three changed.
            if decoder.garbage_bytes != counters.garbage_bytes or \
                    decoder.resyncs != counters.resyncs:
                counters.crc_errors = decoder.crc_errors
                counters.resyncs = decoder.resyncs
                counters.garbage_bytes = decoder.garbage_bytes
            if best is None:
                return None
            counters.samples += accepted
            counters.samples_since_last_poll = accepted
            sample = self._sample
            sample.seq = best[1]
            sample.timestamp_us = (self._timestamp_epoch << 32) | best[2]
            sample.rx_ns = self.last_sample_ns = self._clock_ns()
            _SAMPLE_VALUES.pack_into(sample._storage, 0, best[3], best[4], best[5], best[6],
                                     best[7], best[8])
            if self._axes is not None:
                self._map_axes(sample)
            sample.status = best[9]
            return sample
        except Exception as exc:      # the wall: a device never raises out of poll()
            self._mark_lost(exc)
            return None

    def _read_into(self, space) -> int:
        """Bytes read into `space`; 0 when nothing waits. Raises OSError when the port is gone."""
        if self._readinto is not None:
            n = self._readinto(space)
            if n is None:
                return 0
            if n == 0:
                raise OSError("end of file: the port hung up")
            return n
        if self._socket is not None:
            try:
                n = self._socket.recv_into(space)
            except (BlockingIOError, InterruptedError):
                return 0
            if n == 0:
                raise OSError("the modem closed the socket")
            return n
        data = self._port.read(len(space))       # other URL handlers: their own non-blocking read
        space[:len(data)] = data
        return len(data)

    def _map_axes(self, sample: ImuSample) -> None:
        gyro = sample.gyro_radps
        accel = sample.accel_mps2
        np.dot(self._axes, gyro, out=self._scratch)
        gyro[:] = self._scratch
        np.dot(self._axes, accel, out=self._scratch)
        accel[:] = self._scratch

    def _mark_lost(self, exc: BaseException) -> None:
        self.counters.port_lost += 1
        self.last_error = f"IMU modem port {self.config.port!r} lost: {exc}"
        self.lost = True
        self._next_reopen_ns = self._clock_ns() + int(self.config.reopen_interval_s * 1e9)
        self._release()
