"""The one Euler convention: R = Rz(yaw) Ry(pitch) Rx(roll), checked against independent forms."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from medportd.frames import (euler_from_rotation, rotation_from_euler, rotation_from_euler_into,
                             wrap_pi)


def _elementary(roll, pitch, yaw):
    cx, sx, cy, sy, cz, sz = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_rotation_is_the_zyx_product_and_pinocchio_agrees():
    rng = np.random.default_rng(1)
    out = np.zeros((3, 3))
    for roll, pitch, yaw in rng.uniform([-3, -1.5, -3.14], [3, 1.5, 3.14], (200, 3)):
        rotation_from_euler_into(roll, pitch, yaw, out)
        np.testing.assert_allclose(out, _elementary(roll, pitch, yaw), atol=1e-15)
        np.testing.assert_allclose(rotation_from_euler(roll, pitch, yaw),
                                   pin.rpy.rpyToMatrix(roll, pitch, yaw), atol=1e-15)


def test_euler_angles_round_trip_through_the_rotation_matrix():
    rng = np.random.default_rng(2)
    out = np.zeros(3)
    for angles in rng.uniform([-3, -1.5, -3.14], [3, 1.5, 3.14], (200, 3)):
        euler_from_rotation(_elementary(*angles), out)
        np.testing.assert_allclose(out, angles, atol=1e-9)
    np.testing.assert_allclose(euler_from_rotation(_elementary(0.1, 0.2, 0.3)), [0.1, 0.2, 0.3])


def test_non_finite_rotation_gives_nan_angles():
    bad = np.eye(3)
    bad[2, 1] = np.nan
    assert np.isnan(euler_from_rotation(bad)).all()


def test_wrap_pi_maps_into_the_half_open_interval():
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(0.1 - 4 * math.pi) == pytest.approx(0.1)
