"""The tick loop: absolute deadlines, overruns skipped whole, device pacing, the exception wall."""

from __future__ import annotations

import socket

from medportd.loop import TickLoop
from medportd.rt.clock import MonotonicClock, VirtualClock
from medportd.rt.recorder import Recorder, read_records
from steady_state import frozen_gc, traced_growth

PERIOD = 4_000_000


class Handler:
    """A scripted handler: each phase may advance the virtual clock (to model work) or raise."""

    def __init__(self, clock, work_ns=None, raise_at=(), fds=()):
        self.clock = clock
        self.work_ns = work_ns or {}
        self.raise_at = set(raise_at)
        self.fds = tuple(fds)
        self.calls = []
        self.faults = []

    def wake_fds(self):
        return self.fds

    def read(self, loop):
        self.calls.append(("read", loop.tick, loop.scheduled_ns, loop.wake_ns))
        if loop.tick in self.raise_at:
            raise RuntimeError(f"boom at {loop.tick}")

    def update(self, loop):
        work = self.work_ns.get(loop.tick, 0)
        if work:
            self.clock.advance_to(self.clock.now_ns() + work)

    def write(self, loop):
        self.calls.append(("write", loop.tick))

    def on_fault(self, loop, exc):
        self.faults.append((loop.tick, str(exc)))


class Drain(Handler):
    """Reads (and so clears) the device socket in the read phase."""

    def __init__(self, clock, sock):
        super().__init__(clock, fds=[sock.fileno()])
        sock.setblocking(False)
        self.sock = sock

    def read(self, loop):
        super().read(loop)
        try:
            self.sock.recv(64)
        except BlockingIOError:
            pass


def test_deadlines_advance_on_a_fixed_grid():
    clock = VirtualClock(start_ns=1_000)
    handler = Handler(clock)
    loop = TickLoop(clock, PERIOD, handler)
    assert loop.run(max_ticks=5) == 5
    scheduled = [c[2] for c in handler.calls if c[0] == "read"]
    assert scheduled == [1_000 + PERIOD * k for k in range(1, 6)]
    assert loop.overruns == 0


def test_overrun_counts_and_skips_whole_periods_without_catch_up():
    clock = VirtualClock()
    # tick 2 takes 2.5 periods: the deadlines of ticks 3 and 4 are missed and skipped.
    handler = Handler(clock, work_ns={2: int(2.5 * PERIOD)})
    loop = TickLoop(clock, PERIOD, handler)
    loop.run(max_ticks=6)
    scheduled = [c[2] // PERIOD for c in handler.calls if c[0] == "read"]
    assert scheduled == [1, 2, 3, 6, 7, 8]
    assert loop.overruns == 2
    # the phase is kept: every deadline is still on the grid
    assert all(c[2] % PERIOD == 0 for c in handler.calls if c[0] == "read")


def test_exception_wall_counts_calls_abort_path_and_keeps_ticking(tmp_path):
    clock = VirtualClock()
    handler = Handler(clock, raise_at={1, 3})
    recorder = Recorder(tmp_path / "r.bin", 64, PERIOD)
    loop = TickLoop(clock, PERIOD, handler, recorder)
    loop.run(max_ticks=5)
    assert loop.faults == 2
    assert [t for t, _ in handler.faults] == [1, 3]
    # a faulting tick skips the rest of its phases, the next tick runs normally
    writes = [c[1] for c in handler.calls if c[0] == "write"]
    assert writes == [0, 2, 4]
    _, records = read_records(tmp_path / "r.bin")
    assert records["faults"].tolist() == [0, 1, 1, 2, 2]


def test_request_stop_ends_at_a_tick_boundary():
    clock = VirtualClock()

    class Stopper(Handler):
        def update(self, loop):
            if loop.tick == 2:
                loop.request_stop()

    handler = Stopper(clock)
    loop = TickLoop(clock, PERIOD, handler)
    assert loop.run(max_ticks=100) == 3
    assert handler.calls[-1] == ("write", 2)


def test_a_readable_device_wakes_the_tick_before_the_deadline():
    ours, theirs = socket.socketpair()
    clock = MonotonicClock()

    handler = Drain(clock, ours)
    loop = TickLoop(clock, 200_000_000, handler)   # 200 ms period
    theirs.send(b"state")
    loop.run(max_ticks=1)
    assert loop.woken_by_device
    _, _, scheduled, wake = handler.calls[0]
    assert wake < scheduled - 100_000_000          # woke far before the 200 ms deadline
    ours.close()
    theirs.close()


def test_device_woken_tick_re_anchors_the_deadline_on_the_device():
    ours, theirs = socket.socketpair()
    clock = VirtualClock()

    handler = Drain(clock, ours)
    loop = TickLoop(clock, PERIOD, handler, device_slack_ns=1_000_000)
    theirs.send(b"x")
    loop.run(max_ticks=3)     # tick 0 woken by the device, ticks 1-2 by the clock (no packet)
    reads = [c for c in handler.calls if c[0] == "read"]
    assert reads[1][2] - reads[0][3] == PERIOD + 1_000_000
    assert reads[2][2] - reads[1][2] == PERIOD
    ours.close()
    theirs.close()


def test_monotonic_sleep_until_never_wakes_early():
    clock = MonotonicClock()
    for _ in range(20):
        deadline = clock.now_ns() + 300_000
        clock.sleep_until(deadline)
        assert clock.now_ns() >= deadline


def test_steady_state_is_allocation_free_and_collection_free(tmp_path):
    """2,500 ticks of the daemon's own tick handler (control socket served, recorder written)
    with the GC enabled after a freeze: no collection happens, and memory does not grow."""
    from medportd.config import parse_config
    from medportd.station import State, Station
    from medportd.rt.sdnotify import SdNotifier

    config = parse_config("", "test", [f"control.socket={tmp_path / 'c.sock'}",
                                       f"recorder.path={tmp_path / 'r.bin'}",
                                       "loop.rate_hz=2000"])
    recorder = Recorder(config.recorder.path, 4096, config.period_ns)
    clock = MonotonicClock()
    station = Station(config, clock, recorder, SdNotifier(environ={}), devices_enabled=False,
                      realtime=False)
    station.control.open()
    loop = TickLoop(clock, config.period_ns, station, recorder)
    station.loop = loop
    station.state = State.RUNNING
    try:
        with frozen_gc():
            loop.run(max_ticks=500)              # warm-up: caches, first-call paths
            collections_before = loop.gc_collections
            growth, top = traced_growth(lambda: loop.run(max_ticks=2500))
    finally:
        station.control.close()
        recorder.close()
    assert loop.gc_collections - collections_before == 0
    assert growth < 4096, f"memory grew by {growth} bytes over 2,500 ticks: {top}"


def test_sigterm_stops_the_daemon_cleanly(daemon):
    d = daemon()
    rc, _out, err = d.stop()
    assert rc == 0, err
    assert "stopped after" in err
