"""Start-up, lifecycle and shutdown of the daemon (`medportd` with no subcommand).

Start-up, in order: log the effective config; create the recorder ring (`recorder.path`) and
the control socket (`control.socket`); install SIGTERM/SIGINT handlers that only ask the loop to
stop; apply the real-time set-up (SCHED_FIFO, mlockall, affinity; enforced unless `--no-rt`);
freeze the garbage collector; tell systemd READY=1; tick. Shutdown: STOPPING=1, close the
sockets; the recorder file stays for `medportctl latency`.

Lifecycle (`State`): reading and filtering run while DISARMED; commanding starts only on `arm`,
and only if every input is fresh (STYLE.md 10). Until the catch pipeline is wired in, `arm` is
refused with the reason; `abort` is always accepted, and every abort (and a crash) dumps the
flight recorder (the last `recorder.dump_seconds`) into `recorder.dump_dir`.
"""

from __future__ import annotations

import argparse
import enum
import gc
import json
import logging
import math
import os
import signal
import sys
import time
from pathlib import Path

from medportd.config import config_as_dict
from medportd.devices.control import ControlServer, SocketInUseError
from medportd.errors import SetupError
from medportd.loop import TickLoop
from medportd.rt.clock import MonotonicClock
from medportd.rt.recorder import Field, FlightDump, Recorder, RecorderBusyError
from medportd.rt.scheduling import apply_realtime, freeze_gc
from medportd.rt.sdnotify import SdNotifier

log = logging.getLogger("medportd")

DUMP_RECORDS_PER_TICK = 25          # 12.6 KB of dump I/O per tick at most
DUMP_PATHS_IN_STATUS = 10


class State(enum.IntEnum):
    STARTING = 0
    DISARMED = 1
    ARMED = 2
    ABORTING = 3
    STOPPING = 4


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-rt", action="store_true",
                        help="development only: skip SCHED_FIFO, mlockall and affinity (logged)")
    parser.add_argument("--no-devices", action="store_true",
                        help="run the bare loop with no device opened (host qualification)")
    parser.add_argument("--seconds", type=_positive_seconds, default=None, metavar="N",
                        help="stop after N seconds (default: run until SIGTERM/SIGINT)")


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0 < value < 1e7):
        raise argparse.ArgumentTypeError(f"must be a number of seconds > 0, got {text}")
    return value


class Station:
    """The daemon's tick handler: control socket, lifecycle, watchdog, flight recorder.

    Device stages (sensors, filter, catch, motion, robot) plug into read/update/write here as
    the later issues wire them in; with `--no-devices` the loop runs bare.
    """

    def __init__(self, config, recorder: Recorder, notifier: SdNotifier,
                 devices_enabled: bool, realtime: bool):
        self.config = config
        self.recorder = recorder
        self.notifier = notifier
        self.devices_enabled = devices_enabled
        self.realtime = realtime
        self.state = State.STARTING
        self.loop: TickLoop | None = None
        self.control = ControlServer(config.control, self.handle_request)
        self.dump: FlightDump | None = None
        self.dumps_written: list[str] = []     # newest last, at most DUMP_PATHS_IN_STATUS
        self.dump_counts = {"written": 0, "failed": 0, "skipped": 0}
        self._last_dump_ns: int | None = None
        self._next_watchdog_ns = 0

    # ---- the tick -------------------------------------------------------------------------

    def wake_fds(self) -> tuple[int, ...]:
        return ()   # the control socket must never pace the loop; the robot link will

    def read(self, loop: TickLoop) -> None:
        self.recorder.scratch_i[Field.state] = self.state   # also right if a later phase faults
        self.control.receive(loop.wake_ns)

    def update(self, loop: TickLoop) -> None:
        if self.state is State.ABORTING:
            # Nothing is commanded yet, so the jerk-limited stop is complete at once.
            self.state = State.DISARMED

    def write(self, loop: TickLoop) -> None:
        self.recorder.scratch_i[Field.state] = self.state
        self.control.flush()
        if self.dump is not None and self.dump.step(DUMP_RECORDS_PER_TICK):
            self._dump_done()
        notifier = self.notifier
        if notifier.enabled and loop.late_streak < self.config.loop.watchdog_late_ticks:
            if loop.wake_ns >= self._next_watchdog_ns:
                notifier.watchdog()
                self._next_watchdog_ns = loop.wake_ns + (notifier.watchdog_interval_ns
                                                         or 1_000_000_000)

    def on_fault(self, loop: TickLoop, exc: BaseException) -> None:
        self.abort("fault: " + type(exc).__name__)

    # ---- lifecycle ------------------------------------------------------------------------

    def abort(self, reason: str) -> None:
        if self.state in (State.ARMED, State.DISARMED, State.ABORTING):
            self.state = State.ABORTING
        self.start_dump(reason)

    def start_dump(self, reason: str, rate_limited: bool = True) -> None:
        """Start a flight-recorder dump of the last `recorder.dump_seconds`. At most one dump
        per `recorder.dump_seconds` (an abort storm must not fill the disk; a crash dump is
        always written); at most `recorder.max_dumps` dump files are kept, the oldest go
        first."""
        if self.dump is not None or self.recorder.written == 0:
            return
        now = self.loop.clock.now_ns() if self.loop is not None else time.monotonic_ns()
        if (rate_limited and self._last_dump_ns is not None
                and now - self._last_dump_ns < self.config.recorder.dump_seconds * 1e9):
            self.dump_counts["skipped"] += 1
            return
        self._last_dump_ns = now
        records = round(self.config.recorder.dump_seconds * self.config.loop.rate_hz)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        kind = reason.split(":")[0].replace(" ", "_")
        path = (Path(self.config.recorder.dump_dir)
                / f"flight-{stamp}-{self.recorder.written}-{kind}.bin")
        try:
            self.dump = FlightDump(self.recorder, path, records)
        except OSError:
            self.dump = None   # a full disk must not take the loop down; the ring still has it
            self.dump_counts["failed"] += 1

    def _dump_done(self) -> None:
        dump, self.dump = self.dump, None
        if dump.error is not None:
            self.dump_counts["failed"] += 1
            return
        self.dump_counts["written"] += 1
        self.dumps_written.append(str(dump.path))
        del self.dumps_written[:-DUMP_PATHS_IN_STATUS]
        old = sorted(Path(self.config.recorder.dump_dir).glob("flight-*.bin"),
                     key=lambda p: p.stat().st_mtime)
        for stale in old[:-self.config.recorder.max_dumps]:
            try:
                stale.unlink()
            except OSError:
                pass

    def finish_dump(self) -> None:
        """Complete a pending dump at once (shutdown and crash paths, outside the tick)."""
        if self.dump is not None:
            while not self.dump.step(10_000):
                pass
            self._dump_done()

    def arm_refusal(self) -> str | None:
        if not self.devices_enabled:
            return "refused: --no-devices runs the bare loop; there is nothing to command"
        return "refused: the catch pipeline (sensors, filter, robot link) is not wired in yet"

    def handle_request(self, request: dict) -> dict:
        cmd = request["cmd"]
        if cmd == "status":
            return self.status()
        if cmd == "arm":
            reason = self.arm_refusal()
            if reason is not None:
                return {"ok": False, "cmd": "arm", "error": reason,
                        "state": self.state.name.lower()}
            self.state = State.ARMED
            return {"ok": True, "cmd": "arm", "state": self.state.name.lower()}
        if cmd == "abort":
            self.abort("abort command")
            return {"ok": True, "cmd": "abort", "state": self.state.name.lower()}
        return {"ok": False, "cmd": cmd, "error": f"unknown command {cmd!r} "
                "(known: status, arm, abort)"}

    def status(self) -> dict:
        loop = self.loop
        now = loop.clock.now_ns() if loop is not None else 0
        return {
            "ok": True, "cmd": "status",
            "state": self.state.name.lower(),
            "ticks": loop.tick + 1 if loop is not None else 0,
            "overruns": loop.overruns if loop is not None else 0,
            "faults": loop.faults if loop is not None else 0,
            "device_misses": loop.device_misses if loop is not None else 0,
            "gc_collections": loop.gc_collections if loop is not None else 0,
            "period_us": self.config.period_ns / 1000,
            "uptime_s": (now - loop.start_ns) / 1e9 if loop is not None else 0.0,
            "realtime": self.realtime,
            "devices": self.devices_enabled,
            "pid": os.getpid(),
            "recorder": str(self.recorder.path),
            "dumps": list(self.dumps_written),
            "dump_counts": dict(self.dump_counts),
            "control": dict(vars(self.control.counters)),
        }


def _open_recorder(config) -> Recorder:
    capacity = max(1, round(config.recorder.seconds * config.loop.rate_hz))
    try:
        recorder = Recorder(config.recorder.path, capacity, config.period_ns)
    except RecorderBusyError as exc:
        raise SetupError(f"recorder.path: {exc}; stop it first (systemctl stop medportd) or "
                         f"give this run its own recorder.path and control.socket") from None
    except OSError as exc:
        raise SetupError(
            f"recorder.path: cannot create {config.recorder.path}: {exc.strerror}. Run as the "
            f"medport service user (the unit's RuntimeDirectory=medport makes /run/medport), or "
            f"point recorder.path somewhere writable (--set recorder.path=...).") from None
    try:
        Path(config.recorder.dump_dir).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        recorder.close()
        raise SetupError(f"recorder.dump_dir: cannot create {config.recorder.dump_dir}: "
                         f"{exc.strerror}") from None
    return recorder


def _open_control(station: Station, config) -> None:
    try:
        station.control.open()
    except SocketInUseError as exc:
        raise SetupError(
            f"control.socket: another medportd is already listening on {exc.filename}; stop it "
            f"first (systemctl stop medportd, or `medportctl abort` and end its run) or give "
            f"this run its own control.socket and recorder.path") from None
    except (OSError, KeyError) as exc:
        if isinstance(exc, FileExistsError):
            reason = str(exc)
        elif isinstance(exc, OSError):
            reason = exc.strerror
        else:
            reason = f"no group {config.control.group!r}"
        raise SetupError(
            f"control.socket: cannot create {config.control.socket}: {reason}. Point "
            f"control.socket somewhere writable (--set control.socket=...) or fix control.group."
        ) from None


def run(args, config) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="medportd: %(levelname)s: %(message)s")
    if not args.no_devices:
        log.error("the device stages are not wired into the loop yet: run `medportd "
                  "--no-devices` to qualify this host (the catch pipeline lands with the catch "
                  "issue)")
        return 2
    log.info("effective config: %s", json.dumps(config_as_dict(config), sort_keys=True))
    notifier = SdNotifier()
    recorder = _open_recorder(config)
    station = Station(config, recorder, notifier, devices_enabled=not args.no_devices,
                      realtime=not args.no_rt)
    clock = MonotonicClock()
    loop = TickLoop(clock, config.period_ns, station, recorder)
    station.loop = loop
    try:
        _open_control(station, config)
        previous = {sig: signal.signal(sig, lambda *_: loop.request_stop())
                    for sig in (signal.SIGTERM, signal.SIGINT)}
        if args.no_rt:
            log.warning("--no-rt: NOT real-time (no SCHED_FIFO, no mlockall, no affinity); "
                        "for development only")
        report = apply_realtime(config.rt, enforce=not args.no_rt)
        report.gc_frozen = freeze_gc()
        log.info("real-time: %s", report.describe())
        station.state = State.DISARMED
        notifier.ready(f"ticking at {config.loop.rate_hz:g} Hz")
        until_ns = None
        if args.seconds is not None:
            until_ns = clock.now_ns() + int(args.seconds * 1e9)
        try:
            loop.run(until_ns=until_ns)
        except BaseException:
            notifier.stopping()
            station.finish_dump()
            station.start_dump("crash", rate_limited=False)
            station.finish_dump()
            raise
        station.state = State.STOPPING
        notifier.stopping()
        station.finish_dump()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        log.info("stopped after %d ticks, %d overruns, %d faults, %d garbage collections; "
                 "recorder %s", loop.tick + 1, loop.overruns, loop.faults, loop.gc_collections,
                 recorder.path)
        return 0
    finally:
        gc.enable()
        station.control.close()
        notifier.close()
        recorder.close()
