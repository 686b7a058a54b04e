"""Clocks: integer nanoseconds on CLOCK_MONOTONIC, and a virtual clock for simulations.

Both offer the same three calls:

- `now_ns()`: the current time [ns].
- `sleep_until(deadline_ns)`: sleep to an absolute deadline. The monotonic clock uses
  `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` through ctypes (Python's `time.sleep` is a
  relative sleep: read-then-sleep races and drifts), retrying on EINTR.
- `wait_readable(fds, deadline_ns, earliest_ns=0) -> bool`: wait until one of `fds` has data
  or the deadline passes; True when a descriptor woke it. Nothing is looked at before
  `earliest_ns` (a device that floods cannot spin the loop), and a descriptor that reports an
  error or hang-up (POLLERR/POLLHUP/POLLNVAL) does not count as a wake: the deadline does.
  With no descriptors it is `sleep_until`. This is how a device (the robot link's state
  packet) paces the loop (DESIGN.md §5).

Device clients take such a clock object (`clock=`); `as_clock()` turns the deprecated
`clock_ns=` callable (one batch of grace) into one, and `None` into the shared monotonic clock.

The virtual clock never sleeps: `sleep_until` jumps to the deadline, and `wait_readable` asks
the descriptors with a zero timeout, then jumps. Its `on_advance` hook lets a simulated world step
in lockstep with the loop, over the same sockets.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import select
import time
from typing import Callable, Sequence

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
NS_PER_S = 1_000_000_000


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_libc():
    name = ctypes.util.find_library("c") or "libc.so.6"
    return ctypes.CDLL(name, use_errno=True)


class MonotonicClock:
    """CLOCK_MONOTONIC with absolute-deadline sleeps. Allocation-free in `sleep_until`."""

    def __init__(self):
        self._libc = _load_libc()
        self._nanosleep = self._libc.clock_nanosleep
        self._nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                                    ctypes.c_void_p]
        self._nanosleep.restype = ctypes.c_int
        self._deadline = _Timespec()
        self._deadline_ref = ctypes.byref(self._deadline)
        self._poller = select.poll()
        self._polled: tuple[int, ...] = ()

    @staticmethod
    def now_ns() -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        self._deadline.tv_sec, self._deadline.tv_nsec = divmod(deadline_ns, NS_PER_S)
        while True:
            rc = self._nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, self._deadline_ref, None)
            if rc != errno.EINTR:   # 0, or an error that retrying cannot fix
                return

    def wait_readable(self, fds: Sequence[int], deadline_ns: int, earliest_ns: int = 0) -> bool:
        if not fds:
            self.sleep_until(deadline_ns)
            return False
        _register(self, fds)
        if earliest_ns > time.monotonic_ns():
            self.sleep_until(min(earliest_ns, deadline_ns))
        # poll() has millisecond resolution: wait on the descriptors up to the last whole
        # millisecond before the deadline, then finish with an exact absolute sleep.
        remaining_ns = deadline_ns - time.monotonic_ns()
        while remaining_ns > 0:
            timeout_ms = remaining_ns // 1_000_000
            events = self._poller.poll(timeout_ms)
            if events:
                if _has_data(events):
                    return True
                break         # error / hang-up only: let the deadline tick, do not spin
            if timeout_ms == 0:
                break
            remaining_ns = deadline_ns - time.monotonic_ns()
        if deadline_ns > time.monotonic_ns():
            self.sleep_until(deadline_ns)
        return _has_data(self._poller.poll(0))


class VirtualClock:
    """Simulated time that jumps to each deadline: the loop runs as fast as the world allows.

    `on_advance(t_ns)` is called with the new time whenever the clock advances (before the loop
    reads its inputs), so a simulated world can produce that instant's packets first.
    """

    def __init__(self, start_ns: int = 0, on_advance: Callable[[int], None] | None = None):
        self._now_ns = int(start_ns)
        self.on_advance = on_advance
        self._poller = select.poll()
        self._polled: tuple[int, ...] = ()

    def now_ns(self) -> int:
        return self._now_ns

    def advance_to(self, t_ns: int) -> None:
        if t_ns > self._now_ns:
            self._now_ns = t_ns
            if self.on_advance is not None:
                self.on_advance(t_ns)

    def advance_by(self, dt_ns: int) -> None:
        """advance_to(now + dt_ns): a test's or harness's fixed step."""
        self.advance_to(self._now_ns + int(dt_ns))

    def sleep_until(self, deadline_ns: int) -> None:
        self.advance_to(deadline_ns)

    def wait_readable(self, fds: Sequence[int], deadline_ns: int, earliest_ns: int = 0) -> bool:
        self.advance_to(deadline_ns)
        if not fds:
            return False
        _register(self, fds)
        return _has_data(self._poller.poll(0))


class _CallableClock:
    """Adapter for the deprecated `clock_ns=` keyword: a callable returning ns."""

    def __init__(self, clock_ns: Callable[[], int]):
        self.now_ns = clock_ns


_shared_monotonic: MonotonicClock | None = None


def as_clock(clock=None, clock_ns: Callable[[], int] | None = None):
    """The clock object a device client uses: `clock` (an object with now_ns()), else the
    deprecated `clock_ns` callable wrapped, else one shared MonotonicClock."""
    global _shared_monotonic
    if clock is not None:
        if not callable(getattr(clock, "now_ns", None)):
            raise TypeError("clock= takes an object with now_ns() (medportd.rt.clock)")
        return clock
    if clock_ns is not None:
        return _CallableClock(clock_ns)
    if _shared_monotonic is None:
        _shared_monotonic = MonotonicClock()
    return _shared_monotonic


def _register(clock, fds: Sequence[int]) -> None:
    fds = tuple(fds)
    if fds != clock._polled:
        for fd in clock._polled:
            clock._poller.unregister(fd)
        for fd in fds:
            clock._poller.register(fd, select.POLLIN)
        clock._polled = fds


_BROKEN = select.POLLHUP | select.POLLERR | select.POLLNVAL


def _has_data(events) -> bool:
    """True if some descriptor has data and is healthy. A hung-up stream also reports POLLIN
    (EOF is readable): it must not pace the loop, so any error or hang-up bit disqualifies."""
    for _fd, mask in events:
        if mask & select.POLLIN and not mask & _BROKEN:
            return True
    return False
