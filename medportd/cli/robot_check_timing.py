"""When the controller's states arrived, apart from when robot-check looked (issue 9 §3).

A state that robot-check takes off the socket late was not necessarily sent late: the checker
may have woken late. The kernel stamps every datagram as it is received (`SIOCGSTAMPNS`, the
stamp of the last datagram read on the socket; on loopback that is the sender's `sendto`), so
two figures come apart:

- the controller's timing: each state's kernel arrival against when it was due: k sequence
  numbers after the previous state, k cycles of 4 ms later, and not before our command
  answering the previous state was sent (in RUN the controller waits up to a cycle for that
  command and sends its next state when it comes: a late answer delays the next state, and
  that is the host's lateness, not the controller's). A state more than half a cycle later
  than due is a *late state*: the controller (or the network) was late, whatever the
  checker did. A silence at the end of the run counts the same way.
- the host's timing: kernel arrival -> taken off the socket (`host_late`), a figure only. A
  checker that is so late that the controller misses its command shows up in the
  controller's own report (RUN_STALL), which is judged. When one read drains several
  states (the checker was late), the oldest one's arrival is taken as the newest's less one
  cycle per state (their own stamps are gone), and the interval is judged from the last
  known arrival to the newest, over as many sequence numbers.

Isolated late states are within a budget (`LATE_BUDGET` of the states; libfranka judges its
link the same way, by the share of the last 100 commands received): on a shared PC even a
SCHED_FIFO 95 thread wakes several ms late now and then (cyclictest on the development VM:
up to 12 ms), so a simulated controller is too. A controller that is late often exceeds it;
one that falls silent for `devices.yrc.link_timeout_s` is LINK_LOST (a fault) whatever the
budget.

Without kernel stamps (not Linux) the read time stands in for the arrival (`kernel=False`), and
the checker's own lateness then counts toward the controller's.
"""

from __future__ import annotations

import fcntl
import struct
import time

import numpy as np

SIOCGSTAMPNS = 0x8907            # asm-generic sockios (SIOCGSTAMPNS_OLD on 64-bit: timespec)
LATE_LISTED = 20                 # late states listed by time in the report
LATE_BUDGET = 0.01               # late states tolerated, as a share of the states
HOST_RING = 1 << 16


class KernelRxStamp:
    """The kernel's receive time of the last datagram read from a socket, on CLOCK_MONOTONIC
    [ns]. `enable()` once (datagrams received before it carry no stamp); `read()` after
    each read; None when the socket has no stamp (or the platform none)."""

    def __init__(self, fd: int):
        self.fd = fd
        self._buf = bytearray(16)
        self.available = False
        self.offset_ns = 0          # CLOCK_REALTIME - CLOCK_MONOTONIC (stamps are REALTIME)

    def enable(self) -> bool:
        try:
            fcntl.ioctl(self.fd, SIOCGSTAMPNS, self._buf, True)   # turns stamping on
        except OSError as exc:
            if exc.errno != 2:      # ENOENT: nothing stamped yet, stamping now on
                return False
        self.offset_ns = self._realtime_offset()
        self.available = True
        return True

    @staticmethod
    def _realtime_offset() -> int:
        best = None
        for _ in range(5):          # the tightest of a few back-to-back reads
            m0 = time.monotonic_ns()
            r = time.clock_gettime_ns(time.CLOCK_REALTIME)
            m1 = time.monotonic_ns()
            if best is None or m1 - m0 < best[0]:
                best = (m1 - m0, r - (m0 + m1) // 2)
        return best[1]

    def read(self) -> int | None:
        if not self.available:
            return None
        try:
            fcntl.ioctl(self.fd, SIOCGSTAMPNS, self._buf, True)
        except OSError:
            return None
        sec, nsec = struct.unpack_from("qq", self._buf)
        return sec * 1_000_000_000 + nsec - self.offset_ns


def _percentiles_us(samples_ns) -> dict:
    if len(samples_ns) == 0:
        return {"p50": None, "p99": None, "p999": None, "max": None}
    us = np.asarray(samples_ns, dtype=np.float64) / 1000.0
    return {"p50": round(float(np.percentile(us, 50)), 1),
            "p99": round(float(np.percentile(us, 99)), 1),
            "p999": round(float(np.percentile(us, 99.9)), 1),
            "max": round(float(us.max()), 1)}


class ArrivalMonitor:
    """Late states by arrival time and the controller's sequence; the host's lateness apart.

    `reference(seq, t_ns)`: a state known to have arrived by t_ns (the start-up's state: its
    read time, an upper bound of its arrival, so a later state is judged leniently).
    `arrival(seq, arrival_ns, read_ns)`: a state, its arrival (kernel) and read time [ns,
    monotonic]. `answered(t_ns)`: our command answering the last state was sent at t_ns.
    `unstamped(seq)`: a state whose arrival is not known (the interval to the next one is not
    judged). `finish(end_ns)`: the end of the run; a silence since the last state (or since
    our answer to it) longer than allowed is a late state too."""

    def __init__(self, period_ns: int, t0_ns: int):
        self.period_ns = int(period_ns)
        self.slack_ns = self.period_ns // 2
        self.t0_ns = t0_ns
        self.late_states = 0
        self.late_at: list[dict] = []
        self.unstamped_states = 0
        self.stamped_states = 0
        self.max_late_ns = 0
        self._host = np.zeros(HOST_RING, dtype=np.int64)
        self._host_count = 0
        self._intervals = np.zeros(HOST_RING, dtype=np.int64)
        self._interval_count = 0
        self._prev_seq: int | None = None
        self._prev_ns = 0
        self._answered_ns = 0

    def reference(self, seq: int, t_ns: int) -> None:
        self._prev_seq, self._prev_ns, self._answered_ns = seq, t_ns, 0

    def answered(self, t_ns: int) -> None:
        self._answered_ns = t_ns

    def _late(self, late_ns: int, seq: int, at_ns: int) -> None:
        self.late_states += 1
        if late_ns > self.max_late_ns:
            self.max_late_ns = late_ns
        if len(self.late_at) < LATE_LISTED:
            self.late_at.append({"t_s": round((at_ns - self.t0_ns) / 1e9, 4), "seq": seq,
                                 "late_us": round(late_ns / 1e3, 1)})

    def arrival(self, seq: int, arrival_ns: int, read_ns: int, drained: int = 1) -> None:
        """`drained`: how many states this read took off the socket (the newest is `seq`)."""
        self.stamped_states += 1
        oldest = arrival_ns - (drained - 1) * self.period_ns
        if self._prev_seq is not None and oldest < self._prev_ns:
            oldest = self._prev_ns
        i = self._host_count & (HOST_RING - 1)
        self._host[i] = read_ns - oldest
        self._host_count += 1
        if self._prev_seq is not None:
            steps = (seq - self._prev_seq) & 0xFF
            if steps:
                interval = arrival_ns - self._prev_ns
                j = self._interval_count & (HOST_RING - 1)
                self._intervals[j] = interval // steps
                self._interval_count += 1
                due = max(self._prev_ns + steps * self.period_ns, self._answered_ns)
                late_ns = arrival_ns - due
                if late_ns > self.slack_ns:
                    self._late(late_ns, seq, arrival_ns)
        self._prev_seq, self._prev_ns, self._answered_ns = seq, arrival_ns, 0

    def unstamped(self, seq: int) -> None:
        self.unstamped_states += 1
        self._prev_seq, self._answered_ns = None, 0

    def finish(self, end_ns: int) -> None:
        """The silence after the last state, up to end_ns, judged like an interval of one step."""
        if self._prev_seq is None:
            return
        late_ns = end_ns - max(self._prev_ns + self.period_ns, self._answered_ns)
        if late_ns > self.slack_ns:
            self._late(late_ns, (self._prev_seq + 1) & 0xFF, end_ns)
        self._prev_seq = None

    def late_allowed(self, states: int) -> int:
        """How many late states a run of `states` states may have (LATE_BUDGET of them)."""
        return int(LATE_BUDGET * states)

    def host_late_us(self) -> dict:
        return _percentiles_us(self._host[:min(self._host_count, HOST_RING)])

    def interval_us(self) -> dict:
        """Arrival interval per controller cycle (kernel time), percentiles [us]."""
        return _percentiles_us(self._intervals[:min(self._interval_count, HOST_RING)])


class StallAttribution:
    """Which of the controller's RUN_STALL / RUN_OUT cycles this host caused.

    The controller stalls a cycle when no command came for its last state. It gives a client at
    least one cycle from a state's arrival to answer it (it sends each state before its next
    tick, then waits up to 4 ms for the command), so a stall after a state that this host
    answered within a cycle of its arrival is the link's: a lost command, or the controller
    itself. A stall after a state that went unanswered (drained together with a newer one: this
    host was asleep) or was answered later than that is the host's: a figure
    (`host_stall_cycles`), like the host's other lateness, not a finding about the link.

    Per read: `read(new_stalls, drained)` with the stalled states among the `drained` states
    this read took off the socket, then `answered(arrival_ns, answered_ns)` for its newest
    (or `unanswered()`). Only the newest state of a read is answered, so of n drained states
    the 2nd..nth followed an unanswered state, and the first followed the previous read's
    newest: at most n - 1 stalls of a read are the host's, n when that previous answer was
    late too. "In time" is within 7/8 of a cycle of the arrival (the window is at least a
    cycle from the state's send, and the arrival is a little after it)."""

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.host_stalls = 0
        self.link_stalls = 0
        self._prev_late = False

    def read(self, new_stalls: int, drained: int) -> None:
        if new_stalls <= 0:
            return
        # states 2..n of the read followed a state nobody answered; the first one followed
        # the previous read's newest, answered in time or not
        host = min(new_stalls, max(0, drained - 1) + (1 if self._prev_late else 0))
        self.host_stalls += host
        self.link_stalls += new_stalls - host

    def answered(self, arrival_ns: int, answered_ns: int) -> None:
        self._prev_late = answered_ns - arrival_ns > self.period_ns - self.period_ns // 8

    def unanswered(self) -> None:
        self._prev_late = True
