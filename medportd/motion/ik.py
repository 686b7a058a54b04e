"""Inverse kinematics of the HC10DT P TCP: damped least squares, warm-started, one configuration type.

Target: TCP position in the station frame plus yaw, with the gripper held level (roll = pitch = 0,
the paper's phase-1 orientation: R = Rz(yaw)), or a full 6-D pose (position + rotation matrix).

Method (why not the paper's forward-dynamics solver): the paper used Scherzinger et al.'s
forward-dynamics IK (a mass-weighted Jacobian-transpose law integrated over N virtual steps,
`reference/realtime_python.md` §8). That solver smooths on purpose: it converges linearly, and
with N = 20 and K_P = 5 it added ~16 ms of lag on its own (paper, Fig. 11). In medportd the
smoothing belongs to Ruckig, so IK should be *exact* each tick. Damped least squares
(Levenberg-Marquardt, with Sugihara's error-dependent damping lambda^2 = |e|^2 + lambda0^2) is a
Gauss-Newton step that converges quadratically near the solution: warm-started from the last
tick's solution, a target that moved ~4 mm since the last tick is solved to 0.1 mm / 0.1 mrad in
one or two steps. The damping keeps the step bounded near singularities and far from the
solution; each step is also clipped to `max_step_rad`.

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

The condition number is that of the 6x6 TCP Jacobian J in the station-aligned TCP frame
(rows: linear velocity [m/s] then angular velocity [rad/s], per rad/s of joint speed), computed
as sqrt(eig_max / eig_min) of J J^T.

Everything is preallocated; `solve` allocates only pinocchio's returned Jacobian and a few
temporaries of fixed size.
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


class IkResult:
    """The outcome of one solve. Unpacks as `status, q_rad, condition`.

    `q_rad` is the solver's own array: copy it to keep it past the next solve.
    """
    __slots__ = ("status", "q_rad", "condition", "iterations", "position_error_m",
                 "rotation_error_rad")

    def __init__(self):
        self.status = IkStatus.NOT_CONVERGED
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
    solver's `IkResult` (status, q_rad, condition). After a solve, `jacobian` (6, 6) holds the
    TCP Jacobian at `q_rad` (station-aligned, linear rows first) and `jjt_llt` the factorised
    damped J J^T, for the differential map. Never raises on bad numbers: they give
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
        self.jacobian = np.zeros((6, 6))
        self._target_position = np.zeros(3)
        self._target_rotation = np.eye(3)
        self._rotation_error = np.eye(3)
        self._error = np.zeros(6)
        self._jjt = np.zeros((6, 6))
        self._identity6 = np.eye(6)
        self._step = np.zeros(6)
        self._work6 = np.zeros(6)
        self._q = np.zeros(6)
        self.jjt_llt = eigenpy.LLT(6)
        self._eigen = eigenpy.SelfAdjointEigenSolver(6)
        self._pin_model = model.model
        self._pin_data = model.data
        self._tcp = model.tcp_frame_id
        self._lwa = pin.LOCAL_WORLD_ALIGNED

    # ---- targets -------------------------------------------------------------------------

    def solve_yaw(self, position_m, yaw_rad: float, q_seed) -> IkResult:
        """TCP at `position_m` (station frame) with the gripper level and yawed by `yaw_rad`."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        r = self._target_rotation
        r[0, 0] = c
        r[0, 1] = -s
        r[1, 0] = s
        r[1, 1] = c
        r[0, 2] = r[1, 2] = r[2, 0] = r[2, 1] = 0.0
        r[2, 2] = 1.0
        return self._solve(position_m, q_seed, finite_rotation=math.isfinite(yaw_rad))

    def solve(self, position_m, rotation, q_seed) -> IkResult:
        """TCP at `position_m` with orientation `rotation` (3x3, station <- TCP)."""
        try:
            self._target_rotation[:] = rotation
        except (ValueError, TypeError):
            self._target_rotation[:] = math.nan
        finite = bool(np.isfinite(self._target_rotation).all())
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
        if not np.isfinite(q).all():
            q[:] = 0.5 * (self.lower_rad + self.upper_rad)
            finite_rotation = False
        np.clip(q, self.lower_rad, self.upper_rad, out=q)
        result.iterations = 0
        if not (finite_rotation and np.isfinite(self._target_position).all()):
            result.q_rad[:] = q
            result.status = IkStatus.INVALID_TARGET
            result.condition = math.inf
            result.position_error_m = math.inf
            result.rotation_error_rad = math.inf
            return result

        model, data, fid = self._pin_model, self._pin_data, self._tcp
        error = self._error
        jacobian = self.jacobian
        jjt = self._jjt
        step = self._step
        converged = False
        position_error = rotation_error = math.inf
        iteration = 0
        while True:
            jacobian[:] = pin.computeFrameJacobian(model, data, q, fid, self._lwa)
            placement = data.oMf[fid]
            np.subtract(self._target_position, placement.translation, out=error[:3])
            np.matmul(self._target_rotation, placement.rotation.T, out=self._rotation_error)
            error[3:] = pin.log3(self._rotation_error)
            position_error = math.sqrt(error[0] ** 2 + error[1] ** 2 + error[2] ** 2)
            rotation_error = math.sqrt(error[3] ** 2 + error[4] ** 2 + error[5] ** 2)
            if position_error <= self.position_tolerance_m and \
                    rotation_error <= self.rotation_tolerance_rad:
                converged = True
                break
            if iteration >= self.max_iterations:
                break
            iteration += 1
            # Sugihara's damping: lambda^2 = |e|^2 + lambda0^2 (vanishes near the solution).
            np.matmul(jacobian, jacobian.T, out=jjt)
            damping = position_error ** 2 + rotation_error ** 2 + self.damping_sq
            jjt += damping * self._identity6
            self.jjt_llt.compute(jjt)
            np.matmul(jacobian.T, self.jjt_llt.solve(error), out=step)
            largest = float(np.max(np.abs(step)))
            if largest > self.max_step_rad:
                step *= self.max_step_rad / largest
            q += step
            np.clip(q, self.lower_rad, self.upper_rad, out=q)

        result.iterations = iteration
        result.position_error_m = position_error
        result.rotation_error_rad = rotation_error
        result.q_rad[:] = q
        # Condition of J (sqrt of the eigenvalue ratio of J J^T) and the factorisation of the
        # lightly damped J J^T that the differential map reuses.
        np.matmul(jacobian, jacobian.T, out=jjt)
        self._eigen.compute(jjt)
        eigenvalues = self._eigen.eigenvalues()
        smallest = float(eigenvalues[0])
        result.condition = math.sqrt(float(eigenvalues[-1]) / smallest) if smallest > 0.0 \
            else math.inf
        jjt += self.damping_sq * self._identity6
        self.jjt_llt.compute(jjt)
        if converged:
            result.status = IkStatus.NEAR_SINGULAR if result.condition > self.max_condition \
                else IkStatus.OK
        elif bool(np.any(q <= self.lower_rad)) or bool(np.any(q >= self.upper_rad)):
            result.status = IkStatus.OUT_OF_RANGE
        else:
            result.status = IkStatus.NOT_CONVERGED
        return result
