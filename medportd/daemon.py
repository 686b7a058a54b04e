"""Start-up, lifecycle and shutdown of the daemon (`medportd` with no subcommand); the tick
itself is `medportd.station.Station`.

Start-up, in order: refuse the packaged default config when devices are used (its frames are
not this station's calibration: the daemon needs `/etc/medport/medport.yaml` or `--config`);
log the effective config (YAML, one line per key); create the recorder ring (`recorder.path`)
and the control socket (`control.socket`); open the devices (bounded: a peer that is not there
yet stays DOWN and reconnects from the loop); install SIGTERM/SIGINT handlers that only ask the
loop to stop; apply the real-time set-up (SCHED_FIFO, mlockall, affinity; enforced unless
`--no-rt`); freeze the garbage collector; tell systemd READY=1; tick, paced by the robot's
state packets. Shutdown: STOPPING=1, complete a pending flight dump, close the devices (the
robot link ramps to rest and sends STOP_RT_MODE) and the sockets; the recorder file stays for
`medportctl latency`.

Lifecycle: reading and filtering run while DISARMED; commanding starts only on `arm`, and only
if every input is fresh (STYLE.md 10; the catch state machine decides); `abort` is always
accepted, and every abort (and a crash) dumps the flight recorder (the last
`recorder.dump_seconds`) into `recorder.dump_dir`.
"""

from __future__ import annotations

import argparse
import gc
import logging
import math
import signal
import sys
from pathlib import Path

import yaml

from medportd.config import config_as_dict, packaged_config_path, resolve_config_path
from medportd.devices.control import SocketInUseError
from medportd.errors import DeviceError, SetupError
from medportd.loop import TickLoop
from medportd.rt.clock import MonotonicClock
from medportd.rt.recorder import Recorder, RecorderBusyError
from medportd.rt.scheduling import apply_realtime, freeze_gc
from medportd.rt.sdnotify import SdNotifier
from medportd.station import METHODS, State, Station

log = logging.getLogger("medportd")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-rt", action="store_true",
                        help="development only: skip SCHED_FIFO, mlockall and affinity (logged)")
    parser.add_argument("--no-devices", action="store_true",
                        help="run the bare loop with no device opened (host qualification)")
    parser.add_argument("--seconds", type=_positive_seconds, default=None, metavar="N",
                        help="stop after N seconds (default: run until SIGTERM/SIGINT)")
    parser.add_argument("--method", choices=METHODS, default="predictive",
                        help="predictive (default): the catch point predicted for the robot's "
                             "latency with velocity and acceleration feed-forward; direct: the "
                             "paper's baseline (IK of the current filtered pose only)")


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (0 < value < 1e7):
        raise argparse.ArgumentTypeError(f"must be a number of seconds > 0, got {text}")
    return value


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


def _refuse_packaged_config(args) -> None:
    """The daemon with devices needs this station's calibration: an explicit config."""
    path, _note = resolve_config_path(args.config)
    packaged = packaged_config_path()
    try:
        same = Path(path).resolve() == packaged.resolve() or \
            Path(path).read_bytes() == packaged.read_bytes()
    except OSError:
        same = False
    if same:
        where = ("the packaged default" if args.config is None
                 else f"{args.config}, the packaged default,")
        raise SetupError(
            f"{where} is not this station's calibration (frames, addresses, ports): put the "
            f"station's config at /etc/medport/medport.yaml or pass --config PATH "
            f"(`--no-devices` qualifies a host without one)")


def effective_config_yaml(config) -> str:
    """The effective config as YAML, one key per line, in the config's own order."""
    return yaml.safe_dump(config_as_dict(config), sort_keys=False, default_flow_style=None,
                          width=90)


def run(args, config) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="medportd: %(levelname)s: %(message)s")
    devices = not args.no_devices
    if devices:
        _refuse_packaged_config(args)
    log.info("effective config:\n%s", effective_config_yaml(config).rstrip())
    notifier = SdNotifier()
    recorder = _open_recorder(config)
    clock = MonotonicClock()
    station = Station(config, clock, recorder, notifier, devices_enabled=devices,
                      realtime=not args.no_rt, method=args.method)
    loop = TickLoop(clock, config.period_ns, station, recorder)
    station.loop = loop
    try:
        _open_control(station, config)
        if devices:
            try:
                station.open_devices()
            except DeviceError as exc:
                raise SetupError(str(exc)) from None
        previous = {sig: signal.signal(sig, lambda *_: loop.request_stop())
                    for sig in (signal.SIGTERM, signal.SIGINT)}
        if args.no_rt:
            log.warning("--no-rt: NOT real-time (no SCHED_FIFO, no mlockall, no affinity); "
                        "for development only")
        report = apply_realtime(config.rt, enforce=not args.no_rt)
        report.gc_frozen = freeze_gc()
        log.info("real-time: %s", report.describe())
        station.state = State.RUNNING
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
        station.close_devices()
        station.control.close()
        notifier.close()
        recorder.close()
