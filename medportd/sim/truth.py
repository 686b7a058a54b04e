"""The ground truth that device simulators sample: one aircraft state at one instant.

A *truth source* is any object with `truth(t_s: float) -> AircraftTruth`. The aircraft hover
model (`sim.aircraft`) is one; `StillAircraft` is the trivial one for bench tests. The QTM
simulator turns a truth into a 6D pose (plus its noise and faults); the IMU modem simulator turns
it into body rates and specific force. All in SI units and the frames of DESIGN.md §6: world =
QTM frame, z up; body x forward, y left, z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from medportd.frames import rotation_from_euler

GRAVITY_MPS2 = 9.80665


@dataclass
class AircraftTruth:
    t_s: float
    position_m: np.ndarray                       # (3,) world
    velocity_mps: np.ndarray                     # (3,) world
    acceleration_mps2: np.ndarray                # (3,) world, kinematic (no gravity)
    rotation: np.ndarray                         # (3, 3) R_world<-body
    euler_rad: np.ndarray                        # (3,) roll, pitch, yaw (Z-Y-X)
    body_rates_radps: np.ndarray                 # (3,) p, q, r about body x, y, z
    specific_force_mps2: np.ndarray              # (3,) body frame; +g on z when level at rest
    tracked: bool = True                         # False: the markers are hidden (no QTM pose)
    position_sigma_scale: float = 1.0            # > 1: fewer markers seen, QTM's fit is noisier


@dataclass
class StillAircraft:
    """An aircraft frozen in place: a still target for bench tests of the sensor chain."""
    position_m: np.ndarray = field(default_factory=lambda: np.array([0.6, 0.0, 1.5]))
    euler_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def truth(self, t_s: float) -> AircraftTruth:
        rotation = rotation_from_euler(*self.euler_rad)
        return AircraftTruth(
            t_s=t_s, position_m=np.array(self.position_m, dtype=float),
            velocity_mps=np.zeros(3), acceleration_mps2=np.zeros(3), rotation=rotation,
            euler_rad=np.array(self.euler_rad, dtype=float), body_rates_radps=np.zeros(3),
            specific_force_mps2=rotation.T @ np.array([0.0, 0.0, GRAVITY_MPS2]))
