"""The loop shared by the commissioning dumps (`qtm-dump`, `imu-dump`): wait on the device's
descriptor, poll, emit each sample, stop after N samples or a timeout, then one summary line.
While it runs it says on stderr when the link drops and when it is back (the device reconnects
on its own; the dump runs on), not only in the final counters."""

from __future__ import annotations

import json
import select
import sys
import time
from dataclasses import dataclass
from typing import Callable


@dataclass
class LinkWatch:
    """How a dump sees its device's link: `up()` says whether it is up now, `why()` what went
    wrong when it is not, `maintain(now_ns)` (optional) reconnects outside a poll."""
    tool: str
    up: Callable[[], bool]
    why: Callable[[], str | None]
    maintain: Callable[[int], object] | None = None
    losses: int = 0
    recoveries: int = 0

    def check(self, was_up: bool, now_ns: int) -> bool:
        if self.maintain is not None:
            self.maintain(now_ns)
        is_up = self.up()
        if was_up and not is_up:
            self.losses += 1
            print(f"{self.tool}: link lost: {self.why() or 'no reason given'}; reconnecting",
                  file=sys.stderr, flush=True)
        elif is_up and not was_up:
            self.recoveries += 1
            print(f"{self.tool}: link back", file=sys.stderr, flush=True)
        return is_up


def stream(device, frames: int, timeout_s: float, emit: Callable[[object], None],
           link: LinkWatch | None = None) -> tuple[int, int]:
    """Poll `device` (`fileno()`, `poll()`) and `emit` every sample until `frames` were emitted
    (0: until interrupted) or no sample came for `timeout_s` (while the link is down too).
    Returns (samples emitted, exit status: 0 done, 1 timed out). Ctrl-C ends it quietly."""
    emitted = 0
    status = 0
    last_sample_ns = time.monotonic_ns()
    link_up = link.up() if link is not None else True
    try:
        while frames <= 0 or emitted < frames:
            fd = device.fileno()
            if fd >= 0:
                select.select([fd], [], [], 0.05)
            else:
                time.sleep(0.05)
            sample = device.poll()
            now = time.monotonic_ns()
            if link is not None:
                link_up = link.check(link_up, now)
            if sample is None:
                if now - last_sample_ns > timeout_s * 1e9:
                    status = 1
                    break
                continue
            last_sample_ns = now
            emitted += 1
            emit(sample)
            sys.stdout.flush()
    except KeyboardInterrupt:
        pass
    return emitted, status


def print_summary(summary: dict, as_json: bool) -> None:
    """The closing line: `{"summary": {...}}` with --json, else `summary: k v, ...`."""
    if as_json:
        print(json.dumps({"summary": summary}))
    else:
        print("summary: " + ", ".join(f"{k} {v}" for k, v in summary.items()))
    sys.stdout.flush()
