"""Rotations in the project's one convention (DESIGN.md §6), in one place.

Euler angles are Z-Y-X: R_parent<-child = Rz(yaw) Ry(pitch) Rx(roll), angles in rad, pitch in
[-pi/2, pi/2]; angle differences wrap to (-pi, pi]. The same convention serves the aircraft's
attitude (R_world<-body), config `Pose`s (`rpy_rad`) and the URDF's `rpy`.

The `_into` forms write into preallocated arrays and use plain floats (no numpy calls), for the
tick; the others allocate.
"""

from __future__ import annotations

import math

import numpy as np

_TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """Wrap an angle [rad] to (-pi, pi]."""
    wrapped = math.fmod(angle + math.pi, _TWO_PI)
    if wrapped <= 0.0:
        wrapped += _TWO_PI
    return wrapped - math.pi


def rotation_from_euler_into(roll: float, pitch: float, yaw: float, out: np.ndarray) -> None:
    """R = Rz(yaw) Ry(pitch) Rx(roll) written into `out` (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out[0, 0] = cy * cp
    out[0, 1] = cy * sp * sr - sy * cr
    out[0, 2] = cy * sp * cr + sy * sr
    out[1, 0] = sy * cp
    out[1, 1] = sy * sp * sr + cy * cr
    out[1, 2] = sy * sp * cr - cy * sr
    out[2, 0] = -sp
    out[2, 1] = cp * sr
    out[2, 2] = cp * cr


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) as a new (3, 3) array."""
    out = np.empty((3, 3))
    rotation_from_euler_into(float(roll), float(pitch), float(yaw), out)
    return out


def euler_from_rotation(rotation: np.ndarray, out=None):
    """Z-Y-X Euler angles (roll, pitch, yaw) [rad] of `rotation`, written into `out` (3,) and
    returned (a new array when `out` is None). Pitch is clamped to [-pi/2, pi/2]. A non-finite
    element among those used gives NaN angles (which every gate rejects)."""
    if out is None:
        out = np.empty(3)
    r20, r21, r22 = float(rotation[2, 0]), float(rotation[2, 1]), float(rotation[2, 2])
    r10, r00 = float(rotation[1, 0]), float(rotation[0, 0])
    if not math.isfinite(r20 + r21 + r22 + r10 + r00):
        out[0] = out[1] = out[2] = math.nan
        return out
    s = -r20
    out[1] = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    out[0] = math.atan2(r21, r22)
    out[2] = math.atan2(r10, r00)
    return out
