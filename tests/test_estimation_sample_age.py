"""Sample age: capture times in host time from sensor timestamps, and the filter compensating
each sample's age (the simulators' latencies and clock offsets, lockstep over real sockets)."""

from __future__ import annotations


import numpy as np
import pytest

from medportd.config import Config, FilterConfig
from medportd.estimation.filter import TwoStageFilter
from medportd.estimation.position import PositionStage
from medportd.estimation.gate import Gate
from medportd.estimation.sample_age import SampleAge
from medportd.sim.aircraft import HoverAircraft
from medportd.sim.sensor_lockstep import age_compensation_run, lag_s

PERIOD_S = 0.004
HOST_EPOCH_NS = 5_000_000_000


def test_capture_time_is_timestamp_plus_the_fastest_offset_minus_the_latency():
    age = SampleAge(latency_s=0.006)
    offset_ns = 123_456_789_000                  # host clock minus sensor clock
    rng = np.random.default_rng(4)
    for k in range(1, 2000):
        capture_ns = k * 4_000_000
        wait_ns = int(rng.uniform(0, 4e6))       # waits for the tick: 0 ... 4 ms
        rx_ns = capture_ns + offset_ns + 6_000_000 + wait_ns
        timestamp_us = capture_ns // 1000
        estimated = age.capture_time_ns(timestamp_us, rx_ns) - offset_ns
        if k > 300:                              # the window has seen a fast one
            assert 0 <= estimated - capture_ns < 200_000      # its wait, out of 0 ... 4 ms
    assert age.age_s(timestamp_us, rx_ns, rx_ns) == pytest.approx(0.006 + wait_ns * 1e-9,
                                                                   abs=5e-5)


def test_a_clock_jump_back_restarts_and_a_jump_forward_takes_over_at_once():
    age = SampleAge(latency_s=0.0, window_s=2.0, reset_s=0.25)
    for k in range(1, 100):
        age.capture_time_ns(k * 4000, 10_000_000_000 + k * 4_000_000)
    assert age.offset_ns == 10_000_000_000
    # the sensor clock restarts at 0 (QTM frame-number reset, an aircraft reboot)
    age.capture_time_ns(4000, 10_000_000_000 + 100 * 4_000_000)
    assert age.restarts == 1
    assert age.capture_ns == 10_000_000_000 + 100 * 4_000_000
    # the sensor clock jumps forward by 1 s: the lower difference wins at once
    age.capture_time_ns(1_008_000, 10_000_000_000 + 101 * 4_000_000)
    assert age.capture_ns == 10_000_000_000 + 101 * 4_000_000
    assert age.age_s(1_008_000, 10_404_000_000, 10_405_000_000) == pytest.approx(0.001)


def test_drift_is_followed_within_the_window():
    age = SampleAge(latency_s=0.0, window_s=2.0)
    drift = -50e-6                              # the sensor clock runs 50 ppm slow
    for k in range(1, 10_000):                  # 40 s
        t_ns = k * 4_000_000
        timestamp_us = int(t_ns * (1 + drift)) // 1000
        captured = age.capture_time_ns(timestamp_us, t_ns)
    assert abs(captured - t_ns) < 2.0 * 1e9 * 50e-6 + 2000   # window x drift


def test_age_zero_is_the_papers_filter_and_an_aged_sample_corrects_the_present():
    """With H = (tau^2/2, -tau, 1, 0), a position measured tau ago pulls the estimate toward
    where the target is now: a target moving at 1 m/s, measured 10 ms ago, is 10 mm ahead."""
    def stage():
        s = PositionStage(position_sigma_m=5e-3, accel_sigma_mps2=3e-2, jerk_psd=30.0,
                          offset_psd=1e-4, gravity_mps2=9.81, initial_velocity_sigma_mps=1.5,
                          initial_accel_sigma_mps2=5.0, initial_offset_sigma_mps2=0.5,
                          position_gate=Gate("p", 1e9, 10), accel_gate=Gate("a", 1e9, 10))
        s.initialize([0.0, 0.0, 0.0])
        return s
    fresh, aged = stage(), stage()
    for s, age in ((fresh, 0.0), (aged, 0.010)):
        for k in range(1, 400):
            t = k * PERIOD_S
            s.predict(PERIOD_S)
            s.correct_position([t - age, 0.0, 0.0], age)       # truth x = t (1 m/s)
    t = 399 * PERIOD_S
    assert fresh.x[0][2] == pytest.approx(t, abs=1e-4)
    assert aged.x[0][2] == pytest.approx(t, abs=1e-4)          # compensated: no lag
    assert aged.x[0][1] == pytest.approx(1.0, abs=1e-3)


def test_compensating_the_sample_age_removes_the_sensor_lag_in_lockstep():
    """QTM (6 ms latency, its own clock) and the IMU modem (3 ms, aircraft clock with drift)
    over real sockets and a pty in lockstep; the same samples feed a filter told each
    sample's age and one that is not. Seeded and deterministic."""
    config = Config()
    aircraft = HoverAircraft(seed=7)
    n = 1500
    run = age_compensation_run(config, aircraft, seed=7, ticks=n)
    truth = aircraft.sample(run["t_s"])
    steady = slice(250, n)                                      # after the first second
    lag_ms = {name: 1e3 * lag_s(run[name][steady], truth["position_m"][steady],
                                truth["velocity_mps"][steady]) for name in ("compensated", "plain")}
    # a QTM frame captured at 4k ms leaves at 4k + 6 ms and is read at the tick 4k + 8 ms
    assert 7.0 <= lag_ms["plain"] <= 9.5
    assert abs(lag_ms["compensated"]) <= 3.0
    assert lag_ms["compensated"] < lag_ms["plain"] - 5.0
    # what the estimator can see: the configured latency (the 2 ms wait for the tick is common
    # to every frame, so the window minimum absorbs it: commission latency_s as capture-to-read)
    assert np.median(run["qtm_age_s"]) == pytest.approx(config.devices.qtm.latency_s, abs=2e-4)
    rms = {name: float(np.sqrt(np.mean((run[name][steady] - truth["position_m"][steady]) ** 2)))
           for name in ("compensated", "plain")}
    assert rms["compensated"] < rms["plain"]


def test_aged_ticks_and_the_age_estimate_allocate_nothing_in_steady_state():
    from steady_state import traced_peak
    n = 2500
    t = np.arange(n) * PERIOD_S
    from medportd.sim.aircraft import ideal_sensor_log
    log = ideal_sensor_log(HoverAircraft(seed=5), t, np.random.default_rng(5))
    qtm = [(log["qtm_position_m"][i], log["qtm_rotation"][i]) for i in range(n)]
    imu = [(log["gyro_radps"][i], log["accel_mps2"][i]) for i in range(n)]
    times = [float(x) for x in t]
    stamps = [int(x * 1e6) for x in times]
    rx = [HOST_EPOCH_NS + int(x * 1e9) + 8_000_000 for x in times]
    filt = TwoStageFilter(FilterConfig(), PERIOD_S)
    age = SampleAge(0.006)

    def run(a, b):
        for i in range(a, b):
            qa = age.age_s(stamps[i], rx[i], rx[i])
            filt.tick(times[i], qtm[i] if i % 50 else None, imu[i] if i % 70 else None,
                      qtm_age_s=qa, imu_age_s=0.003)

    run(0, 500)
    grown, peak = traced_peak(lambda: run(500, 600), lambda: run(600, n))
    assert grown < 2048, f"memory grew by {grown} bytes over 1900 ticks"
    assert peak < 2048, f"peak {peak} bytes above the steady state"
    assert filt.initialized
