"""The true geometry of a catch: where the fuselage is relative to the jaws, whether the jaws
can close on it, whether the gripper strikes it, and which markers the cameras still see.

Everything here is truth (the world's), never an estimate. Station frame, SI units.

**Relative pose: the one sign convention of Δ** (the station's F_t uses the same, README "The
catch"):

    Δp = R_tcpᵀ (p_catch − p_jaws),   p_jaws = p_tcp + catch.grip_offset_m · z_tcp
    ΔR = R_tcpᵀ R_aircraft  ->  (Δroll, Δpitch, Δyaw), Z-Y-X Euler angles

in the gripper frame (x along the fuselage, y lateral, z up). `p_catch` is the aircraft's catch
point (`catch.catch_point_body_m` in the body frame: where the closed jaws hold the fuselage,
the centre of its cross-section there); `p_jaws` the jaws' grip centre. Δz < 0: the fuselage
sits lower than the jaws' centre; the tolerance −45…0 mm lets it sit up to 45 mm low, never
high. Δx > 0: the catch point is ahead of the jaws along the fuselage; Δy > 0: to their left.

**Tolerances** (`catch.tolerance_*`, DESIGN.md §2): Δx ±60 mm, Δy ±20 mm, Δz −45…0 mm, Δroll
±20°, Δpitch ±5°, Δyaw ±10°. The jaws close on the fuselage only inside them.

**Strike** (the gripper hits the fuselage before its jaws close), in the gripper's y-z plane
relative to the jaws' centre, the fuselage an ellipse of half axes (a, b) =
(`fuselage_half_width_m`, `fuselage_half_height_m`) centred at (Δy, Δz):
- the cradle (the palm, |y| ≤ `jaw_open_half_width_m`) lies b + 45 mm below the jaws' centre,
  deep enough for the whole Δz tolerance; the fuselage's underside reaching more than
  `palm_clearance_m` (foam) below it is a strike: the gripper rose into the fuselage (or, with
  all of the fuselage below the cradle, the gripper's body and the wrist beneath it are there);
- an open jaw (the vertical segment y = ±`jaw_open_half_width_m` from the palm up to
  `jaw_height_m` above the jaws' centre) inside the ellipse is a strike: the fuselage came down
  on a jaw, off to one side.
Along x the fuselage is long and the jaws are short: the fuselage reaches
`fuselage_half_length_m` fore and aft of the catch point, the jaws and the cradle
`jaw_half_length_m` fore and aft of their centre, so nothing is struck while |Δx| ≥ the sum (the
jaws are beyond the nose or the tail); within it, a displacement along x is judged by the
tolerance when the jaws close, not as a strike. The fuselage's axis is taken along the gripper's
x (the gripper follows the aircraft's yaw). Roll is not part of the strike model.

**Occlusion** (QTM's view): ten markers on the fuselage around the catch point in a fixed,
irregular pattern (the paper's "randomized pattern", `markers_body`), four cameras on the
corners of a square (`camera_square_m`, source paper 4 m) at `camera_height_m`, looking at the
aircraft. A marker is seen by a camera when it faces it (its surface normal points to the
camera's side) and the line of sight passes farther than `gripper_radius_m` from the gripper's
axis (from the cradle to the jaw tips) and farther than `arm_radius_m` from the arm (elbow to
wrist to cradle). QTM tracks the rigid body when at least `min_markers` markers are seen by two cameras
each; with fewer it reports the body untracked (a gap), and with some hidden its residual grows
(position noise scaled by sqrt(seen without the arm / seen)). As the gripper closes in under the
fuselage it hides the underside markers: the gaps peak at the catch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from medportd.frames import euler_from_rotation

@dataclass(frozen=True)
class Tolerances:
    """Catch tolerances in the gripper frame, (lo, hi) per axis [m] and per angle [rad]."""
    x_m: tuple = (-0.060, 0.060)
    y_m: tuple = (-0.020, 0.020)
    z_m: tuple = (-0.045, 0.0)
    roll_rad: tuple = (-math.radians(20.0), math.radians(20.0))
    pitch_rad: tuple = (-math.radians(5.0), math.radians(5.0))
    yaw_rad: tuple = (-math.radians(10.0), math.radians(10.0))

    @classmethod
    def from_catch_config(cls, catch) -> "Tolerances":
        return cls(x_m=tuple(catch.tolerance_x_m), y_m=tuple(catch.tolerance_y_m),
                   z_m=tuple(catch.tolerance_z_m), roll_rad=tuple(catch.tolerance_roll_rad),
                   pitch_rad=tuple(catch.tolerance_pitch_rad),
                   yaw_rad=tuple(catch.tolerance_yaw_rad))

    def violations(self, delta_m, delta_rad) -> list[str]:
        """The tolerances a relative pose (Δp [m], Δroll/pitch/yaw [rad]) breaks, as text."""
        out = []
        for name, value, (lo, hi) in zip("xyz", delta_m, (self.x_m, self.y_m, self.z_m)):
            if not lo <= float(value) <= hi:
                out.append(f"d{name} {float(value) * 1e3:+.1f} mm (tolerance {lo * 1e3:.0f}..."
                           f"{hi * 1e3:.0f})")
        for name, value, (lo, hi) in zip(("roll", "pitch", "yaw"), delta_rad,
                                         (self.roll_rad, self.pitch_rad, self.yaw_rad)):
            if not lo <= float(value) <= hi:
                out.append(f"d{name} {math.degrees(value):+.1f} deg (tolerance "
                           f"{math.degrees(lo):.0f}...{math.degrees(hi):.0f})")
        return out


def relative_pose(p_jaws, r_tcp, p_catch, r_aircraft, delta_m: np.ndarray,
                  delta_rad: np.ndarray) -> None:
    """Δp and (Δroll, Δpitch, Δyaw) as defined in the module docstring, written in place."""
    np.dot(r_tcp.T, np.subtract(p_catch, p_jaws), out=delta_m)
    euler_from_rotation(r_tcp.T @ r_aircraft, delta_rad)


class StrikeModel:
    """The strike test of the module docstring. `check(delta_m)` -> None or the reason."""

    def __init__(self, world_config, tolerances: Tolerances):
        w = world_config
        self.a = w.fuselage_half_width_m
        self.b = w.fuselage_half_height_m
        self.jaw_y = w.jaw_open_half_width_m
        self.palm_z = -(self.b - tolerances.z_m[0])      # below the jaws' centre
        self.tip_z = w.jaw_height_m
        self.clearance = w.palm_clearance_m
        self.reach_x = w.fuselage_half_length_m + w.jaw_half_length_m

    def check(self, delta_m) -> str | None:
        if not abs(float(delta_m[0])) < self.reach_x:
            return None                                # beyond the nose or the tail
        yc, zc = float(delta_m[1]), float(delta_m[2])   # the fuselage's centre
        a, b = self.a, self.b
        underside = zc - b
        if underside < self.palm_z - self.clearance and abs(yc) < self.jaw_y:
            if zc + b < self.palm_z:       # all of it below: the gripper's body and wrist
                return (f"the gripper's body below the cradle struck the fuselage (dz "
                        f"{zc * 1e3:+.1f} mm, its top {(self.palm_z - zc - b) * 1e3:.1f} mm "
                        f"below the cradle)")
            return (f"the cradle struck the fuselage's underside (dz {zc * 1e3:+.1f} mm, "
                    f"{(self.palm_z - underside) * 1e3:.1f} mm into it)")
        for side in (-1.0, 1.0):
            u = (side * self.jaw_y - yc) / a
            if abs(u) >= 1.0:
                continue
            half = b * math.sqrt(1.0 - u * u)          # the ellipse's z extent at this y
            if zc - half < self.tip_z and zc + half > self.palm_z:
                return (f"an open jaw struck the fuselage's side (dy {yc * 1e3:+.1f} mm, "
                        f"dz {zc * 1e3:+.1f} mm)")
        return None


def _marker_pattern(count: int = 10, seed: int = 11):
    """Fixed irregular marker pattern on an elliptic fuselage: (angle from the bottom [rad],
    x along the fuselage [m]). Not per-run random: the pattern belongs to the aircraft."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-0.8 * math.pi, 0.8 * math.pi, count)
    xs = rng.uniform(-0.35, 0.35, count)
    return angles, xs


def markers_body(catch_point_body_m, half_width_m: float, half_height_m: float):
    """Marker positions (10, 3) and outward unit normals (10, 3) in the body frame, on the
    elliptic fuselage whose axis passes through the catch point."""
    angles, xs = _marker_pattern()
    a, b = half_width_m, half_height_m
    c = np.asarray(catch_point_body_m, dtype=float)
    s, co = np.sin(angles), np.cos(angles)
    positions = np.stack([xs, a * s, -b * co], axis=1) + c
    normals = np.stack([np.zeros_like(s), s / a, -co / b], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return positions, normals


def _segment_distance(p1, q1, p2, q2):
    """Shortest distance between segments p1-q1 and p2-q2 (..., 3), broadcasting (the clamped
    closest-point method, Ericson, Real-Time Collision Detection §5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.maximum((d1 * d1).sum(-1), 1e-18)
    e = np.maximum((d2 * d2).sum(-1), 1e-18)
    f = (d2 * r).sum(-1)
    c = (d1 * r).sum(-1)
    b = (d1 * d2).sum(-1)
    denominator = np.maximum(a * e - b * b, 1e-18)
    s = np.clip((b * f - c * e) / denominator, 0.0, 1.0)
    t = (b * s + f) / e
    s = np.where(t < 0.0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a,
                                                                             0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    gap = r + s[..., None] * d1 - t[..., None] * d2
    return np.sqrt((gap * gap).sum(-1))


class OcclusionModel:
    """Which markers the cameras see, given the aircraft's and the arm's true poses."""

    def __init__(self, world_config, catch_point_body_m, grip_offset_m: float = 0.0):
        w = world_config
        self.grip_offset = grip_offset_m
        self.enabled = w.occlusion
        self.min_markers = w.min_markers
        self.gripper_radius = w.gripper_radius_m
        self.arm_radius = w.arm_radius_m
        self.jaw_h = w.jaw_height_m
        self.palm_depth = w.fuselage_half_height_m + 0.045     # as in StrikeModel
        half = w.camera_square_m / 2.0
        cx, cy = w.camera_center_m
        self.cameras = np.array([[cx + sx * half, cy + sy * half, w.camera_height_m]
                                 for sx in (-1, 1) for sy in (-1, 1)])
        self.markers_body, self.normals_body = markers_body(
            catch_point_body_m, w.fuselage_half_width_m, w.fuselage_half_height_m)
        self._radii = np.array([w.gripper_radius_m, w.arm_radius_m, w.arm_radius_m])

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
            up = r_tcp[:, 2]
            jaws = p_tcp + self.grip_offset * up
            palm = jaws - self.palm_depth * up
            tips = jaws + self.jaw_h * up
            starts = np.array([palm, p_elbow, p_wrist])          # gripper, forearm, wrist
            ends = np.array([tips, p_wrist, palm])
            d = _segment_distance(markers[:, None, None, :], self.cameras[None, :, None, :],
                                  starts[None, None, :, :], ends[None, None, :, :])  # (10, 4, 3)
            blocked = (d < self._radii).any(axis=2)
            facing &= ~blocked
        return int((facing.sum(axis=1) >= 2).sum()), seen_free

    def view(self, seen: int, seen_free: int) -> tuple[bool, float]:
        """(tracked, position noise scale) for the markers seen with and without the arm."""
        if seen < self.min_markers:
            return False, 1.0
        return True, math.sqrt(max(seen_free, seen) / seen)


__all__ = ["Tolerances", "relative_pose", "StrikeModel", "OcclusionModel", "markers_body"]
