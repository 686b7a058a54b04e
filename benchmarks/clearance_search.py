"""Time the ARMED back-off's clearance search (medportd/catching/clearance.py), the extra cost
of a state machine step while a low aircraft is waited for.

    python benchmarks/clearance_search.py [--calls N] [--rt]

One `ClearanceSearch.choose` (every candidate scored over the horizon) per call, the four moving
candidates set first as the state machine does, on an aircraft crossing T low. Prints p50 / p99
/ p99.9 in microseconds and a verdict against the aim: p99 <= 100 us (the whole catch step's
p99 aim is 50 us in SYNC, where the search does not run; the wired tick's p99.9 aim is 500 us).
The GC is disabled during the timing, as in the daemon.
"""

from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_common import RT_HELP, Aim, judged, realtime_like_the_daemon  # noqa: E402
from medportd.catching.clearance import BETWEEN, LEFT, LEGACY, RIGHT  # noqa: E402
from medportd.catching.clearance import ClearanceSearch  # noqa: E402
from medportd.catching.task_space import TaskSpace  # noqa: E402
from medportd.config import Config  # noqa: E402

AIM_P99 = Aim("<=", 100.0, "us")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000, help="timed calls (default 20000)")
    parser.add_argument("--rt", action="store_true", help=RT_HELP)
    args = parser.parse_args(argv)
    if args.calls < 100:
        print("error: --calls must be at least 100", file=sys.stderr)
        return 2
    if args.rt:
        realtime_like_the_daemon()
    c = Config().catch
    search = ClearanceSearch(c, TaskSpace(c.task_space))
    out = np.empty(args.calls)
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for i in range(-500, args.calls):
            t = 0.004 * i
            px, py = 0.6 + 0.2 * math.sin(0.5 * t), -0.4 + 0.5 * math.sin(0.3 * t)
            vx, vy = 0.1 * math.cos(0.5 * t), 0.15 * math.cos(0.3 * t)
            start = clock()
            search.set_moving(LEGACY, 0.5, -0.2, 0.0, 0.0, False)
            search.set_moving(BETWEEN, px, py, vx, vy)
            search.set_moving(LEFT, px, py + 0.25, vx, vy)
            search.set_moving(RIGHT, px, py - 0.25, vx, vy)
            search.choose(px, py, 1.37, vx, vy, -0.05, 0.2, 0.5, -0.2, 1.3, 0.5, -0.2)
            stop = clock()
            if i >= 0:
                out[i] = (stop - start) / 1e3
    finally:
        gc.enable()
    p50, p99, p999 = np.percentile(out, [50, 99, 99.9])
    print(f"clearance search ({search.count} candidates), {args.calls} calls [us]: "
          f"p50 {p50:.1f}  p99 {judged(p99, AIM_P99)}  p99.9 {p999:.1f}")
    return 0 if AIM_P99.met(p99) else 1


if __name__ == "__main__":
    sys.exit(main())
