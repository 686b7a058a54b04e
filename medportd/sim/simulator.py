"""The lifecycle every device simulator shares (QTM server, IMU modem, YRC1000 controller,
gripper).

- `start()` opens the simulator's sockets or pty (and, for those that run their own clock in a
  thread from the start, starts it) and returns the simulator; it records `start_ns`.
- `close()` closes everything and joins its threads. Idempotent. `stop()` is the same call
  (the older name of the QTM server and the IMU modem).
- A `with` block starts the simulator unless `start()` was called already (so both
  `with QtmServer(...) as server` and `with YrcControllerSim(cfg).start() as sim` work) and
  closes it on the way out.

Each simulator implements `start()` (calling `_mark_started()`) and `close()`; this class holds
only what would otherwise be copied into each of them.
"""

from __future__ import annotations

import time


class Simulator:
    """Mixin: `start_ns`, `stop()`, the `with` block. Subclasses define `start()` and `close()`."""

    _t0_ns: int = 0          # CLOCK_MONOTONIC at start(); 0: not started

    def start(self):
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def _mark_started(self) -> None:
        """Called by `start()` once the simulator is open: its time 0 in real time."""
        self._t0_ns = time.monotonic_ns()

    @property
    def start_ns(self) -> int:
        """CLOCK_MONOTONIC at `start()` (0: not started): the simulator's time 0 in real time."""
        return self._t0_ns

    @property
    def started(self) -> bool:
        """True once `start()` has run (and still after `close()`)."""
        return self._t0_ns != 0

    def stop(self) -> None:
        """The same as `close()`. Idempotent."""
        self.close()

    def __enter__(self):
        return self if self.started else self.start()

    def __exit__(self, *exc) -> None:
        self.close()
