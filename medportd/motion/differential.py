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

    `map(velocity_mps, yaw_rate_radps, acceleration_mps2, yaw_acceleration_radps2)` returns
    (qd_radps, qdd_radps2) at the solver's last solution `solver.result.q_rad`: the attributes
    `qd_radps` and `qdd_radps2`, preallocated and overwritten by each call (copy to keep them).
    Without an acceleration the joint acceleration is zero. (The solves themselves return
    small temporaries, freed at once: eigenpy has no out= form.)

    The Jacobian is the solver's `jacobian_lwa` and the drift term runs on the solver's own
    pinocchio data, which still holds the kinematics at its solution
    (`IkSolver.kinematics_at_result`), so the map does not rerun them; when the solver did not
    iterate (an invalid target) the Jacobian is computed afresh."""

    def __init__(self, solver: IkSolver):
        self.solver = solver
        self._model = solver.model.model
        self._data = solver.pin_data
        self._tcp = solver.model.tcp_frame_id
        self._lwa = pin.LOCAL_WORLD_ALIGNED
        self._damping_sq = solver.damping_sq
        self._llt = eigenpy.LLT(6)
        self._lu = eigenpy.PartialPivLU(6)
        self._rhs = np.zeros(6)
        self._zero = np.zeros(6)
        self._twist = np.zeros(6)
        self._accel = np.zeros(6)
        self._jjt = np.zeros((6, 6))
        self.qd_radps = np.zeros(6)
        self.qdd_radps2 = np.zeros(6)

    def map(self, velocity_mps, yaw_rate_radps: float, acceleration_mps2=None,
            yaw_acceleration_radps2: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        solver = self.solver
        result = solver.result
        q = result.q_rad
        model, data, tcp, lwa = self._model, self._data, self._tcp, self._lwa
        if solver.kinematics_at_result:
            jacobian = solver.jacobian_lwa
        else:
            jacobian = pin.computeFrameJacobian(model, data, q, tcp, lwa)
            solver.data_joints = None           # the data now hold a partial computation
        twist = self._twist
        twist[:3] = velocity_mps
        twist[5] = yaw_rate_radps
        if result.condition <= solver.max_condition:
            # Well conditioned: J^+ = J^-1 (the damping lambda0^2 = 1e-6 would change nothing).
            lu = self._lu
            lu.compute(jacobian)
            solve = lu.solve
            qd = solve(twist)
        else:
            jjt = np.dot(jacobian, jacobian.T, out=self._jjt)
            jjt.flat[::7] += self._damping_sq
            self._llt.compute(jjt)
            jt = jacobian.T

            def solve(rhs, _solve=self._llt.solve, _jt=jt):
                return _jt @ _solve(rhs)
            qd = solve(twist)
        qd_out = self.qd_radps
        qd_out[:] = qd
        qd = qd_out
        if acceleration_mps2 is None:
            qdd = self.qdd_radps2
            qdd[:] = 0.0
            return qd, qdd
        # Second-order kinematics at (q, qd, 0): the same placements (q is unchanged), so the
        # solver's data stays at its solution.
        pin.forwardKinematics(model, data, q, qd, self._zero)
        d0, d1, d2, d3, d4, d5 = pin.getFrameClassicalAcceleration(model, data, tcp,
                                                                   lwa).vector.tolist()
        if type(acceleration_mps2) is np.ndarray and acceleration_mps2.shape == (3,):
            a0, a1, a2 = acceleration_mps2.tolist()
        else:
            accel = self._accel
            accel[:3] = acceleration_mps2
            a0, a1, a2 = accel[:3].tolist()
        # a - Jdot qd in plain Python (a numpy ufunc costs more, cold, than six subtractions).
        # Six scalar writes (cheaper, cold, than numpy's conversion of a tuple).
        rhs = self._rhs
        rhs[0] = a0 - d0
        rhs[1] = a1 - d1
        rhs[2] = a2 - d2
        rhs[3] = -d3
        rhs[4] = -d4
        rhs[5] = yaw_acceleration_radps2 - d5
        qdd = self.qdd_radps2
        qdd[:] = solve(rhs)
        return qd, qdd
