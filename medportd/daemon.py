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
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

from medportd.config import config_as_dict
from medportd.devices.control import ControlServer
from medportd.errors import SetupError
from medportd.loop import TickLoop
from medportd.rt.clock import MonotonicClock
from medportd.rt.recorder import Field, FlightDump, Recorder
from medportd.rt.scheduling import apply_realtime, freeze_gc
from medportd.rt.sdnotify import SdNotifier

log = logging.getLogger("medportd")

DUMP_RECORDS_PER_TICK = 100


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
    parser.add_argument("--seconds", type=float, default=None, metavar="N",
                        help="stop after N seconds (default: run until SIGTERM/SIGINT)")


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
        self.dumps_written: list[str] = []
        self._next_watchdog_ns = 0

    # ---- the tick -------------------------------------------------------------------------

    def wake_fds(self) -> tuple[int, ...]:
        return ()   # the control socket must never pace the loop; the robot link will

    def read(self, loop: TickLoop) -> None:
        self.control.receive(loop.wake_ns)

    def update(self, loop: TickLoop) -> None:
        if self.state is State.ABORTING:
            # Nothing is commanded yet, so the jerk-limited stop is complete at once.
            self.state = State.DISARMED

    def write(self, loop: TickLoop) -> None:
        self.recorder.scratch_i[Field.state] = self.state
        self.control.flush()
        if self.dump is not None and self.dump.step(DUMP_RECORDS_PER_TICK):
            self.dumps_written.append(str(self.dump.path))
            self.dump = None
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

    def start_dump(self, reason: str) -> None:
        if self.dump is not None or self.recorder.written == 0:
            return
        records = round(self.config.recorder.dump_seconds * self.config.loop.rate_hz)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        kind = reason.split(":")[0].replace(" ", "_")
        path = Path(self.config.recorder.dump_dir) / f"flight-{stamp}-{self.recorder.written}-{kind}.bin"
        try:
            self.dump = FlightDump(self.recorder, path, records)
        except OSError:
            self.dump = None   # a full disk must not take the loop down; the ring still has it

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
            "gc_collections": loop.gc_collections if loop is not None else 0,
            "period_us": self.config.period_ns / 1000,
            "uptime_s": (now - loop.start_ns) / 1e9 if loop is not None else 0.0,
            "realtime": self.realtime,
            "devices": self.devices_enabled,
            "pid": os.getpid(),
            "recorder": str(self.recorder.path),
            "dumps": list(self.dumps_written),
            "control": dict(vars(self.control.counters)),
        }


def _open_recorder(config) -> Recorder:
    capacity = max(1, round(config.recorder.seconds * config.loop.rate_hz))
    try:
        return Recorder(config.recorder.path, capacity, config.period_ns)
    except OSError as exc:
        raise SetupError(
            f"recorder.path: cannot create {config.recorder.path}: {exc.strerror}. Run as the "
            f"medport service user (the unit's RuntimeDirectory=medport makes /run/medport), or "
            f"point recorder.path somewhere writable (--set recorder.path=...).") from None


def _open_control(station: Station, config) -> None:
    try:
        station.control.open()
    except (OSError, KeyError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else f"no group {config.control.group!r}"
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
            station.start_dump("crash")
            if station.dump is not None:
                station.dump.finish()
            raise
        station.state = State.STOPPING
        notifier.stopping()
        if station.dump is not None:
            station.dumps_written.append(str(station.dump.finish()))
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        log.info("stopped after %d ticks, %d overruns, %d faults, %d garbage collections; "
                 "recorder %s", loop.tick + 1, loop.overruns, loop.faults, loop.gc_collections,
                 recorder.path)
        return 0
    finally:
        import gc
        gc.enable()
        station.control.close()
        notifier.close()
        recorder.close()
