"""Lockstep drivers: wait (bounded) until the bytes a simulator wrote can be read.

A pty hands what the simulator wrote to the reader's side through the kernel's flip buffer, a
TCP socket through the network stack: a few microseconds after the write, not inside it. A
driver that must see the bytes in the same tick waits until they are there, counted with
FIONREAD on a descriptor of the reader's side (the reader's own, or the pty slave the simulator
keeps open: `ImuModem.slave_fd`, `GripperSim.slave_fd`).

The handover is mostly done at once or within microseconds, so the descriptor is polled
`SPIN_POLLS` times (about a microsecond each) before the first sleep: a sleep costs a trip
through the scheduler. Then it sleeps 50 us between polls, up to the timeout.
"""

from __future__ import annotations

import array
import fcntl
import select
import termios
import time

SPIN_POLLS = 40                  # FIONREAD polls before the first sleep
SLEEP_S = 0.00005                # between polls after that

_WAITING = array.array("i", [0])


def bytes_waiting(fd: int) -> int:
    """How many bytes wait to be read on `fd` (FIONREAD); -1 for no descriptor (fd < 0) or one
    the ioctl refuses (closed)."""
    if fd < 0:
        return -1
    try:
        fcntl.ioctl(fd, termios.FIONREAD, _WAITING, True)
    except OSError:
        return -1
    return _WAITING[0]


def wait_until_waiting(fd: int, count: int, timeout_s: float) -> bool:
    """Wait until at least `count` bytes wait on `fd`: True once they do (at once for
    count <= 0), False when `timeout_s` [s, wall clock] passed or the descriptor is gone."""
    if count <= 0:
        return True
    for _ in range(SPIN_POLLS):
        waiting = bytes_waiting(fd)
        if waiting >= count:
            return True
        if waiting < 0:
            return False
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        select.select([], [], [], SLEEP_S)
        waiting = bytes_waiting(fd)
        if waiting >= count:
            return True
        if waiting < 0:
            return False
    return False
