"""Joint limits of the motion stage and the last check of every setpoint before `write`.

One owner per safety job (DESIGN.md §4; README "Safety: who checks what before write"):
`SetpointValidator` here is *the* last check before write, against the robot's limits and T;
`motion.brake.JerkLimitedBrake` is the one planner of jerk-limited stops (the validator's hold,
the smoother's stop and the robot link's stop ramp all ask it); the robot link's
`devices.yrc_guard.IncrementClamp` only keeps the wire inside the controller's caps relative to
the controller's own trajectory (a protocol job: it never refuses and never plans a stop).

Where each limit comes from (`motion_limits`):

- velocity: the smaller of `robot.max_velocity_radps` (the HC10DTP specification, equal to the
  controller's maxSpeed, `docs/hc10dtp-kinematics.md` §1 "Joints") and the controller's per-cycle
  increment cap INC_MAX at `robot.inc_factor` (`medportd.hc10.increment_limits`), less one pulse
  of rounding, times `robot.controller_cap_fraction`;
- acceleration: the smaller of `robot.max_acceleration_radps2` (arm side; Yaskawa publishes no
  joint acceleration limits and MoveIt has none) and the controller's cap on the change of
  increment ACC_MAX at `robot.acc_factor`, less two pulses of rounding, times the fraction;
- jerk: `robot.max_jerk_radps3` (the controller has no jerk limit; the tracking benchmark chose
  it: the jerk limit decides the tracking error, DESIGN.md §7a).

A stream inside the first two is followed by the controller exactly (IN_SYNC,
`docs/yrc1000-rt-link.md` §6 "What the controller does with a setpoint"). The rounding
allowance matters because the controller rounds each position to pulses: the increment of
rounded positions can differ from the exact one by one pulse, the change of increment by two.

`SetpointValidator.validate(q_setpoint)` checks, in this order: finite; inside the joint ranges
together with the distance a jerk-limited stop from the setpoint's state would still travel
(so that the hold started there stays inside them); the
per-cycle increment and increment change, in pulses exactly as the controller computes them;
the per-cycle jerk (third difference) within the jerk limit; the TCP (by FK) inside T plus
`catch.task_space.margin_m` — or, while it is still outside (coming from the parked pose, or
after a hold), not further from T than the last sent setpoint. The FK is skipped when a bound
proves the answer: no joint motion moves the TCP further than sum_i R_i |q_i - q_ref_i|, with
R_i the summed link lengths from joint i to the TCP (`tcp_reach_bounds_m`), so a setpoint that
close to a reference setpoint whose TCP (by FK) lies deeper than that inside T + margin has its
TCP inside too — the same decision the FK gives. On any violation the value is
not sent: `q_out` becomes the next sample of a jerk-limited stop from the last sent state
(`JerkLimitedBrake`, the one planner of stops, independent of Ruckig), the violation is counted
in `counts[status]`, and the status says why.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from medportd import hc10
from medportd.config import RobotConfig, TaskSpaceConfig
from medportd.motion.brake import JerkLimitedBrake  # noqa: F401  (re-exported: the one planner)


@dataclass(frozen=True)
class MotionLimits:
    """Per-joint limits of the smoother and validator (S, L, U, R, B, T)."""
    velocity_radps: np.ndarray
    acceleration_radps2: np.ndarray
    jerk_radps3: np.ndarray
    inc_max_pulses: np.ndarray
    acc_max_pulses: np.ndarray
    cycle_s: float


def motion_limits(robot: RobotConfig, cycle_s: float = hc10.CYCLE_S) -> MotionLimits:
    """The smoother's limits from config and the controller caps (see the module docstring)."""
    caps = hc10.increment_limits(robot.inc_factor, robot.acc_factor)
    fraction = robot.controller_cap_fraction
    inc_velocity = fraction * np.maximum(caps.inc_max_pulses - 1, 0) / hc10.PULSES_PER_RAD / cycle_s
    acc_accel = fraction * np.maximum(caps.acc_max_pulses - 2, 0) / hc10.PULSES_PER_RAD / cycle_s**2
    return MotionLimits(
        velocity_radps=np.minimum(np.array(robot.max_velocity_radps), inc_velocity),
        acceleration_radps2=np.minimum(np.array(robot.max_acceleration_radps2), acc_accel),
        jerk_radps3=np.array(robot.max_jerk_radps3, dtype=float),
        inc_max_pulses=caps.inc_max_pulses.copy(),
        acc_max_pulses=caps.acc_max_pulses.copy(),
        cycle_s=cycle_s)


def stopping_distance_rad(speed_radps: float, outward_acceleration_radps2: float,
                          acceleration_radps2: float, jerk_radps3: float, cycle_s: float) -> float:
    """An upper bound of the distance one joint travels in a jerk-limited stop [rad].

    From speed |v| with an acceleration a_out >= 0 pushing further out: ramping a_out to zero
    takes t1 = a_out/j and covers |v| t1 + a_out t1^2/2, reaching v' = |v| + a_out^2/(2j);
    braking from v' covers at most v'^2/(2a) + v' a/j (the jerk ramps in and out); two cycles
    of travel at v' cover the discrete start."""
    t1 = outward_acceleration_radps2 / jerk_radps3
    peak = speed_radps + outward_acceleration_radps2 * t1 / 2.0
    return (speed_radps * t1 + outward_acceleration_radps2 * t1 * t1 / 2.0
            + peak * peak / (2.0 * acceleration_radps2) + peak * acceleration_radps2 / jerk_radps3
            + 2.0 * peak * cycle_s)


class ValidationStatus(enum.IntEnum):
    OK = 0
    NOT_FINITE = 1
    OUT_OF_RANGE = 2
    INCREMENT = 3            # |increment| > INC_MAX pulses
    INCREMENT_CHANGE = 4     # |change of increment| > ACC_MAX pulses
    JERK = 5                 # third difference over the jerk limit
    OUTSIDE_TASK_SPACE = 6   # TCP outside T + margin and moving away from it


# Enum members as module constants: an Enum attribute lookup costs ~0.2 us, which the
# tick pays a dozen times.
_VALIDATION_INCREMENT = ValidationStatus.INCREMENT
_VALIDATION_INCREMENT_CHANGE = ValidationStatus.INCREMENT_CHANGE
_VALIDATION_JERK = ValidationStatus.JERK
_VALIDATION_NOT_FINITE = ValidationStatus.NOT_FINITE
_VALIDATION_OK = ValidationStatus.OK
_VALIDATION_OUTSIDE_TASK_SPACE = ValidationStatus.OUTSIDE_TASK_SPACE
_VALIDATION_OUT_OF_RANGE = ValidationStatus.OUT_OF_RANGE


def tcp_reach_bounds_m(model) -> list:
    """Per joint i, an upper bound R_i of the TCP's distance from joint i's axis [m] in any
    configuration: the lengths of the placements from joint i to the TCP, summed. Moving the
    joints from q to q' moves the TCP by at most sum_i R_i |q'_i - q_i|. `model` is an
    `Hc10dtpModel` (a serial chain of revolute joints, the TCP on the last); any other chain
    gives infinite bounds (no FK is ever skipped)."""
    try:
        pin_model = model.model
        frame = pin_model.frames[model.tcp_frame_id]
        joints = pin_model.njoints - 1
        serial = all(pin_model.parents[k] == k - 1 for k in range(1, joints + 1)) and \
            frame.parentJoint == joints and pin_model.nq == pin_model.nv == joints
        if not serial:
            raise ValueError("not a serial chain")
        lengths = [float(np.linalg.norm(pin_model.jointPlacements[k].translation))
                   for k in range(1, joints + 1)]
        tcp_length = float(np.linalg.norm(frame.placement.translation))
    except (AttributeError, IndexError, ValueError, TypeError):
        return [math.inf] * 6
    return [sum(lengths[i + 1:]) + tcp_length for i in range(joints)]


def _pulses(q_rad: float, pulses_per_rad: float) -> float:
    """C round() of q * pulses/rad: half away from zero."""
    x = q_rad * pulses_per_rad
    return math.copysign(math.floor(abs(x) + 0.5), x)


class SetpointValidator:
    """The last check before `write` (see the module docstring).

    Call `reset(q_rad)` with the robot's commanded position before the first `validate`. After
    `validate`, `q_out` (preallocated) is the value to send: the setpoint itself when the status
    is OK, otherwise the next sample of a jerk-limited stop from the last sent state.
    `velocity_radps` / `acceleration_radps2` estimate the sent state (for re-syncing a
    smoother). `counts[status]` counts refusals per reason; `fk_skipped` counts checks whose
    task-space FK the reach bound made unnecessary. Never raises on bad values.

    The per-axis checks run in plain Python over lists: numpy's reductions cost several
    microseconds each on 6-element arrays, a loop over six floats about one."""

    def __init__(self, robot: RobotConfig, task_space: TaskSpaceConfig, model,
                 limits: MotionLimits | None = None):
        self.limits = motion_limits(robot) if limits is None else limits
        self.model = model
        dt = self.limits.cycle_s
        self.cycle_s = dt
        self.range_lower_rad = np.array(robot.joint_lower_rad, dtype=float)
        self.range_upper_rad = np.array(robot.joint_upper_rad, dtype=float)
        # Ruckig respects its limits to ~1e-12 absolute (~1e-3 relative in rare edge cases).
        self.jerk_step_rad = self.limits.jerk_radps3 * dt ** 3 * 1.01 + 1e-9
        # Inside [lower + worst, upper - worst] no stop can leave the range (worst: the stopping
        # distance from the fastest, most outward-accelerating state a valid setpoint can
        # have); only setpoints outside that band need the state-dependent check.
        worst = [stopping_distance_rad(v, a, a, j, dt) for v, a, j in zip(
            (self.limits.inc_max_pulses / hc10.PULSES_PER_RAD / dt).tolist(),
            (self.limits.acc_max_pulses / hc10.PULSES_PER_RAD / dt ** 2).tolist(),
            self.limits.jerk_radps3.tolist())]
        self._safe_band = [(lo + w, hi - w) for lo, hi, w in zip(
            self.range_lower_rad.tolist(), self.range_upper_rad.tolist(), worst)]
        self._axes = list(zip(self.range_lower_rad.tolist(), self.range_upper_rad.tolist(),
                              hc10.PULSES_PER_RAD.tolist(),
                              self.limits.inc_max_pulses.astype(float).tolist(),
                              self.limits.acc_max_pulses.astype(float).tolist(),
                              self.jerk_step_rad.tolist(),
                              self.limits.acceleration_radps2.tolist(),
                              self.limits.jerk_radps3.tolist()))
        # The same per-axis constants with the safe band first, for `check`'s loop.
        self._check_axes = [band + axis for band, axis in zip(self._safe_band, self._axes)]
        m = task_space.margin_m
        self.task_lower_m = [task_space.x_m[0] - m, task_space.y_m[0] - m, task_space.z_m[0] - m]
        self.task_upper_m = [task_space.x_m[1] + m, task_space.y_m[1] + m, task_space.z_m[1] + m]
        self._task_box = tuple(self.task_lower_m) + tuple(self.task_upper_m)
        # FK skip (module docstring): a reference setpoint (list) with its TCP's clearance inside
        # T + margin, less a slack far above FK rounding; None until the first FK inside.
        self._reach_m = tcp_reach_bounds_m(model)
        self._reference_q = None
        self._reference_clearance_m = -1.0
        self.fk_skipped = 0
        self.brake = JerkLimitedBrake(self.limits)
        self.counts = np.zeros(len(ValidationStatus), dtype=np.int64)
        self.q_out = np.zeros(6)
        self.holding = False
        self._q1 = [0.0] * 6
        self._q2 = [0.0] * 6
        self._q3 = [0.0] * 6
        self._p1 = [0.0] * 6
        self._p2 = [0.0] * 6
        self._candidate = np.zeros(6)
        self._float64 = self._candidate.dtype
        self._candidate_list = [0.0] * 6
        self._candidate_pulses = [0.0] * 6
        self._candidate_outside_m = 0.0
        self._outside_m_sent = 0.0

    def reset(self, q_rad) -> None:
        """Start from rest at q_rad (the robot's commanded position)."""
        q = [float(v) for v in q_rad]
        self._q1, self._q2, self._q3 = q, list(q), list(q)
        self._p1 = [_pulses(v, axis[2]) for v, axis in zip(q, self._axes)]
        self._p2 = list(self._p1)
        self.q_out[:] = q
        self._outside_m_sent = self._outside_m(self.model.tcp_position(self.q_out))
        self.holding = False

    def check(self, q_setpoint) -> ValidationStatus:
        """Classify a proposed setpoint against the sent history without sending it."""
        if type(q_setpoint) is np.ndarray and q_setpoint.shape == (6,) \
                and q_setpoint.dtype is self._float64:
            # The usual case (the smoother's array): the list is all the checks need; the
            # candidate array is filled only if the FK must run.
            q = self._candidate_list = q_setpoint.tolist()
            candidate_filled = False
        else:
            try:
                self._candidate[:] = q_setpoint
            except (ValueError, TypeError):
                return _VALIDATION_NOT_FINITE
            q = self._candidate_list = self._candidate.tolist()
            candidate_filled = True
        if not math.isfinite(sum(q)):          # NaN or inf in, NaN or inf out
            return _VALIDATION_NOT_FINITE
        q1, q2, q3, p1, p2 = self._q1, self._q2, self._q3, self._p1, self._p2
        pulses = self._candidate_pulses
        dt = self.cycle_s
        floor = math.floor
        i = 0
        # Chained comparisons instead of abs(): the same test for finite values, no call.
        for safe_lower, safe_upper, lower, upper, ppr, inc_max, acc_max, jerk_step, acc_limit, \
                jerk_limit in self._check_axes:
            value = q[i]
            if not safe_lower <= value <= safe_upper:
                velocity = (value - q1[i]) / dt
                acceleration = (value - 2.0 * q1[i] + q2[i]) / (dt * dt)
                if velocity >= 0.0:
                    reach = value + stopping_distance_rad(velocity, max(acceleration, 0.0),
                                                          acc_limit, jerk_limit, dt)
                    if value < lower or reach > upper:
                        return _VALIDATION_OUT_OF_RANGE
                else:
                    reach = value - stopping_distance_rad(-velocity, max(-acceleration, 0.0),
                                                          acc_limit, jerk_limit, dt)
                    if reach < lower or value > upper:
                        return _VALIDATION_OUT_OF_RANGE
            # C round() (half away from zero), as `_pulses`.
            x = value * ppr
            p = floor(x + 0.5) if x >= 0.0 else -floor(0.5 - x)
            pulses[i] = p
            last = p1[i]
            increment = p - last
            if not -inc_max <= increment <= inc_max:
                return _VALIDATION_INCREMENT
            if not -acc_max <= increment - (last - p2[i]) <= acc_max:
                return _VALIDATION_INCREMENT_CHANGE
            if not -jerk_step <= value - 3.0 * (q1[i] - q2[i]) - q3[i] <= jerk_step:
                return _VALIDATION_JERK
            i += 1
        reference = self._reference_q
        if reference is not None:
            moved = 0.0
            for value, ref, reach in zip(q, reference, self._reach_m):
                moved += reach * (value - ref if value >= ref else ref - value)
            if moved < self._reference_clearance_m:
                # Proven inside T + margin: what the FK would give (outside 0).
                self.fk_skipped += 1
                self._candidate_outside_m = 0.0
                return _VALIDATION_OK
        if not candidate_filled:
            self._candidate[:] = q
        tcp = self.model.tcp_position(self._candidate)
        outside = self._outside_m(tcp)
        self._candidate_outside_m = outside
        if outside == 0.0:
            x, y, z = tcp
            x_lower, y_lower, z_lower, x_upper, y_upper, z_upper = self._task_box
            self._reference_clearance_m = min(x - x_lower, x_upper - x, y - y_lower, y_upper - y,
                                              z - z_lower, z_upper - z) - 1e-9
            self._reference_q = q
        # Outside T + margin the TCP may only approach T (e.g. from the parked pose), never
        # move further away from it.
        if outside > 0.0 and outside > self._outside_m_sent + 1e-9:
            return _VALIDATION_OUTSIDE_TASK_SPACE
        return _VALIDATION_OK

    def _outside_m(self, tcp: list) -> float:
        """How far a TCP position lies outside T + margin [m] (0 inside)."""
        x, y, z = tcp
        x_lower, y_lower, z_lower, x_upper, y_upper, z_upper = self._task_box
        gap = x_lower - x if x < x_lower else x - x_upper if x > x_upper else 0.0
        total = gap * gap
        gap = y_lower - y if y < y_lower else y - y_upper if y > y_upper else 0.0
        total += gap * gap
        gap = z_lower - z if z < z_lower else z - z_upper if z > z_upper else 0.0
        total += gap * gap
        return math.sqrt(total) if total > 0.0 else 0.0

    def validate(self, q_setpoint) -> ValidationStatus:
        """Check one setpoint; afterwards send `q_out` (the setpoint, or the hold)."""
        status = self.check(q_setpoint)
        if status == _VALIDATION_OK:
            # The oldest pulse list drops out of the history: reuse it for the next candidate.
            spare = self._p2
            self._commit(self._candidate_list, self._candidate_pulses)
            self._candidate_pulses = spare
            self._outside_m_sent = self._candidate_outside_m
            self.holding = False
        else:
            self.counts[status] += 1
            q = self.brake.next(self._q1, self._q2, self._q3)
            self._commit(q, [_pulses(v, axis[2]) for v, axis in zip(q, self._axes)])
            self._outside_m_sent = self._outside_m(self.model.tcp_position(self.q_out))
            self.holding = True
        return status

    def _commit(self, q: list, pulses: list) -> None:
        self._q3 = self._q2
        self._q2 = self._q1
        self._q1 = q
        self._p2 = self._p1
        self._p1 = pulses
        self.q_out[:] = q

    # The state a smoother must start from to continue the sent sequence with its third
    # difference equal to j dt^3 / 6: a = second difference / dt^2, v = first difference / dt
    # + a dt / 2. Computed on demand (only a re-sync after a hold needs them).

    @property
    def acceleration_radps2(self) -> np.ndarray:
        dt = self.cycle_s
        return (np.array(self._q1) - 2.0 * np.array(self._q2) + np.array(self._q3)) / (dt * dt)

    @property
    def velocity_radps(self) -> np.ndarray:
        dt = self.cycle_s
        return (np.array(self._q1) - np.array(self._q2)) / dt + 0.5 * dt * self.acceleration_radps2

    @property
    def at_rest(self) -> bool:
        """True when the last two sent setpoints are equal (no motion commanded)."""
        return self._q1 == self._q2
