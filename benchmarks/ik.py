"""IK time per tick and accuracy while tracking a moving target (and from cold starts).

Tracking: the TCP target follows the hover-like trajectory of `benchmarks/tracking.py`
(`ScriptedHover`) at 250 Hz; each tick solves once, warm-started from the last solution, with
the tick's iteration budget (`robot.ik.max_iterations`). Prints time per solve (p50, p99, max),
iterations, the position/rotation error and the status counts. Cold starts: random targets in
T solved from the middle of the configuration type with a 200-step budget.

    python benchmarks/ik.py [--seconds 60] [--rt]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from medportd.config import load_config  # noqa: E402
from medportd.motion.ik import IkSolver, IkStatus  # noqa: E402
from medportd.motion.model import Hc10dtpModel  # noqa: E402
from bench_common import (RT_HELP, Aim, add_config_arguments, judged,  # noqa: E402
                          realtime_like_the_daemon)
from tracking import ScriptedHover  # noqa: E402

CYCLE_S = 0.004


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--cold", type=int, default=1000, help="cold-start targets")
    parser.add_argument("--rt", action="store_true", help=RT_HELP)
    args = parser.parse_args(argv)
    if args.rt:
        realtime_like_the_daemon()
    config = load_config(args.config, args.overrides)
    model = Hc10dtpModel(config.robot, config.frames.station_from_base)
    solver = IkSolver(model, config.robot)
    truth = ScriptedHover()
    ticks = int(args.seconds / CYCLE_S)
    targets = [truth.truth(k * CYCLE_S) for k in range(ticks)]
    cold = IkSolver(model, config.robot, dataclasses.replace(config.robot.ik, max_iterations=200))
    first = cold.solve_yaw(targets[0].position_m, float(targets[0].euler_rad[2]),
                           0.5 * (cold.lower_rad + cold.upper_rad))
    q = first.q_rad.copy()
    times_ns = np.zeros(ticks, dtype=np.int64)
    iterations = np.zeros(ticks, dtype=np.int64)
    position_error = np.zeros(ticks)
    rotation_error = np.zeros(ticks)
    statuses = np.zeros(ticks, dtype=np.int64)
    gc.collect()
    gc.freeze()
    gc.disable()
    clock = time.perf_counter_ns
    for k, target in enumerate(targets):
        position = target.position_m
        yaw = float(target.euler_rad[2])
        start = clock()
        result = solver.solve_yaw(position, yaw, q)
        times_ns[k] = clock() - start
        q[:] = result.q_rad
        iterations[k] = result.iterations
        position_error[k] = result.position_error_m
        rotation_error[k] = result.rotation_error_rad
        statuses[k] = result.status
    gc.enable()
    us = times_ns / 1e3
    print(f"IK tracking the hover trajectory: {ticks} ticks ({args.seconds:g} s at 250 Hz), "
          f"budget {config.robot.ik.max_iterations} iterations, tolerance "
          f"{config.robot.ik.position_tolerance_m * 1e3:g} mm / "
          f"{config.robot.ik.rotation_tolerance_rad * 1e3:g} mrad")
    print(f"  time per solve [us]: p50 {np.percentile(us, 50):.1f}  p99 "
          f"{judged(float(np.percentile(us, 99)), Aim('<=', 100, 'us'))}"
          f"  p99.9 {np.percentile(us, 99.9):.1f}  max {us.max():.1f}")
    counts = np.bincount(iterations)
    print("  iterations: " + ", ".join(f"{i}: {c}" for i, c in enumerate(counts) if c))
    print(f"  position error [mm]: p99 {1e3 * np.percentile(position_error, 99):.4f}  max "
          f"{1e3 * position_error.max():.4f}")
    print(f"  rotation error [mrad]: p99 {1e3 * np.percentile(rotation_error, 99):.4f}  max "
          f"{1e3 * rotation_error.max():.4f}")
    print("  status: " + ", ".join(f"{IkStatus(s).name} {c}" for s, c in
                                   enumerate(np.bincount(statuses)) if c))

    rng = np.random.default_rng(7)
    ts = config.catch.task_space
    lo = np.array([ts.x_m[0], ts.y_m[0], ts.z_m[0]])
    hi = np.array([ts.x_m[1], ts.y_m[1], ts.z_m[1]])
    middle = 0.5 * (cold.lower_rad + cold.upper_rad)
    cold_status = np.zeros(args.cold, dtype=np.int64)
    cold_iterations = np.zeros(args.cold, dtype=np.int64)
    cold_error = np.zeros(args.cold)
    cold_us = np.zeros(args.cold)
    for i in range(args.cold):
        target = rng.uniform(lo, hi)
        yaw = rng.uniform(-0.3, 0.3)
        start = clock()
        result = cold.solve_yaw(target, yaw, middle)
        cold_us[i] = (clock() - start) / 1e3
        cold_status[i] = result.status
        cold_iterations[i] = result.iterations
        cold_error[i] = result.position_error_m
    ok = cold_status == IkStatus.OK
    print(f"cold starts: {args.cold} random targets in T, yaw +-0.3 rad, from the middle of the "
          f"configuration type")
    print("  status: " + ", ".join(f"{IkStatus(s).name} {c}" for s, c in
                                   enumerate(np.bincount(cold_status)) if c))
    if ok.any():
        print(f"  converged: iterations median {np.median(cold_iterations[ok]):.0f} max "
              f"{cold_iterations[ok].max()}, position error max {1e3 * cold_error[ok].max():.5f} "
              f"mm, time median {np.median(cold_us[ok]):.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
