"""The TCP motion the robot has been commanded: the motion stage's sent joint state in Cartesian terms.

`CommandedTcp(stage).update()` reads the smoother's last commanded state (q, qd, qdd: what was
sent; after a refused setpoint the smoother holds the validator's sent state) and writes, in
the station frame, the TCP position (FK of q), velocity (J qd), acceleration (J qdd + Jdot qd,
the classical acceleration of the TCP point), yaw (Z-Y-X) and yaw rate (the angular velocity
about station z; the gripper is level). This is where the sent sequence is: the catch state
machine plans the stop of the held aircraft from it, so that the stop continues the sequence
instead of starting from the predicted target, which the smoother would have to catch up with.

It costs one pinocchio kinematics pass with velocity and acceleration (~10-20 us), so it runs
on demand (the state machine calls `update()` on the tick it plans the stop), on its own
pinocchio data (the model's `fk` and the IK solver keep theirs). Preallocated; no allocation
beyond pinocchio's small temporaries.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin


class CommandedTcp:
    """The commanded TCP state of `stage` (a `MotionStage`). After `update()` (True when every
    value is finite): `position_m`, `velocity_mps`, `acceleration_mps2` (3,), `yaw_rad`,
    `yaw_rate_radps`; station frame, SI units."""

    def __init__(self, stage):
        self.stage = stage
        model = stage.model
        self._model = model.model
        self._data = model.model.createData()
        self._tcp = model.tcp_frame_id
        self._lwa = pin.LOCAL_WORLD_ALIGNED
        self.position_m = np.zeros(3)
        self.velocity_mps = np.zeros(3)
        self.acceleration_mps2 = np.zeros(3)
        self.yaw_rad = 0.0
        self.yaw_rate_radps = 0.0

    def update(self) -> bool:
        smoother = self.stage.smoother
        model, data, tcp, lwa = self._model, self._data, self._tcp, self._lwa
        pin.forwardKinematics(model, data, smoother.q_setpoint, smoother.qd_setpoint,
                              smoother.qdd_setpoint)
        placement = pin.updateFramePlacement(model, data, tcp)
        self.position_m[:] = placement.translation
        rotation = placement.rotation
        self.yaw_rad = math.atan2(rotation[1, 0], rotation[0, 0])
        twist = pin.getFrameVelocity(model, data, tcp, lwa)
        self.velocity_mps[:] = twist.linear
        self.yaw_rate_radps = float(twist.angular[2])
        self.acceleration_mps2[:] = pin.getFrameClassicalAcceleration(model, data, tcp,
                                                                      lwa).linear
        return math.isfinite(float(self.position_m.sum() + self.velocity_mps.sum()
                                   + self.acceleration_mps2.sum())
                             + self.yaw_rad + self.yaw_rate_radps)
