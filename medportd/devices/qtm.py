"""QTM RT client: set-up over TCP, 6D-residual poses over UDP, polled without blocking.

Set-up (`open()`, outside the tick, bounded by `connect_timeout_s` and `reply_timeout_s`): TCP to
QTM's little-endian port, the welcome, `Version` negotiation from the first entry of
`protocol_versions` downward, `GetParameters General 6D` (capture frequency; body index = the
body's position in `The_6D`), then `StreamFrames AllFrames UDP:<port> 6DRes` (or
`FrequencyDivisor:n`). The UDP socket is bound once and kept across reconnections.

In the tick, `poll()` drains the UDP socket without blocking and returns the newest valid pose.
It also looks at the TCP control channel for events, without blocking: every
`TCP_CHECK_EVERY` polls, in a poll that has no new pose (one that has spare time: nothing to
decode), and after `TCP_CHECK_AT_LATEST` polls even in one that has a pose, so that a stream that
never pauses still sees QTM's events within a second at 250 Hz.

A lost TCP link (QTM closed, QTM shutting down, garbage on the stream) is re-established by the
same set-up steps run as a non-blocking state machine from `maintain(now_ns)` (outside the read
phase: the parameters XML is parsed there, never in `poll()`): one connect/send/recv step per
call, never a wait; the host name is resolved once, in `open()`.

Device contract (`medportd.devices.base`): `open()` leaves the client DOWN (reason in
`last_error`) when QTM is absent and `maintain()` keeps trying every reconnect_interval_s;
`open(strict=True)` (the commissioning tools) raises instead. `health()`: CLOSED, STARTING
(set-up in progress, or no pose yet), DOWN (link lost or QTM absent), STALE (no pose for
`stale_s`, or QTM sent No-More-Data: `health_detail()` "NOT_MEASURING"), OK.

Frame acceptance (in arrival order, against the last accepted frame): a higher frame number with
a timestamp not going backwards is accepted (a jump counts the missing frames as `drops`); frame
number 1, or a jump back by more than `RESET_WINDOW_FRAMES`, is a QTM reset (RT from file
looping) and is accepted; any other frame number at or below the last is a duplicate or late
datagram and is dropped; a higher frame number whose timestamp goes backwards is dropped. After
`RESYNC_AFTER_DROPPED` frames dropped in a row the next one is taken as a reset, so that one
datagram with a wild frame number or timestamp (QTM datagrams carry no checksum) cannot lock
the stream out.
"""

from __future__ import annotations

import dataclasses
import errno
import math
import select
import socket
import struct
import time
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from medportd.config import QtmConfig
from medportd.devices import qtm_codec as codec
from medportd.devices.axes import axes_matrix, is_identity
from medportd.devices.base import Device, DeviceHealth
from medportd.rt.clock import as_clock
from medportd.errors import DeviceError, DeviceTimeout, ProtocolError

RESET_WINDOW_FRAMES = 1000      # a frame number this far below the last one is a QTM reset
RESYNC_AFTER_DROPPED = 25       # after this many frames dropped in a row, take the next as a reset
TCP_CHECK_EVERY = 10            # polls between looks at the TCP control channel (25 Hz at 250 Hz),
                                # taken in a poll with no new pose ...
TCP_CHECK_AT_LATEST = 250       # ... or, while poses keep coming, after this many polls (1 s)
_TCP_OVERDUE = TCP_CHECK_EVERY - TCP_CHECK_AT_LATEST    # _polls_to_tcp_check at the latest look
_RESTREAM_EVENTS = (codec.Event.CONNECTED, codec.Event.CAPTURE_STARTED,
                    codec.Event.RT_FROM_FILE_STARTED)
_UDP_BUFFER_BYTES = 65536
_TCP_READ_BYTES = 65536
_STREAMING = 4          # LinkState.STREAMING, as a plain int for the hot path
_CLOSED = 0
_NOT_DATA = codec.Reject.NOT_DATA
_NO_MORE_DATA = int(codec.PacketType.NO_MORE_DATA)


class LinkState(IntEnum):
    """State of the TCP control link (the UDP stream socket stays open throughout)."""
    CLOSED = 0          # not opened, or closed
    DOWN = 1            # lost; a reconnection attempt is due after reconnect_interval_s
    CONNECTING = 2      # non-blocking TCP connect in progress
    NEGOTIATING = 3     # welcome/version/parameters exchange in progress
    STREAMING = 4       # StreamFrames sent; poses flow over UDP


assert LinkState.STREAMING == _STREAMING and LinkState.CLOSED == _CLOSED


@dataclass
class QtmCounters:
    """Everything the client received, accepted and dropped (monotonic counts since open)."""
    datagrams: int = 0          # UDP datagrams received from any address
    frames: int = 0             # frames accepted (tracked or not)
    nan_frames: int = 0         # accepted frames with the body untracked (NaN)
    drops: int = 0              # frames missing from gaps in the accepted frame numbers
    duplicates: int = 0         # datagrams repeating the last accepted frame number (dropped)
    late: int = 0               # datagrams older than the last accepted frame (dropped)
    backwards: int = 0          # newer frame number but older timestamp (dropped)
    resets: int = 0             # QTM frame-number resets (frame 1 or a large jump back)
    rejected: int = 0           # datagrams that failed decoding (see last_reject)
    last_reject: int = 0        # the codec.Reject of the latest rejected datagram
    foreign: int = 0            # datagrams from an address other than the QTM host (dropped)
    no_more_data: int = 0       # No-More-Data packets (QTM not measuring)
    events: int = 0             # event packets received on TCP
    last_event: int = 0         # id of the latest event (codec.Event), 0 before any
    restreams: int = 0          # StreamFrames re-sent after an event that needs it
    tcp_errors: int = 0         # error packets received while streaming
    link_losses: int = 0        # times the TCP link was lost
    qtm_shutdowns: int = 0      # "QTM shutting down" events
    reconnects: int = 0         # successful set-ups after a link loss
    connect_failures: int = 0   # failed set-up attempts after a link loss

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


_POSE_VALUES = struct.Struct("=12d")    # position (m), rotation row-major: native float64
_NAN12 = (math.nan,) * 12
_pack_pose = _POSE_VALUES.pack_into
_isfinite = math.isfinite


class QtmPose:
    """One 6D pose of the configured body, SI units, world = QTM frame (axis-mapped per
    config). The client owns one instance and overwrites it in place on every poll() that
    returns it: copy what you need to keep.

    frame         QTM frame number (int)
    timestamp_us  QTM's capture timestamp, microseconds of QTM's clock (int)
    rx_ns         host CLOCK_MONOTONIC (or the client's clock) when the datagram was read (int)
    tracked       False when QTM reports the body untracked: position and rotation are NaN
    position_m    (3,) body origin in the world frame, metres
    rotation      (3, 3) R_world<-body (columns: body x, y, z axes in world coordinates)
    residual_mm   QTM's 6D residual, millimetres (NaN when untracked)
    """
    __slots__ = ("frame", "timestamp_us", "rx_ns", "tracked", "position_m", "rotation",
                 "residual_mm", "_storage")

    def __init__(self):
        self.frame = 0
        self.timestamp_us = 0
        self.rx_ns = 0
        self.tracked = False
        # Both arrays view one buffer, so a single struct.pack_into fills them (the cheapest
        # way to write 12 floats from Python); they are ordinary C-contiguous float64 arrays.
        self._storage = bytearray(12 * 8)
        self.position_m = np.frombuffer(self._storage, dtype=np.float64, count=3)
        self.rotation = np.frombuffer(self._storage, dtype=np.float64, count=9,
                                      offset=24).reshape(3, 3)
        _POSE_VALUES.pack_into(self._storage, 0, *_NAN12)
        self.residual_mm = math.nan


class QtmClient(Device):
    """The QTM device. `open()` sets up (blocking, bounded); `poll()` runs in the tick;
    `maintain()` reconnects outside it.

    `clock`: an object with now_ns() (medportd.rt.clock; default CLOCK_MONOTONIC); `clock_ns`:
    the deprecated callable form."""

    name = "qtm"

    def __init__(self, config: QtmConfig, clock=None, *, clock_ns=None):
        self.config = config
        self.counters = QtmCounters()
        self.state = LinkState.CLOSED
        self.frequency_hz: float | None = None     # QTM's capture frequency (from General)
        self.body_index = -1
        self.body_names: list[str] = []
        self.protocol_version: str | None = None
        self.last_error: str | None = None
        self.last_sample_ns = 0
        self.measuring = True         # False after No-More-Data until the next accepted frame
        self._failure: DeviceError | None = None
        self.clock = as_clock(clock, clock_ns)
        self._clock_ns = self.clock.now_ns
        self._stale_ns = int(config.stale_s * 1e9)
        self._pose = QtmPose()
        self._world = None if is_identity(config.world_axes) else axes_matrix(config.world_axes)
        self._body_t = None if is_identity(config.body_axes) else axes_matrix(config.body_axes).T
        if self._world is not None or self._body_t is not None:
            self._world = np.eye(3) if self._world is None else self._world
            self._body_t = np.eye(3) if self._body_t is None else self._body_t
        self._scratch_position = np.zeros(3)
        self._scratch_rotation = np.zeros((3, 3))
        self._scratch_product = np.zeros((3, 3))
        self._udp_buffer = bytearray(_UDP_BUFFER_BYTES)
        self._udp_view = memoryview(self._udp_buffer)
        self._udp: socket.socket | None = None
        self._tcp: socket.socket | None = None
        self._udp_fd = -1
        self._tcp_fd = -1                   # registered with _tcp_poller while STREAMING
        self._tcp_poller = select.poll()
        self._udp_poller = select.poll()
        self._udp_more = self._udp_poller.poll      # poll(0): does another datagram wait?
        self._recvfrom_into = None                  # the UDP socket's, while it is open
        self._polls_to_tcp_check = TCP_CHECK_EVERY
        self._decoder = codec.PoseDecoder()     # rebuilt with the parameters (_set_body)
        self._stream = codec.PacketStream()
        self._host_ip: str | None = None
        self._udp_port = 0
        self._last_frame = -1
        self._last_timestamp_us = 0
        self._dropped_streak = 0          # consecutive frames dropped as duplicate/late/backwards
        self._deadline_ns = 0
        self._next_attempt_ns = 0
        self._expect = ""                 # "version" | "parameters" while NEGOTIATING
        self._version_index = 0
        self._reconnecting = False

    # ---- set-up -----------------------------------------------------------------------------

    def open(self, strict: bool = False) -> None:
        """Connect and start the UDP stream. Blocks at most connect_timeout_s plus
        reply_timeout_s per reply.

        QTM absent, silent or answering something else: the client stays DOWN (the reason in
        `last_error`) and maintain() tries again every reconnect_interval_s. Always raised, as
        a retry cannot fix them: DeviceError for an unresolvable host, a UDP port that cannot
        be bound, or a body QTM does not define. With `strict` (the commissioning tools) every
        failure raises: DeviceError (cannot connect), DeviceTimeout (no reply in time) or
        ProtocolError (QTM answered something else), and the client is closed."""
        if self.state != LinkState.CLOSED:
            return
        cfg = self.config
        try:
            infos = socket.getaddrinfo(cfg.host, cfg.port, socket.AF_INET, socket.SOCK_STREAM)
        except socket.gaierror as exc:
            raise DeviceError(f"QTM host {cfg.host!r} does not resolve ({exc.strerror}); set "
                              "devices.qtm.host") from None
        self._host_ip = infos[0][4][0]
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, cfg.udp_rcvbuf_bytes)
            udp.bind((cfg.udp_bind_address, cfg.udp_port))
        except OSError as exc:
            udp.close()
            raise DeviceError(f"cannot bind the QTM UDP stream socket to "
                              f"{cfg.udp_bind_address}:{cfg.udp_port} ({exc.strerror}); set "
                              "devices.qtm.udp_port / udp_bind_address") from None
        udp.setblocking(False)
        self._udp = udp
        self._udp_fd = udp.fileno()
        self._udp_poller.register(self._udp_fd, select.POLLIN)
        self._recvfrom_into = udp.recvfrom_into
        self._udp_port = udp.getsockname()[1]
        self.state = LinkState.DOWN
        self._next_attempt_ns = 0
        while True:
            now = time.monotonic_ns()       # set-up runs in real time, whatever the tick clock
            self._advance(now)
            if self.state == LinkState.STREAMING:
                return
            if self.state == LinkState.DOWN:
                failure = self._failure
                if not strict and not getattr(failure, "config_error", False):
                    self._reconnecting = True
                    self._next_attempt_ns = self._clock_ns() + int(
                        cfg.reconnect_interval_s * 1e9)
                    return
                self.close()
                raise failure
            wait_s = max(0.0, (self._deadline_ns - time.monotonic_ns()) / 1e9)
            if self.state == LinkState.CONNECTING:
                select.select([], [self._tcp], [], min(wait_s, 0.05))
            else:
                select.select([self._tcp], [], [], min(wait_s, 0.05))

    @property
    def udp_port(self) -> int:
        """The local UDP port QTM streams to (valid after open())."""
        return self._udp_port

    def fileno(self) -> int:
        """The UDP stream socket, for the loop's select()."""
        return self._udp.fileno() if self._udp is not None else -1

    def close(self) -> None:
        """Stop the stream (best effort) and close both sockets. Idempotent."""
        if self._tcp is not None:
            if self.state == LinkState.STREAMING:
                try:
                    self._tcp.send(codec.pack_command("StreamFrames Stop"))
                except OSError:
                    pass
            self._unwatch_tcp()
            self._tcp.close()
            self._tcp = None
        if self._udp is not None:
            self._udp_poller.unregister(self._udp_fd)
            self._recvfrom_into = None
            self._udp.close()
            self._udp = None
            self._udp_fd = -1
        self.state = LinkState.CLOSED
        self._reconnecting = False

    def maintain(self, now_ns: int) -> None:
        """Outside the read phase: one non-blocking step of the set-up state machine when the
        TCP link is not streaming (reconnect after a loss, re-read the parameters after a
        camera-settings change). Never raises, never waits."""
        if self.state != _STREAMING and self.state != _CLOSED:
            try:
                self._advance(now_ns)
            except Exception as exc:          # the wall: never out of maintain()
                self._fail(DeviceError(f"QTM set-up step failed: {exc}"), now_ns)

    def health(self) -> DeviceHealth:
        state = self.state
        if state == _STREAMING:
            if not self.last_sample_ns:
                return DeviceHealth.STARTING
            if not self.measuring or self._clock_ns() - self.last_sample_ns > self._stale_ns:
                return DeviceHealth.STALE
            return DeviceHealth.OK
        if state == _CLOSED:
            return DeviceHealth.CLOSED
        if state == LinkState.DOWN or self._reconnecting:
            return DeviceHealth.DOWN
        return DeviceHealth.STARTING

    def health_detail(self) -> str:
        """The link state (LinkState name), or NOT_MEASURING while streaming when QTM said
        No-More-Data after the last accepted frame."""
        if self.state == _STREAMING and not self.measuring:
            return "NOT_MEASURING"
        return LinkState(self.state).name

    # ---- the tick ---------------------------------------------------------------------------

    def poll(self):
        """Drain UDP (and, when a look is due, the TCP control channel: see the module
        docstring) without blocking; return the newest valid pose or None.

        The returned QtmPose is the client's one preallocated instance, overwritten in place by
        the next poll() that returns it. Never raises: malformed, foreign, duplicate, late and
        backwards datagrams are dropped and counted in `counters`."""
        try:
            recvfrom_into = self._recvfrom_into
            if recvfrom_into is None:
                return None
            if self.state == _STREAMING:
                self._polls_to_tcp_check -= 1
                if self._polls_to_tcp_check <= _TCP_OVERDUE:
                    self._check_tcp()
            buf = self._udp_buffer
            try:
                n, address = recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                if self._polls_to_tcp_check <= 0 and self.state == _STREAMING:
                    self._check_tcp()
                return None
            # The drain, inlined (this runs cache-cold once per tick: every call and attribute
            # look-up saved shows). Each datagram is decoded by the codec's PoseDecoder (its
            # fast path: QTM's usual datagram in one unpack; any other layout through
            # codec.decode_pose), which returns the same record layout either way.
            counters = self.counters
            decoder = self._decoder
            decode = decoder.decode
            best = None
            while True:
                counters.datagrams += 1
                if address[0] != self._host_ip:
                    counters.foreign += 1
                else:
                    fields = decode(buf, n)
                    if fields is None:
                        reject = decoder.reject
                        if reject == _NOT_DATA and n == 8 and buf[4] == _NO_MORE_DATA:
                            counters.no_more_data += 1
                            self.measuring = False
                        else:
                            counters.rejected += 1
                            counters.last_reject = reject
                    else:
                        timestamp_us = fields[2]
                        frame = fields[3]
                        if frame == self._last_frame + 1 and \
                                timestamp_us >= self._last_timestamp_us:
                            self._last_frame = frame        # the usual case, inlined
                            self._last_timestamp_us = timestamp_us
                            self._dropped_streak = 0
                            counters.frames += 1
                            if best is not None:
                                self._superseded(best)
                            best = fields
                        elif self._accept(frame, timestamp_us):
                            if best is not None:
                                self._superseded(best)
                            best = fields
                # poll(0) says when to stop: cheaper than a would-block exception.
                if not self._udp_more(0):
                    break
                try:
                    n, address = recvfrom_into(buf)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break      # e.g. ECONNREFUSED echoed from an ICMP error: nothing to read
            best_rx = self._clock_ns()
            if best is None:
                if self._polls_to_tcp_check <= 0 and self.state == _STREAMING:
                    self._check_tcp()
                return None
            pose = self._pose
            pose.frame = best[3]
            pose.timestamp_us = best[2]
            pose.rx_ns = best_rx
            self.last_sample_ns = best_rx
            self.measuring = True
            # best[8:21]: x, y, z (mm), the 9 column-major matrix entries, the residual (mm).
            if _isfinite(best[8] + best[9] + best[10] + best[11] + best[12] + best[13]
                             + best[14] + best[15] + best[16] + best[17] + best[18] + best[19]):
                pose.tracked = True
                # R[row][col] = wire[3 * col + row]: the wire is column-major.
                _pack_pose(pose._storage, 0, best[8] * 1e-3, best[9] * 1e-3, best[10] * 1e-3,
                           best[11], best[14], best[17], best[12], best[15], best[18], best[13],
                           best[16], best[19])
                if self._world is not None:
                    self._map_axes(pose)
                pose.residual_mm = best[20]
            else:
                counters.nan_frames += 1
                pose.tracked = False
                _POSE_VALUES.pack_into(pose._storage, 0, *_NAN12)
                pose.residual_mm = math.nan
            return pose
        except Exception:       # the wall: a device never raises out of poll()
            self.counters.rejected += 1
            return None

    def _superseded(self, fields) -> None:
        """An accepted frame a newer one in the same poll replaced: still counted as untracked
        when it was (nan_frames counts every accepted frame with the body untracked)."""
        if not _isfinite(sum(fields[8:20])):
            self.counters.nan_frames += 1

    def _check_tcp(self) -> None:
        """The look at the TCP control channel: service it if anything waits."""
        self._polls_to_tcp_check = TCP_CHECK_EVERY
        if self._tcp_poller.poll(0):
            self._service_tcp()

    def _set_body(self, body_names: list[str], body_index: int) -> None:
        """Take the 6D parameters: the codec's decoder for this body and body count."""
        self.body_names = body_names
        self.body_index = body_index
        self._decoder = codec.PoseDecoder(body_index, len(body_names))

    def _accept(self, frame: int, timestamp_us: int) -> bool:
        """The frame-acceptance rules of the module docstring; counts what it drops."""
        counters = self.counters
        last = self._last_frame
        if last >= 0:
            if frame == 1 and last != 1 or last - frame > RESET_WINDOW_FRAMES \
                    or self._dropped_streak >= RESYNC_AFTER_DROPPED:
                counters.resets += 1
            elif frame <= last or timestamp_us < self._last_timestamp_us:
                if frame == last:
                    counters.duplicates += 1
                elif frame < last:
                    counters.late += 1
                else:
                    counters.backwards += 1
                self._dropped_streak += 1
                return False
            elif frame > last + 1:
                counters.drops += frame - last - 1
        self._dropped_streak = 0
        self._last_frame = frame
        self._last_timestamp_us = timestamp_us
        counters.frames += 1
        return True

    def _map_axes(self, pose: QtmPose) -> None:
        # world = A qtm; R_world<-body = A R_qtm<-qbody B^T (body = B qbody)
        np.dot(self._world, pose.position_m, out=self._scratch_position)
        pose.position_m[:] = self._scratch_position
        np.dot(self._world, pose.rotation, out=self._scratch_product)
        np.dot(self._scratch_product, self._body_t, out=pose.rotation)

    # ---- TCP control channel ----------------------------------------------------------------

    def _read_tcp(self) -> bool:
        """Read what is waiting on TCP into the packet stream. False if the link is gone."""
        try:
            data = self._tcp.recv(_TCP_READ_BYTES)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError:
            return False
        if not data:
            return False
        self._stream.feed(data)
        return True

    def _service_tcp(self) -> None:
        if not self._read_tcp():
            self._link_lost()
            return
        counters = self.counters
        for packet_type, packet in self._stream.packets():
            if packet_type == codec.PacketType.EVENT:
                event = codec.packet_event(packet)
                counters.events += 1
                counters.last_event = event or 0
                if event in _RESTREAM_EVENTS:
                    counters.restreams += 1
                    self._send(self._stream_command())
                elif event == codec.Event.CAMERA_SETTINGS_CHANGED:
                    # Bodies may have been redefined: read the parameters again, then restream.
                    self._send(codec.pack_command("GetParameters General 6D"))
                    if self._tcp is None:
                        return
                    self._unwatch_tcp()
                    self.state = LinkState.NEGOTIATING
                    self._expect = "parameters"
                    self._deadline_ns = self._clock_ns() + int(self.config.reply_timeout_s * 1e9)
                elif event == codec.Event.QTM_SHUTTING_DOWN:
                    counters.qtm_shutdowns += 1
                    self._link_lost()
                    return
            elif packet_type == codec.PacketType.ERROR:
                counters.tcp_errors += 1
            elif packet_type == codec.PacketType.NO_MORE_DATA:
                counters.no_more_data += 1
                self.measuring = False
        if self._stream.corrupt:
            self._link_lost()

    def _send(self, packet: bytes) -> None:
        if self._tcp is None:
            return
        try:
            sent = self._tcp.send(packet)
        except OSError:
            sent = -1
        if sent != len(packet):
            if self.state == LinkState.STREAMING:
                self._link_lost()
            else:
                cfg = self.config
                self._fail(DeviceError(f"QTM at {cfg.host}:{cfg.port}: the connection failed "
                                       "during set-up"), self._clock_ns())

    def _stream_command(self) -> bytes:
        divisor = self.config.frequency_divisor
        rate = "AllFrames" if divisor == 1 else f"FrequencyDivisor:{divisor}"
        return codec.pack_command(f"StreamFrames {rate} UDP:{self._udp_port} 6DRes")

    def _watch_tcp(self) -> None:
        self._tcp_fd = self._tcp.fileno()
        self._tcp_poller.register(self._tcp_fd, select.POLLIN)

    def _unwatch_tcp(self) -> None:
        if self._tcp_fd >= 0:
            self._tcp_poller.unregister(self._tcp_fd)
            self._tcp_fd = -1

    def _link_lost(self) -> None:
        self._unwatch_tcp()
        if self._tcp is not None:
            self._tcp.close()
            self._tcp = None
        self.counters.link_losses += 1
        self.last_error = f"QTM at {self.config.host}:{self.config.port}: the TCP link was lost"
        self._reconnecting = True
        self.state = LinkState.DOWN
        self._next_attempt_ns = self._clock_ns() + int(self.config.reconnect_interval_s * 1e9)

    def _fail(self, failure: DeviceError, now_ns: int) -> None:
        self._unwatch_tcp()
        if self._tcp is not None:
            self._tcp.close()
            self._tcp = None
        self._failure = failure
        self.last_error = str(failure)
        if self._reconnecting:
            self.counters.connect_failures += 1
        self.state = LinkState.DOWN
        self._next_attempt_ns = now_ns + int(self.config.reconnect_interval_s * 1e9)

    def _advance(self, now_ns: int) -> None:
        """One non-blocking step of the set-up state machine."""
        cfg = self.config
        where = f"QTM at {cfg.host}:{cfg.port}"
        if self.state == LinkState.DOWN:
            if now_ns < self._next_attempt_ns:
                return
            tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            tcp.setblocking(False)
            tcp.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            code = tcp.connect_ex((self._host_ip, cfg.port))
            self._tcp = tcp
            self._stream.clear()
            if code not in (0, errno.EINPROGRESS):
                self._fail(DeviceError(f"cannot connect to {where} ({errno.errorcode.get(code, code)}): "
                                       "is QTM running with RT output enabled? check "
                                       "devices.qtm.host/port"), now_ns)
                return
            self.state = LinkState.CONNECTING
            self._deadline_ns = now_ns + int(cfg.connect_timeout_s * 1e9)
            return
        if self.state == LinkState.CONNECTING:
            _, writable, _ = select.select([], [self._tcp], [], 0)
            if not writable:
                if now_ns >= self._deadline_ns:
                    self._fail(DeviceTimeout(f"no TCP connection to {where} within "
                                             f"{cfg.connect_timeout_s} s (devices.qtm."
                                             "connect_timeout_s)"), now_ns)
                return
            code = self._tcp.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if code:
                self._fail(DeviceError(f"cannot connect to {where} "
                                       f"({errno.errorcode.get(code, code)}): is QTM running "
                                       "with RT output enabled? check devices.qtm.host/port"),
                           now_ns)
                return
            self._version_index = 0
            self._send_version(now_ns)
            return
        if self.state == LinkState.NEGOTIATING:
            if not self._read_tcp():
                self._fail(DeviceError(f"{where} closed the connection during set-up"), now_ns)
                return
            for packet_type, packet in self._stream.packets():
                if self.state != LinkState.NEGOTIATING:
                    return
                self._negotiate(packet_type, packet, now_ns)
            if self._stream.corrupt:
                self._fail(ProtocolError(f"{where} sent a packet with an invalid size field"),
                           now_ns)
            elif self.state == LinkState.NEGOTIATING and now_ns >= self._deadline_ns:
                self._fail(DeviceTimeout(f"{where} did not answer {self._expect!r} within "
                                         f"{cfg.reply_timeout_s} s (devices.qtm."
                                         "reply_timeout_s)"), now_ns)

    def _send_version(self, now_ns: int) -> None:
        version = self.config.protocol_versions[self._version_index]
        self.state = LinkState.NEGOTIATING
        self._expect = "version"
        self._deadline_ns = now_ns + int(self.config.reply_timeout_s * 1e9)
        self._send(codec.pack_command(f"Version {version}"))

    def _negotiate(self, packet_type: int, packet: bytes, now_ns: int) -> None:
        cfg = self.config
        where = f"QTM at {cfg.host}:{cfg.port}"
        if packet_type == codec.PacketType.EVENT:
            self.counters.events += 1
            self.counters.last_event = codec.packet_event(packet) or 0
            return
        if packet_type == codec.PacketType.COMMAND and codec.packet_text(packet) == \
                codec.WELCOME_TEXT:
            return
        if packet_type not in (codec.PacketType.COMMAND, codec.PacketType.ERROR,
                               codec.PacketType.XML):
            return            # stray data / no-more-data from an earlier stream
        text = codec.packet_text(packet)
        if self._expect == "version":
            if packet_type == codec.PacketType.COMMAND and text.startswith("Version set to"):
                self.protocol_version = cfg.protocol_versions[self._version_index]
                self._expect = "parameters"
                self._deadline_ns = now_ns + int(cfg.reply_timeout_s * 1e9)
                self._send(codec.pack_command("GetParameters General 6D"))
                return
            self._version_index += 1
            if self._version_index < len(cfg.protocol_versions):
                self._send_version(now_ns)
                return
            self._fail(ProtocolError(f"{where} accepts none of the protocol versions "
                                     f"{', '.join(cfg.protocol_versions)} (last reply: {text!r}); "
                                     "set devices.qtm.protocol_versions"), now_ns)
            return
        if self._expect == "parameters":
            if packet_type != codec.PacketType.XML:
                self._fail(ProtocolError(f"{where} answered GetParameters with {text!r}"), now_ns)
                return
            try:
                parameters = codec.parse_parameters(text)
            except ProtocolError as exc:
                self._fail(exc, now_ns)
                return
            if cfg.body not in parameters.body_names:
                error = DeviceError(f"{where} defines no 6D body {cfg.body!r} (bodies: "
                                    f"{', '.join(parameters.body_names) or 'none'}); set "
                                    "devices.qtm.body")
                error.config_error = True         # open() raises it: a retry cannot fix it
                self._fail(error, now_ns)
                return
            self._set_body(parameters.body_names, parameters.body_names.index(cfg.body))
            self.frequency_hz = parameters.frequency_hz
            self._send(self._stream_command())
            if self._tcp is None:
                return
            if self._reconnecting:
                self.counters.reconnects += 1
                self._reconnecting = False
            self._watch_tcp()
            self.state = LinkState.STREAMING
