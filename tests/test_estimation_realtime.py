"""Real-time discipline of the filter: steady-state ticks and predictions allocate nothing."""

from __future__ import annotations

import numpy as np

from medportd.config import FilterConfig
from medportd.estimation.filter import Prediction, TwoStageFilter
from medportd.sim.aircraft import HoverAircraft, ideal_sensor_log
from steady_state import traced_peak


def _samples(n):
    t = np.arange(n) * 0.004
    log = ideal_sensor_log(HoverAircraft(seed=5), t, np.random.default_rng(5))
    qtm = [(log["qtm_position_m"][i], log["qtm_rotation"][i]) for i in range(n)]
    imu = [(log["gyro_radps"][i], log["accel_mps2"][i]) for i in range(n)]
    return [float(x) for x in t], qtm, imu


def test_steady_state_ticks_and_predictions_allocate_nothing():
    n = 2500
    times, qtm, imu = _samples(n)
    filt = TwoStageFilter(FilterConfig(), 0.004)
    out = Prediction()

    def run(a, b):
        for i in range(a, b):
            # every source pattern: both, QTM gaps, IMU gaps
            filt.tick(times[i], qtm[i] if i % 50 else None, imu[i] if i % 70 else None)
            filt.predict(0.044, out)
            filt.estimate

    run(0, 500)                        # warm-up: initialisation, caches
    grown, peak = traced_peak(lambda: run(500, 600), lambda: run(600, n))
    # 1900 ticks: a single object kept per tick would be >= 40 kB; an array made per tick
    # (>= 100 bytes each for the object alone) would add to the peak. What remains is the few
    # live float objects of the state and tracemalloc's own bookkeeping.
    assert grown < 2048, f"memory grew by {grown} bytes over 1900 ticks"
    assert peak < 2048, f"peak {peak} bytes above the steady state"
    assert filt.initialized and np.all(np.isfinite(out.position_m))
