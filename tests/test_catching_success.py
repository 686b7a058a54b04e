"""F_t against a Monte Carlo estimate of the same probability (seeded)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from catch_rig import Rig, ready_inputs
from medportd.catching.phases import Phase
from medportd.catching.success import SuccessModel, interval_probability
from medportd.config import Config

SAMPLES = 100_000


def _model() -> SuccessModel:
    return SuccessModel(Config().catch)


def _mc_box(rng, mean, cov, lower, upper, samples=SAMPLES):
    x = rng.multivariate_normal(mean, cov, size=samples, method="cholesky")
    p = float(np.mean(np.all((x >= lower) & (x <= upper), axis=1)))
    return p, math.sqrt(max(p * (1.0 - p), 1.0 / samples) / samples)


def _rotation_z(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _box(model, mean, cov):
    return model.box_probability(mean[0], mean[1], mean[2], cov[0, 0], cov[0, 1], cov[0, 2],
                                 cov[1, 1], cov[1, 2], cov[2, 2])


def test_interval_probability_matches_the_normal_cdf():
    assert interval_probability(0.0, 1.0, -1.96, 1.96) == pytest.approx(0.95, abs=1e-4)
    assert interval_probability(0.0, 0.0, -1.0, 1.0) == 1.0
    assert interval_probability(2.0, 0.0, -1.0, 1.0) == 0.0


def test_box_probability_with_rotated_covariances_agrees_with_monte_carlo():
    """Anisotropic x/y covariances rotated by any yaw (strongly correlated in the gripper
    frame), z independent, offset means: exact up to quadrature, so within MC error."""
    model = _model()
    lower, upper = np.array(model.lower), np.array(model.upper)
    rng = np.random.default_rng(11)
    worst = 0.0
    product_misses = 0
    correlations = []
    for case in range(30):
        sigma = np.array([rng.uniform(0.002, 0.04), rng.uniform(0.002, 0.015),
                          rng.uniform(0.003, 0.02)])
        rotation = _rotation_z(rng.uniform(-math.pi, math.pi))
        cov = rotation @ np.diag(sigma ** 2) @ rotation.T
        mean = np.array([rng.normal(0, 0.03), rng.normal(0, 0.01), rng.uniform(-0.05, 0.01)])
        p = _box(model, mean, cov)
        mc, se = _mc_box(rng, mean, cov, lower, upper)
        z = abs(p - mc) / se
        worst = max(worst, z)
        assert z < 4.5, (case, p, mc, se, mean, cov)
        assert model.error_bound < 1e-9 or model.outer_axis == -1
        correlations.append(abs(cov[0, 1]) / math.sqrt(cov[0, 0] * cov[1, 1]))
        product = np.prod([interval_probability(mean[i], math.sqrt(cov[i, i]), lower[i],
                                                upper[i]) for i in range(3)])
        product_misses += abs(product - mc) > 5 * se
    # The cases are really correlated, and neglecting that would be detected.
    assert max(correlations) > 0.8
    assert product_misses >= 8


def test_box_probability_with_any_covariance_is_within_its_error_bound():
    """Fully correlated covariances: |F - MC| <= error_bound (Pinsker) + MC error."""
    model = _model()
    lower, upper = np.array(model.lower), np.array(model.upper)
    rng = np.random.default_rng(12)
    exceeded_mc_only = 0
    for case in range(30):
        factor = np.tril(rng.normal(size=(3, 3))) * rng.uniform(0.003, 0.02)
        cov = factor @ factor.T + np.diag(rng.uniform(0.001, 0.01, 3) ** 2)
        mean = np.array([rng.normal(0, 0.02), rng.normal(0, 0.008), rng.uniform(-0.04, 0.0)])
        p = _box(model, mean, cov)
        mc, se = _mc_box(rng, mean, cov, lower, upper)
        assert abs(p - mc) <= model.error_bound + 4.5 * se, (case, p, mc, model.error_bound)
        exceeded_mc_only += abs(p - mc) > 4.5 * se
    assert exceeded_mc_only < 15     # the bound is not vacuous: most cases are near exact


def test_small_correlations_use_the_product_with_a_small_bound():
    model = _model()
    cov = np.diag([1e-4, 1e-4, 1e-4])
    cov[0, 1] = cov[1, 0] = 5e-8               # rho 5e-4
    _box(model, (0.0, 0.0, -0.02), cov)
    assert model.outer_axis == -1
    assert 0.0 < model.error_bound < 1e-3


def _mc_f_t(rng, config, tracking_error, cov, gripper_yaw, roll, pitch, yaw_error, sigma_att,
            samples=SAMPLES):
    """Sample the documented model directly in the station frame: the catch point at contact
    around its prediction, the jaws at the aimed point plus the tracking error and the servo
    noise, the attitude; count the samples inside every tolerance."""
    catch = config
    z_mid = 0.5 * sum(catch.tolerance_z_m)
    contact = np.array([0.6, 0.0, 1.6])
    aim = contact - np.array([0.0, 0.0, catch.grip_offset_m + z_mid])
    tcp_noise = rng.normal(0.0, catch.tracking_sigma_m, size=(samples, 3))
    aircraft = rng.multivariate_normal(contact, cov, size=samples, method="cholesky")
    jaws = aim + np.asarray(tracking_error) + tcp_noise + np.array([0, 0, catch.grip_offset_m])
    delta_station = aircraft - jaws
    rotation = _rotation_z(gripper_yaw)
    delta = delta_station @ rotation               # R^T d for each row
    att = rng.normal(size=(samples, 3)) * np.asarray(sigma_att) + np.array(
        [roll, pitch, yaw_error])
    ok = np.ones(samples, dtype=bool)
    for axis, (lo, hi) in enumerate((catch.tolerance_x_m, catch.tolerance_y_m,
                                     catch.tolerance_z_m)):
        ok &= (delta[:, axis] >= lo) & (delta[:, axis] <= hi)
    for axis, (lo, hi) in enumerate((catch.tolerance_roll_rad, catch.tolerance_pitch_rad,
                                     catch.tolerance_yaw_rad)):
        ok &= (att[:, axis] >= lo) & (att[:, axis] <= hi)
    p = float(np.mean(ok))
    return p, math.sqrt(max(p * (1.0 - p), 1.0 / samples) / samples)


def test_f_t_agrees_with_monte_carlo_of_the_pose_at_contact():
    config = Config().catch
    model = SuccessModel(config)
    rng = np.random.default_rng(13)
    for case in range(25):
        sigma = np.array([rng.uniform(0.003, 0.03), rng.uniform(0.002, 0.012),
                          rng.uniform(0.003, 0.02)])
        station_yaw = rng.uniform(-math.pi, math.pi)
        rotation = _rotation_z(station_yaw)
        cov = rotation @ np.diag(sigma ** 2) @ rotation.T
        velocity_cov = np.diag(rng.uniform(0.0, 0.03, 3) ** 2)
        dt = rng.uniform(0.0, 0.4)
        error = rng.normal(0.0, [0.01, 0.006, 0.01])
        gripper_yaw = rng.uniform(-math.pi, math.pi)
        roll, pitch = rng.normal(0.0, 0.15), rng.normal(0.0, 0.04)
        yaw_error = rng.normal(0.0, 0.1)
        sigma_att = rng.uniform(0.005, 0.08, 3)
        f_t = model.evaluate(error[0], error[1], error[2], cov, dt, velocity_cov, gripper_yaw,
                             roll, pitch, yaw_error, sigma_att, True)
        mc, se = _mc_f_t(rng, config, error, cov + dt * dt * velocity_cov, gripper_yaw, roll,
                         pitch, yaw_error, sigma_att)
        assert abs(f_t - mc) < 4.5 * se, (case, f_t, mc, se)


def test_f_t_is_zero_without_room_to_decelerate():
    model = _model()
    cov = np.eye(3) * 1e-6
    assert model.evaluate(0.0, 0.0, 0.0, cov, 0.1, None, 0.0, 0.0, 0.0, 0.0,
                          np.full(3, 1e-3), True) > 0.99
    assert model.evaluate(0.0, 0.0, 0.0, cov, 0.1, None, 0.0, 0.0, 0.0, 0.0,
                          np.full(3, 1e-3), False) == 0.0


def test_f_t_is_zero_for_nan_inputs():
    model = _model()
    cov = np.eye(3) * 1e-6
    assert model.evaluate(math.nan, 0.0, 0.0, cov, 0.1, None, 0.0, 0.0, 0.0, 0.0,
                          np.full(3, 1e-3), True) == 0.0


def test_state_machine_f_t_is_the_documented_model():
    """The machine's F_t in SYNC (still aircraft, TCP settled) equals a Monte Carlo of the
    pose at now + contact horizon, with the covariance grown by the velocity covariance."""
    full = Config()
    config = dataclasses.replace(full.catch, f_t_hold_ticks=100000)   # stay in SYNC
    rig = Rig(config=dataclasses.replace(full, catch=config))
    inputs = rig.inputs
    sigma = np.array([0.02, 0.012, 0.01])
    rotation = _rotation_z(0.7)
    inputs.catch_position_cov[:] = rotation @ np.diag(sigma ** 2) @ rotation.T
    inputs.catch_velocity_cov[:] = np.diag([0.02, 0.01, 0.01]) ** 2
    inputs.yaw_rad = 0.4
    inputs.tcp_yaw_rad = 0.4
    inputs.roll_rad, inputs.pitch_rad = 0.1, 0.03
    inputs.attitude_sigma_rad[:] = (0.05, 0.02, 0.06)
    assert rig.arm() is None
    rig.run_until(Phase.SYNC)
    rig.run(40)
    assert rig.machine.phase == Phase.SYNC
    dt = rig.machine.contact_horizon_s - config.robot_latency_s
    mc, se = _mc_f_t(np.random.default_rng(14), config, rig.machine.tracking_error_m,
                     inputs.catch_position_cov + dt * dt * inputs.catch_velocity_cov,
                     0.4 + rig.machine.yaw_error_rad, 0.1, 0.03, -rig.machine.yaw_error_rad,
                     inputs.attitude_sigma_rad)
    assert 0.05 < mc < 0.95                      # an informative case
    assert abs(rig.machine.f_t - mc) < 4.5 * se


def test_contact_horizon_is_rise_plus_latency_plus_jaw_travel():
    config = Config().catch
    rig = Rig(inputs=ready_inputs())
    expected = config.capture_rise_s + config.robot_latency_s + config.gripper_latency_s + \
        (1 - config.gripper_contact_position) * config.gripper_closing_time_s
    assert rig.machine.contact_horizon_s == pytest.approx(expected)
    assert expected == pytest.approx(0.35 + 0.044 + 0.005 + 0.0975)
