"""The hover-flight model: the source paper's statistics, exact derivatives, the approach."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medportd.config import Config
from medportd.sim.aircraft import HoverAircraft, wind_scale
from medportd.sim.truth import GRAVITY_MPS2

SAMPLE_HZ = 10.0
FLIGHT_S = 3000.0          # 50 min, like the paper's 49 min of hover data


def _sample_long(aircraft, duration_s=FLIGHT_S, rate_hz=SAMPLE_HZ):
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    parts = [aircraft.sample(t[i:i + 4000]) for i in range(0, t.shape[0], 4000)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _longest_run_s(mask, rate_hz):
    best = run = 0
    for inside in mask:
        run = run + 1 if inside else 0
        best = max(best, run)
    return best / rate_hz


@pytest.fixture(scope="module")
def long_flight():
    aircraft = HoverAircraft(seed=11)
    return aircraft, _sample_long(aircraft)


def test_hover_deviation_is_an_oblate_ellipsoid_with_the_papers_spread(long_flight):
    aircraft, s = long_flight
    d = s["position_m"] - aircraft.setpoint_m
    sigma = d.std(axis=0)
    assert 0.17 < sigma[0] < 0.25 and 0.17 < sigma[1] < 0.25
    ratio = (sigma[0] + sigma[1]) / 2 / sigma[2]
    assert 1.8 < ratio < 2.2, f"horizontal/vertical {ratio:.2f}, paper: 2"
    p_half_m = float(np.mean(np.linalg.norm(d, axis=1) <= 0.5))
    assert 0.90 <= p_half_m <= 0.96, f"P(d <= 0.5 m) = {p_half_m:.3f}, paper: 0.93"


def test_speed_and_acceleration_peak_where_the_paper_says(long_flight):
    _, s = long_flight
    speed = np.linalg.norm(s["velocity_mps"], axis=1)
    accel = np.linalg.norm(s["acceleration_mps2"], axis=1)
    assert 0.8 <= speed.max() <= 1.6, f"max speed {speed.max():.2f} m/s, paper ~1 (1.5)"
    assert 2.5 <= accel.max() <= 4.5, f"max acceleration {accel.max():.2f}, paper ~3.5"


def test_attitude_three_sigma_matches_the_paper(long_flight):
    _, s = long_flight
    three_sigma = 3 * s["euler_rad"].std(axis=0)
    for measured, paper in zip(three_sigma, (0.07, 0.03, 0.31)):
        assert measured == pytest.approx(paper, rel=0.15)


def test_presence_within_a_tenth_of_a_metre_lasts_seconds(long_flight):
    aircraft, s = long_flight
    dist = np.linalg.norm(s["position_m"] - aircraft.setpoint_m, axis=1)
    longest_01 = _longest_run_s(dist <= 0.1, SAMPLE_HZ)
    longest_08 = _longest_run_s(dist <= 0.8, SAMPLE_HZ)
    assert 2.0 <= longest_01 <= 60.0, f"longest stay within 0.1 m: {longest_01} s (paper 14.4)"
    assert longest_08 >= 100.0, f"longest stay within 0.8 m: {longest_08} s (paper 1101.8)"


def test_wind_scales_the_deviation():
    calm = _sample_long(HoverAircraft(seed=3, wind_mps=0.0), 600.0)
    rated = _sample_long(HoverAircraft(seed=3, wind_mps=10.0), 600.0)
    ratio = rated["position_m"][:, 0].std() / calm["position_m"][:, 0].std()
    assert ratio == pytest.approx(wind_scale(10.0) / wind_scale(0.0), rel=0.05)
    assert wind_scale(5.8) == pytest.approx(1.0)
    assert np.linalg.norm(rated["velocity_mps"], axis=1).max() <= 2.5


def test_velocity_acceleration_and_rates_are_the_true_derivatives():
    aircraft = HoverAircraft(seed=4, approach_duration_s=6.0)
    t = np.linspace(1.0, 9.0, 400)
    h = 1e-5
    s, sp, sm = aircraft.sample(t), aircraft.sample(t + h), aircraft.sample(t - h)
    np.testing.assert_allclose((sp["position_m"] - sm["position_m"]) / (2 * h),
                               s["velocity_mps"], atol=1e-6)
    np.testing.assert_allclose((sp["velocity_mps"] - sm["velocity_mps"]) / (2 * h),
                               s["acceleration_mps2"], atol=1e-5)
    # body rates: R^T dR/dt = [omega]x
    dR = (sp["rotation"] - sm["rotation"]) / (2 * h)
    omega_x = np.einsum("mji,mjk->mik", s["rotation"], dR)
    omega = np.stack([omega_x[:, 2, 1], omega_x[:, 0, 2], omega_x[:, 1, 0]], axis=1)
    np.testing.assert_allclose(omega, s["body_rates_radps"], atol=1e-6)
    # specific force: R^T (a + g z)
    expected = np.einsum("mji,mj->mi", s["rotation"],
                         s["acceleration_mps2"] + np.array([0, 0, GRAVITY_MPS2]))
    np.testing.assert_allclose(s["specific_force_mps2"], expected, atol=1e-12)


def test_truth_matches_the_vectorised_sample_and_is_seeded():
    a, b, c = HoverAircraft(seed=9), HoverAircraft(seed=9), HoverAircraft(seed=10)
    truth = a.truth(12.345)
    s = b.sample(np.array([12.345]))
    np.testing.assert_array_equal(truth.position_m, s["position_m"][0])
    np.testing.assert_array_equal(truth.rotation, s["rotation"][0])
    np.testing.assert_array_equal(truth.specific_force_mps2, s["specific_force_mps2"][0])
    assert truth.tracked and truth.t_s == 12.345
    assert not np.allclose(c.truth(12.345).position_m, truth.position_m)


def test_approach_starts_outside_the_task_space_and_ends_at_the_setpoint():
    config = Config()
    aircraft = HoverAircraft.from_config(config)      # sim.aircraft defaults: 8 s approach
    T = config.catch.task_space
    start = aircraft.truth(-1.0).position_m
    inside = (T.x_m[0] <= start[0] <= T.x_m[1] and T.y_m[0] <= start[1] <= T.y_m[1]
              and T.z_m[0] <= start[2] <= T.z_m[1])
    assert not inside, f"approach starts inside T at {start}"
    duration = config.sim.aircraft.approach_duration_s
    after = aircraft.sample(np.linspace(duration, duration + 20.0, 200))
    d = np.linalg.norm(after["position_m"] - aircraft.setpoint_m, axis=1)
    assert np.median(d) < 0.5
    during = aircraft.sample(np.linspace(0.0, duration, 400))
    speed = np.linalg.norm(during["velocity_mps"], axis=1)
    assert speed.max() < 2.0            # a gentle approach: minimum-jerk over 8 s
    assert math.isclose(float(np.linalg.norm(start - aircraft.setpoint_m)),
                        float(np.linalg.norm(config.sim.aircraft.approach_from_m)), abs_tol=1.0)
