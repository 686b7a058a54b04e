"""The linear position stage against filterpy's KalmanFilter: agreement and speed.

    python benchmarks/filter_vs_filterpy.py [--steps N]

Both filters get the same 12-state matrices (PositionStage.paper_matrices: the paper's state
order) and the same inputs from a seeded hover flight (QTM position, specific force rotated
into the world frame with the true attitude), each step: QTM correction, IMU correction, one
prediction. Prints the largest state and covariance difference (aim: <= 1e-9) and the time per
step of each, with the speed ratio. filterpy is a benchmark-only dependency.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from medportd.config import FilterConfig  # noqa: E402
from medportd.estimation.gate import Gate  # noqa: E402
from medportd.estimation.position import PositionStage  # noqa: E402
from medportd.sim.aircraft import HoverAircraft, ideal_sensor_log  # noqa: E402
from bench_common import Aim, judged  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10000)
    args = parser.parse_args(argv)
    try:
        from filterpy.kalman import KalmanFilter
    except ImportError:
        print("filterpy is not installed (pip install '.[bench]')")
        return 2
    n, dt = args.steps, 0.004
    log = ideal_sensor_log(HoverAircraft(seed=1), np.arange(n) * dt, np.random.default_rng(1))
    zp = log["qtm_position_m"]
    za = np.einsum("mij,mj->mi", log["truth"]["rotation"], log["accel_mps2"])
    cfg = FilterConfig()
    stage = PositionStage(position_sigma_m=cfg.qtm_position_sigma_m,
                          accel_sigma_mps2=cfg.accel_sigma_mps2, jerk_psd=cfg.jerk_psd,
                          offset_psd=cfg.offset_psd, gravity_mps2=cfg.gravity_mps2,
                          initial_velocity_sigma_mps=cfg.initial_velocity_sigma_mps,
                          initial_accel_sigma_mps2=cfg.initial_accel_sigma_mps2,
                          initial_offset_sigma_mps2=cfg.initial_offset_sigma_mps2,
                          position_gate=Gate("p", 0.0, 1), accel_gate=Gate("a", 0.0, 1))
    stage.initialize(zp[0])
    m = stage.paper_matrices(dt)
    kf = KalmanFilter(dim_x=12, dim_z=3)
    kf.x, kf.P = stage.paper_state(), stage.paper_covariance()
    kf.F, kf.Q = m["F"], m["Q"]
    Hp, Ha, Rp, Ra = m["H_position"], m["H_accel"], m["R_position"], m["R_accel"]
    zp_list = [zp[i] for i in range(n)]
    za_list = [za[i] for i in range(n)]

    t0 = time.perf_counter()
    for i in range(1, n):
        kf.update(zp_list[i], R=Rp, H=Hp)
        kf.update(za_list[i], R=Ra, H=Ha)
        kf.predict()
    t_filterpy = (time.perf_counter() - t0) / (n - 1)

    max_dx = max_dp = 0.0
    t_stage = 0.0
    clock = time.perf_counter
    # run ours (timed), then replay filterpy step by step for the agreement check
    kf2 = KalmanFilter(dim_x=12, dim_z=3)
    kf2.x, kf2.P = stage.paper_state(), stage.paper_covariance()
    kf2.F, kf2.Q = m["F"], m["Q"]
    for i in range(1, n):
        t0 = clock()
        stage.correct_position(zp_list[i])
        stage.correct_accel(za_list[i])
        stage.predict(dt)
        t_stage += clock() - t0
        kf2.update(zp_list[i], R=Rp, H=Hp)
        kf2.update(za_list[i], R=Ra, H=Ha)
        kf2.predict()
        if i % 50 == 0 or i == n - 1:
            max_dx = max(max_dx, float(np.max(np.abs(stage.paper_state() - kf2.x))))
            max_dp = max(max_dp, float(np.max(np.abs(stage.paper_covariance() - kf2.P))))
    t_stage /= (n - 1)
    print(f"filter_vs_filterpy: {n - 1} steps (QTM correction, IMU correction, prediction)")
    agree = Aim("<=", 1e-9)
    print(f"max |state difference|      {max_dx:.3e}   (aim {agree}: {agree.verdict(max_dx)})")
    print(f"max |covariance difference| {max_dp:.3e}   (aim {agree}: {agree.verdict(max_dp)})")
    print(f"filterpy KalmanFilter (12x12): {t_filterpy * 1e6:8.1f} us/step")
    print(f"medportd PositionStage:        {t_stage * 1e6:8.1f} us/step")
    print(f"speed ratio filterpy/medportd: {t_filterpy / t_stage:8.1f}x")
    return 0 if agree.met(max_dx, max_dp) else 1


if __name__ == "__main__":
    sys.exit(main())
