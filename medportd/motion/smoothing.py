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


def _as_list(values) -> list:
    """A float list from an array (fast path) or any sequence of numbers."""
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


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
        self._axes = list(zip(self.joint_lower_rad.tolist(), self.joint_upper_rad.tolist(),
                              limits.velocity_radps.tolist(),
                              (0.98 * limits.velocity_radps).tolist(),
                              (0.98 * limits.acceleration_radps2).tolist(),
                              (2.0 * limits.jerk_radps3).tolist()))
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
        """One cycle toward the target state (rad, rad/s, rad/s^2; sequences of 6 floats).
        Non-finite targets give INVALID_TARGET and a stop cycle."""
        try:
            q, qd, qdd = _as_list(q_target), _as_list(qd_target), _as_list(qdd_target)
            finite = len(q) == len(qd) == len(qdd) == self.dofs and \
                math.isfinite(sum(q) + sum(qd) + sum(qdd))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            self.invalid_target_count += 1
            self.stop()
            self.status = SmootherStatus.INVALID_TARGET
            return self.status
        # Clamp in plain Python on the lists the binding needs anyway (numpy ufuncs on six
        # elements cost about a microsecond each). Target velocity within 98 % of the limit;
        # target acceleration within what that velocity allows, sqrt(2 j (v_max - |v|)), so
        # Ruckig can reach and hold the target state (issue #74).
        for i, (lower, upper, v_max, v_cap, a_cap, jerk2) in enumerate(self._axes):
            value = q[i]
            q[i] = lower if value < lower else upper if value > upper else value
            velocity = qd[i]
            velocity = -v_cap if velocity < -v_cap else v_cap if velocity > v_cap else velocity
            qd[i] = velocity
            bound = 0.98 * math.sqrt(jerk2 * (v_max - abs(velocity)))
            if bound > a_cap:
                bound = a_cap
            acceleration = qdd[i]
            qdd[i] = -bound if acceleration < -bound else bound if acceleration > bound \
                else acceleration
        inp = self.inp
        if self._interface != ruckig.ControlInterface.Position:
            inp.control_interface = ruckig.ControlInterface.Position
            self._interface = ruckig.ControlInterface.Position
        inp.target_position = q
        inp.target_velocity = qd
        inp.target_acceleration = qdd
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
