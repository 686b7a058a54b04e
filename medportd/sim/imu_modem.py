"""IMU radio-modem simulator: writes format-1 frames (`medportd.devices.imu_codec`) at 250 Hz
into a pty (the reader opens the slave path) or to a TCP client (the reader opens
`socket://host:port`).

Samples come from a truth source (`truth(t_s) -> AircraftTruth`, `StillAircraft` by default):
body rates and specific force plus the paper's noise (σ 3e-3 rad/s, 3e-2 m/s²) and an optional
constant bias. Frame k (k = 1, 2, ...) is sampled at t = k / rate_hz and written `latency_s`
later (the modem's radio and serial latency: the paper's modem delivers in under 4 ms); its
sequence number is `first_seq + k - 1` and its timestamp the aircraft clock at sampling,
`timestamp_offset_us + (clock_offset_s + t (1 + clock_drift_ppm 1e-6)) 1e6` microseconds, both
mod 2^32 (the aircraft clock started `clock_offset_s` before the simulation's t = 0 and runs
`clock_drift_ppm` fast: a crystal's tolerance).

Scripted faults (`ImuFaults`, probabilities per frame): dropouts (frames lost), corrupted bytes
(one byte flipped), lost bytes (one byte of a frame missing), bursts of random bytes, and a
stalled port (frames held back, then delivered at once). `unplug()`/`replug()` model a USB
disconnect: the pty is closed (the reader gets a hang-up) and a new one made; give `link_path`
to keep a stable name (a symlink re-pointed at each new pty, like /dev/serial/by-id).

Time: `realtime=True` runs a thread against CLOCK_MONOTONIC; `realtime=False` writes only when
`step_to(t_s)` is called (lockstep with a virtual clock): every frame sampled at t <= t_s is
sampled, and every frame with t + latency_s <= t_s is written. `close()` (or `stop()`, the same
call: `sim.simulator`) is idempotent. A pty hands the bytes to the reader's side through the
kernel's flip buffer, a few microseconds later: a lockstep driver that must see them in the same
tick selects on the reader's descriptor (bounded) after `step_to`.

Run it: `python -m medportd.sim.imu_modem [--link PATH | --tcp PORT] [--seconds N] [faults]`;
it prints the port URL to open on its first line of stdout.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import sys
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from medportd.devices import imu_codec
from medportd.sim.truth import StillAircraft
from medportd.sim.run import run_until_stopped
from medportd.sim.simulator import Simulator

MAX_PENDING_BYTES = 1 << 16


@dataclass
class ImuFaults:
    dropout_probability: float = 0.0
    dropout_s: float = 0.05
    dropouts: list[tuple[float, float]] = field(default_factory=list)   # no frames in [t0, t1)
    corrupt_probability: float = 0.0
    byte_loss_probability: float = 0.0
    burst_probability: float = 0.0
    burst_max_bytes: int = 64
    stall_probability: float = 0.0
    stall_s: float = 0.05
    stalls: list[tuple[float, float]] = field(default_factory=list)     # held in [t0, t1)
    status: int = 0                                                      # status byte sent

    @classmethod
    def from_config(cls, cfg) -> "ImuFaults":
        return cls(dropout_probability=cfg.dropout_probability, dropout_s=cfg.dropout_s,
                   corrupt_probability=cfg.corrupt_probability,
                   byte_loss_probability=cfg.byte_loss_probability,
                   burst_probability=cfg.burst_probability, burst_max_bytes=cfg.burst_max_bytes,
                   stall_probability=cfg.stall_probability, stall_s=cfg.stall_s)


@dataclass
class ImuModemCounters:
    frames: int = 0               # frames sampled
    frames_written: int = 0       # frames handed to the port (intact or damaged)
    dropped: int = 0              # frames lost to dropouts
    corrupted: int = 0            # frames with a flipped byte
    bytes_lost: int = 0           # frames with a lost byte
    bursts: int = 0               # bursts of random bytes written
    stalled: int = 0              # frames delivered late after a stall
    overflow_bytes: int = 0       # bytes the port would not take (reader not reading)
    bytes_written: int = 0         # bytes the port accepted


class ImuModem(Simulator):
    """The modem. `start()`/`close()` (or a `with` block); `url` is what the reader opens."""

    def __init__(self, truth=None, *, rate_hz: float = 250.0, gyro_sigma_radps: float = 3e-3,
                 accel_sigma_mps2: float = 3e-2, gyro_bias_radps=(0.0, 0.0, 0.0),
                 accel_bias_mps2=(0.0, 0.0, 0.0), faults: ImuFaults | None = None,
                 seed: int = 1, realtime: bool = True, transport: str = "pty",
                 host: str = "127.0.0.1", port: int = 0, link_path: str | None = None,
                 first_seq: int = 0, timestamp_offset_us: int = 0, history: int = 1000,
                 latency_s: float = 0.0, clock_offset_s: float = 0.0,
                 clock_drift_ppm: float = 0.0):
        if transport not in ("pty", "tcp"):
            raise ValueError("transport must be 'pty' or 'tcp'")
        self.truth = truth if truth is not None else StillAircraft()
        self.rate_hz = float(rate_hz)
        self.gyro_sigma_radps = gyro_sigma_radps
        self.accel_sigma_mps2 = accel_sigma_mps2
        self.gyro_bias_radps = np.asarray(gyro_bias_radps, dtype=float)
        self.accel_bias_mps2 = np.asarray(accel_bias_mps2, dtype=float)
        self.faults = faults or ImuFaults()
        self.realtime = realtime
        self.transport = transport
        self.host = host
        self.port = port
        self.link_path = link_path
        self.first_seq = first_seq
        self.timestamp_offset_us = timestamp_offset_us
        if not (latency_s >= 0.0 and math.isfinite(clock_offset_s)
                and math.isfinite(clock_drift_ppm)):
            raise ValueError("latency_s must be >= 0; clock_offset_s, clock_drift_ppm finite")
        self.latency_s = float(latency_s)
        self.clock_offset_s = float(clock_offset_s)
        self.clock_drift_ppm = float(clock_drift_ppm)
        self._clock_rate = 1.0 + self.clock_drift_ppm * 1e-6
        self._in_flight: deque[tuple[float, bytes]] = deque()     # (write_s, bytes)
        self.counters = ImuModemCounters()
        self.history: list = []          # (seq, timestamp_us, gyro, accel, status) as sent
        self._history_max = history
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        self._k = 0
        self._dropout_until_s = -math.inf
        self._stall_until_s = -math.inf
        self._held: list[bytes] = []
        self._pending = bytearray()
        self._master = -1
        self._slave = -1
        self.slave_path: str | None = None
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._running = False

    @classmethod
    def from_config(cls, cfg, truth=None, *, seed: int = 1, realtime: bool = True, **kwargs):
        """Build from a `SimImuConfig` (config.sim.imu)."""
        options = dict(rate_hz=cfg.rate_hz, gyro_sigma_radps=cfg.gyro_sigma_radps,
                       accel_sigma_mps2=cfg.accel_sigma_mps2, gyro_bias_radps=cfg.gyro_bias_radps,
                       accel_bias_mps2=cfg.accel_bias_mps2, faults=ImuFaults.from_config(cfg),
                       seed=seed, realtime=realtime, link_path=cfg.link_path,
                       latency_s=cfg.latency_s, clock_offset_s=cfg.clock_offset_s,
                       clock_drift_ppm=cfg.clock_drift_ppm)
        options.update(kwargs)
        return cls(truth, **options)

    # ---- lifecycle --------------------------------------------------------------------------

    @property
    def slave_fd(self) -> int:
        """The pty's reader side held by the simulator (-1: none), e.g. for FIONREAD: how many
        bytes wait for the reader."""
        return self._slave

    @property
    def url(self) -> str:
        """What the reader opens: the pty path (or link_path), or socket://host:port."""
        if self.transport == "tcp":
            return f"socket://{self.host}:{self.port}"
        return self.link_path or self.slave_path

    def start(self) -> "ImuModem":
        if self.transport == "pty":
            self._open_pty()
        else:
            listener = socket.create_server((self.host, self.port), backlog=4)
            listener.setblocking(False)
            self._listener = listener
            self.port = listener.getsockname()[1]
        self._mark_started()
        self._running = True
        if self.realtime:
            self._thread = threading.Thread(target=self._run, name="imu-modem", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop and close everything. Idempotent."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        with self._lock:
            self._close_pty()
            if self._conn is not None:
                self._conn.close()
                self._conn = None
            if self._listener is not None:
                self._listener.close()
                self._listener = None
            if self.link_path and os.path.islink(self.link_path):
                os.unlink(self.link_path)

    def inject(self, raw: bytes) -> None:
        """Write raw bytes into the port now (a scripted fault: garbage, hand-made frames)."""
        with self._lock:
            self._accept()
            self._write(bytes(raw))

    def unplug(self) -> None:
        """The modem vanishes (USB unplug): the reader's port hangs up."""
        with self._lock:
            if self.transport == "pty":
                self._close_pty()
            elif self._conn is not None:
                self._conn.close()
                self._conn = None
            self._pending.clear()

    def replug(self) -> None:
        """The modem is back (a new pty; link_path, if given, points at it)."""
        with self._lock:
            if self.transport == "pty" and self._master < 0:
                self._open_pty()

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)               # no line discipline: bytes pass unchanged
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.slave_path = os.ttyname(slave)
        if self.link_path:
            temporary = self.link_path + ".new"
            if os.path.lexists(temporary):
                os.unlink(temporary)
            os.symlink(self.slave_path, temporary)
            os.replace(temporary, self.link_path)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    # ---- time -------------------------------------------------------------------------------

    def _run(self) -> None:
        while self._running:
            now_s = (time.monotonic_ns() - self._t0_ns) / 1e9
            self.step_to(now_s)
            next_s = (self._k + 1) / self.rate_hz
            if self._in_flight:
                next_s = min(next_s, self._in_flight[0][0])
            delay = next_s - (time.monotonic_ns() - self._t0_ns) / 1e9
            if delay > 0:
                time.sleep(min(delay, 0.05))

    def step_to(self, t_s: float) -> None:
        """Sample every frame due up to simulated time t_s [s]; write every frame sampled at
        least `latency_s` before t_s."""
        with self._lock:
            self._accept()
            out = bytearray()
            latency = self.latency_s
            in_flight = self._in_flight
            while (self._k + 1) / self.rate_hz <= t_s + 1e-12:
                self._k += 1
                frame = self._frame_bytes(self._k)
                if frame:
                    if latency > 0.0 or in_flight:
                        in_flight.append((self._k / self.rate_hz + latency, frame))
                    else:
                        out += frame
            while in_flight and in_flight[0][0] <= t_s + 1e-12:
                out += in_flight.popleft()[1]
            if self._held and t_s >= self._stall_until_s and not self._in(self.faults.stalls, t_s):
                out += b"".join(self._held)
                self._held.clear()
            if out:
                self._write(bytes(out))

    @staticmethod
    def _in(intervals, t_s: float) -> bool:
        return any(t0 <= t_s < t1 for t0, t1 in intervals)

    def _frame_bytes(self, k: int) -> bytes:
        t_s = k / self.rate_hz
        faults = self.faults
        rng = self._rng
        counters = self.counters
        counters.frames += 1
        truth = self.truth.truth(t_s)
        gyro = np.asarray(truth.body_rates_radps, dtype=float) + self.gyro_bias_radps + \
            rng.normal(0.0, self.gyro_sigma_radps, 3)
        accel = np.asarray(truth.specific_force_mps2, dtype=float) + self.accel_bias_mps2 + \
            rng.normal(0.0, self.accel_sigma_mps2, 3)
        seq = (self.first_seq + k - 1) & 0xFFFFFFFF
        timestamp_us = (self.timestamp_offset_us + round(
            (self.clock_offset_s + t_s * self._clock_rate) * 1e6)) & 0xFFFFFFFF
        if faults.dropout_probability and rng.random() < faults.dropout_probability:
            self._dropout_until_s = t_s + faults.dropout_s
        if t_s < self._dropout_until_s or self._in(faults.dropouts, t_s):
            counters.dropped += 1
            return b""
        frame = imu_codec.pack_frame(seq, timestamp_us, gyro, accel, faults.status)
        self.history.append((seq, timestamp_us, tuple(np.float32(gyro).tolist()),
                             tuple(np.float32(accel).tolist()), faults.status))
        if len(self.history) > self._history_max:
            del self.history[:len(self.history) - self._history_max]
        if faults.corrupt_probability and rng.random() < faults.corrupt_probability:
            damaged = bytearray(frame)
            damaged[rng.integers(0, len(damaged))] ^= 1 << int(rng.integers(0, 8))
            frame = bytes(damaged)
            counters.corrupted += 1
        if faults.byte_loss_probability and rng.random() < faults.byte_loss_probability:
            lost = int(rng.integers(0, len(frame)))
            frame = frame[:lost] + frame[lost + 1:]
            counters.bytes_lost += 1
        if faults.burst_probability and rng.random() < faults.burst_probability:
            length = int(rng.integers(1, faults.burst_max_bytes + 1))
            frame = rng.integers(0, 256, length, dtype=np.uint8).tobytes() + frame
            counters.bursts += 1
        if faults.stall_probability and rng.random() < faults.stall_probability:
            self._stall_until_s = t_s + faults.stall_s
        if t_s < self._stall_until_s or self._in(faults.stalls, t_s):
            self._held.append(frame)
            counters.stalled += 1
            return b""
        counters.frames_written += 1
        if self._held:              # the stall is over: what it held goes out first
            frame = b"".join(self._held) + frame
            self._held.clear()
        return frame

    # ---- the port ---------------------------------------------------------------------------

    def _accept(self) -> None:
        if self._listener is None:
            return
        try:
            conn, _ = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self._conn is not None:
            self._conn.close()
        self._conn = conn
        self._pending.clear()

    def _write(self, data: bytes) -> None:
        pending = self._pending
        pending += data
        while pending:
            try:
                if self._master >= 0:
                    n = os.write(self._master, pending)
                elif self._conn is not None:
                    n = self._conn.send(pending)
                else:                        # nobody attached: the bytes go nowhere
                    self.counters.overflow_bytes += len(pending)
                    pending.clear()
                    break
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                if self._conn is not None:
                    self._conn.close()
                    self._conn = None
                self.counters.overflow_bytes += len(pending)
                pending.clear()
                break
            self.counters.bytes_written += n
            del pending[:n]
        if len(pending) > MAX_PENDING_BYTES:
            self.counters.overflow_bytes += len(pending)
            pending.clear()


def build_parser() -> argparse.ArgumentParser:
    from medportd.cli import args as types
    parser = types.ArgumentParser(prog="python -m medportd.sim.imu_modem",
                                  description="IMU radio-modem simulator (real time)")
    types.add_config_arguments(parser)
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--link", metavar="PATH", help="keep a symlink to the pty at PATH")
    where.add_argument("--tcp", type=types.port_or_zero, metavar="PORT",
                       help="serve socket://127.0.0.1:PORT instead of a pty (0: the OS picks)")
    parser.add_argument("--rate", type=types.finite_float, metavar="HZ",
                        help="frame rate (sim.imu.rate_hz)")
    parser.add_argument("--euler", type=types.finite_float, nargs=3,
                        metavar=("ROLL", "PITCH", "YAW"), default=(0.0, 0.0, 0.0),
                        help="still aircraft attitude [rad], Z-Y-X")
    parser.add_argument("--seed", type=types.non_negative_int, help="random seed (sim.seed)")
    parser.add_argument("--seconds", type=types.positive_float, help="stop after N seconds")
    for key in _FAULT_FLAGS:
        parser.add_argument(f"--{key}", type=types.finite_float,
                            help=f"sim.imu.{key.replace('-', '_')}")
    parser.add_argument("--burst-max-bytes", type=types.integer, help="sim.imu.burst_max_bytes")
    parser.add_argument("--gyro-bias-radps", type=types.finite_float, nargs=3,
                        help="sim.imu.gyro_bias_radps")
    parser.add_argument("--accel-bias-mps2", type=types.finite_float, nargs=3,
                        help="sim.imu.accel_bias_mps2")
    return parser


_FAULT_FLAGS = ("gyro-sigma-radps", "accel-sigma-mps2", "dropout-probability", "dropout-s",
                "corrupt-probability", "byte-loss-probability", "burst-probability",
                "stall-probability", "stall-s")


def main(argv: list[str] | None = None) -> int:
    from medportd.cli.args import bind_failure, fail, simulator_config
    from medportd.errors import ConfigError
    parser = build_parser()
    args = parser.parse_args(argv)
    flags = {key.replace("-", "_"): key for key in
             (*_FAULT_FLAGS, "burst-max-bytes", "gyro-bias-radps", "accel-bias-mps2", "rate",
              "link")}
    try:
        config, cfg = simulator_config(args, "imu", flags,
                                       rename={"rate": "rate_hz", "link": "link_path"})
    except ConfigError as exc:
        return fail(parser.prog, str(exc))
    truth = StillAircraft(euler_rad=np.array(args.euler))
    extra = {"transport": "tcp", "port": args.tcp} if args.tcp is not None else \
        {"link_path": cfg.link_path}
    modem = ImuModem.from_config(cfg, truth, seed=config.sim.seed if args.seed is None
                                 else args.seed, **extra)
    try:
        modem.start()
    except OSError as exc:
        modem.close()
        if args.tcp is not None:
            return fail(parser.prog, bind_failure(exc, modem.host, [("--tcp", args.tcp, "tcp")]))
        return fail(parser.prog, f"--link {cfg.link_path}: cannot make the link to the pty: "
                                 f"{exc.strerror or exc}")
    print(modem.url, flush=True)
    run_until_stopped(modem.close, args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
