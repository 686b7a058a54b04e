"""The one planner of jerk-limited stops (DESIGN.md §4: one owner per safety job).

`JerkLimitedBrake.next(q1, q2, q3)` gives, from the last three sent setpoints, the next setpoint
of a per-axis stop inside an acceleration and a jerk limit, ending at rest without reversing.
Everyone who stops the arm asks it:

- the smoother's stop (`motion.smoothing.JointSmoother.stop`: abort, IK failure, a bad target, a
  Ruckig error), with the motion stage's limits;
- the last check before write (`motion.limits.SetpointValidator`): a refused setpoint is replaced
  by the brake's next sample from what was really sent, with the same limits;
- the robot link's stop ramp before STOP_RT_MODE (`devices.yrc.YrcClient.ramp_command`, used by
  `close()`), in controller pulses, with `devices.yrc.stop_decel_radps2` / `stop_jerk_radps3`
  (capped by ACC_MAX).

Pure Python over lists (six axes: faster than numpy), no allocation beyond the returned list,
never raises on finite input.
"""

from __future__ import annotations


class JerkLimitedBrake:
    """A per-axis discrete brake: from the last three sent setpoints, the next setpoint of a stop
    whose increment d, increment change c and jerk step obey |c| <= a dt^2 and
    |c_next - c| <= j dt^3, ending at rest without reversing. Pure Python, no Ruckig, so it
    still works when Ruckig raised.

    `JerkLimitedBrake(limits)` takes a `MotionLimits` (rad, s: the motion stage's limits);
    `from_steps(acc_step, jerk_step)` takes the per-cycle steps directly, in any unit of
    position (the robot link brakes in controller pulses)."""

    def __init__(self, limits):
        dt = limits.cycle_s
        self.acc_step = (limits.acceleration_radps2 * dt * dt).tolist()
        self.jerk_step = (limits.jerk_radps3 * dt ** 3).tolist()

    @classmethod
    def from_steps(cls, acc_step, jerk_step) -> "JerkLimitedBrake":
        """A brake from per-axis steps: the largest increment change a dt^2 and the largest
        change of that, j dt^3, per cycle (six positive numbers each, one unit of position)."""
        brake = cls.__new__(cls)
        brake.acc_step = [float(a) for a in acc_step]
        brake.jerk_step = [float(j) for j in jerk_step]
        if not all(a > 0.0 for a in brake.acc_step) or not all(j > 0.0 for j in brake.jerk_step):
            raise ValueError("acceleration and jerk steps must be positive")
        return brake

    @staticmethod
    def stop_state(q1: list, q2: list, q3: list, dt: float, velocity: list,
                   acceleration: list) -> None:
        """The continuous state (v, a) of a sent sequence, per axis, into `velocity` and
        `acceleration` (lists of 6): a = second difference / dt^2, v = first difference / dt
        + a dt / 2, the state a smoother must start from to continue the sequence."""
        for axis in range(6):
            a = (q1[axis] - 2.0 * q2[axis] + q3[axis]) / (dt * dt)
            acceleration[axis] = a
            velocity[axis] = (q1[axis] - q2[axis]) / dt + 0.5 * dt * a

    @staticmethod
    def history(q_rad, qd_radps, qdd_radps2, dt: float) -> tuple[list, list, list]:
        """The three setpoints (newest first) of a sent sequence whose state is (q, v, a): the
        inverse of `stop_state`."""
        q1 = [float(v) for v in q_rad]
        q2, q3 = [], []
        for axis in range(6):
            a = float(qdd_radps2[axis])
            d = (float(qd_radps[axis]) - 0.5 * a * dt) * dt
            q2.append(q1[axis] - d)
            q3.append(q1[axis] - 2.0 * d + a * dt * dt)
        return q1, q2, q3

    @staticmethod
    def _most_negative_change(d: float, jerk: float, acc: float) -> float:
        """The most negative increment change c >= -acc after which ramping c back to zero at
        `jerk` per cycle leaves the increment d (> 0) non-negative (no reversal).

        With k = ceil(-c/jerk) - 1 the increment left is d + (k+1) c + jerk k (k+1)/2, linear
        in c on each interval -(k+1) jerk <= c < -k jerk: its root there is
        -d/(k+1) - jerk k/2. The left-over increment grows with c, so the first interval (from
        k = 0) whose root lies inside it holds the answer."""
        for k in range(int(acc / jerk) + 2):
            root = -d / (k + 1) - jerk * k / 2.0
            if root >= -(k + 1) * jerk:
                return max(root, -acc) if root < -k * jerk else -k * jerk
        return -acc

    def next(self, q1: list, q2: list, q3: list) -> list:
        """q1 newest, q3 oldest sent setpoint (lists) -> the next stop setpoint (a new list)."""
        out = []
        for axis in range(6):
            d = q1[axis] - q2[axis]
            c = d - (q2[axis] - q3[axis])
            jerk, acc = self.jerk_step[axis], self.acc_step[axis]
            sign = 1.0 if d > 0.0 else -1.0
            d *= sign
            c *= sign
            lo = max(c - jerk, -acc)
            hi = min(c + jerk, acc)
            if lo > hi and c > 0.0:
                # Accelerating beyond the limit (a sequence planned with other limits, e.g.
                # before the arm carried the aircraft): ramp back at the jerk limit, no step.
                hi = lo
            if d == 0.0:
                c_next = min(max(0.0, lo), hi)
            else:
                c_next = min(max(self._most_negative_change(d, jerk, acc), lo), hi)
            if d + c_next < 0.0 and d <= jerk and lo <= -d <= hi:
                c_next = -d          # land exactly at rest (the next change, d <= jerk, is allowed)
            out.append(q1[axis] + sign * (d + c_next))
        return out
