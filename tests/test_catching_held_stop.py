"""The held aircraft's stop within the joints' acceleration limits with the aircraft as payload
(`catching.deceleration`, module docstring "Within the joints' limits"): a joint map
(J^-1, the velocity term, the held limits) scales the force-limited profile down until the
linearised joint accelerations stay inside `catch.decel_joint_use_fraction` of the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medportd.catching.deceleration import CartesianStop, DecelerationLimits, MIN_JOINT_SCALE
from medportd.config import Config

CATCH = Config().catch
HELD = np.array(Config().robot.held_max_acceleration_radps2)
START = dict(px=0.6, py=0.1, pz=1.5, vx=-0.36, vy=0.27, vz=0.2, ax=-3.0, ay=2.5, az=2.3,
             yaw_rad=0.3, yaw_rate_radps=-0.05)


class _JointMap:
    """A joint map as `motion.commanded.CommandedTcp.joint_map()` fills it (fixed values)."""

    def __init__(self, gain: float, seed: int, bias: float = 0.5):
        rng = np.random.default_rng(seed)
        self.inverse_jacobian = gain * rng.uniform(-1.0, 1.0, (6, 6))
        self.joint_bias_radps2 = bias * rng.uniform(-1.0, 1.0, 6)
        self.held_acceleration_radps2 = tuple(HELD)
        self.tilt_acceleration_radps2 = 1.0


def _plan(joints=None, **start) -> CartesianStop:
    stop = CartesianStop(DecelerationLimits(CATCH))
    state = dict(START, **start)
    stop.plan(state["px"], state["py"], state["pz"], state["vx"], state["vy"], state["vz"],
              state["ax"], state["ay"], state["az"], state["yaw_rad"], state["yaw_rate_radps"],
              0.0, joints)
    return stop


def _joint_accelerations(stop: CartesianStop, joints, step_s: float = 2.5e-4):
    """The linearised joint accelerations b + J^-1 (a, alpha) over the stop, after every
    axis' recovery ramp (an initial acceleration beyond the bounds is not the plan's)."""
    start = max(axis.recover_s for axis in (*stop.axes, stop.yaw))
    out = []
    for t in np.arange(start, stop.duration_s + step_s, step_s):
        stop.sample(t)
        yaw_accel = stop.yaw.acceleration
        twist = np.array([*stop.acceleration_mps2, 0.0, 0.0, yaw_accel])
        out.append(joints.joint_bias_radps2 + joints.inverse_jacobian @ twist)
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_the_fitted_stop_keeps_the_joints_inside_the_held_limits(seed):
    """Changed behaviour (was: the force budget alone; with these maps the joints were asked
    for 1.3-2.2 x their held limits; fitted: 0.36-0.53, the rest the tilt brake's reserve)."""
    joints = _JointMap(gain=2.0, seed=seed)
    free = _plan()
    before = np.abs(_joint_accelerations(free, joints)).max(axis=0)
    assert np.any(before > HELD)                     # the force budget alone asks too much
    fitted = _plan(joints)
    assert MIN_JOINT_SCALE < fitted.joint_scale < 1.0
    after = np.abs(_joint_accelerations(fitted, joints)).max(axis=0)
    assert np.all(after <= CATCH.decel_joint_use_fraction * HELD + 1e-9), after / HELD
    # Still a stop from the same state: to rest, longer, and the start unchanged.
    assert fitted.duration_s > free.duration_s
    fitted.sample(0.0)
    np.testing.assert_allclose(fitted.velocity_mps, (START["vx"], START["vy"], START["vz"]),
                               atol=1e-12)
    fitted.sample(fitted.duration_s + 0.01)
    assert np.allclose(fitted.velocity_mps, 0.0) and fitted.yaw_rate_radps == 0.0


def test_a_stop_inside_the_joint_limits_is_the_force_limited_one():
    joints = _JointMap(gain=0.05, seed=1, bias=0.0)
    free, fitted = _plan(), _plan(joints)
    assert fitted.joint_scale == 1.0
    assert fitted.duration_s == free.duration_s
    assert fitted.final_position_m == free.final_position_m


def test_a_velocity_term_beyond_a_limit_still_stops_at_the_floor_scale():
    """A joint whose velocity term alone exceeds its limit leaves no room: the stop is still
    planned (at MIN_JOINT_SCALE of the force-limited braking), never a stop without braking."""
    joints = _JointMap(gain=2.0, seed=3)
    joints.joint_bias_radps2[2] = 2.0 * HELD[2]
    fitted = _plan(joints)
    assert fitted.joint_scale == MIN_JOINT_SCALE
    assert math.isfinite(fitted.duration_s) and fitted.duration_s > 0.0
    fitted.sample(fitted.duration_s)
    assert np.allclose(fitted.velocity_mps, 0.0)
