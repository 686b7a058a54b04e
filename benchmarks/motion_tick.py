"""IK + smoothing + validation together: time per 250 Hz tick (target p99 <= 200 us).

Runs `MotionStage.track` on the hover-like trajectory of `benchmarks/tracking.py` (predicted
40 ms ahead, with target velocity and acceleration: case (c)), as the daemon's tick would:
garbage collector collected, frozen and disabled first (README, "The daemon": start-up).
Prints p50 / p99 / p99.9 / max of the whole stage and of each part (IK, differential map,
Ruckig, validation), and the machine's load average, since the figures are wall-clock.

    python benchmarks/motion_tick.py [--seconds 60] [--paced] [--rt]
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from medportd.config import load_config  # noqa: E402
from medportd.motion.stage import MotionStage  # noqa: E402
from bench_common import (RT_HELP, Aim, add_config_arguments, judged,  # noqa: E402
                          realtime_like_the_daemon)
from tracking import ScriptedHover, yaw_rate_of  # noqa: E402

CYCLE_S = 0.004


def percentiles(values_ns: np.ndarray) -> str:
    us = values_ns / 1e3
    return (f"p50 {np.percentile(us, 50):6.1f}  p99 {np.percentile(us, 99):6.1f}  "
            f"p99.9 {np.percentile(us, 99.9):6.1f}  max {us.max():7.1f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--prediction-ms", type=float, default=40.0)
    parser.add_argument("--paced", action="store_true",
                        help="tick at 250 Hz to absolute deadlines (as the loop does) instead of "
                             "back to back; the run then takes --seconds of wall time")
    parser.add_argument("--rt", action="store_true", help=RT_HELP)
    args = parser.parse_args(argv)
    if args.rt:
        realtime_like_the_daemon()
    config = load_config(args.config, args.overrides)
    stage = MotionStage(config)
    truth = ScriptedHover()
    ticks = int(args.seconds / CYCLE_S)
    tau = args.prediction_ms / 1e3
    inputs = []
    for k in range(ticks):
        t = truth.truth(k * CYCLE_S)
        p, v, a = t.position_m, t.velocity_mps, t.acceleration_mps2
        inputs.append((p + v * tau + a * (tau * tau / 2), float(t.euler_rad[2]), v + a * tau,
                       yaw_rate_of(t), a.copy()))
    ik = stage.ik
    budget = ik.max_iterations
    ik.max_iterations = 200
    start = ik.solve_yaw(inputs[0][0], inputs[0][1], 0.5 * (ik.lower_rad + ik.upper_rad))
    ik.max_iterations = budget
    stage.reset(start.q_rad.copy())
    total = np.zeros(ticks, dtype=np.int64)
    parts = {name: np.zeros(ticks, dtype=np.int64) for name in ("ik", "map", "ruckig", "validate")}
    clock = time.perf_counter_ns
    gc.collect()
    gc.freeze()
    gc.disable()
    # 1) the stage as the loop calls it
    deadline = time.monotonic_ns()
    for k, (p, yaw, v, yaw_rate, a) in enumerate(inputs):
        if args.paced:
            deadline += int(CYCLE_S * 1e9)
            pause = deadline - time.monotonic_ns()
            if pause > 0:
                time.sleep(pause / 1e9)
        t0 = clock()
        stage.track(p, yaw, v, yaw_rate, a, 0.0)
        total[k] = clock() - t0
    counts = stage.validator.counts.copy()
    fk_skipped = stage.validator.fk_skipped
    # 2) the same parts, timed one by one (a second pass over the trajectory)
    stage.reset(start.q_rad.copy())
    for k, (p, yaw, v, yaw_rate, a) in enumerate(inputs):
        t0 = clock()
        result = ik.solve_yaw(p, yaw, stage.q_ik)
        t1 = clock()
        stage.q_ik[:] = result.q_rad
        qd, qdd = stage.differential.map(v, yaw_rate, a, 0.0)
        t2 = clock()
        stage.smoother.update(result.q_rad, qd, qdd)
        t3 = clock()
        stage.validator.validate(stage.smoother.q_setpoint)
        t4 = clock()
        parts["ik"][k], parts["map"][k] = t1 - t0, t2 - t1
        parts["ruckig"][k], parts["validate"][k] = t3 - t2, t4 - t3
    gc.enable()
    load = os.getloadavg()
    print(f"motion stage per tick, {ticks} ticks ({args.seconds:g} s of the hover trajectory, "
          f"case (c), prediction {args.prediction_ms:g} ms, "
          f"{'paced at 250 Hz' if args.paced else 'back to back'}); load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
    print(f"  whole stage [us]: {percentiles(total)}")
    p99 = float(np.percentile(total / 1e3, 99))
    print(f"  whole stage p99 [us]: {judged(p99, Aim('<=', 200, 'us'))}")
    print("  parts, timed one by one in a second, back-to-back pass:")
    for name, values in parts.items():
        print(f"  {name:<16} [us]: {percentiles(values)}")
    print(f"  validator refusals: {int(counts.sum())}, Ruckig errors: {stage.smoother.error_count}, "
          f"task-space FK skipped (proven inside T) on {fk_skipped} of {ticks} ticks")
    return 0


if __name__ == "__main__":
    sys.exit(main())
