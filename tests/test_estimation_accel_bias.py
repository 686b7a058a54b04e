"""The IMU's body-frame specific-force bias: fitted from the offsets and the attitude.

A body-frame bias b appears in the world frame as R(t) b and turns with the attitude; the
paper's world-frame offsets (a slow random walk) lag it as the aircraft yaws. The filter fits b
(`medportd.estimation.accel_bias.BodyAccelBias`) and reports the whole offset of the rotated
specific force, g + R(t) b. Seeded, short (40 s of simulated time at 250 Hz), no timing.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from medportd.config import FilterConfig
from medportd.estimation.accel_bias import BodyAccelBias
from medportd.estimation.filter import TwoStageFilter
from medportd.frames import rotation_from_euler

PERIOD_S = 0.004
G = 9.80665


def yawing_flight(seconds: float, bias_body, seed: int = 3):
    """An aircraft holding its position while it yaws +-0.2 rad with a 10 s period (hover
    yaw is 0.1 rad 1 sigma, paper), level; QTM and IMU with the paper's noise, a body bias.
    Returns (t, qtm positions, qtm rotations, gyro, accel, true offset g + R b)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, PERIOD_S)
    omega = 2.0 * math.pi / 10.0
    yaw = 0.2 * np.sin(omega * t)
    yaw_rate = 0.2 * omega * np.cos(omega * t)
    rotation = np.array([rotation_from_euler(0.0, 0.0, y) for y in yaw])
    position = np.array([0.5, 0.0, 1.5]) + rng.normal(0.0, 5e-3, (t.size, 3))
    euler_noisy = np.column_stack([np.zeros_like(t), np.zeros_like(t), yaw]) + rng.normal(
        0.0, 5e-5, (t.size, 3))
    qtm_rotation = np.array([rotation_from_euler(*e) for e in euler_noisy])
    gyro = np.column_stack([np.zeros_like(t), np.zeros_like(t), yaw_rate]) + rng.normal(
        0.0, 3e-3, (t.size, 3))
    # level and not accelerating: the specific force is gravity along body z, plus the bias
    accel = np.array([0.0, 0.0, G]) + np.asarray(bias_body) + rng.normal(0.0, 3e-2, (t.size, 3))
    true_offset = np.array([0.0, 0.0, G]) + np.einsum("mij,j->mi", rotation,
                                                      np.asarray(bias_body, dtype=float))
    return t, position, qtm_rotation, gyro, accel, true_offset


def run(config, flight):
    t, position, rotation, gyro, accel, _ = flight
    filt = TwoStageFilter(config, PERIOD_S)
    offset = np.empty((t.size, 3))
    for i in range(t.size):
        filt.tick(float(t[i]), (position[i], rotation[i]), (gyro[i], accel[i]))
        offset[i] = filt.estimate.accel_offset_mps2
    return filt, offset


def test_offset_follows_a_body_bias_as_the_aircraft_yaws():
    flight = yawing_flight(40.0, (0.05, 0.05, 0.0))
    filt, offset = run(FilterConfig(), flight)
    error = np.linalg.norm(offset - flight[5], axis=1)[int(20.0 / PERIOD_S):]
    p95 = float(np.quantile(error, 0.95))
    assert p95 <= 0.01, f"offset error p95 {p95:.4f} m/s^2 after 20 s (aim 0.01)"
    bias = filt.accel_bias.bias_body_mps2
    # still converging after 40 s (the stage's offset lags, accel_bias.py): most of the way
    assert 0.025 < bias[0] < 0.055 and 0.025 < bias[1] < 0.055, bias
    assert bias[2] == 0.0          # body z is left to the world-frame offset (module docstring)


def test_the_papers_world_frame_offsets_alone_lag_a_turning_bias():
    """The cause, kept visible: with the fit disabled the same flight misses the aim."""
    flight = yawing_flight(40.0, (0.05, 0.05, 0.0))
    _, offset = run(dataclasses.replace(FilterConfig(), accel_bias_window_s=0.0), flight)
    error = np.linalg.norm(offset - flight[5], axis=1)[int(20.0 / PERIOD_S):]
    assert float(np.quantile(error, 0.95)) > 0.01


def test_without_a_bias_the_fit_stays_near_zero_and_costs_nothing():
    flight = yawing_flight(40.0, (0.0, 0.0, 0.0))
    filt, offset = run(FilterConfig(), flight)
    _, offset_paper = run(dataclasses.replace(FilterConfig(), accel_bias_window_s=0.0), flight)
    late = slice(int(20.0 / PERIOD_S), None)
    p95 = float(np.quantile(np.linalg.norm(offset - flight[5], axis=1)[late], 0.95))
    p95_paper = float(np.quantile(np.linalg.norm(offset_paper - flight[5], axis=1)[late], 0.95))
    assert max(abs(b) for b in filt.accel_bias.bias_body_mps2) < 0.01
    assert p95 <= 1.1 * p95_paper, (p95, p95_paper)


def ideal_stage_loop(fit: BodyAccelBias, yaws, bias, world):
    """Drive the fit with a stage that follows its offset instantly: o = g + R (b - b_hat).
    Returns the total offsets o + R b_hat reported per step."""
    shift = [0.0, 0.0, 0.0]
    world_rotated = [0.0, 0.0, 0.0]
    totals = []
    for yaw in yaws:
        fit.to_world(0.0, 0.0, float(yaw), (0.0, 0.0, 0.0), world_rotated)  # sets R
        r = rotation_from_euler(0.0, 0.0, float(yaw))
        o = np.asarray(world) + r @ (np.asarray(bias) - np.asarray(fit.bias_body_mps2))
        if fit.update(float(o[0]), float(o[1]), float(o[2]), shift):
            o = o - np.asarray(shift)
        total = o.copy()
        fit.add_world_bias(total)
        totals.append(total)
    return np.array(totals)


def test_fit_recovers_the_horizontal_body_bias_and_keeps_the_total_offset_continuous():
    fit = BodyAccelBias(window_s=60.0, period_s=PERIOD_S, min_excursion_rad=0.03)
    yaws = 0.2 * np.sin(np.arange(0.0, 20.0, PERIOD_S) * 2.0 * math.pi / 10.0)
    world = (-0.17, 0.0, G)                        # QTM tilted about 1 degree
    totals = ideal_stage_loop(fit, yaws, (0.05, -0.04, 0.3), world)
    b = fit.bias_body_mps2
    # shrunk by lambda / (lambda + excursion^2) ~ 4 % (0.03^2 against 0.14^2)
    assert abs(b[0] - 0.05) < 4e-3 and abs(b[1] + 0.04) < 4e-3 and b[2] == 0.0
    # the total offset is what the stage sees, bias or no bias: the transfer never jumps it
    expected = np.array([np.asarray(world) + rotation_from_euler(0.0, 0.0, y)
                         @ np.array([0.05, -0.04, 0.3]) for y in yaws])
    assert np.max(np.abs(totals - expected)) < 1e-9


def test_a_direction_the_attitude_has_not_turned_through_is_not_fitted():
    fit = BodyAccelBias(window_s=60.0, period_s=PERIOD_S, min_excursion_rad=0.03)
    yaws = 0.005 * np.sin(np.arange(0.0, 20.0, PERIOD_S) * 2.0 * math.pi / 10.0)
    ideal_stage_loop(fit, yaws, (0.05, 0.05, 0.0), (0.0, 0.0, G))
    assert max(abs(b) for b in fit.bias_body_mps2) < 0.005   # left in the world offset


def test_a_zero_window_disables_the_fit():
    fit = BodyAccelBias(window_s=0.0, period_s=PERIOD_S, min_excursion_rad=0.03)
    shift = [0.0, 0.0, 0.0]
    out = [0.0, 0.0, 0.0]
    fit.to_world(0.0, 0.0, 0.3, (0.1, 0.2, G), out)
    assert not fit.update(0.1, 0.2, G, shift)
    assert fit.bias_body_mps2 == [0.0, 0.0, 0.0]
    expected = rotation_from_euler(0.0, 0.0, 0.3) @ np.array([0.1, 0.2, G])
    assert np.allclose(out, expected, atol=1e-12)
