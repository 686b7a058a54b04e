"""HC10 controller constants of the YRC1000 micro and the per-cycle caps they give.

Source: `docs/hc10dtp-kinematics.md` §4 "Controller constants" and `docs/yrc1000-rt-link.md`
§6 "What the controller does with a setpoint" (captured from the adv4ncr/motoman_ROS2
author's HC10, `hc10_params.h`; verify on the target controller: MotoROS prints pulses/rad,
maxInc and maxSpeed at boot). The controller clamps each axis's per-cycle pulse increment to
INC_MAX and its change per cycle to ACC_MAX, computed in float32:

    INC_MAX = trunc_to_uint16(maxIncrement * INC_FACTOR)
    ACC_MAX = trunc_to_uint16(2 * maxIncrement * ACC_FACTOR)

A setpoint stream that stays inside both caps is followed exactly (the axis stays IN_SYNC);
the client's and the smoother's limits must stay inside them. Used by the robot-link codec and
simulator (pulse conversion) and by motion (limits). Order of axes: S, L, U, R, B, T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CYCLE_S = 0.004
"""The controller's interpolation period (4 ms, 250 Hz)."""

PULSES_PER_RAD = np.array([153054.453125, 153054.453125, 134496.984375,
                           92770.187500, 92770.187500, 92770.187500])
MAX_INCREMENT_PULSES = np.array([1389, 1389, 1690, 1165, 1619, 1619], dtype=np.int64)


def round_half_away(x: float) -> int:
    """C `round()`: half away from zero (not Python's banker's rounding)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def rad_to_pulses(q_rad) -> np.ndarray:
    """Joint angles [rad] -> controller pulse counts, as the controller rounds them."""
    return np.array([round_half_away(float(q) * float(ppr))
                     for q, ppr in zip(q_rad, PULSES_PER_RAD)], dtype=np.int64)


def pulses_to_rad(pulses) -> np.ndarray:
    return np.asarray(pulses, dtype=np.float64) / PULSES_PER_RAD


@dataclass(frozen=True)
class IncrementLimits:
    """Per-axis caps for one 4 ms cycle at the given factors."""
    inc_max_pulses: np.ndarray      # per-cycle increment cap [pulse/cycle]
    acc_max_pulses: np.ndarray      # per-cycle change of increment cap [pulse/cycle^2]

    @property
    def velocity_radps(self) -> np.ndarray:
        """INC_MAX as a joint speed [rad/s]."""
        return self.inc_max_pulses / PULSES_PER_RAD / CYCLE_S

    @property
    def acceleration_radps2(self) -> np.ndarray:
        """ACC_MAX as a joint acceleration [rad/s^2]."""
        return self.acc_max_pulses / PULSES_PER_RAD / CYCLE_S**2

    @property
    def inc_max_rad(self) -> np.ndarray:
        """INC_MAX per cycle [rad]."""
        return self.inc_max_pulses / PULSES_PER_RAD

    @property
    def acc_max_rad(self) -> np.ndarray:
        """ACC_MAX per cycle [rad]."""
        return self.acc_max_pulses / PULSES_PER_RAD


def _trunc_uint16(x: np.float32) -> int:
    return int(x) & 0xFFFF


def increment_limits(inc_factor: float, acc_factor: float) -> IncrementLimits:
    """The controller's INC_MAX and ACC_MAX for factors in (0, 1], in float32 as on the controller."""
    if not (0.0 < inc_factor <= 1.0 and 0.0 < acc_factor <= 1.0):
        raise ValueError(f"factors must be in (0, 1], got {inc_factor}, {acc_factor}")
    inc = np.float32(inc_factor)
    acc = np.float32(acc_factor)
    inc_max = [_trunc_uint16(np.float32(m) * inc) for m in MAX_INCREMENT_PULSES]
    acc_max = [_trunc_uint16(np.float32(2 * m) * acc) for m in MAX_INCREMENT_PULSES]
    return IncrementLimits(np.array(inc_max, dtype=np.int64), np.array(acc_max, dtype=np.int64))
