"""Servo and encoder of the simulated HC10: the controller's commanded pulse position and the
encoder feedback that follows it, through a real servo's limits.

`pulse_pos` is what `mpGetPulsePos` returns: the sum of the increments handed to
`mpExRcsIncrementMove` (the protocol's `pos_set`). The axis behind it, per joint, every 4 ms:

1. **Dead time**: the commanded position reaches the servo `dead_time_s` later (whole cycles).
2. **Following error**: a first-order lag of `lag_s` (a position loop of gain 1/lag_s without
   velocity feed-forward: in steady motion at speed v the axis trails by v * lag_s). Together
   with the one cycle a command waits on the controller this is the >= 40 ms command-to-feedback
   chain of the reference (§8) and DESIGN.md §3. This lagged signal is the motion the servo
   *wants*.
3. **Acceleration (torque) limit**: the axis follows the wanted motion exactly as long as its
   acceleration stays within the joint's limit `a_max(payload)`, and its speed within the
   controller's maxSpeed. Outside, the axis accelerates at the limit and chases the wanted
   motion with a braking-aware law (closing speed at most sqrt(a_max |gap|), i.e. a braking
   deceleration of a_max / 2, leaving the other half for the target's own acceleration), so
   it rejoins without overshoot. This is the paper's "up to ~50 ms from the axis acceleration
   limits": a step to speed v costs at most v / (2 a_max) of extra lag (DESIGN.md §3).

Payload (`set_payload(kg)`): a rigid-body torque model per joint. At a fixed motor torque
tau_j the acceleration is tau_j / (J_j + m r_j^2): the joint's own reflected inertia J_j plus
the payload m at the TCP's lever r_j. So 1 / a_max is linear in the payload mass; two figures
per joint fix the line: the acceleration with no payload (`acceleration_radps2`) and at the
rated payload (`rated_payload_acceleration_radps2` at `rated_payload_kg`):

    1 / a_max(m) = 1 / a_0 + (m / m_rated) * (1 / a_rated - 1 / a_0)

(conservative: r_j taken at the arm's reach, not at the current pose; the pose-dependent
gravity load is not modelled). Defaults and where they come from: `medportd.config`
SimRobotConfig.

The encoder `pos_fb` is the axis position quantised to 1 pulse: what the protocol reports.
`vel_fb` is derived from the encoder as the speed-feedback registers would give it: pulses per
second truncated to an integer, optionally without its sign (the unsigned join of the two 16-bit
registers, `docs/yrc1000-rt-link.md` §7 "Feedback and dead time").

Per-cycle cost: a ring buffer of preallocated lists for the dead time and a handful of float
operations per joint, no allocation except the six-int feedback list.
"""

from __future__ import annotations

import math

from medportd.hc10 import CYCLE_S, MAX_INCREMENT_PULSES, PULSES_PER_RAD

JOINTS = 6
# Effectively unlimited: the ideal servo (dead time + lag only), e.g. for protocol tests.
UNLIMITED_ACCELERATION_RADPS2 = (1e9,) * JOINTS


def payload_acceleration_radps2(payload_kg: float, acceleration_radps2,
                                rated_payload_acceleration_radps2,
                                rated_payload_kg: float) -> list[float]:
    """The joint acceleration limits [rad/s^2] with `payload_kg` at the TCP (module docstring:
    1 / a is linear in the payload mass at a fixed motor torque)."""
    if not payload_kg >= 0.0:
        raise ValueError(f"payload must be >= 0 kg, got {payload_kg}")
    share = payload_kg / rated_payload_kg if rated_payload_kg > 0 else 0.0
    out = []
    for a0, a_rated in zip(acceleration_radps2, rated_payload_acceleration_radps2):
        inverse = 1.0 / a0 + share * (1.0 / a_rated - 1.0 / a0)
        out.append(1.0 / inverse if inverse > 0.0 else float(a0))
    return out


class ServoModel:
    """One HC10's servos and encoders. Units: pulses and 4 ms cycles inside; rad, s, kg at the
    interface. Construct with the initial pulse position; call `apply_increments` (the
    controller's increment move) and `step` once per cycle."""

    def __init__(self, initial_pulses, dead_time_s: float, lag_s: float,
                 vel_fb_sign_quirk: bool = True,
                 acceleration_radps2=UNLIMITED_ACCELERATION_RADPS2,
                 rated_payload_acceleration_radps2=None, rated_payload_kg: float = 10.0,
                 payload_kg: float = 0.0):
        self.pulse_pos = [int(p) for p in initial_pulses]
        n = max(0, int(round(dead_time_s / CYCLE_S)))
        self._ring = [list(self.pulse_pos) for _ in range(n + 1)]
        self._head = 0
        self._alpha = 1.0 if lag_s <= 0 else 1.0 - math.exp(-CYCLE_S / lag_s)
        self._wanted = [float(p) for p in self.pulse_pos]     # after dead time and lag
        self._axis = [float(p) for p in self.pulse_pos]       # the physical axis [pulse]
        self._axis_inc = [0.0] * JOINTS                       # its speed [pulse/cycle]
        self.fb_pulses = list(self.pulse_pos)
        self.fb_speed_pulses_s = [0] * JOINTS
        self.vel_fb_sign_quirk = vel_fb_sign_quirk
        self._accel_empty = tuple(float(a) for a in acceleration_radps2)
        self._accel_rated = tuple(float(a) for a in (
            rated_payload_acceleration_radps2 or acceleration_radps2))
        self._rated_kg = float(rated_payload_kg)
        self._inc_cap = [float(v) for v in MAX_INCREMENT_PULSES]   # maxSpeed [pulse/cycle]
        self.payload_kg = 0.0
        self.acceleration_radps2: list[float] = list(self._accel_empty)
        self._acc_cap = [0.0] * JOINTS                             # [pulse/cycle^2]
        self.cycles = 0               # cycles stepped
        self.limited_cycles = 0       # cycles in which some axis could not follow exactly
        self.set_payload(payload_kg)

    def set_payload(self, payload_kg: float) -> None:
        """The mass carried at the TCP [kg] (the gripper; the gripper and the aircraft after a
        catch). Lowers each joint's acceleration limit (module docstring). Raises ValueError
        for a negative or non-finite mass."""
        if not (math.isfinite(payload_kg) and payload_kg >= 0.0):
            raise ValueError(f"payload must be a finite mass >= 0 kg, got {payload_kg}")
        self.payload_kg = float(payload_kg)
        self.acceleration_radps2 = payload_acceleration_radps2(
            self.payload_kg, self._accel_empty, self._accel_rated, self._rated_kg)
        scale = CYCLE_S * CYCLE_S
        self._acc_cap = [a * float(ppr) * scale
                         for a, ppr in zip(self.acceleration_radps2, PULSES_PER_RAD)]

    def apply_increments(self, increments) -> None:
        """mpExRcsIncrementMove: add one cycle's pulse increments to the commanded position."""
        for a in range(JOINTS):
            self.pulse_pos[a] += int(increments[a])

    def step(self) -> None:
        """Advance the servo by one 4 ms cycle (called every controller cycle)."""
        self.cycles += 1
        ring = self._ring
        slot = ring[self._head]
        slot[:] = self.pulse_pos
        self._head = (self._head + 1) % len(ring)
        delayed = ring[self._head]
        wanted, axis, axis_inc = self._wanted, self._axis, self._axis_inc
        alpha = self._alpha
        prev = self.fb_pulses
        fb = [0] * JOINTS
        limited = False
        sqrt = math.sqrt
        for a in range(JOINTS):
            wanted_prev = wanted[a]
            w = wanted_prev + alpha * (delayed[a] - wanted_prev)
            wanted[a] = w
            y = axis[a]
            v = axis_inc[a]
            acc = self._acc_cap[a]
            # The exact step lands on the wanted position: v_w + gap, the wanted motion's own
            # step plus the lag behind its previous position. A large gap closes at most at
            # sqrt(acc |gap|) (braking at acc / 2 remains possible).
            gap = wanted_prev - y
            if gap > acc:
                gap = sqrt(acc * gap)
            elif gap < -acc:
                gap = -sqrt(-acc * gap)
            desired = (w - wanted_prev) + gap
            change = desired - v
            if change > acc:
                desired = v + acc
            elif change < -acc:
                desired = v - acc
            cap = self._inc_cap[a]
            if desired > cap:
                desired = cap
            elif desired < -cap:
                desired = -cap
            if not -0.5 <= w - y - desired <= 0.5:
                limited = True
            y += desired
            axis[a] = y
            axis_inc[a] = desired
            fb[a] = int(round(y))
        if limited:
            self.limited_cycles += 1
        self.fb_speed_pulses_s = [int((fb[a] - prev[a]) / CYCLE_S) for a in range(JOINTS)]
        self.fb_pulses = fb

    def reported_speed_pulses_s(self) -> list[int]:
        if self.vel_fb_sign_quirk:
            return [abs(v) for v in self.fb_speed_pulses_s]
        return list(self.fb_speed_pulses_s)

    def in_motion(self) -> bool:
        """ROBOT_STATUS in_motion: feedback and command differ by more than 30 pulses."""
        return any(abs(self.fb_pulses[a] - self.pulse_pos[a]) > 30 for a in range(JOINTS))


def follow_command(model: ServoModel, command_rad):
    """Feed a joint command (n, 6) [rad] to `model` as the controller does (pulse increments,
    one step per cycle, from the position it was last commanded) and return the encoder
    position (n, 6) [rad] after each cycle (for the fidelity tests and benchmarks; the
    controller simulator feeds the model itself)."""
    import numpy as np
    fb = np.empty_like(command_rad)
    sent = np.array(model.pulse_pos, dtype=np.int64)
    for k, q in enumerate(command_rad):
        pulses = np.round(q * PULSES_PER_RAD).astype(np.int64)
        model.apply_increments((pulses - sent).tolist())
        sent = pulses
        model.step()
        fb[k] = np.array(model.fb_pulses) / PULSES_PER_RAD
    return fb
