"""Time one filter tick: both stages, two corrections (QTM and IMU) and one prediction each.

    python benchmarks/filter_step.py [--ticks N] [--no-rt]

Prints p50 / p99 / p99.9 / max in microseconds for: the tick with both sources, the tick with
QTM missing, and `predict(horizon)` (the setpoint prediction the loop makes each tick). The aim
(issue 5) is tick p99 <= 100 us. Like the daemon, the measurement runs with the garbage
collector frozen and disabled and, unless --no-rt, under SCHED_FIFO (priority 80, pinned to the
last CPU) when the process may; it says which. Samples are a seeded hover flight with the paper's
sensor noise. The run is short (~2 s) so that real-time priority never starves a shared host.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from medportd.config import FilterConfig  # noqa: E402
from medportd.estimation.filter import Prediction, TwoStageFilter  # noqa: E402
from medportd.sim.aircraft import HoverAircraft, ideal_sensor_log  # noqa: E402
from bench_common import Aim, judged  # noqa: E402


def stats(ns):
    us = np.asarray(ns) / 1e3
    return (f"p50 {np.median(us):6.1f}  p99 {np.quantile(us, 0.99):6.1f}  "
            f"p99.9 {np.quantile(us, 0.999):6.1f}  max {us.max():7.1f}  (us, n={us.size})")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--no-rt", action="store_true", help="do not ask for SCHED_FIFO")
    args = parser.parse_args(argv)
    n = args.ticks
    t = np.arange(n) * 0.004
    log = ideal_sensor_log(HoverAircraft(seed=1), t, np.random.default_rng(1))
    times = [float(x) for x in t]
    qtm = [(log["qtm_position_m"][i], log["qtm_rotation"][i]) for i in range(n)]
    imu = [(log["gyro_radps"][i], log["accel_mps2"][i]) for i in range(n)]
    filt = TwoStageFilter(FilterConfig(), 0.004)
    out = Prediction()
    for i in range(1000):                    # converge first
        filt.tick(times[i], qtm[i], imu[i])
    gc.collect()
    gc.freeze()
    gc.disable()
    rt = "SCHED_OTHER (--no-rt)"
    if not args.no_rt:
        try:
            cpu = max(os.sched_getaffinity(0))
            os.sched_setaffinity(0, {cpu})
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(80))
            rt = f"SCHED_FIFO 80 on CPU {cpu}"
        except (OSError, AttributeError) as exc:
            rt = f"SCHED_OTHER (SCHED_FIFO refused: {exc})"
    for i in range(1000, 1200):              # settle on the new CPU and scheduling class
        filt.tick(times[i], qtm[i], imu[i])
        filt.predict(0.044, out)
    clock = time.perf_counter_ns
    both, qtm_missing, predict = [], [], []
    for i in range(1200, n):
        if i % 10 == 0:
            t0 = clock()
            filt.tick(times[i], None, imu[i])
            t1 = clock()
            qtm_missing.append(t1 - t0)
        else:
            t0 = clock()
            filt.tick(times[i], qtm[i], imu[i])
            t1 = clock()
            both.append(t1 - t0)
        t0 = clock()
        filt.predict(0.044, out)
        predict.append(clock() - t0)
    if not args.no_rt:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, AttributeError):
            pass
    gc.enable()
    print(f"filter_step: {platform.python_implementation()} {platform.python_version()}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, {rt}")
    print(f"tick, QTM + IMU (2 corrections + 1 prediction per stage): {stats(both)}")
    print(f"tick, IMU only:                                            {stats(qtm_missing)}")
    print(f"predict(0.044 s) with covariance:                          {stats(predict)}")
    p99 = np.quantile(np.asarray(both) / 1e3, 0.99)
    print(f"tick (QTM + IMU) p99 [us]: {judged(float(p99), Aim('<=', 100, 'us'))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
