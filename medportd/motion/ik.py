"""HC10DT P TCP inverse kinematics: damped least squares, warm-started, one configuration type.

Target: TCP position in the station frame plus yaw, with the gripper held level (roll = pitch = 0,
the paper's phase-1 orientation: R = Rz(yaw)), or a full 6-D pose (position + rotation matrix).

Method (why not the paper's forward-dynamics solver): the paper used Scherzinger et al.'s
forward-dynamics IK (a mass-weighted Jacobian-transpose law integrated over N virtual steps,
FZI's `cartesian_controllers`). That solver smooths on purpose: it converges linearly, and
with N = 20 and K_P = 5 it added ~16 ms of lag on its own (paper, Fig. 11). In medportd the
smoothing belongs to Ruckig, so IK should be *exact* each tick. Damped least squares
(Levenberg-Marquardt, with Sugihara's error-dependent damping lambda^2 = |e|^2 + lambda0^2) is a
Gauss-Newton step that converges quadratically near the solution: warm-started from the last
tick's solution, a target that moved ~4 mm since the last tick is solved to 0.1 mm / 0.1 mrad in
one or two steps. The damping keeps the step bounded near singularities and far from the
solution; each step is also clipped to `max_step_rad`. Close to the solution (|e|^2 < 1e-3)
and with a well-conditioned Jacobian the damping is ~lambda0^2 and the step is Newton's, so it
is taken as an LU solve of J (several times cheaper in Python than forming J J^T).

Error and convergence: e = log6(oMtcp^-1 * oMtarget) in the TCP frame (pinocchio's CLIK
example), with the LOCAL Jacobian; converged when |e_linear| <= `position_tolerance_m` and
|e_angular| <= `rotation_tolerance_rad`; `position_error_m` and `rotation_error_rad` report
those two norms (the first equals the Euclidean distance to second order).

Configuration type: after every step the joints are projected into `robot.config_lower_rad ..
config_upper_rad` (the ranges that keep the arm away from its singularities, chosen by
`medportd taskspace`), so the solver never changes configuration type.

Statuses (`IkStatus`), in order of precedence:
- INVALID_TARGET: a non-finite target or seed; q is the (finite, clamped) seed.
- OUT_OF_RANGE: not converged and a joint sits on its configuration-type bound (the target lies
  outside what the configuration type reaches).
- NOT_CONVERGED: the iteration budget ran out.
- NEAR_SINGULAR: converged, but the Jacobian's condition number exceeds `ik.max_condition`.
- OK.

The condition number is that of the 6x6 TCP Jacobian J (rows: linear velocity [m/s] then
angular velocity [rad/s], per rad/s of joint speed; the same in the TCP and the station-aligned
frame), computed as sigma_max / sigma_min (Jacobi SVD; = sqrt(eig_max / eig_min) of J J^T) at
the returned q.

Everything is preallocated; `solve` allocates only pinocchio's returned Jacobian and a few
fixed-size temporaries per iteration. Reductions over numpy arrays (`any`, `all`, `max`) cost
several microseconds each for 6 elements, so the checks use `tolist()` and plain Python.
"""

from __future__ import annotations

import enum
import math

import eigenpy
import numpy as np
import pinocchio as pin

from medportd.config import IkConfig, RobotConfig
from medportd.motion.model import Hc10dtpModel


class IkStatus(enum.IntEnum):
    OK = 0
    NOT_CONVERGED = 1
    OUT_OF_RANGE = 2
    NEAR_SINGULAR = 3
    INVALID_TARGET = 4


# Enum members as module constants: an Enum attribute lookup costs ~0.2 us, which the
# tick pays a dozen times.
_IK_INVALID_TARGET = IkStatus.INVALID_TARGET
_IK_NEAR_SINGULAR = IkStatus.NEAR_SINGULAR
_IK_NOT_CONVERGED = IkStatus.NOT_CONVERGED
_IK_OK = IkStatus.OK
_IK_OUT_OF_RANGE = IkStatus.OUT_OF_RANGE


class IkResult:
    """The outcome of one solve. Unpacks as `status, q_rad, condition`.

    `q_rad` is the solver's own array: copy it to keep it past the next solve.
    """
    __slots__ = ("status", "q_rad", "condition", "iterations", "position_error_m",
                 "rotation_error_rad")

    def __init__(self):
        self.status = _IK_NOT_CONVERGED
        self.q_rad = np.zeros(6)
        self.condition = math.inf
        self.iterations = 0
        self.position_error_m = math.inf
        self.rotation_error_rad = math.inf

    def __iter__(self):
        yield self.status
        yield self.q_rad
        yield self.condition


class IkSolver:
    """Damped-least-squares IK for the TCP of an `Hc10dtpModel` (station frame).

    `solve(position_m, rotation, q_seed)` and `solve_yaw(position_m, yaw_rad, q_seed)` return the
    solver's `IkResult` (status, q_rad, condition). Never raises on bad numbers: they give
    INVALID_TARGET.
    """

    def __init__(self, model: Hc10dtpModel, robot: RobotConfig, ik: IkConfig | None = None):
        ik = robot.ik if ik is None else ik
        self.model = model
        self.max_iterations = ik.max_iterations
        self.position_tolerance_m = ik.position_tolerance_m
        self.rotation_tolerance_rad = ik.rotation_tolerance_rad
        self.damping_sq = ik.damping ** 2
        self.max_step_rad = ik.max_step_rad
        self.max_condition = ik.max_condition
        self.lower_rad = np.array(robot.config_lower_rad, dtype=float)
        self.upper_rad = np.array(robot.config_upper_rad, dtype=float)
        self.result = IkResult()
        self._lower_list = self.lower_rad.tolist()
        self._upper_list = self.upper_rad.tolist()
        self._middle = 0.5 * (self.lower_rad + self.upper_rad)
        self._desired = pin.SE3.Identity()
        # Views into the desired placement: writing them writes the SE3 (eigenpy >= 2.5).
        self._target_position = self._desired.translation
        self._target_rotation = self._desired.rotation
        self._error = np.zeros(6)
        # The iterate is the result's array (no copy at the end of a solve).
        self._q = self.result.q_rad
        self._llt = eigenpy.LLT(6)
        self._lu = eigenpy.PartialPivLU(6)
        self._last_condition = math.inf
        # Below this squared error (m^2 + rad^2) a well-conditioned step is a plain Newton step.
        self._newton_region_sq = 1e-3
        self._svd = eigenpy.NoPrecondJacobiSVD(6, 6)
        self._pin_model = model.model
        # The solver's own pinocchio data: after a solve that ran the iteration it holds the
        # kinematics and joint Jacobians at `result.q_rad` (`kinematics_at_result`), and
        # `jacobian_lwa` the TCP Jacobian there (station-aligned, linear rows first), which the
        # differential map reuses instead of recomputing them.
        self.pin_data = model.model.createData()
        self._pin_data = self.pin_data
        self.kinematics_at_result = False
        # The joint positions (list) at which `pin_data` holds the kinematics and joint
        # Jacobians, or None: a seed equal to them (the last solution, as the stage passes it)
        # needs no new computeJointJacobians for the first error.
        self.data_joints = None
        self._tcp = model.tcp_frame_id
        self._local = pin.LOCAL
        self._lwa = pin.LOCAL_WORLD_ALIGNED
        self.jacobian_lwa = np.zeros((6, 6))
        # True while the target rotation's third row and column are (0, 0, 1): solve_yaw then
        # writes only the four yaw entries.
        self._level_target = True

    # ---- targets -------------------------------------------------------------------------

    def solve_yaw(self, position_m, yaw_rad: float, q_seed) -> IkResult:
        """TCP at `position_m` (station frame) with the gripper level and yawed by `yaw_rad`."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rotation = self._target_rotation
        if not self._level_target:
            rotation.flat[:] = (c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
            self._level_target = True
        else:
            # Four scalar writes cost a third of one sequence assignment to `flat`.
            rotation[0, 0] = c
            rotation[0, 1] = -s
            rotation[1, 0] = s
            rotation[1, 1] = c
        return self._solve(position_m, q_seed, finite_rotation=math.isfinite(yaw_rad))

    def solve(self, position_m, rotation, q_seed) -> IkResult:
        """TCP at `position_m` with orientation `rotation` (3x3, station <- TCP; a proper
        rotation matrix)."""
        self._level_target = False
        try:
            self._target_rotation[:] = rotation
        except (ValueError, TypeError):
            self._target_rotation[:] = math.nan
        finite = math.isfinite(float(np.dot(self._target_rotation.ravel(),
                                            self._target_rotation.ravel())))
        return self._solve(position_m, q_seed, finite_rotation=finite)

    # ---- the iteration -------------------------------------------------------------------

    def _solve(self, position_m, q_seed, finite_rotation: bool) -> IkResult:
        result = self.result
        q = self._q
        try:
            self._target_position[:] = position_m
            q[:] = q_seed
        except (ValueError, TypeError):
            self._target_position[:] = math.nan
            q[:] = math.nan
        # A sum is NaN or inf exactly when an element is (or the values are absurd).
        # The iterate is also kept as a list: clamping and stepping run in plain Python, which
        # keeps numpy's ufunc machinery (cold at every tick of the loop) out of the solve.
        joints = q.tolist()
        lower, upper = self._lower_list, self._upper_list
        j0, j1, j2, j3, j4, j5 = joints
        l0, l1, l2, l3, l4, l5 = lower
        u0, u1, u2, u3, u4, u5 = upper
        # The usual seed (the last solution) is finite and inside the configuration type: one
        # chain of comparisons (False for NaN) proves both.
        if not (l0 <= j0 <= u0 and l1 <= j1 <= u1 and l2 <= j2 <= u2 and l3 <= j3 <= u3
                and l4 <= j4 <= u4 and l5 <= j5 <= u5):
            if not math.isfinite(sum(joints)):
                q[:] = self._middle
                joints = q.tolist()
                finite_rotation = False
            q[:] = joints = [lo if value < lo else hi if value > hi else value
                             for value, lo, hi in zip(joints, lower, upper)]
        result.iterations = 0
        self.kinematics_at_result = False
        target = self._target_position
        if not (finite_rotation and math.isfinite(sum(target.tolist()))):
            result.status = _IK_INVALID_TARGET
            result.condition = math.inf
            result.position_error_m = math.inf
            result.rotation_error_rad = math.inf
            return result
        desired = self._desired

        model, data, fid = self._pin_model, self._pin_data, self._tcp
        joint_jacobians, frame_placement = pin.computeJointJacobians, pin.updateFramePlacement
        frame_jacobian, log6 = pin.getFrameJacobian, pin.log6
        converged = False
        position_error = rotation_error = math.inf
        iteration = 0
        max_iterations = self.max_iterations
        tol_p, tol_r = self.position_tolerance_m, self.rotation_tolerance_rad
        newton = self._newton_region_sq
        while True:
            # Local-frame error (pinocchio's CLIK formulation); the joint Jacobians run the
            # kinematics, and the frame Jacobian is read from them only when a step is taken.
            if joints != self.data_joints:
                joint_jacobians(model, data, q)
                self.data_joints = joints
            error = log6(frame_placement(model, data, fid).actInv(desired)).vector
            e0, e1, e2, e3, e4, e5 = error.tolist()
            position_sq = e0 * e0 + e1 * e1 + e2 * e2
            rotation_sq = e3 * e3 + e4 * e4 + e5 * e5
            if position_sq <= tol_p * tol_p and rotation_sq <= tol_r * tol_r:
                converged = True
                break
            if iteration >= max_iterations:
                break
            iteration += 1
            jacobian = frame_jacobian(model, data, fid, self._local)
            if position_sq + rotation_sq < newton and self._last_condition <= self.max_condition:
                # Close to the solution and well conditioned: Sugihara's damping is ~lambda0^2,
                # so the step is Newton's; an LU solve of J is several times cheaper.
                self._lu.compute(jacobian)
                step = self._lu.solve(error)
            else:
                # Damped least squares, lambda^2 = |e|^2 + lambda0^2 (Sugihara).
                jjt = jacobian @ jacobian.T
                jjt.flat[::7] += position_sq + rotation_sq + self.damping_sq
                self._llt.compute(jjt)
                step = jacobian.T @ self._llt.solve(error)
            steps = step.tolist()
            largest = max(map(abs, steps))
            if largest > self.max_step_rad:
                scale = self.max_step_rad / largest
                steps = [change * scale for change in steps]
            joints = [lo if value < lo else hi if value > hi else value
                      for value, lo, hi in zip(map(float.__add__, joints, steps), lower, upper)]
            # Six scalar writes: numpy's sequence conversion (q[:] = list) is a code path the
            # rest of the tick does not keep warm; it costs ~2 us more cold.
            q[0], q[1], q[2], q[3], q[4], q[5] = joints

        # The linear part of log6 equals the Euclidean position error to second order (within
        # 1e-8 m at the tolerances), so it is reported as such.
        position_error = math.sqrt(position_sq)
        rotation_error = math.sqrt(rotation_sq)
        result.iterations = iteration
        result.position_error_m = position_error
        result.rotation_error_rad = rotation_error
        # The station-aligned TCP Jacobian at the returned q, kept for the differential map.
        jacobian = self.jacobian_lwa = frame_jacobian(model, data, fid, self._lwa)
        self.kinematics_at_result = True
        # Condition number sigma_max / sigma_min (the same in the local and the station-aligned
        # frame: they differ by a rotation). One Jacobi SVD of J costs less than forming J J^T
        # (a BLAS call) and solving for its eigenvalues.
        svd = self._svd
        svd.compute(jacobian)
        largest_sv, *_, smallest_sv = svd.singularValues().tolist()
        result.condition = largest_sv / smallest_sv if smallest_sv > 0.0 else math.inf
        self._last_condition = result.condition
        if converged:
            result.status = _IK_NEAR_SINGULAR if result.condition > self.max_condition \
                else _IK_OK
        elif any(a <= b for a, b in zip(joints, lower)) or \
                any(a >= b for a, b in zip(joints, upper)):
            result.status = _IK_OUT_OF_RANGE
        else:
            result.status = _IK_NOT_CONVERGED
        return result
