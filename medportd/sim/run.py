"""Running a device simulator as its own program: until SIGINT/SIGTERM or for a set time."""

from __future__ import annotations

import signal
import threading


def run_until_stopped(stop, seconds: float | None = None) -> None:
    """Block until SIGINT or SIGTERM (or `seconds` passed, when given), then call `stop()`.
    The simulator runs in its own threads meanwhile."""
    done = threading.Event()
    previous = {signum: signal.signal(signum, lambda *_: done.set())
                for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        done.wait(seconds)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        stop()
