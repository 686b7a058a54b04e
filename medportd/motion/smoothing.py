"""Jerk-limited joint smoothing with Ruckig at the tick period, tracking a moving target.

Each tick `update(q_target, qd_target, qdd_target)` re-plans from the last *commanded* state
(Ruckig's `pass_to_input`, as its author advises for position-controlled arms) to the target
state and takes one cycle of the plan. Giving Ruckig the target's velocity and acceleration
(J^+ v and J^+ (a - Jdot qdot), `medportd.motion.differential`) is what makes it follow a
moving target instead of lagging it (DESIGN.md §7a): with a zero target velocity Ruckig plans
to arrive *at rest* and trails the target by tens of ms whatever the prediction.

`stop()` is one cycle of a time-optimal jerk-limited stop through Ruckig's velocity interface
(target velocity 0, acceleration 0; Ruckig issue #55); call it every tick until STOPPED.

Limits: `medportd.motion.limits.motion_limits` (velocity, acceleration, jerk per joint, inside
the controller's INC_MAX/ACC_MAX). Target velocities are clipped to 98 % of the velocity limit
and target accelerations to what that velocity still allows (|a| <= sqrt(2 j (v_max - |v|))),
since Ruckig rejects target states it cannot hold (issue #74).

Pitfalls handled (`reference/realtime_python.md` §6): every binding error is raised as
`RuckigError` and caught here (status ERROR, then a stop); the binding's list properties are
assigned whole (element assignment is silently lost, issue #258); intermediate waypoints are
never used (the community build computes them with a remote service); one constant cycle.
Inputs, outputs and the Ruckig instance are allocated once in `__init__`; each property write
still builds a small list (the binding converts lists).
"""

from __future__ import annotations

import enum
import math

import numpy as np
import ruckig

from medportd.motion.limits import MotionLimits


class SmootherStatus(enum.IntEnum):
    TRACKING = 0         # moving toward the target state
    REACHED = 1          # at the target state (Ruckig Finished)
    STOPPING = 2         # velocity-interface stop in progress
    STOPPED = 3          # at rest after a stop
    INVALID_TARGET = 4   # the target was not finite: a stop cycle was taken instead
    ERROR = 5            # Ruckig raised: a stop cycle (or a hold) was taken instead


class JointSmoother:
    """Ruckig in the loop. After each call `q_setpoint`, `qd_setpoint`, `qdd_setpoint`
    (preallocated, rad, rad/s, rad/s^2) hold the next commanded state; `error_count` counts
    Ruckig errors and `invalid_target_count` refused targets. Never raises."""

    def __init__(self, limits: MotionLimits, joint_lower_rad, joint_upper_rad,
                 synchronization: str = "none"):
        self.limits = limits
        self.dofs = 6
        self.otg = ruckig.Ruckig(self.dofs, limits.cycle_s)
        self.inp = ruckig.InputParameter(self.dofs)
        self.out = ruckig.OutputParameter(self.dofs)
        self.inp.max_velocity = limits.velocity_radps.tolist()
        self.inp.max_acceleration = limits.acceleration_radps2.tolist()
        self.inp.max_jerk = limits.jerk_radps3.tolist()
        self.inp.synchronization = {
            "none": ruckig.Synchronization.No, "time": ruckig.Synchronization.Time,
            "phase": ruckig.Synchronization.Phase}[synchronization]
        self.inp.control_interface = ruckig.ControlInterface.Position
        self._interface = ruckig.ControlInterface.Position
        self._zeros = [0.0] * self.dofs
        self.joint_lower_rad = np.array(joint_lower_rad, dtype=float)
        self.joint_upper_rad = np.array(joint_upper_rad, dtype=float)
        self.q_setpoint = np.zeros(self.dofs)
        self.qd_setpoint = np.zeros(self.dofs)
        self.qdd_setpoint = np.zeros(self.dofs)
        self._q_target = np.zeros(self.dofs)
        self._qd_target = np.zeros(self.dofs)
        self._qdd_target = np.zeros(self.dofs)
        self._velocity_cap = 0.98 * limits.velocity_radps
        self._accel_cap = 0.98 * limits.acceleration_radps2
        self._jerk2 = 2.0 * limits.jerk_radps3
        self._headroom = np.zeros(self.dofs)
        self.error_count = 0
        self.invalid_target_count = 0
        self.status = SmootherStatus.STOPPED

    def reset(self, q_rad, qd_radps=None, qdd_radps2=None) -> None:
        """Set the commanded state (e.g. the robot's commanded position at arm time, or the
        validator's sent state after a hold)."""
        self.q_setpoint[:] = q_rad
        self.qd_setpoint[:] = 0.0 if qd_radps is None else qd_radps
        self.qdd_setpoint[:] = 0.0 if qdd_radps2 is None else qdd_radps2
        self.inp.current_position = self.q_setpoint.tolist()
        self.inp.current_velocity = self.qd_setpoint.tolist()
        self.inp.current_acceleration = self.qdd_setpoint.tolist()
        self.status = SmootherStatus.STOPPED

    def update(self, q_target, qd_target, qdd_target) -> SmootherStatus:
        """One cycle toward the target state (rad, rad/s, rad/s^2). Non-finite targets give
        INVALID_TARGET and a stop cycle."""
        q, qd, qdd = self._q_target, self._qd_target, self._qdd_target
        try:
            q[:] = q_target
            qd[:] = qd_target
            qdd[:] = qdd_target
        except (ValueError, TypeError):
            q[:] = math.nan
        if not (np.isfinite(q).all() and np.isfinite(qd).all() and np.isfinite(qdd).all()):
            self.invalid_target_count += 1
            self.stop()
            self.status = SmootherStatus.INVALID_TARGET
            return self.status
        np.clip(q, self.joint_lower_rad, self.joint_upper_rad, out=q)
        np.clip(qd, -self._velocity_cap, self._velocity_cap, out=qd)
        # |a| <= sqrt(2 j (v_max - |v|)): a state Ruckig can reach and keep within limits.
        np.abs(qd, out=self._headroom)
        np.subtract(self.limits.velocity_radps, self._headroom, out=self._headroom)
        self._headroom *= self._jerk2
        np.sqrt(self._headroom, out=self._headroom)
        self._headroom *= 0.98
        np.minimum(self._headroom, self._accel_cap, out=self._headroom)
        np.clip(qdd, -self._headroom, self._headroom, out=qdd)
        inp = self.inp
        if self._interface != ruckig.ControlInterface.Position:
            inp.control_interface = ruckig.ControlInterface.Position
            self._interface = ruckig.ControlInterface.Position
        inp.target_position = q.tolist()
        inp.target_velocity = qd.tolist()
        inp.target_acceleration = qdd.tolist()
        try:
            result = self.otg.update(inp, self.out)
        except ruckig.RuckigError:
            self.error_count += 1
            self.stop()
            self.status = SmootherStatus.ERROR
            return self.status
        self._take_output()
        self.status = SmootherStatus.REACHED if result == ruckig.Result.Finished \
            else SmootherStatus.TRACKING
        return self.status

    def stop(self) -> SmootherStatus:
        """One cycle of a jerk-limited stop (Ruckig velocity interface, target v = a = 0)."""
        inp = self.inp
        if self._interface != ruckig.ControlInterface.Velocity:
            inp.control_interface = ruckig.ControlInterface.Velocity
            self._interface = ruckig.ControlInterface.Velocity
            inp.target_velocity = self._zeros
            inp.target_acceleration = self._zeros
        try:
            result = self.otg.update(inp, self.out)
        except ruckig.RuckigError:
            # Hold the last commanded position; the validator turns any resulting jump in
            # the increment into its own jerk-limited brake.
            self.error_count += 1
            self.qd_setpoint[:] = 0.0
            self.qdd_setpoint[:] = 0.0
            self.reset(self.q_setpoint)
            self.status = SmootherStatus.ERROR
            return self.status
        self._take_output()
        self.status = SmootherStatus.STOPPED if result == ruckig.Result.Finished \
            else SmootherStatus.STOPPING
        return self.status

    def _take_output(self) -> None:
        out = self.out
        self.q_setpoint[:] = out.new_position
        self.qd_setpoint[:] = out.new_velocity
        self.qdd_setpoint[:] = out.new_acceleration
        out.pass_to_input(self.inp)
