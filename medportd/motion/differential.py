"""Task-space velocity and acceleration of the catch target mapped into joint space.

q_dot = J^+ v and q_ddot = J^+ (a - Jdot q_dot), with v = (linear velocity, angular velocity)
and a = (linear acceleration, angular acceleration) of the TCP in the station frame, J the
TCP Jacobian at the IK solution (station-aligned, linear rows first) and Jdot q_dot the TCP's
classical drift acceleration at (q, q_dot) (pinocchio `getFrameClassicalAcceleration`). J^+ is
J^-1 (an LU solve) where the IK found J well conditioned, else the damped inverse
J^T (J J^T + lambda0^2 I)^-1 with the IK's base damping lambda0.

For the level gripper tracking a yaw, the angular velocity is (0, 0, yaw rate) and the angular
acceleration (0, 0, yaw acceleration): the z axis stays vertical.
"""

from __future__ import annotations

import eigenpy
import numpy as np
import pinocchio as pin

from medportd.motion.ik import IkSolver


class DifferentialMap:
    """Maps TCP velocity/acceleration to joint velocity/acceleration at the last IK solution.

    `map(velocity_mps, yaw_rate_radps, acceleration_mps2, yaw_acceleration_radps2)` fills and
    returns the preallocated (qd_radps, qdd_radps2) at the solver's last solution
    `solver.result.q_rad`. Without an acceleration the joint acceleration is zero."""

    def __init__(self, solver: IkSolver):
        self.solver = solver
        self._model = solver.model.model
        self._data = solver.model.data
        self._tcp = solver.model.tcp_frame_id
        self._lwa = pin.LOCAL_WORLD_ALIGNED
        self._damping_sq = solver.damping_sq
        self._llt = eigenpy.LLT(6)
        self._lu = eigenpy.PartialPivLU(6)
        self._rhs = np.zeros(6)
        self._zero = np.zeros(6)
        self._twist = np.zeros(6)
        self._accel = np.zeros(6)
        self.qd_radps = np.zeros(6)
        self.qdd_radps2 = np.zeros(6)

    def map(self, velocity_mps, yaw_rate_radps: float, acceleration_mps2=None,
            yaw_acceleration_radps2: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        solver = self.solver
        q = solver.result.q_rad
        jacobian = pin.computeFrameJacobian(self._model, self._data, q, self._tcp, self._lwa)
        if solver.result.condition <= solver.max_condition:
            # Well conditioned: J^+ = J^-1 (the damping lambda0^2 = 1e-6 would change nothing).
            self._lu.compute(jacobian)
            solve = self._lu.solve
        else:
            jjt = jacobian @ jacobian.T
            jjt.flat[::7] += self._damping_sq
            self._llt.compute(jjt)
            jt = jacobian.T

            def solve(rhs, _solve=self._llt.solve, _jt=jt):
                return _jt @ _solve(rhs)
        twist = self._twist
        twist[:3] = velocity_mps
        twist[5] = yaw_rate_radps
        self.qd_radps[:] = solve(twist)
        if acceleration_mps2 is None:
            self.qdd_radps2[:] = 0.0
            return self.qd_radps, self.qdd_radps2
        pin.forwardKinematics(self._model, self._data, q, self.qd_radps, self._zero)
        drift = pin.getFrameClassicalAcceleration(self._model, self._data, self._tcp, self._lwa)
        accel = self._accel
        accel[:3] = acceleration_mps2
        accel[5] = yaw_acceleration_radps2
        self.qdd_radps2[:] = solve(np.subtract(accel, drift.vector, out=self._rhs))
        return self.qd_radps, self.qdd_radps2
