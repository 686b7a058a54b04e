"""Reading a pyserial port straight from its file descriptor, inside the tick.

pyserial stays the way ports are opened and configured (URLs, baud rate, termios); in the tick
its `in_waiting` (an ioctl) and `read` (a select, then a read, then pyserial's own checks) cost
two or three system calls and several Python frames per poll. A port with a descriptor of its
own (a tty, a pty) is read instead with one `readinto` of an unbuffered `io.FileIO` on that
descriptor: no copy, no allocation, and None rather than an exception when nothing waits.

A read that finds a tty's line discipline empty is not free: Linux's n_tty_read first waits for
the tty layer's pending hand-over of received bytes (tty_buffer_flush_work, a kworker), which
under load took milliseconds (the gripper poll's p99 went from 67 us to 1.2 ms when it read
without asking first). A caller that must never wait asks FIONREAD first (what the line
discipline already holds; an ioctl that does not wait) and reads only when it is > 0, as
pyserial's in_waiting + read did. Both clients (gripper, IMU) do. The price: bytes still in the
hand-over at poll time are read at the next poll (one tick later) instead of after the wait. A
pty with a writer every 4 ms, polled at random offsets under SCHED_FIFO on one CPU: read-only
polls p99 90-343 us, p99.9 1.4-3.0 ms, max 2.7-13 ms; FIONREAD first p99 18-21 us, p99.9
87-159 us, max 160-177 us (two pairs each, load ~5).

On a tty pyserial leaves VMIN = VTIME = 0, where an empty read means "no data" and a hang-up
cannot be told apart. `descriptor_reader` sets VMIN = 1 (with O_NONBLOCK): no data is None
(EAGAIN), an empty read (0) or an OSError (EIO) is a vanished port.
"""

from __future__ import annotations

import io
import os


def descriptor_reader(port):
    """(fd, readinto) for a pyserial port with a descriptor of its own, made non-blocking;
    (-1, None) for a URL handler without one (`socket://`, `loop://`: use the port's methods).
    `readinto(buffer)` returns the bytes read, None when nothing waits, 0 when the port hung
    up (and raises OSError when it is gone)."""
    if getattr(port, "_socket", None) is not None:      # socket:// has no fd of its own
        return -1, None
    try:
        fd = port.fileno()
        os.set_blocking(fd, False)
    except Exception:                 # a URL handler without a descriptor of its own
        return -1, None
    if os.isatty(fd):
        import termios
        attributes = termios.tcgetattr(fd)
        attributes[6][termios.VMIN] = 1
        attributes[6][termios.VTIME] = 0
        termios.tcsetattr(fd, termios.TCSANOW, attributes)
    return fd, io.FileIO(fd, "rb", closefd=False).readinto
