"""The one interface every device client follows (libfranka's `Robot`, python-can's `BusABC`).

The station's tick handler sees the QTM client, the IMU reader, the robot link and the gripper
through this surface only, so "arm only when every input is fresh and healthy" is one loop over
the devices, and a new backend (a simulator, a replay) is a subclass, never a special case.

Lifecycle (all clients):

- `open()` sets the device up. Bounded (each client documents its bound). It raises only for
  what a retry cannot fix (a config value that cannot work: an unresolvable host, a port that
  cannot be bound, a body not defined in QTM) as `DeviceError` naming the key; a peer that is
  simply not there yet leaves the device `DOWN` with the reason in `last_error`, and
  `maintain()` tries again.
- `maintain(now_ns)` does the reconnection work (reopen a vanished port, reconnect a lost link,
  restart the robot link once the controller saw the old connection close). It may block
  briefly and is called outside the read phase (after `write`), never inside `poll`.
- `poll()` drains everything queued without blocking and returns the newest valid sample, or
  None when nothing new arrived. Stale, duplicate and malformed input is dropped and counted in
  `counters`. The returned object is owned by the client and overwritten by the next poll.
- `close()` releases everything; idempotent.

State (all clients, cheap enough to read every tick):

- `fileno()`: the descriptor that becomes readable when a sample arrives (-1: none open).
- `health()`: a `DeviceHealth` (the coarse, common level) and `health_detail()`: the
  client's own enum name or reason ("LINK_LOST", "QTM not measuring", "FEEDBACK_NOT_FOLLOWING").
- `last_sample_ns`: clock time (the client's clock) of the newest valid sample, 0 before any.
  `sample_age_s(now_ns)` is derived from it (inf before any).
- `counters`: a dataclass of monotonic counts with `as_dict()`.
- `last_error`: the text of the latest set-up or link failure (None: none yet).

Clocks: every client takes a clock object with `now_ns()` (`medportd.rt.clock`), the same one
the loop runs on, so a virtual clock drives clients, simulators and loop in lockstep.
"""

from __future__ import annotations

import abc
import enum
import math


class DeviceHealth(enum.IntEnum):
    """The common health level, best first. Only OK may arm; FAULT latches until a new open."""
    OK = 0          # samples flow and the device reports nothing wrong
    STARTING = 1    # opened, no valid sample yet (or the link is still being set up)
    STALE = 2       # link up, but no valid sample within the device's freshness limit
    DOWN = 3        # link lost or peer absent; maintain() is reconnecting
    FAULT = 4       # the device reports a fault (alarm, DEMO_MODE, gripper fault)
    CLOSED = 5      # not opened, or closed


class Device(abc.ABC):
    """Base class of the device clients. Subclasses set `name` and implement the abstract
    methods; `last_sample_ns`, `last_error` and `counters` are plain attributes."""

    name = "device"
    last_sample_ns = 0
    last_error: str | None = None

    @abc.abstractmethod
    def open(self) -> None:
        """Set up (bounded). Raises DeviceError only for what a retry cannot fix."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release everything; idempotent."""

    @abc.abstractmethod
    def fileno(self) -> int:
        """The descriptor that becomes readable when a sample arrives; -1 when none is open."""

    @abc.abstractmethod
    def poll(self):
        """Drain without blocking; the newest valid sample, or None."""

    @abc.abstractmethod
    def health(self) -> DeviceHealth:
        """The common health level now."""

    def health_detail(self) -> str:
        """The client's own name for its state (its enum member or a reason)."""
        return self.health().name

    def maintain(self, now_ns: int) -> None:
        """Reconnection work outside the read phase. Default: nothing to do."""

    def sample_age_s(self, now_ns: int) -> float:
        """Seconds since the newest valid sample (inf before any)."""
        last = self.last_sample_ns
        return (now_ns - last) * 1e-9 if last else math.inf


def reopen_when_due(device, now_ns: int, interval_s: float) -> bool:
    """maintain() of a device on a port that can vanish (IMU modem, gripper): when `lost` and
    its `_next_reopen_ns` has come, one `open(strict=True)` attempt (a retry `interval_s` later
    if it fails: `counters.reopen_failures`, `last_error`; `counters.reopens` when it works).
    Returns True if the port was reopened. Never raises."""
    if not device.lost or now_ns < device._next_reopen_ns:
        return False
    device._next_reopen_ns = now_ns + int(interval_s * 1e9)
    try:
        device.open(strict=True)
    except Exception as exc:              # DeviceError, or anything a port driver raises
        device.counters.reopen_failures += 1
        device.last_error = str(exc)
        return False
    device.counters.reopens += 1
    return True

