"""The true geometry of a catch: where the fuselage is relative to the gripper, whether the jaws
can close on it, whether the gripper strikes it, and which markers the cameras still see.

Everything here is truth (the world's), never an estimate. Station frame, SI units.

**Relative pose, and the sign of Δ (used everywhere in `medportd sim`):**

    Δp = R_tcpᵀ (p_tcp − p_catch)          gripper frame: x along the fuselage, y lateral, z up
    ΔR = R_tcpᵀ R_aircraft  ->  (Δroll, Δpitch, Δyaw), Z-Y-X Euler angles

`p_catch` is the aircraft's catch point (the fuselage underside at `catch.catch_point_body_m`,
body frame), `p_tcp` the gripper's TCP (the cradle between the jaws), both from the true poses.
So Δz < 0 means the cradle is below the underside: DESIGN.md §2's Δz −45…0 mm is "the cradle at
most 45 mm below the underside, never above it" when the jaws meet the fuselage; Δx > 0 means
the TCP is ahead of the catch point along the fuselage; Δy > 0 to its left.

**Tolerances** (DESIGN.md §2): |Δx| ≤ 60 mm, |Δy| ≤ 20 mm, −45 mm ≤ Δz ≤ 0, |Δroll| ≤ 20°,
|Δpitch| ≤ 5°, |Δyaw| ≤ 10°. The jaws close on the fuselage only inside them.

**Strike** (the gripper hits the fuselage before its jaws close), in the gripper's y-z plane,
with the fuselage an ellipse of half axes (a, b) = (`fuselage_half_width_m`,
`fuselage_half_height_m`) whose lowest point is the catch point (centre at y = −Δy,
z = −Δz + b relative to the TCP):
- the cradle (the segment |y| ≤ `jaw_open_half_width_m` at z = 0) is higher than the underside
  by more than `palm_clearance_m` (foam), with the underside over the cradle;
- an open jaw (the vertical segment y = ±`jaw_open_half_width_m`, 0 ≤ z ≤ `jaw_height_m`)
  enters the ellipse: the fuselage came down on a jaw, off to one side.
Along x the fuselage is long and the jaws are short: a displacement along x is judged by the
tolerance when the jaws close, not as a strike. Roll is not part of the strike model.

**Occlusion** (QTM's view): ten markers on the fuselage in a fixed, irregular pattern (the
paper's "randomized pattern", `MARKERS_BODY`), four cameras on the corners of a square
(`camera_square_m`, source paper 4 m) at `camera_height_m`, looking at the aircraft. A marker is
seen by a camera when it faces it (its surface normal points to the camera side) and the line of
sight passes farther than `gripper_radius_m` from the gripper's axis (from the wrist to the jaw
tips) and farther than `arm_radius_m` from the forearm (wrist to elbow). QTM tracks the rigid body
when at least `min_markers` markers are seen by two cameras each; with fewer it reports the body
untracked (a gap), and with fewer than all ten its residual grows (position noise scaled by
sqrt(seen at the start / seen now), the least-squares fit over fewer points). As the gripper
closes in under the fuselage, it hides the underside markers: the gaps peak at the catch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from medportd.frames import euler_from_rotation

DEFAULT_CATCH_POINT_BODY_M = (0.0, 0.0, -0.08)   # used when catch.catch_point_body_m is absent


@dataclass(frozen=True)
class Tolerances:
    """Catch tolerances in the gripper frame (DESIGN.md §2), SI units."""
    x_m: float = 0.060
    y_m: float = 0.020
    z_lo_m: float = -0.045
    z_hi_m: float = 0.0
    roll_rad: float = math.radians(20.0)
    pitch_rad: float = math.radians(5.0)
    yaw_rad: float = math.radians(10.0)

    def violations(self, delta_m, delta_rad) -> list[str]:
        """The tolerances a relative pose (Δp [m], Δroll/pitch/yaw [rad]) breaks, as text."""
        out = []
        dx, dy, dz = (float(v) for v in delta_m)
        droll, dpitch, dyaw = (float(v) for v in delta_rad)
        if abs(dx) > self.x_m:
            out.append(f"dx {dx * 1e3:+.1f} mm (limit +-{self.x_m * 1e3:.0f})")
        if abs(dy) > self.y_m:
            out.append(f"dy {dy * 1e3:+.1f} mm (limit +-{self.y_m * 1e3:.0f})")
        if not self.z_lo_m <= dz <= self.z_hi_m:
            out.append(f"dz {dz * 1e3:+.1f} mm (limit {self.z_lo_m * 1e3:.0f}..."
                       f"{self.z_hi_m * 1e3:.0f})")
        for name, value, limit in (("roll", droll, self.roll_rad), ("pitch", dpitch,
                                   self.pitch_rad), ("yaw", dyaw, self.yaw_rad)):
            if abs(value) > limit:
                out.append(f"d{name} {math.degrees(value):+.1f} deg (limit "
                           f"+-{math.degrees(limit):.0f})")
        return out


def relative_pose(p_tcp, r_tcp, p_catch, r_aircraft, delta_m: np.ndarray,
                  delta_rad: np.ndarray) -> None:
    """Δp and (Δroll, Δpitch, Δyaw) as defined in the module docstring, written in place."""
    np.dot(r_tcp.T, np.subtract(p_tcp, p_catch), out=delta_m)
    euler_from_rotation(r_tcp.T @ r_aircraft, delta_rad)


class StrikeModel:
    """The strike test of the module docstring. `check(delta_m)` -> None or the reason."""

    def __init__(self, world_config):
        w = world_config
        self.a = w.fuselage_half_width_m
        self.b = w.fuselage_half_height_m
        self.jaw_y = w.jaw_open_half_width_m
        self.jaw_h = w.jaw_height_m
        self.clearance = w.palm_clearance_m

    def check(self, delta_m) -> str | None:
        dy, dz = float(delta_m[1]), float(delta_m[2])
        a, b = self.a, self.b
        yc, zc = -dy, -dz + b            # fuselage centre relative to the TCP (gripper y, z)
        if -dz < -self.clearance and abs(yc) < self.jaw_y:
            return (f"the cradle struck the fuselage's underside ({dz * 1e3:+.1f} mm above it, "
                    f"foam {self.clearance * 1e3:.0f} mm)")
        for side in (-1.0, 1.0):
            u = (side * self.jaw_y - yc) / a
            if abs(u) >= 1.0:
                continue
            half = b * math.sqrt(1.0 - u * u)          # the ellipse's z extent at this y
            if zc - half < self.jaw_h and zc + half > 0.0:
                return (f"an open jaw struck the fuselage's side (dy {dy * 1e3:+.1f} mm, "
                        f"dz {dz * 1e3:+.1f} mm)")
        return None


def _marker_pattern(count: int = 10, seed: int = 11):
    """Fixed irregular marker pattern on an elliptic fuselage: (angle from the bottom [rad],
    x along the fuselage [m]). Not per-run random: the pattern belongs to the aircraft."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-0.8 * math.pi, 0.8 * math.pi, count)
    xs = rng.uniform(-0.35, 0.35, count)
    return angles, xs


def markers_body(catch_point_body_m, half_width_m: float, half_height_m: float):
    """Marker positions (10, 3) and outward unit normals (10, 3) in the body frame."""
    angles, xs = _marker_pattern()
    a, b = half_width_m, half_height_m
    c = np.asarray(catch_point_body_m, dtype=float)
    s, co = np.sin(angles), np.cos(angles)
    positions = np.stack([xs, a * s, b - b * co], axis=1) + c
    normals = np.stack([np.zeros_like(s), s / a, -co / b], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return positions, normals


def _point_segment_distance(points, a, b):
    """Distance of points (..., 3) to the segments a->b (..., 3), broadcasting."""
    ab = b - a
    t = np.einsum("...i,...i->...", points - a, ab) / np.maximum(
        np.einsum("...i,...i->...", ab, ab), 1e-18)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points - closest, axis=-1)


class OcclusionModel:
    """Which markers the cameras see, given the aircraft's and the arm's true poses."""

    SAMPLES = 7                                 # points along each occluder axis

    def __init__(self, world_config, catch_point_body_m):
        w = world_config
        self.enabled = w.occlusion
        self.min_markers = w.min_markers
        self.gripper_radius = w.gripper_radius_m
        self.arm_radius = w.arm_radius_m
        self.jaw_h = w.jaw_height_m
        half = w.camera_square_m / 2.0
        cx, cy = w.camera_center_m
        self.cameras = np.array([[cx + sx * half, cy + sy * half, w.camera_height_m]
                                 for sx in (-1, 1) for sy in (-1, 1)])
        self.markers_body, self.normals_body = markers_body(
            catch_point_body_m, w.fuselage_half_width_m, w.fuselage_half_height_m)
        self._fractions = np.linspace(0.0, 1.0, self.SAMPLES)

    def visible_markers(self, p_aircraft, r_aircraft, p_tcp=None, r_tcp=None, p_wrist=None,
                        p_elbow=None) -> tuple[int, int]:
        """(seen, seen_free): how many markers two or more cameras see, with the arm in the way
        and without it (station frame poses; the arm's points None: nothing in the way)."""
        markers = p_aircraft + self.markers_body @ r_aircraft.T          # (10, 3)
        normals = self.normals_body @ r_aircraft.T
        to_camera = self.cameras[None, :, :] - markers[:, None, :]       # (10, 4, 3)
        facing = np.einsum("mci,mi->mc", to_camera, normals) > 0.0
        seen_free = int((facing.sum(axis=1) >= 2).sum())
        if self.enabled and p_tcp is not None:
            tips = p_tcp + self.jaw_h * r_tcp[:, 2]
            f = self._fractions[:, None]
            gripper = p_wrist + f * (tips - p_wrist)                      # (S, 3)
            forearm = p_elbow + f * (p_wrist - p_elbow)
            occluders = np.concatenate([gripper, forearm])                # (2S, 3)
            radius = np.concatenate([np.full(self.SAMPLES, self.gripper_radius),
                                     np.full(self.SAMPLES, self.arm_radius)])
            d = _point_segment_distance(occluders[None, None, :, :],
                                        markers[:, None, None, :],
                                        self.cameras[None, :, None, :])   # (10, 4, 2S)
            blocked = (d < radius).any(axis=2)
            facing &= ~blocked
        return int((facing.sum(axis=1) >= 2).sum()), seen_free

    def view(self, seen: int, seen_free: int) -> tuple[bool, float]:
        """(tracked, position noise scale) for the markers seen with and without the arm."""
        if seen < self.min_markers:
            return False, 1.0
        return True, math.sqrt(max(seen_free, seen) / seen)


__all__ = ["Tolerances", "relative_pose", "StrikeModel", "OcclusionModel", "markers_body",
           "DEFAULT_CATCH_POINT_BODY_M"]
