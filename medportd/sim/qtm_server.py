"""QTM RT server simulator: speaks the RT protocol (little-endian port) well enough for the
official Python SDK (`qtm_rt`) and for medportd's client, over real TCP and UDP sockets.

Implements: the welcome, `Version`, `QTMVersion`, `ByteOrder`, `GetState` (an event packet),
`GetParameters` (General, 3D, 6D XML shaped for protocol >= 1.21), `GetCurrentFrame`,
`StreamFrames` over TCP and UDP (`AllFrames`, `Frequency:n`, `FrequencyDivisor:n`,
`UDP[:addr]:port`; components 6D, 6DRes, 6DEuler, 6DEulerRes, Timecode and empty 3D
components), `StreamFrames Stop`, `TakeControl`/`ReleaseControl`/`New`/`Close`/`Start`/`Stop`/
`Trig`, events pushed to every client, `Parse Error` for anything else. Every string reply is
NUL-terminated; exactly one reply per reply-expecting command, in order.

Frames come from a truth source (`truth(t_s) -> AircraftTruth`, `StillAircraft` by default):
the first defined body follows it with the paper's noise (σ 5 mm position, 5e-5 rad rotation),
other bodies are untracked (NaN). Frame k (k = 1, 2, ...) is captured at t = k / f and leaves
the simulator `latency_s` later (QTM's capture-to-datagram latency: Qualisys reports under 6 ms at
160 Hz; 6-7 ms were measured at 200 Hz), the UDP faults below on top. Its QTM timestamp is QTM's
own clock at capture, in microseconds: `clock_offset_s + (k / f) * (1 + clock_drift_ppm * 1e-6)`
(the offset: QTM's clock started that long before the simulation's t = 0; both the timestamp and
the frame number restart at a frame-number reset). The receiving side cannot see the latency in
the timestamp: it is a different clock (medportd.estimation.sample_age). Scripted faults
(`QtmFaults`): outliers, detection gaps (NaN), and on UDP only: dropped, duplicated and reordered
datagrams, send jitter; frame-number resets.

Time: with `realtime=True` a service thread captures frames against CLOCK_MONOTONIC. With
`realtime=False` frames are produced only by `step_to(t_s)`, called by a lockstep driver (the
simulated world with a virtual clock): every frame captured at t <= t_s is captured, and every
frame whose emission time t + latency_s <= t_s is sent; loopback UDP and TCP deliver
synchronously, so a client polled right after `step_to` sees the frames. Commands are always
served by the service thread. `close()` (or `stop()`, the same call: `sim.simulator`) is idempotent.

Run it: `python -m medportd.sim.qtm_server --port 22223 [--seconds N] [fault options]`.
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import select
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from medportd.devices import qtm_codec as codec
from medportd.sim.truth import StillAircraft
from medportd.sim.run import run_until_stopped
from medportd.sim.simulator import Simulator

SIM_QTM_VERSION = "QTM Version is 2024.2 (build 19876)"
MAX_CLIENTS = 10
MAX_PENDING_TCP_BYTES = 4 << 20
_SUPPORTED_COMPONENTS = {"6d", "6dres", "6deuler", "6deulerres", "timecode", "3d", "3dres",
                         "3dnolabels", "3dnolabelsres"}
_PARAMETER_GROUPS = {"all", "general", "3d", "6d", "analog", "force", "gazevector",
                     "eyetracker", "image", "skeleton", "skeleton:global", "calibration"}


@dataclass
class QtmFaults:
    """Scripted faults. Probabilities are per frame (UDP faults: per datagram)."""
    outlier_probability: float = 0.0
    outlier_m: float = 0.1
    gap_probability: float = 0.0
    gap_s: float = 0.1
    gap_s_range: tuple[float, float] | None = None   # gap length uniform in it instead of gap_s
    gaps: list[tuple[float, float]] = field(default_factory=list)   # NaN in [t0, t1) (sim s)
    drop_probability: float = 0.0
    duplicate_probability: float = 0.0
    reorder_probability: float = 0.0
    jitter_s: float = 0.0
    reset_period_s: float = 0.0
    resets_at_s: list[float] = field(default_factory=list)          # frame number -> 1 here

    @classmethod
    def from_config(cls, cfg) -> "QtmFaults":
        return cls(outlier_probability=cfg.outlier_probability, outlier_m=cfg.outlier_m,
                   gap_probability=cfg.gap_probability, gap_s=cfg.gap_s,
                   gap_s_range=cfg.gap_s_range,
                   drop_probability=cfg.drop_probability,
                   duplicate_probability=cfg.duplicate_probability,
                   reorder_probability=cfg.reorder_probability, jitter_s=cfg.jitter_s,
                   reset_period_s=cfg.reset_period_s)


@dataclass
class SentFrame:
    """What the simulator captured for one frame (wire units), for tests to compare against."""
    frame: int
    timestamp_us: int
    bodies: list[codec.Body6D | None]


@dataclass
class _Stream:
    mode: str                    # "allframes" | "frequency" | "divisor"
    value: float
    components: tuple[str, ...]
    udp_target: tuple[str, int] | None
    held: bytes | None = None    # a datagram held back for reordering


class _Client:
    def __init__(self, sock: socket.socket, address):
        self.sock = sock
        self.address = address
        self.stream_in = codec.PacketStream()
        self.out = bytearray()
        self.stream: _Stream | None = None
        self.version = "1.1"
        self.pending_current: list[tuple[str, ...]] = []
        self.closed = False


def rotation_to_qualisys_euler_deg(rotation: np.ndarray) -> tuple[float, float, float]:
    """QTM's default Euler output ("Qualisys standard": R = Rx(roll) Ry(pitch) Rz(yaw)),
    degrees, in the order roll, pitch, yaw."""
    pitch = math.asin(max(-1.0, min(1.0, rotation[0, 2])))
    roll = math.atan2(-rotation[1, 2], rotation[2, 2])
    yaw = math.atan2(-rotation[0, 1], rotation[0, 0])
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def _small_rotation(rotation_vector: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotation_vector))
    if angle < 1e-15:
        return np.eye(3)
    k = rotation_vector / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _version_tuple(text: str) -> tuple[int, int] | None:
    major, _, minor = text.partition(".")
    if not (major.isdigit() and minor.isdigit()):
        return None
    return int(major), int(minor)


class QtmServer(Simulator):
    """A QTM RT server on (host, port). Use `start()`/`close()` (or a `with` block)."""

    def __init__(self, truth=None, *, host: str = "127.0.0.1", port: int = 22223,
                 bodies=("aircraft",), frequency_hz: float = 250.0,
                 position_sigma_m: float = 5e-3, rotation_sigma_rad: float = 5e-5,
                 faults: QtmFaults | None = None, seed: int = 1, realtime: bool = True,
                 max_version: str = "1.25", history: int = 1000, latency_s: float = 0.0,
                 clock_offset_s: float = 0.0, clock_drift_ppm: float = 0.0):
        self.truth = truth if truth is not None else StillAircraft()
        self.host = host
        self.port = port
        self.bodies = tuple(bodies)
        self.frequency_hz = float(frequency_hz)
        self.position_sigma_m = position_sigma_m
        self.rotation_sigma_rad = rotation_sigma_rad
        self.faults = faults or QtmFaults()
        self.realtime = realtime
        if not (latency_s >= 0.0 and clock_offset_s >= 0.0 and math.isfinite(clock_drift_ppm)):
            raise ValueError("latency_s and clock_offset_s must be >= 0, clock_drift_ppm finite")
        self.latency_s = float(latency_s)
        self.clock_offset_s = float(clock_offset_s)
        self.clock_drift_ppm = float(clock_drift_ppm)
        self._clock_rate = 1.0 + self.clock_drift_ppm * 1e-6
        self._in_flight: deque[tuple[float, int, SentFrame]] = deque()   # (emit_s, k, frame)
        self.max_version = _version_tuple(max_version)
        self.history: deque[SentFrame] = deque(maxlen=history)
        self.measuring = True
        self.state_event = codec.Event.CONNECTED
        self.datagrams_sent = 0        # UDP datagrams sent (duplicates included)
        self.datagrams_dropped = 0     # UDP datagrams not sent (drop fault, or send failed)
        self.datagrams_duplicated = 0  # UDP datagrams sent a second time
        self.datagrams_reordered = 0   # UDP datagrams sent after their successor
        self.frames_captured = 0
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        self._clients: list[_Client] = []
        self._listener: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._running = False
        self._wake_r, self._wake_w = -1, -1
        self._capture_index = 0          # frames captured since start (k)
        self._frame_base = 0             # k of the last reset (frame number = k - base)
        self._next_reset_s = self.faults.reset_period_s or math.inf
        self._scripted_resets = sorted(self.faults.resets_at_s)
        self._gap_until_s = -math.inf
        self._schedule: list[tuple[float, int, tuple[str, int], bytes]] = []
        self._schedule_seq = 0
        self._sim_time_s = 0.0
        self._last_frame: SentFrame | None = None

    @classmethod
    def from_config(cls, cfg, truth=None, *, seed: int = 1, realtime: bool = True, **kwargs):
        """Build from a `SimQtmConfig` (config.sim.qtm)."""
        options = dict(host=cfg.host, port=cfg.port, bodies=cfg.bodies,
                       frequency_hz=cfg.frequency_hz, position_sigma_m=cfg.position_sigma_m,
                       rotation_sigma_rad=cfg.rotation_sigma_rad,
                       faults=QtmFaults.from_config(cfg), seed=seed, realtime=realtime,
                       latency_s=cfg.latency_s, clock_offset_s=cfg.clock_offset_s,
                       clock_drift_ppm=cfg.clock_drift_ppm)
        options.update(kwargs)
        return cls(truth, **options)

    # ---- lifecycle --------------------------------------------------------------------------

    def start(self) -> "QtmServer":
        listener = socket.create_server((self.host, self.port), backlog=16)
        listener.setblocking(False)
        self._listener = listener
        self.port = listener.getsockname()[1]
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind((self.host, 0))
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._mark_started()
        self._running = True
        self._thread = threading.Thread(target=self._serve, name="qtm-sim", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and close every socket. Idempotent."""
        if not self._running:
            return
        self._running = False
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=5)
        with self._lock:
            for client in self._clients:
                client.sock.close()
            self._clients.clear()
        for sock in (self._listener, self._udp):
            if sock is not None:
                sock.close()
        self._listener = self._udp = None
        for fd in (self._wake_r, self._wake_w):
            if fd >= 0:
                os.close(fd)
        self._wake_r = self._wake_w = -1

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    @property
    def udp_source(self) -> tuple[str, int]:
        """The address the UDP datagrams come from."""
        return self._udp.getsockname()

    @property
    def client_count(self) -> int:
        with self._lock:
            return len(self._clients)

    @property
    def streaming_count(self) -> int:
        """Clients with an active StreamFrames."""
        with self._lock:
            return sum(1 for c in self._clients if c.stream is not None)

    def commands_pending(self) -> bool:
        """True while a client's command (or connection) waits to be served or a reply waits
        to be sent: a lockstep driver waits for False so that every command is answered before
        the next tick, whatever the service thread's timing."""
        with self._lock:
            socks = [c.sock for c in self._clients if not c.closed]
            if any(c.out for c in self._clients):
                return True
            if self._listener is None:
                return False
            try:
                readable, _, _ = select.select([self._listener, *socks], [], [], 0)
            except (OSError, ValueError):
                return False
            return bool(readable)

    # ---- simulated time ---------------------------------------------------------------------

    def step_to(self, t_s: float) -> None:
        """Capture every frame due up to simulated time t_s [s], emit every frame captured at
        least `latency_s` before t_s, and send every datagram due by then (lockstep mode; with
        realtime=True the service thread does this itself)."""
        with self._lock:
            self._sim_time_s = max(self._sim_time_s, t_s)
            while (self._capture_index + 1) / self.frequency_hz <= t_s + 1e-12:
                self._capture_index += 1
                self._capture(self._capture_index)
            in_flight = self._in_flight
            while in_flight and in_flight[0][0] <= t_s + 1e-12:
                emit_s, k, sent = in_flight.popleft()
                self._emit(sent, k, emit_s)
            self._flush_schedule(t_s)

    def push_event(self, event: int) -> None:
        """Send an event packet to every client (a QTM state change)."""
        with self._lock:
            if event in (codec.Event.CONNECTED, codec.Event.CAPTURE_STARTED,
                         codec.Event.RT_FROM_FILE_STARTED, codec.Event.CONNECTION_CLOSED,
                         codec.Event.CAPTURE_STOPPED, codec.Event.RT_FROM_FILE_STOPPED):
                self.state_event = codec.Event(event)
            for client in list(self._clients):
                self._queue(client, codec.pack_event(event))

    def set_measuring(self, measuring: bool) -> None:
        """Start or stop producing frames. Stopping sends No-More-Data to streaming clients
        (streams stay armed, as in QTM)."""
        with self._lock:
            if measuring == self.measuring:
                return
            self.measuring = measuring
            self.push_event(codec.Event.CAPTURE_STARTED if measuring
                            else codec.Event.CAPTURE_STOPPED)
            if not measuring:
                # Frames still in flight are not sent after No-More-Data (a client takes
                # No-More-Data for "not measuring").
                self._in_flight.clear()
                for client in list(self._clients):
                    if client.stream is not None:
                        self._send_no_more_data(client)

    def shut_down_qtm(self) -> None:
        """Announce 'QTM shutting down' and drop every client (the listener stays open)."""
        with self._lock:
            for client in list(self._clients):
                self._queue(client, codec.pack_event(codec.Event.QTM_SHUTTING_DOWN))
                self._flush(client)
                self._drop(client)

    def inject_datagram(self, datagram: bytes, target: tuple[str, int] | None = None) -> None:
        """Send raw bytes from the simulator's UDP socket (a scripted fault), to `target` or to
        every UDP stream's target."""
        with self._lock:
            targets = [target] if target else [c.stream.udp_target for c in self._clients
                                               if c.stream and c.stream.udp_target]
            for address in targets:
                self._udp.sendto(datagram, address)

    def drop_clients(self) -> None:
        """Close every client connection without a word (a network failure)."""
        with self._lock:
            for client in list(self._clients):
                self._drop(client)

    # ---- frame capture ----------------------------------------------------------------------

    def _capture(self, k: int) -> None:
        t_s = k / self.frequency_hz
        faults = self.faults
        if t_s >= self._next_reset_s or (self._scripted_resets and t_s >= self._scripted_resets[0]):
            if self._scripted_resets and t_s >= self._scripted_resets[0]:
                self._scripted_resets.pop(0)
            if t_s >= self._next_reset_s:
                self._next_reset_s += faults.reset_period_s
            self._frame_base = k - 1
        frame = k - self._frame_base
        timestamp_us = round((self.clock_offset_s + frame / self.frequency_hz * self._clock_rate)
                             * 1e6)
        self.frames_captured += 1
        if not self.measuring:
            return
        truth = self.truth.truth(t_s)
        rng = self._rng
        if faults.gap_probability and rng.random() < faults.gap_probability:
            self._gap_until_s = t_s + (faults.gap_s if faults.gap_s_range is None
                                       else rng.uniform(*faults.gap_s_range))
        in_gap = t_s < self._gap_until_s or any(t0 <= t_s < t1 for t0, t1 in faults.gaps)
        bodies: list[codec.Body6D | None] = [None] * len(self.bodies)
        if self.bodies and truth.tracked and not in_gap:
            scale = getattr(truth, "position_sigma_scale", 1.0)
            position = np.asarray(truth.position_m, dtype=float) + rng.normal(
                0.0, self.position_sigma_m * scale, 3)
            if faults.outlier_probability and rng.random() < faults.outlier_probability:
                direction = rng.normal(size=3)
                position += faults.outlier_m * direction / np.linalg.norm(direction)
            rotation = np.asarray(truth.rotation, dtype=float) @ _small_rotation(
                rng.normal(0.0, self.rotation_sigma_rad, 3))
            residual = (0.5 + abs(rng.normal(0.0, 0.2))) * scale
            bodies[0] = codec.Body6D(tuple(float(v) for v in position * 1e3),
                                     codec.matrix_to_wire(rotation), float(residual))
        sent = SentFrame(frame, timestamp_us, bodies)
        self.history.append(sent)
        if self.latency_s > 0.0:
            self._in_flight.append((t_s + self.latency_s, k, sent))
        else:
            self._emit(sent, k, t_s)

    def _emit(self, sent: SentFrame, k: int, t_s: float) -> None:
        """Hand one captured frame to the clients at simulated time t_s (capture + latency)."""
        self._last_frame = sent
        cache: dict[tuple[str, ...], bytes] = {}
        for client in list(self._clients):
            if client.pending_current:
                for components in client.pending_current:
                    self._queue(client, self._data_packet(sent, components, cache))
                client.pending_current.clear()
            stream = client.stream
            if stream is None or not self._selected(stream, k):
                continue
            packet = self._data_packet(sent, stream.components, cache)
            if stream.udp_target is None:
                self._queue(client, packet)
            else:
                self._send_udp(stream, packet, t_s)

    def _selected(self, stream: _Stream, k: int) -> bool:
        if stream.mode == "allframes":
            return True
        if stream.mode == "divisor":
            return k % int(stream.value) == 0
        f = self.frequency_hz
        return math.floor(k * stream.value / f) > math.floor((k - 1) * stream.value / f)

    def _data_packet(self, sent: SentFrame, components: tuple[str, ...], cache) -> bytes:
        packet = cache.get(components)
        if packet is not None:
            return packet
        parts = []
        for name in components:
            if name in ("6d", "6dres"):
                parts.append(codec.pack_6d(sent.bodies, residual=name == "6dres"))
            elif name in ("6deuler", "6deulerres"):
                euler_bodies = []
                for body in sent.bodies:
                    if body is None:
                        euler_bodies.append(None)
                        continue
                    m = body.matrix_colmajor
                    rotation = np.array([[m[0], m[3], m[6]], [m[1], m[4], m[7]],
                                         [m[2], m[5], m[8]]])
                    euler_bodies.append(codec.BodyEuler(
                        body.position_mm, rotation_to_qualisys_euler_deg(rotation),
                        body.residual_mm))
                parts.append(codec.pack_6d_euler(euler_bodies, residual=name == "6deulerres"))
            elif name == "timecode":
                camera_time = sent.timestamp_us
                parts.append(codec.pack_timecode([(2, camera_time >> 32,
                                                   camera_time & 0xFFFFFFFF)]))
            else:   # 3D flavours: no labelled markers in this simulation
                ctype = codec.COMPONENT_NAMES[name]
                parts.append(codec.pack_component(ctype, codec.SIX_D_INFO.pack(0, 0, 0)))
        packet = codec.pack_data(sent.timestamp_us, sent.frame, parts)
        cache[components] = packet
        return packet

    def _send_udp(self, stream: _Stream, packet: bytes, t_s: float) -> None:
        faults = self.faults
        rng = self._rng
        if faults.drop_probability and rng.random() < faults.drop_probability:
            self.datagrams_dropped += 1
            return
        copies = 2 if faults.duplicate_probability and rng.random() < \
            faults.duplicate_probability else 1
        if faults.reorder_probability and stream.held is None and rng.random() < \
                faults.reorder_probability:
            stream.held = packet
            return
        for _ in range(copies):
            self._schedule_udp(stream.udp_target, packet, t_s)
        self.datagrams_duplicated += copies - 1
        if stream.held is not None:
            self._schedule_udp(stream.udp_target, stream.held, t_s)
            self.datagrams_reordered += 1
            stream.held = None

    def _schedule_udp(self, target, packet: bytes, t_s: float) -> None:
        delay = self._rng.uniform(0.0, self.faults.jitter_s) if self.faults.jitter_s else 0.0
        self._schedule_seq += 1
        heapq.heappush(self._schedule, (t_s + delay, self._schedule_seq, target, packet))

    def _flush_schedule(self, t_s: float) -> None:
        schedule = self._schedule
        while schedule and schedule[0][0] <= t_s + 1e-12:
            _, _, target, packet = heapq.heappop(schedule)
            try:
                self._udp.sendto(packet, target)
                self.datagrams_sent += 1
            except OSError:
                self.datagrams_dropped += 1

    # ---- service thread ---------------------------------------------------------------------

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass

    def _serve(self) -> None:
        while self._running:
            with self._lock:
                readers = [self._listener, self._wake_r] + [c.sock for c in self._clients]
                writers = [c.sock for c in self._clients if c.out]
            timeout = 0.05
            if self.realtime:
                now_s = (time.monotonic_ns() - self._t0_ns) / 1e9
                next_s = (self._capture_index + 1) / self.frequency_hz
                if self._in_flight:
                    next_s = min(next_s, self._in_flight[0][0])
                if self._schedule:
                    next_s = min(next_s, self._schedule[0][0])
                timeout = min(timeout, max(0.0, next_s - now_s))
            try:
                readable, writable, _ = select.select(readers, writers, [], timeout)
            except (OSError, ValueError):
                if not self._running:
                    return
                continue
            with self._lock:
                if not self._running:
                    return
                if self._wake_r in readable:
                    try:
                        os.read(self._wake_r, 4096)
                    except OSError:
                        pass
                if self._listener in readable:
                    self._accept()
                for client in list(self._clients):
                    if client.sock in writable:
                        self._flush(client)
                    if client.sock in readable and not client.closed:
                        self._receive(client)
                if self.realtime:
                    self.step_to((time.monotonic_ns() - self._t0_ns) / 1e9)

    def _accept(self) -> None:
        try:
            sock, address = self._listener.accept()
        except OSError:
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(sock, address)
        if len(self._clients) >= MAX_CLIENTS:
            try:
                sock.send(codec.pack_error("Connection refused. Max number of clients reached"))
            except OSError:
                pass
            sock.close()
            return
        self._clients.append(client)
        self._queue(client, codec.pack_command(codec.WELCOME_TEXT))

    def _receive(self, client: _Client) -> None:
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(client)
            return
        client.stream_in.feed(data)
        for packet_type, packet in client.stream_in.packets():
            if client.closed:
                return
            if packet_type == codec.PacketType.COMMAND:
                self._command(client, codec.packet_text(packet))
            elif packet_type == codec.PacketType.XML:
                self._queue(client, codec.pack_error("Setting parameters failed"))
            else:
                self._queue(client, codec.pack_error("Parse Error"))
        if client.stream_in.corrupt:
            self._drop(client)

    def _queue(self, client: _Client, data: bytes) -> None:
        if client.closed:
            return
        client.out += data
        if len(client.out) > MAX_PENDING_TCP_BYTES:
            self._drop(client)
            return
        self._flush(client)
        if client.out:
            self._wake()

    def _flush(self, client: _Client) -> None:
        while client.out and not client.closed:
            try:
                sent = client.sock.send(client.out)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._drop(client)
                return
            del client.out[:sent]

    def _drop(self, client: _Client) -> None:
        if client.closed:
            return
        client.closed = True
        try:
            client.sock.close()
        except OSError:
            pass
        if client in self._clients:
            self._clients.remove(client)

    def _send_no_more_data(self, client: _Client) -> None:
        packet = codec.pack_no_more_data()
        stream = client.stream
        if stream is not None and stream.udp_target is not None:
            try:
                self._udp.sendto(packet, stream.udp_target)
            except OSError:
                pass
        self._queue(client, packet)

    # ---- commands ---------------------------------------------------------------------------

    def _command(self, client: _Client, text: str) -> None:
        tokens = text.strip().split()
        if not tokens:
            self._queue(client, codec.pack_error("Parse Error"))
            return
        name = tokens[0].lower()
        args = tokens[1:]
        reply = codec.pack_command
        if name == "version":
            if not args:
                self._queue(client, reply(f"Version is {client.version}"))
                return
            version = _version_tuple(args[0])
            if version is None or version < (1, 1) or version > self.max_version:
                self._queue(client, codec.pack_error("Version NOT supported"))
                return
            client.version = args[0]
            self._queue(client, reply(f"Version set to {args[0]}"))
        elif name == "qtmversion":
            self._queue(client, reply(SIM_QTM_VERSION))
        elif name == "byteorder":
            self._queue(client, reply("Byte order is little endian"))
        elif name == "getstate":
            self._queue(client, codec.pack_event(self.state_event))
        elif name == "getparameters":
            groups = [a.lower() for a in args] or ["all"]
            if any(g not in _PARAMETER_GROUPS for g in groups):
                self._queue(client, codec.pack_error("Parameters not available"))
                return
            self._queue(client, codec.pack_xml(codec.build_parameters_xml(
                client.version, groups, self.bodies, self.frequency_hz)))
        elif name == "getcurrentframe":
            components = tuple(a.lower() for a in args)
            if not components or any(c not in _SUPPORTED_COMPONENTS for c in components):
                self._queue(client, codec.pack_error("Parse Error"))
            elif not self.measuring:
                self._queue(client, codec.pack_no_more_data())
            elif self._last_frame is not None:
                self._queue(client, self._data_packet(self._last_frame, components, {}))
            else:
                client.pending_current.append(components)
        elif name == "streamframes":
            self._stream_frames(client, args)
        elif name == "takecontrol":
            self._queue(client, reply("You are now master"))
        elif name == "releasecontrol":
            self._queue(client, reply("You are now a regular client"))
        elif name == "new":
            self._queue(client, reply("Already connected"))
        elif name == "close":
            self._queue(client, reply("No connection to close"))
        elif name == "start":
            self._queue(client, reply("Starting RT from file" if args else
                                      "Starting measurement"))
            self.set_measuring(True)
        elif name == "stop":
            self._queue(client, reply("Stopping measurement"))
            self.set_measuring(False)
        elif name == "trig":
            self._queue(client, reply("Trig ok"))
        elif name in ("event", "setqtmevent"):
            self._queue(client, reply("Event set"))
        else:
            self._queue(client, codec.pack_error("Parse Error"))

    def _stream_frames(self, client: _Client, args: list[str]) -> None:
        if len(args) == 1 and args[0].lower() == "stop":
            client.stream = None
            return
        if len(args) < 2:
            self._queue(client, codec.pack_error("Parse Error"))
            return
        rate = args[0].lower()
        try:
            if rate == "allframes":
                mode, value = "allframes", 0.0
            elif rate.startswith("frequencydivisor:"):
                mode, value = "divisor", float(int(rate.split(":", 1)[1]))
            elif rate.startswith("frequency:"):
                mode, value = "frequency", float(rate.split(":", 1)[1])
            else:
                raise ValueError(rate)
            if value < 0 or (mode != "allframes" and value <= 0):
                raise ValueError(rate)
        except ValueError:
            self._queue(client, codec.pack_error("Parse Error"))
            return
        rest = args[1:]
        udp_target = None
        if rest and rest[0].lower().startswith("udp:"):
            fields = rest[0].split(":")[1:]
            try:
                port = int(fields[-1])
                address = fields[0] if len(fields) == 2 else client.address[0]
                if not 0 < port < 65536 or len(fields) > 2:
                    raise ValueError
            except (ValueError, IndexError):
                self._queue(client, codec.pack_error("Parse Error"))
                return
            udp_target = (address, port)
            rest = rest[1:]
        components = tuple(c.lower() for c in rest)
        if not components or any(c not in _SUPPORTED_COMPONENTS for c in components):
            self._queue(client, codec.pack_error("Parse Error"))
            return
        client.stream = _Stream(mode, value, components, udp_target)
        if not self.measuring:
            self._send_no_more_data(client)


# ---- command line ---------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    from medportd.cli import args as types
    parser = types.ArgumentParser(prog="python -m medportd.sim.qtm_server",
                                  description="QTM RT server simulator (real time)")
    types.add_config_arguments(parser)
    parser.add_argument("--host", help="listen address (sim.qtm.host)")
    parser.add_argument("--port", type=types.port_or_zero,
                        help="TCP port (sim.qtm.port, default 22223; 0: the OS picks)")
    parser.add_argument("--body", action="append", dest="bodies", metavar="NAME",
                        help="a rigid body name, repeatable (sim.qtm.bodies)")
    parser.add_argument("--frequency", type=types.finite_float, metavar="HZ",
                        help="capture rate (sim.qtm.frequency_hz)")
    parser.add_argument("--position", type=types.finite_float, nargs=3, metavar=("X", "Y", "Z"),
                        default=(0.6, 0.0, 1.5), help="still aircraft position [m]")
    parser.add_argument("--euler", type=types.finite_float, nargs=3,
                        metavar=("ROLL", "PITCH", "YAW"), default=(0.0, 0.0, 0.0),
                        help="still aircraft attitude [rad], Z-Y-X")
    parser.add_argument("--seed", type=types.non_negative_int, help="random seed (sim.seed)")
    parser.add_argument("--seconds", type=types.positive_float, help="stop after N seconds "
                        "(default: run until interrupted)")
    for key, help_text in _FAULT_FLAGS:
        parser.add_argument(f"--{key}", type=types.finite_float,
                            help=help_text + f" (sim.qtm.{key.replace('-', '_')})")
    return parser


_FAULT_FLAGS = (("position-sigma-m", "position noise [m]"),
                ("rotation-sigma-rad", "rotation noise [rad]"),
                ("outlier-probability", "outlier chance per frame"),
                ("outlier-m", "outlier size [m]"),
                ("gap-probability", "detection-gap chance per frame"),
                ("gap-s", "gap length [s]"),
                ("drop-probability", "UDP drop chance"),
                ("duplicate-probability", "UDP duplicate chance"),
                ("reorder-probability", "UDP reorder chance"),
                ("jitter-s", "UDP send jitter [s]"),
                ("reset-period-s", "frame-number reset period [s] (0: never)"))


def main(argv: list[str] | None = None) -> int:
    from medportd.cli.args import bind_failure, fail, simulator_config
    from medportd.errors import ConfigError
    parser = build_parser()
    args = parser.parse_args(argv)
    flags = {"host": "host", "port": "port", "bodies": "body", "frequency": "frequency",
             **{key.replace("-", "_"): key for key, _ in _FAULT_FLAGS}}
    try:
        config, cfg = simulator_config(args, "qtm", flags, rename={"frequency": "frequency_hz"})
    except ConfigError as exc:
        return fail(parser.prog, str(exc))
    truth = StillAircraft(position_m=np.array(args.position), euler_rad=np.array(args.euler))
    server = QtmServer.from_config(cfg, truth, seed=config.sim.seed if args.seed is None
                                   else args.seed)
    try:
        server.start()
    except OSError as exc:
        server.close()
        return fail(parser.prog, bind_failure(exc, cfg.host, [("--port", cfg.port, "tcp")]))
    print(f"qtm_server: listening on {server.host}:{server.port}, bodies "
          f"{', '.join(server.bodies)}, {server.frequency_hz:g} Hz", file=sys.stderr, flush=True)
    run_until_stopped(server.close, args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
