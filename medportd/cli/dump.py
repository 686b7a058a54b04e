"""The loop shared by the commissioning dumps (`qtm-dump`, `imu-dump`): wait on the device's
descriptor, poll, emit each sample, stop after N samples or a timeout, then one summary line."""

from __future__ import annotations

import json
import select
import sys
import time
from typing import Callable


def stream(device, frames: int, timeout_s: float, emit: Callable[[object], None],
           lost: Callable[[], bool] = lambda: False) -> tuple[int, int]:
    """Poll `device` (`fileno()`, `poll()`) and `emit` every sample until `frames` were emitted
    (0: until interrupted), no sample came for `timeout_s`, or `lost()` says the device is gone.
    Returns (samples emitted, exit status: 0 done, 1 timed out or lost). Ctrl-C ends it quietly."""
    emitted = 0
    status = 0
    last_sample_ns = time.monotonic_ns()
    try:
        while frames <= 0 or emitted < frames:
            fd = device.fileno()
            if fd >= 0:
                select.select([fd], [], [], 0.05)
            sample = device.poll()
            now = time.monotonic_ns()
            if lost():
                status = 1
                break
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
