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
the per-cycle jerk (third difference) within the jerk limit; and that the TCP *could still be
stopped* inside T plus `catch.task_space.margin_m`: the box of every point the TCP can reach in
the brake's stop from the setpoint's state (below) lies inside T + margin — or, while it still
pokes out (coming from the parked pose, or after a hold), pokes out no further than the last
sent setpoint's. Checking the position alone let the TCP leave at full speed: the stop from
there overshot T + margin by ~0.1 m with the servo's real accelerations.

The stop box, a conservative Cartesian bound of the brake under the joint limits: in the
brake's stop every joint moves monotonically (it never reverses) by at most s_i =
`stopping_distance_rad` of its speed and outward acceleration (the same bound the range check
uses), in the direction sigma_i of its motion. With J the TCP Jacobian at the setpoint, c = sigma
J_k (row k: x, y or z) and R_i the reach bounds below, every point of the stop lies within

    along +e_k:  sum_i s_i max(0, c_i) + rem        along -e_k:  sum_i s_i max(0, -c_i) + rem
    rem = 1/2 sum_ij s_i s_j C_max(i,j),   C_m = min(R_m, rho_m + sum_{n>m} R_n s_n)

of the setpoint's TCP: Taylor to first order at each point of the monotone joint path, the
remainder bounded by the second derivative of a revolute chain, d2p/dq_i dq_j = z_i x (z_j x
(p - o_j)) for i <= j, whose norm is the TCP's distance rho_j from axis j (the norm of J's
linear column j at the setpoint; the later joints' stop changes it by at most their reach).
When that box pokes out of T + margin, the first-order part is refined with the joints' timing
(`_stop_profile`: a joint moving the TCP back toward T is still moving while the others brake).
Every bound is also capped by the reach bound alone, sum_i R_i s_i in any direction (with S's
lever arm, the TCP's distance from the S axis, in place of R_1). The Cartesian speed toward a
face enters through J s: a TCP moving away from a face has nothing but rem toward it.

The FK (and the Jacobian) are skipped when a bound proves the answer: no joint motion moves the
TCP further than sum_i R_i |q_i - q_ref_i|, with R_i the summed link lengths from joint i to the
TCP (`tcp_reach_bounds_m`), so a setpoint that close to a reference setpoint whose TCP (by FK)
lies deeper inside T + margin than that plus its own stopping reach sum_i R_i s_i can be
stopped inside too — the same decision the FK gives. After an FK the Jacobian is computed only
when the isotropic reach does not already prove the stop inside. On any violation the value is
not sent: `q_out` becomes the next sample of a jerk-limited stop from the last sent state
(`JerkLimitedBrake`, the one planner of stops, independent of Ruckig), the violation is counted
in `counts[status]`, and the status says why.

Carrying the aircraft (`carry(True)`, from the tick the gripper reports holding): the joints'
acceleration limits are `robot.held_max_acceleration_radps2` (the servo's torque limit with the
aircraft as payload; beyond it the axes lag and then brake hard, which the held fuselage feels).
The check then also refuses a setpoint whose second difference exceeds a held limit *and* is
larger than the last sent one's on that joint (ACCELERATION): a sequence that is already beyond
(the commanded state at the hold, planned with the gripper's limits) may ramp back, never grow.
The hold after a refusal, and the motion stage's stop, brake at the held limits too (the
brake's deceleration only ever shrinks an acceleration beyond them, so it is never refused).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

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


def held_motion_limits(robot: RobotConfig, limits: MotionLimits) -> MotionLimits:
    """`limits` with the joint accelerations carrying the aircraft: the smaller of
    `robot.held_max_acceleration_radps2` and the free limits."""
    return dataclasses.replace(limits, acceleration_radps2=np.minimum(
        np.array(robot.held_max_acceleration_radps2, dtype=float), limits.acceleration_radps2))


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
    OUTSIDE_TASK_SPACE = 6   # its stop could not end inside T + margin (and is no closer)
    ACCELERATION = 7         # carrying the aircraft: second difference beyond the held limit,
                             #   and growing


# Enum members as module constants: an Enum attribute lookup costs ~0.2 us, which the
# tick pays a dozen times.
_VALIDATION_ACCELERATION = ValidationStatus.ACCELERATION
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


# Samples of the stop's time profile in the task-space check (`_stop_outside_m`): more is
# tighter (the slack is half a sample of the TCP's speed) and slower.
_STOP_SAMPLES = 16


def _first_axis(model):
    """(point, unit direction) of the first joint's axis in the station frame, or None when
    it is not a fixed revolute axis about z of its placement (then no lever arm is used)."""
    try:
        pin_model = model.model
        if pin_model.joints[1].shortname() != "JointModelRZ" or pin_model.parents[1] != 0:
            return None
        placement = pin_model.jointPlacements[1]
        return (tuple(placement.translation.tolist()),
                tuple(placement.rotation[:, 2].tolist()))
    except (AttributeError, IndexError, TypeError):
        return None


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

    `validate(q)` is `send(check(q))`: a planner may `check` first and, refused, propose
    `brake_sample()` (the hold a refusal would send) instead; whatever it `send`s is what its
    last `check` judged (the motion stage's BRAKING, `motion.stage`).

    The per-axis checks run in plain Python over lists: numpy's reductions cost several
    microseconds each on 6-element arrays, a loop over six floats about one."""

    def __init__(self, robot: RobotConfig, task_space: TaskSpaceConfig, model,
                 limits: MotionLimits | None = None):
        self.limits = motion_limits(robot) if limits is None else limits
        self.model = model
        dt = self.limits.cycle_s
        self.cycle_s = dt
        # Carrying the aircraft (module docstring): the held limits, as second differences
        # (1e-9 rad above: the float rounding of a sequence exactly at the limit), and their
        # brake.
        self.held_limits = held_motion_limits(robot, self.limits)
        self._held_step = (self.held_limits.acceleration_radps2 * dt * dt + 1e-9).tolist()
        self.held_brake = JerkLimitedBrake(self.held_limits)
        self.carrying = False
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
        # The same per-axis constants with the safe band first and the stopping-distance
        # constants last (1 / (2 a), a / j + 2 dt, 1 / j, R_i), for `check`'s loop.
        self._check_axes = [band + axis[:6] + (0.5 / a, a / j + 2.0 * dt, 1.0 / j, reach)
                            for band, axis, a, j, reach in zip(
                                self._safe_band, self._axes,
                                self.limits.acceleration_radps2.tolist(),
                                self.limits.jerk_radps3.tolist(), tcp_reach_bounds_m(model))]
        self._inverse_dt = 1.0 / dt
        self._inverse_dt2 = 1.0 / (dt * dt)
        m = task_space.margin_m
        self.task_lower_m = [task_space.x_m[0] - m, task_space.y_m[0] - m, task_space.z_m[0] - m]
        self.task_upper_m = [task_space.x_m[1] + m, task_space.y_m[1] + m, task_space.z_m[1] + m]
        self._task_box = tuple(self.task_lower_m) + tuple(self.task_upper_m)
        # FK skip (module docstring): a reference setpoint (list) with its TCP's clearance inside
        # T + margin, less a slack far above FK rounding; None until the first FK inside.
        self._reach_m = tcp_reach_bounds_m(model)
        # The stop box's constants (module docstring): R_i for its isotropic part and sqrt(R_i)
        # for the second-order remainder (kept apart from `_reach_m`, which only decides the
        # FK skip).
        self._stop_reach_m = list(self._reach_m)
        # S's lever arm: the TCP's distance from the first joint's axis (fixed in the station
        # frame) bounds what S's stop moves it; joints 2..6 change that distance by at most
        # sum_j R_j |dq_j|. Much tighter than R_1 (the arm's whole reach) in T.
        self._s_axis = _first_axis(model)
        self._reference_lever_m = math.inf
        self._stop_rad = [0.0] * 6
        self._stop_sign = [0.0] * 6
        self._stop_speed = [0.0] * 6      # |v| in the direction of motion [rad/s]
        self._stop_push = [0.0] * 6       # acceleration in that direction [rad/s^2] (< 0: braking)
        # The stop's time profile (`_stop_outside_m`): per joint a, j and the sample times.
        self._stop_acc = self.limits.acceleration_radps2.astype(float).copy()
        self._stop_jerk = self.limits.jerk_radps3.astype(float).copy()
        self._stop_fractions = np.linspace(0.0, 1.0, _STOP_SAMPLES + 1)
        self._stop_jacobian = np.zeros((6, 6))
        self.jacobians = 0
        self._reference_q = None
        self._reference_clearance_m = -1.0
        self.fk_skipped = 0
        self.free_brake = self.brake = JerkLimitedBrake(self.limits)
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
        self._history = [0.0] * 6

    def carry(self, carrying: bool) -> None:
        """The gripper holds the aircraft (True) or not: the held acceleration limits apply to
        the check and to the hold's brake (module docstring)."""
        carrying = bool(carrying)
        if carrying is not self.carrying:
            self.carrying = carrying
            self.brake = self.held_brake if carrying else self.free_brake

    def reset(self, q_rad) -> None:
        """Start from rest at q_rad (the robot's commanded position)."""
        q = [float(v) for v in q_rad]
        self._q1, self._q2, self._q3 = q, list(q), list(q)
        self._p1 = [_pulses(v, axis[2]) for v, axis in zip(q, self._axes)]
        self._p2 = list(self._p1)
        self.q_out[:] = q
        self._outside_m_sent = self._sent_stop_outside_m()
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
        inverse_dt, inverse_dt2 = self._inverse_dt, self._inverse_dt2
        floor = math.floor
        stop, sign = self._stop_rad, self._stop_sign
        speed, push = self._stop_speed, self._stop_push
        stop_reach = 0.0
        i = 0
        # Chained comparisons instead of abs(): the same test for finite values, no call.
        for safe_lower, safe_upper, lower, upper, ppr, inc_max, acc_max, jerk_step, \
                half_inverse_acc, coast, inverse_jerk, reach_m in self._check_axes:
            value = q[i]
            # The stopping distance of this joint: `stopping_distance_rad` rewritten as
            # peak (t1 + peak / (2 a) + a / j + 2 dt), inlined (the range check near the joint
            # limits and the task-space stop box both use it).
            velocity = (value - q1[i]) * inverse_dt
            acceleration = (value - 2.0 * q1[i] + q2[i]) * inverse_dt2
            if velocity > 0.0 or (velocity == 0.0 and acceleration >= 0.0):
                direction = 1.0
            else:
                direction = -1.0
                velocity = -velocity
                acceleration = -acceleration
            if acceleration > 0.0:
                t1 = acceleration * inverse_jerk
                peak = velocity + 0.5 * acceleration * t1
                distance = peak * (t1 + peak * half_inverse_acc + coast)
            else:
                distance = velocity * (velocity * half_inverse_acc + coast)
            stop[i] = distance
            sign[i] = direction
            speed[i] = velocity
            push[i] = acceleration
            stop_reach += reach_m * distance
            if not safe_lower <= value <= safe_upper:
                if direction > 0.0:
                    if value < lower or value + distance > upper:
                        return _VALIDATION_OUT_OF_RANGE
                elif value - distance < lower or value > upper:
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
        if self.carrying:
            i = 0
            for held_step in self._held_step:
                second = q[i] - 2.0 * q1[i] + q2[i]
                if not -held_step <= second <= held_step:
                    last = q1[i] - 2.0 * q2[i] + q3[i]
                    if abs(second) > abs(last):
                        return _VALIDATION_ACCELERATION
                i += 1
        # The stop's reach, S's part by its lever arm (see `_s_axis`): s_1 min(rho + rest, R_1)
        # + rest, rest = sum over joints 2..6 of R_j s_j (rho: at the reference, plus how far
        # joints 2..6 moved from it).
        s_distance = stop[0]
        rest = stop_reach - self._stop_reach_m[0] * s_distance
        reference = self._reference_q
        if reference is not None:
            moved = 0.0
            for value, ref, reach in zip(q, reference, self._reach_m):
                moved += reach * (value - ref if value >= ref else ref - value)
            first = self._reach_m[0]
            value, ref = q[0], reference[0]
            moved_s = first * (value - ref if value >= ref else ref - value)
            lever = self._reference_lever_m + (moved - moved_s) + rest
            if lever < first:
                stop_reach = s_distance * lever + rest
            if moved + stop_reach < self._reference_clearance_m:
                # Proven: the TCP and all of its stop inside T + margin (what the FK gives).
                self.fk_skipped += 1
                self._candidate_outside_m = 0.0
                return _VALIDATION_OK
        if not candidate_filled:
            self._candidate[:] = q
        tcp = self.model.tcp_position(self._candidate)
        x, y, z = tcp
        x_lower, y_lower, z_lower, x_upper, y_upper, z_upper = self._task_box
        clearance = min(x - x_lower, x_upper - x, y - y_lower, y_upper - y, z - z_lower,
                        z_upper - z)
        lever = self._lever_m(tcp)
        if clearance > 0.0:
            self._reference_clearance_m = clearance - 1e-9
            self._reference_q = q
            self._reference_lever_m = lever
        lever += rest
        stop_reach = s_distance * lever + rest if lever < self._stop_reach_m[0] \
            else self._stop_reach_m[0] * s_distance + rest
        if clearance > stop_reach:
            outside = 0.0               # the whole stop box inside: no Jacobian needed
        else:
            outside = self._stop_outside_m(tcp, self._candidate, stop_reach)
        self._candidate_outside_m = outside
        # A stop that could end outside T + margin is refused, unless it pokes out less than
        # the last sent setpoint's (approaching T from the parked pose, or after a hold).
        if outside > 0.0 and outside > self._outside_m_sent + 1e-9:
            return _VALIDATION_OUTSIDE_TASK_SPACE
        return _VALIDATION_OK

    def _lever_m(self, tcp: list) -> float:
        """The TCP's distance from the first joint's axis [m] (inf if it is not known)."""
        if self._s_axis is None:
            return math.inf
        (ox, oy, oz), (ax, ay, az) = self._s_axis
        dx, dy, dz = tcp[0] - ox, tcp[1] - oy, tcp[2] - oz
        along = dx * ax + dy * ay + dz * az
        square = dx * dx + dy * dy + dz * dz - along * along
        return math.sqrt(square) if square > 0.0 else 0.0

    def _stop_outside_m(self, tcp: list, q: np.ndarray, isotropic: float) -> float:
        """How far the stop box (module docstring) of the setpoint q with TCP `tcp` pokes out
        of T + margin [m] (0: inside). Needs `_stop_rad` / `_stop_sign` of q; `isotropic`
        bounds the stop's reach in any direction."""
        self.jacobians += 1
        model = self.model
        jacobian = pin.computeFrameJacobian(model.model, model.data, q, model.tcp_frame_id,
                                            pin.LOCAL_WORLD_ALIGNED)
        rows = jacobian.tolist()
        stop, sign = self._stop_rad, self._stop_sign
        if not math.isfinite(isotropic):
            return math.inf             # no reach bound (not a serial chain): never proven
        # rem = 1/2 sum_ij s_i s_j C_max(i,j), C_k = min(R_k, rho_k + sum_{m>k} R_m s_m): rho_k,
        # the TCP's distance from axis k, is the norm of J's linear column k; the later joints'
        # stop changes it by at most their reach (module docstring).
        x_row, y_row, z_row = rows[0], rows[1], rows[2]
        rem = 0.0
        after = 0.0                     # sum over later joints of R_m s_m
        before = sum(stop)              # sum over joints up to k of s_i
        for k in range(5, -1, -1):
            distance = stop[k]
            before -= distance
            if distance > 0.0:
                rho = math.sqrt(x_row[k] * x_row[k] + y_row[k] * y_row[k] + z_row[k] * z_row[k])
                bound = rho + after
                reach = self._stop_reach_m[k]
                rem += (bound if bound < reach else reach) * distance * (distance + 2.0 * before)
            after += self._stop_reach_m[k] * distance
        rem *= 0.5
        # First the plain box: along +e_k at most sum_i s_i max(0, c_i) (c = sigma J_k), which
        # is all a check far enough from the faces needs.
        lower_box, upper_box = self.task_lower_m, self.task_upper_m
        total = 0.0
        for k in range(3):
            row = rows[k]
            up = down = 0.0
            for i in range(6):
                motion = sign[i] * row[i] * stop[i]
                if motion > 0.0:
                    up += motion
                else:
                    down -= motion
            up = min(up + rem, isotropic)
            down = min(down + rem, isotropic)
            p = tcp[k]
            gap = max(lower_box[k] - (p - down), (p + up) - upper_box[k], 0.0)
            total += gap * gap
        if total == 0.0:
            return 0.0
        up_profile, down_profile = self._stop_profile(jacobian)
        total = 0.0
        for k in range(3):
            up = min(up_profile[k] + rem, isotropic)
            down = min(down_profile[k] + rem, isotropic)
            p = tcp[k]
            gap = max(lower_box[k] - (p - down), (p + up) - upper_box[k], 0.0)
            total += gap * gap
        return math.sqrt(total) if total > 0.0 else 0.0

    def _stop_profile(self, jacobian: np.ndarray) -> tuple[list, list]:
        """The first-order displacement of the stop along +e_k and -e_k (k = x, y, z) [m],
        with the joints' timing (only when the plain box pokes out of T + margin).

        Each joint's travel delta_i(t) lies between a lower profile (it cannot brake harder
        than a, and the discrete brake lags by at most half a cycle: delta >= t (v - a (t + dt)
        / 2)) and an upper one (speed <= v_peak, and <= v_peak - a (t - t_d) once the
        deceleration has ramped in, t_d = (a_out + a) / j + 2 dt), capped by s_i. Along a face
        normal the displacement c . delta(t) is at most c+ . hi(t) + c- . lo(t): sampled at
        _STOP_SAMPLES + 1 times over the stop, plus half a sample's worth of its largest rate
        (sum |c_i| v_peak_i). The plain box sum_i s_i max(0, c_i) ignores that a joint that
        moves the TCP back toward T is still moving while the others brake."""
        a = self._stop_acc
        dt = self.cycle_s
        v = np.array(self._stop_speed)
        a_out = np.maximum(np.array(self._stop_push), 0.0)
        s_vec = np.array(self._stop_rad)
        peak = v + 0.5 * a_out * a_out / self._stop_jerk
        ramp = (a_out + a) / self._stop_jerk + 2.0 * dt
        end = ramp + peak / a
        duration = float(end.max())
        t = (self._stop_fractions * duration)[None, :]
        low_t = np.minimum(t, np.maximum(v / a - 0.5 * dt, 0.0)[:, None])
        lo = np.maximum(low_t * (v[:, None] - 0.5 * a[:, None] * (low_t + dt)), 0.0)
        braking = np.clip(t - ramp[:, None], 0.0, (peak / a)[:, None])
        hi = np.minimum(peak[:, None] * np.minimum(t, end[:, None])
                        - 0.5 * a[:, None] * braking * braking, s_vec[:, None])
        c = jacobian[:3] * np.array(self._stop_sign)
        c_plus = np.maximum(c, 0.0)
        c_minus = np.minimum(c, 0.0)
        slack = (np.abs(c) @ peak) * (0.5 * duration / _STOP_SAMPLES)
        up = np.minimum((c_plus @ hi + c_minus @ lo).max(axis=1) + slack, c_plus @ s_vec)
        down = np.minimum((-(c_minus @ hi) - c_plus @ lo).max(axis=1) + slack,
                          -(c_minus @ s_vec))
        return up.tolist(), down.tolist()

    def _sent_stop_outside_m(self) -> float:
        """`_stop_outside_m` of the last sent setpoint (its state from the sent history)."""
        dt = self.cycle_s
        for i, (q0, q1, q2, axis) in enumerate(zip(self._q1, self._q2, self._q3, self._axes)):
            velocity = (q0 - q1) / dt
            acceleration = (q0 - 2.0 * q1 + q2) / (dt * dt)
            direction = 1.0 if velocity > 0.0 or (velocity == 0.0 and acceleration >= 0.0) \
                else -1.0
            self._stop_rad[i] = stopping_distance_rad(
                direction * velocity, max(direction * acceleration, 0.0), axis[6], axis[7], dt)
            self._stop_sign[i] = direction
            self._stop_speed[i] = direction * velocity
            self._stop_push[i] = direction * acceleration
        self._history[:] = self._q1
        q = np.array(self._history)
        tcp = self.model.tcp_position(q)
        rest = sum(r * d for r, d in zip(self._stop_reach_m[1:], self._stop_rad[1:]))
        lever = min(self._lever_m(tcp) + rest, self._stop_reach_m[0])
        return self._stop_outside_m(tcp, q, self._stop_rad[0] * lever + rest)

    def validate(self, q_setpoint) -> ValidationStatus:
        """Check one setpoint; afterwards send `q_out` (the setpoint, or the hold)."""
        return self.send(self.check(q_setpoint))

    def brake_sample(self) -> list:
        """The brake's next sample from the sent history (a new list): what a refusal sends
        as the hold. A planner that would be refused can propose it instead (`check` it
        first: the motion stage does when Ruckig's step would break a stopping bound)."""
        return self.brake.next(self._q1, self._q2, self._q3)

    def send(self, status: ValidationStatus) -> ValidationStatus:
        """Send the candidate of the last `check`, whose result `status` is: OK sends it, any
        other status sends the hold instead and counts the refusal. `validate(q)` is
        `send(check(q))`; call `send` only right after the `check` it belongs to."""
        if status == _VALIDATION_OK:
            # The oldest pulse list drops out of the history: reuse it for the next candidate.
            spare = self._p2
            self._commit(self._candidate_list, self._candidate_pulses)
            self._candidate_pulses = spare
            self._outside_m_sent = self._candidate_outside_m
            self.holding = False
        else:
            self.counts[status] += 1
            q = self.brake_sample()
            self._commit(q, [_pulses(v, axis[2]) for v, axis in zip(q, self._axes)])
            self._outside_m_sent = self._sent_stop_outside_m()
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
