"""The TCP motion the robot has been commanded: the sent setpoint sequence in Cartesian terms.

`CommandedTcp(stage).update()` takes the last three joint setpoints the motion stage sent (its
last check's history, `SetpointValidator.q_out` with the sequence's velocity and acceleration:
what really went to the controller, a hold included) and writes, in the station frame, the
state that continues that sequence (the convention of `JerkLimitedBrake.stop_state`): TCP
position p1 = FK(q1), acceleration a = (p1 - 2 p2 + p3) / dt^2, velocity (p1 - p2) / dt +
a dt / 2, and likewise the yaw (Z-Y-X), yaw rate and yaw acceleration. A path planned from
this state and sampled one cycle later continues the samples the controller has received, with
no catch-up.

Why the samples and not the smoother's own (q, qd, qdd): Ruckig plans each tick over the 30 ms
horizon with jerk ramps shorter than a cycle (3,000 rad/s^3 reaches 10 rad/s^2 in 3.3 ms), so
the acceleration it reports at the sample instant is mostly 0 or at a limit, not what the
samples do between ticks; the controller only sees the samples.

`joint_map()` (after `update()`) gives what maps a TCP acceleration of that state to joint
accelerations: q'' = J^-1 ([a; alpha] - Jdot qdot), J the TCP Jacobian at q1 (station-aligned,
linear over angular), Jdot qdot the TCP's classical acceleration at the sequence's joint velocity
with no joint acceleration. The state machine plans the held aircraft's stop within the joint
acceleration limits with the aircraft as payload from it (`catching.deceleration`).

It costs three FKs, so it runs on demand (the state machine calls `update()` on the tick it
plans the stop of the held aircraft), on its own pinocchio data (the model's `fk` and the IK
solver keep theirs).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from medportd.frames import wrap_pi
from medportd.motion.brake import JerkLimitedBrake


class CommandedTcp:
    """The commanded TCP state of `stage` (a `MotionStage`). After `update()` (True when every
    value is finite): `position_m`, `velocity_mps`, `acceleration_mps2` (3,), `yaw_rad`,
    `yaw_rate_radps`, `yaw_acceleration_radps2`; station frame, SI units."""

    def __init__(self, stage):
        self.stage = stage
        model = stage.model
        self._model = model.model
        self._data = model.model.createData()
        self._tcp = model.tcp_frame_id
        self._dt = stage.limits.cycle_s
        self._q = np.zeros(6)
        self._p = np.zeros((3, 3))
        self._yaw = [0.0, 0.0, 0.0]
        self.position_m = np.zeros(3)
        self.velocity_mps = np.zeros(3)
        self.acceleration_mps2 = np.zeros(3)
        self.yaw_rad = 0.0
        self.yaw_rate_radps = 0.0
        self.yaw_acceleration_radps2 = 0.0
        # joint_map(): J^-1 (joint accelerations per TCP linear, angular acceleration) and the
        # joint accelerations at zero TCP acceleration; the joint limits with the aircraft held,
        # and the largest roll/pitch acceleration of `follow`'s tilt brake.
        self.inverse_jacobian = np.zeros((6, 6))
        self.joint_bias_radps2 = np.zeros(6)
        self.held_acceleration_radps2 = tuple(
            float(a) for a in stage.held_acceleration_radps2)
        self.tilt_acceleration_radps2 = float(stage.tilt_acceleration_radps2)
        self._qd = np.zeros(6)
        self._zero6 = np.zeros(6)
        self._sent = None

    def joint_map(self) -> bool:
        """Fill `inverse_jacobian` and `joint_bias_radps2` at the state of the last `update()`
        (module docstring). False (and nothing usable) when J is singular or a value is not
        finite."""
        if self._sent is None:
            return False
        model, data, tcp, q, qd = self._model, self._data, self._tcp, self._q, self._qd
        dt = self._dt
        q1, q2, q3 = self._sent
        for i in range(6):
            acc = (q1[i] - 2.0 * q2[i] + q3[i]) / (dt * dt)
            qd[i] = (q1[i] - q2[i]) / dt + 0.5 * dt * acc
        q[:] = q1
        jacobian = pin.computeFrameJacobian(model, data, q, tcp, pin.LOCAL_WORLD_ALIGNED)
        pin.forwardKinematics(model, data, q, qd, self._zero6)
        bias = pin.getFrameClassicalAcceleration(model, data, tcp, pin.LOCAL_WORLD_ALIGNED)
        try:
            inverse = np.linalg.inv(jacobian)
        except np.linalg.LinAlgError:
            return False
        self.inverse_jacobian[:] = inverse
        self.joint_bias_radps2[:] = -(inverse[:, :3] @ bias.linear + inverse[:, 3:] @ bias.angular)
        return bool(np.isfinite(self.inverse_jacobian).all()
                    and np.isfinite(self.joint_bias_radps2).all())

    def update(self) -> bool:
        validator = self.stage.validator
        dt = self._dt
        sent = JerkLimitedBrake.history(validator.q_out, validator.velocity_radps,
                                        validator.acceleration_radps2, dt)
        self._sent = sent
        model, data, tcp, q, p, yaw = self._model, self._data, self._tcp, self._q, self._p, \
            self._yaw
        for k in range(3):
            q[:] = sent[k]
            pin.forwardKinematics(model, data, q)
            placement = pin.updateFramePlacement(model, data, tcp)
            p[k] = placement.translation
            rotation = placement.rotation
            yaw[k] = math.atan2(rotation[1, 0], rotation[0, 0])
        p1, p2, p3 = p[0], p[1], p[2]
        a = self.acceleration_mps2
        a[:] = (p1 - 2.0 * p2 + p3) / (dt * dt)
        self.velocity_mps[:] = (p1 - p2) / dt + 0.5 * dt * a
        self.position_m[:] = p1
        d1, d2 = wrap_pi(yaw[0] - yaw[1]), wrap_pi(yaw[1] - yaw[2])
        self.yaw_rad = yaw[0]
        self.yaw_acceleration_radps2 = (d1 - d2) / (dt * dt)
        self.yaw_rate_radps = d1 / dt + 0.5 * (d1 - d2) / dt
        return math.isfinite(float(p.sum() + a.sum()) + self.yaw_rad + self.yaw_rate_radps)
