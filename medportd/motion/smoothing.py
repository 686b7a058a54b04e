"""Jerk-limited joint smoothing with Ruckig at the tick period, tracking a moving target.

Each tick `update(q_target, qd_target, qdd_target)` re-plans from the last *commanded* state
(Ruckig's `pass_to_input`, as its author advises for position-controlled arms) to the target
state and takes one cycle of the plan. Giving Ruckig the target's velocity and acceleration
(J^+ v and J^+ (a - Jdot qdot), `medportd.motion.differential`) is what makes it follow a
moving target instead of lagging it (DESIGN.md §7a): with a zero target velocity Ruckig plans
to arrive *at rest* and trails the target by tens of ms whatever the prediction.

A moving target is planned over a horizon (`robot.tracking_horizon_s`, H): Ruckig gets the
target state extrapolated to H ahead (q + v h + a h^2/2, v + a h, a with h = H - one cycle, the
plan starting at the last commanded sample) and must take at least H to get there
(`minimum_duration`, which Ruckig honours only with time synchronization). Without that,
Ruckig's time-optimal plan to a target one cycle ahead arrives *early* (within the cycle) and
coasts past it at the target's velocity for the rest of the cycle, so the commanded state
creeps ahead of the target; a position behind the arm with a forward target velocity is only
reachable with a loop (brake, reverse, re-accelerate at full acceleration): the 50-96 rad/s^2
bursts of the old limits, and with the servo's real limits (~10 rad/s^2) 0.1 rad excursions
and 37 mm y error p99 (`benchmarks/tracking.py`). Over H the same deviation is a small change
of a plan that stays ahead of the arm, and a feed-forward that is not quite consistent (noise,
a stale acceleration) is absorbed instead of triggering a loop. A target at rest (zero velocity
and acceleration) is reached time-optimally as before.

Intercept: H is the plan's horizon only while the target state H ahead can be reached in H
(the steady state of following). Far from a moving target (the catch-up from P_T0 when the
catch starts shadowing the aircraft, up to ~0.3 m away from a target moving at up to 0.65 m/s)
Ruckig's plan to that state takes longer than H and so aims at where the target *was* meant to
be, not where it will be when the plan arrives; re-planned every tick, such plans lag, then
overshoot and oscillate at the acceleration limits (the same ~10 rad/s^2 loops, now 0.05-0.1
rad on L and U: 40-90 mm of x error p99 in SYNC in the campaign). The horizon is then
lengthened to the earliest h >= H at which the target extrapolated h ahead is reachable in h
(`_intercept`: raise h to the plan's own duration until reachable, then halve the bracket,
INTERCEPT_BISECTIONS times; each try is one `Ruckig.calculate`, ~6 us: up to ~35 us more on
a catch-up tick, none in the steady state, where the tick's one plan fits), so that the plan
arrives at the target's state when the target does: the catch-up converges without
overshooting. `intercept=False` keeps H fixed. `plan_horizon_s` is the horizon of the last
plan, `intercept_count` counts the plans lengthened.

`stop()` is one cycle of the jerk-limited stop; call it every tick until STOPPED. The stop is
planned by the one planner of stops, `motion.brake.JerkLimitedBrake`, from the last three
commanded setpoints (not by Ruckig: the same brake serves the validator's hold and the robot
link's ramp, and it still works after Ruckig raised); a later `update()` continues from the
brake's state.

Limits: `medportd.motion.limits.motion_limits` (velocity, acceleration, jerk per joint, inside
the controller's INC_MAX/ACC_MAX). Target velocities are clipped to 98 % of the velocity limit
and target accelerations to what that velocity still allows (|a| <= sqrt(2 j (v_max - |v|))),
since Ruckig rejects target states it cannot hold (issue #74).

Pitfalls of Ruckig's Python binding handled: every binding error is raised as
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

from medportd.motion.brake import JerkLimitedBrake
from medportd.motion.limits import MotionLimits


class SmootherStatus(enum.IntEnum):
    TRACKING = 0         # moving toward the target state
    REACHED = 1          # at the target state (Ruckig Finished)
    STOPPING = 2         # velocity-interface stop in progress
    STOPPED = 3          # at rest after a stop
    INVALID_TARGET = 4   # the target was not finite: a stop cycle was taken instead
    ERROR = 5            # Ruckig raised: a stop cycle (or a hold) was taken instead


# Enum members as module constants: an Enum attribute lookup costs ~0.2 us, which the
# tick pays a dozen times.
_SMOOTHER_ERROR = SmootherStatus.ERROR
_SMOOTHER_INVALID_TARGET = SmootherStatus.INVALID_TARGET
_SMOOTHER_REACHED = SmootherStatus.REACHED
_SMOOTHER_STOPPED = SmootherStatus.STOPPED
_SMOOTHER_STOPPING = SmootherStatus.STOPPING
_SMOOTHER_TRACKING = SmootherStatus.TRACKING
# Intercepting a target the plan cannot reach within the horizon (module docstring): at most
# this many extra plans per tick, done once a plan's duration exceeds its horizon by less than
# the tolerance.
INTERCEPT_ITERATIONS = 4
INTERCEPT_BISECTIONS = 3
INTERCEPT_TOLERANCE_S = 0.002


def _as_list(values) -> list:
    """A float list from an array (fast path) or any sequence of numbers."""
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


class JointSmoother:
    """Ruckig in the loop. After each call `q_setpoint`, `qd_setpoint`, `qdd_setpoint`
    (preallocated, rad, rad/s, rad/s^2) hold the next commanded state; `error_count` counts
    Ruckig errors and `invalid_target_count` refused targets. Never raises."""

    def __init__(self, limits: MotionLimits, joint_lower_rad, joint_upper_rad,
                 synchronization: str = "time", horizon_s: float = 0.0,
                 intercept: bool = True):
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
        self._finished = ruckig.Result.Finished
        self._zeros = [0.0] * self.dofs
        self.joint_lower_rad = np.array(joint_lower_rad, dtype=float)
        self.joint_upper_rad = np.array(joint_upper_rad, dtype=float)
        self.q_setpoint = np.zeros(self.dofs)
        # The commanded velocity and acceleration are kept as Ruckig's lists and copied into
        # these arrays only when read (the properties `qd_setpoint`, `qdd_setpoint`).
        self._qd_setpoint = np.zeros(self.dofs)
        self._qdd_setpoint = np.zeros(self.dofs)
        self._qd_list = self._zeros
        self._qdd_list = self._zeros
        self._qd_stale = self._qdd_stale = False
        velocity = limits.velocity_radps
        acceleration_cap = 0.98 * limits.acceleration_radps2
        jerk2 = 2.0 * limits.jerk_radps3
        # Below |v| = v_max - (a_cap / 0.98)^2 / (2 j) the velocity-dependent acceleration bound
        # 0.98 sqrt(2 j (v_max - |v|)) exceeds a_cap, so the bound is a_cap without a sqrt.
        free_velocity = velocity - (acceleration_cap / 0.98) ** 2 / jerk2
        self._axes = list(zip(self.joint_lower_rad.tolist(), self.joint_upper_rad.tolist(),
                              velocity.tolist(), (0.98 * velocity).tolist(),
                              acceleration_cap.tolist(), jerk2.tolist(),
                              free_velocity.tolist()))
        # The planning horizon (module docstring); Ruckig honours minimum_duration only when it
        # synchronizes, so with "none" the target is not extrapolated either.
        self.horizon_s = float(horizon_s) if synchronization != "none" else 0.0
        self._extrapolate_s = max(self.horizon_s - limits.cycle_s, 0.0)
        self._horizon_set = False
        self.intercept = intercept and self.horizon_s > 0.0
        self._trajectory = ruckig.Trajectory(self.dofs)
        self.plan_horizon_s = 0.0        # the horizon of the last moving-target plan [s]
        self.intercept_count = 0         # plans lengthened to intercept the target
        self.error_count = 0
        self.invalid_target_count = 0
        self.status = _SMOOTHER_STOPPED
        # the last three commanded positions (newest first), for the brake
        self.brake = JerkLimitedBrake(limits)
        self._h1 = [0.0] * self.dofs
        self._h2 = [0.0] * self.dofs
        self._h3 = [0.0] * self.dofs
        self._stop_v = [0.0] * self.dofs
        self._stop_a = [0.0] * self.dofs

    @property
    def qd_setpoint(self) -> np.ndarray:
        """Commanded joint velocity [rad/s] (preallocated)."""
        if self._qd_stale:
            self._qd_setpoint[:] = self._qd_list
            self._qd_stale = False
        return self._qd_setpoint

    @property
    def qdd_setpoint(self) -> np.ndarray:
        """Commanded joint acceleration [rad/s^2] (preallocated)."""
        if self._qdd_stale:
            self._qdd_setpoint[:] = self._qdd_list
            self._qdd_stale = False
        return self._qdd_setpoint

    def reset(self, q_rad, qd_radps=None, qdd_radps2=None) -> None:
        """Set the commanded state (e.g. the robot's commanded position at arm time, or the
        validator's sent state after a hold)."""
        self.q_setpoint[:] = q_rad
        self._qd_setpoint[:] = 0.0 if qd_radps is None else qd_radps
        self._qdd_setpoint[:] = 0.0 if qdd_radps2 is None else qdd_radps2
        self._qd_stale = self._qdd_stale = False
        self.inp.current_position = self.q_setpoint.tolist()
        self.inp.current_velocity = self._qd_list = self._qd_setpoint.tolist()
        self.inp.current_acceleration = self._qdd_list = self._qdd_setpoint.tolist()
        self._h1, self._h2, self._h3 = JerkLimitedBrake.history(
            self.q_setpoint, self._qd_setpoint, self._qdd_setpoint, self.limits.cycle_s)
        self.status = _SMOOTHER_STOPPED

    def update(self, q_target, qd_target, qdd_target, intercept: bool = True) -> SmootherStatus:
        """One cycle toward the target state (rad, rad/s, rad/s^2; sequences of 6 floats).
        Non-finite targets give INVALID_TARGET and a stop cycle. `intercept` False plans to the
        target state H ahead even when it takes longer than H (a target whose constant-
        acceleration extrapolation is wrong, e.g. a stop profile near its end)."""
        try:
            q, qd, qdd = _as_list(q_target), _as_list(qd_target), _as_list(qdd_target)
            finite = len(q) == len(qd) == len(qdd) == self.dofs and \
                math.isfinite(sum(q) + sum(qd) + sum(qdd))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            self.invalid_target_count += 1
            self.stop()
            self.status = _SMOOTHER_INVALID_TARGET
            return self.status
        # Clamp in plain Python on the lists the binding needs anyway (numpy ufuncs on six
        # elements cost about a microsecond each). Target velocity within 98 % of the limit;
        # target acceleration within what that velocity allows, sqrt(2 j (v_max - |v|)), so
        # Ruckig can reach and hold the target state (issue #74).
        moving = self._extrapolate_s > 0.0 and (any(qd) or any(qdd))
        inp = self.inp
        if not moving:
            self._set_target(q, qd, qdd, 0.0)
            if self._horizon_set:
                inp.minimum_duration = None
                self._horizon_set = False
        else:
            # The target acceleration inside the limit, then the target state H ahead
            # (module docstring).
            i = 0
            for axis in self._axes:
                a_cap = axis[4]
                if qdd[i] < -a_cap:
                    qdd[i] = -a_cap
                elif qdd[i] > a_cap:
                    qdd[i] = a_cap
                i += 1
            horizon = self.horizon_s
            self._set_target(q, qd, qdd, horizon - self.limits.cycle_s)
            inp.minimum_duration = horizon
            self._horizon_set = True
            self.plan_horizon_s = horizon
        try:
            result = self.otg.update(inp, self.out)
            if moving and intercept and self.intercept and \
                    self.out.trajectory.duration > horizon + INTERCEPT_TOLERANCE_S:
                # not reachable within H: plan to the intercept instead (steady state: never)
                self.plan_horizon_s = self._intercept(q, qd, qdd, horizon,
                                                      self.out.trajectory.duration)
                result = self.otg.update(inp, self.out)
        except ruckig.RuckigError:
            self.error_count += 1
            self.stop()
            self.status = _SMOOTHER_ERROR
            return self.status
        self._take_output()
        self.status = _SMOOTHER_REACHED if result == self._finished \
            else _SMOOTHER_TRACKING
        return self.status

    def _set_target(self, q, qd, qdd, h: float) -> None:
        """Ruckig's target: the state (q, qd, qdd) extrapolated h ahead with a constant
        acceleration (h = 0: as given), clamped into the joint range and the velocity limit, its
        acceleration within what that velocity allows."""
        tq, tqd, tqdd = list(q), list(qd), list(qdd)
        i = 0
        for lower, upper, v_max, v_cap, a_cap, jerk2, v_free in self._axes:
            velocity = tqd[i]
            acceleration = tqdd[i]
            if h > 0.0:
                tq[i] += h * (velocity + 0.5 * h * acceleration)
                velocity = tqd[i] = velocity + h * acceleration
            value = tq[i]
            if value < lower:
                tq[i] = lower
            elif value > upper:
                tq[i] = upper
            if velocity < -v_cap:
                velocity = tqd[i] = -v_cap
            elif velocity > v_cap:
                velocity = tqd[i] = v_cap
            speed = velocity if velocity >= 0.0 else -velocity
            if speed > v_free:
                bound = 0.98 * math.sqrt(jerk2 * (v_max - speed))
                if bound > a_cap:
                    bound = a_cap
            else:
                bound = a_cap
            if acceleration < -bound:
                tqdd[i] = -bound
            elif acceleration > bound:
                tqdd[i] = bound
            i += 1
        inp = self.inp
        inp.target_position = tq
        inp.target_velocity = tqd
        inp.target_acceleration = tqdd

    def _intercept(self, q, qd, qdd, horizon: float, duration: float) -> float:
        """The plan's horizon when the target state H ahead cannot be reached in H (`duration`,
        that plan's, is longer; module docstring, "intercept"): the earliest h >= H at which the
        target state extrapolated h ahead can be reached in h (a plan that arrives when the
        target does), found by raising h to the plan's own duration until it is reachable, then
        halving the bracket. Leaves Ruckig's input set for that h and returns it."""
        inp, trajectory, otg = self.inp, self._trajectory, self.otg
        cycle = self.limits.cycle_s
        low = horizon                        # not reachable in low; reachable in high
        high = 0.0
        h = duration
        for _ in range(INTERCEPT_ITERATIONS):
            self._set_target(q, qd, qdd, h - cycle)
            try:
                otg.calculate(inp, trajectory)
            except ruckig.RuckigError:
                break
            duration = trajectory.duration
            if duration <= h + INTERCEPT_TOLERANCE_S:
                high = h
                break
            low, h = h, duration
        if high > 0.0:
            for _ in range(INTERCEPT_BISECTIONS):
                if high - low <= INTERCEPT_TOLERANCE_S:
                    break
                h = 0.5 * (low + high)
                self._set_target(q, qd, qdd, h - cycle)
                try:
                    otg.calculate(inp, trajectory)
                except ruckig.RuckigError:
                    break
                if trajectory.duration <= h + INTERCEPT_TOLERANCE_S:
                    high = h
                else:
                    low = h
            h = high
        self._set_target(q, qd, qdd, h - cycle)
        inp.minimum_duration = h
        self.intercept_count += 1
        return h

    def stop(self) -> SmootherStatus:
        """One cycle of the jerk-limited stop (`JerkLimitedBrake` from the last three commanded
        positions); STOPPED once at rest. Ruckig's input follows, so `update()` can resume."""
        nxt = self.brake.next(self._h1, self._h2, self._h3)
        h1 = self._send_sequence(nxt)
        self.status = _SMOOTHER_STOPPED if nxt == h1 == self._h3 else _SMOOTHER_STOPPING
        return self.status

    def take(self, q_rad) -> SmootherStatus:
        """Send `q_rad` (6 finite floats) as this cycle's setpoint without smoothing: for a
        path that is already jerk-limited and must be executed as planned (the catch's stop of
        the held aircraft, `MotionStage.follow`). The commanded velocity and acceleration
        follow from the last three setpoints (as the brake reads a sent sequence), so that a
        later `update()` or `stop()` continues from it."""
        self._send_sequence(_as_list(q_rad))
        self.status = _SMOOTHER_TRACKING
        return self.status

    def _send_sequence(self, q: list) -> list:
        """`q` as the next commanded setpoint outside Ruckig (the brake's, or taken as it is):
        the history shifts, the commanded velocity and acceleration follow from the last three
        setpoints, and Ruckig's input follows. Returns the setpoint before `q`."""
        h1 = self._h1
        self._h3, self._h2, self._h1 = self._h2, h1, q
        v, a = self._stop_v, self._stop_a
        JerkLimitedBrake.stop_state(q, h1, self._h3, self.limits.cycle_s, v, a)
        self.q_setpoint[:] = q
        self._qd_list = v
        self._qdd_list = a
        self._qd_stale = self._qdd_stale = True
        inp = self.inp
        inp.current_position = q
        inp.current_velocity = v
        inp.current_acceleration = a
        return h1

    def _take_output(self) -> None:
        out = self.out
        position = out.new_position
        self.q_setpoint[:] = position
        self._h3, self._h2, self._h1 = self._h2, self._h1, position
        self._qd_list = out.new_velocity
        self._qdd_list = out.new_acceleration
        self._qd_stale = self._qdd_stale = True
        out.pass_to_input(self.inp)
