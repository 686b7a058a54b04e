"""Daemon lifecycle: aborts and the flight recorder, a second instance, a hung-up device."""

from __future__ import annotations

import socket
import subprocess
import sys

from medportd.config import parse_config
from medportd.station import State, Station
from medportd.loop import TickLoop
from medportd.rt.clock import MonotonicClock, VirtualClock
from medportd.rt.recorder import Recorder, read_records
from medportd.rt.sdnotify import SdNotifier

from conftest import CONFIG_PATH, REPO


def _station(tmp_path, *overrides, clock=None):
    config = parse_config("", "test", [f"control.socket={tmp_path / 'c.sock'}",
                                       f"recorder.path={tmp_path / 'r.bin'}",
                                       f"recorder.dump_dir={tmp_path / 'flights'}",
                                       "recorder.seconds=4", "recorder.dump_seconds=1",
                                       *overrides])
    recorder = Recorder(config.recorder.path, 1000, config.period_ns)
    clock = clock or VirtualClock(1_000_000_000)
    station = Station(config, clock, recorder, SdNotifier(environ={}), devices_enabled=False,
                      realtime=False)
    loop = TickLoop(clock, config.period_ns, station, recorder)
    station.loop = loop
    station.state = State.RUNNING
    return station, loop


def test_abort_dumps_the_last_seconds_in_bounded_chunks(tmp_path):
    station, loop = _station(tmp_path)
    loop.run(max_ticks=500)
    assert station.handle_request({"cmd": "abort"})["ok"]
    loop.run(max_ticks=20)          # 250 records at 25 per tick: done within 10 ticks
    assert station.dumps.counts["written"] == 1
    [dump] = (tmp_path / "flights").glob("flight-*-abort_command.bin")
    header, records = read_records(dump)
    assert header.written == 250 and records["tick"][-1] == 499
    assert station.phase.name == "DISARMED"


def test_an_abort_storm_neither_fills_the_disk_nor_locks_out_status(tmp_path):
    station, loop = _station(tmp_path, "recorder.max_dumps=3")
    loop.run(max_ticks=300)
    for burst in range(12):          # 12 s of aborts, 50 per second
        for _ in range(50):
            station.handle_request({"cmd": "abort"})
            loop.run(max_ticks=5)
    status = station.status()
    assert status["dump_counts"]["written"] <= 13           # one per dump_seconds at most
    assert status["dump_counts"]["skipped"] > 500
    assert len(list((tmp_path / "flights").glob("flight-*.bin"))) == 3
    assert len(status["dumps"]) <= 10
    assert loop.faults == 0


def test_a_dump_that_fails_to_write_is_abandoned_and_counted(tmp_path):
    station, loop = _station(tmp_path)
    loop.run(max_ticks=300)
    station.handle_request({"cmd": "abort"})
    station.dumps.dump._file.close()
    station.dumps.dump._file = open("/dev/full", "wb", buffering=0)     # every write: ENOSPC
    loop.run(max_ticks=20)
    assert loop.faults == 0
    assert station.dumps.dump is None and station.dumps.counts == {"written": 0, "failed": 1,
                                                                   "skipped": 0}
    assert not list((tmp_path / "flights").glob("*.tmp"))


class PassiveDevice:
    """A tick handler that waits on one descriptor and never reads it."""

    def __init__(self, fd):
        self.fds = (fd,)

    def wake_fds(self):
        return self.fds

    def read(self, loop):
        pass

    update = write = read

    def on_fault(self, loop, exc):
        raise AssertionError(exc)


def test_a_hung_up_device_does_not_spin_the_loop(tmp_path):
    ours, theirs = socket.socketpair()
    theirs.close()                   # POLLHUP forever, never data

    clock = MonotonicClock()
    loop = TickLoop(clock, 2_000_000, PassiveDevice(ours.fileno()))
    start = clock.now_ns()
    loop.run(max_ticks=20)
    assert clock.now_ns() - start >= 19 * 2_000_000     # every tick waited for its deadline
    assert loop.device_misses == 20
    ours.close()


def test_a_flooding_device_is_not_polled_faster_than_half_a_period():
    ours, theirs = socket.socketpair()
    theirs.send(b"x")                # readable forever (never drained)

    clock = MonotonicClock()
    loop = TickLoop(clock, 2_000_000, PassiveDevice(ours.fileno()))
    start = clock.now_ns()
    loop.run(max_ticks=21)
    assert clock.now_ns() - start >= 20 * 1_000_000
    ours.close()
    theirs.close()


def test_a_second_daemon_on_the_same_files_is_refused_and_the_first_runs_on(daemon, tmp_path):
    first = daemon()
    second = subprocess.run(
        [sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH), "--no-devices",
         "--no-rt", "--seconds", "1", "--set", f"control.socket={first.socket}",
         "--set", f"recorder.path={first.recorder}", "--set", f"recorder.dump_dir={tmp_path}"],
        cwd=REPO, capture_output=True, text=True, timeout=60)
    assert second.returncode == 2
    assert "recorder.path" in second.stderr and "in use by another medportd" in second.stderr
    assert first.proc.poll() is None
    before = first.status()["ticks"]
    assert first.socket.exists()
    import time
    time.sleep(0.2)
    assert first.status()["ticks"] > before
    rc, _, err = first.stop()
    assert rc == 0, err


def test_bad_seconds_is_refused_before_start(capsys):
    from medportd.cli.main import main
    import pytest
    for bad in ("nan", "inf", "-1"):
        with pytest.raises(SystemExit):
            main(["--no-devices", "--seconds", bad])
