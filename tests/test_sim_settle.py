"""Lockstep settling (medportd.sim.settle): waiting, bounded, until written bytes can be read."""

from __future__ import annotations

import os
import tty

from medportd.sim.settle import bytes_waiting, wait_until_waiting


def test_bytes_written_to_a_pty_are_counted_on_its_reader_side_once_handed_over():
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        assert bytes_waiting(slave) == 0
        assert wait_until_waiting(slave, 1, 0.01) is False          # nothing written: times out
        os.write(master, b"x" * 39)
        assert wait_until_waiting(slave, 39, 2.0) is True
        assert bytes_waiting(slave) == 39
        assert wait_until_waiting(slave, 40, 0.01) is False         # never more than was written
        assert wait_until_waiting(slave, 0, 0.0) is True            # nothing to wait for
    finally:
        os.close(master)
        os.close(slave)


def test_no_descriptor_or_a_closed_one_counts_nothing_and_is_not_waited_for():
    unused = os.sysconf("SC_OPEN_MAX") - 1          # the highest number: never opened here
    for fd in (-1, unused):
        assert bytes_waiting(fd) == -1
        assert wait_until_waiting(fd, 1, 5.0) is False
