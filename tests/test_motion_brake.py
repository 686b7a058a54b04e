"""One planner of jerk-limited stops: the smoother's stop and the robot link's stop ramp are the
brake's own steps (motion/brake.py), not plans of their own."""

from __future__ import annotations

import numpy as np

from medportd.config import Config
from medportd.hc10 import CYCLE_S, PULSES_PER_RAD
from medportd.motion.brake import JerkLimitedBrake
from medportd.motion.limits import motion_limits
from medportd.motion.smoothing import JointSmoother, SmootherStatus
from medportd.sim.yrc_lockstep import YrcLockstep

CONFIG = Config()
LIMITS = motion_limits(CONFIG.robot)
Q0 = np.array([-0.27, 0.25, -0.38, 0.0, 2.2, -0.27])


def test_the_smoothers_stop_is_the_brakes_next_setpoint_every_cycle():
    s = JointSmoother(LIMITS, CONFIG.robot.config_lower_rad, CONFIG.robot.config_upper_rad)
    s.reset(Q0)
    sent = []
    for k in range(60):                                   # moving fast
        s.update(Q0 + 1.0, LIMITS.velocity_radps * 0.5, np.zeros(6))
        sent.append(s.q_setpoint.tolist())
    brake = JerkLimitedBrake(LIMITS)
    for _ in range(300):
        expected = brake.next(sent[-1], sent[-2], sent[-3])
        status = s.stop()
        assert s.q_setpoint.tolist() == expected
        sent.append(expected)
        if status == SmootherStatus.STOPPED:
            break
    assert status == SmootherStatus.STOPPED
    # and tracking resumes from the brake's state without a jump in the increment
    s.update(Q0, np.zeros(6), np.zeros(6))
    step = np.abs(np.array(s.q_setpoint) - np.array(sent[-1]))
    assert np.all(step <= LIMITS.acceleration_radps2 * CYCLE_S ** 2 * 1.01 + 1e-12)


def test_the_links_stop_ramp_is_the_brake_in_pulses():
    with YrcLockstep(record=True) as link:
        first = link.start()
        q = first.pos_set_rad.copy()
        for k in range(100):                              # cruise at 0.5 rad/s on every axis
            q = q + 0.5 * CYCLE_S * min(1.0, k / 50)
            link.tick(q)
        y = link.client.yrc
        acc = np.maximum(np.minimum(y.stop_decel_radps2 * PULSES_PER_RAD * CYCLE_S ** 2,
                                    link.client.limits.acc_max_pulses) - 1.0, 0.5)
        brake = JerkLimitedBrake.from_steps(acc, y.stop_jerk_radps3 * PULSES_PER_RAD
                                            * CYCLE_S ** 3)
        g = link.client.guard
        h1 = [float(p) for p in g.pos_p]
        h2 = [h1[a] - g.inc_p[a] for a in range(6)]
        h3 = [h2[a] - g.prev_inc_p[a] for a in range(6)]
        for _ in range(400):
            expected = brake.next(h1, h2, h3)
            done = link.tick_ramp()
            np.testing.assert_array_equal(g.pos_p, np.floor(np.array(expected) + 0.5))
            h1, h2, h3 = expected, h1, h2
            if done:
                break
        assert done and g.at_rest


def test_an_acceleration_beyond_the_limit_is_ramped_back_at_the_jerk_limit_not_stepped():
    """Changed behaviour (was: accelerating beyond the limit, the next increment change was
    the limit at once, a step of the excess: a JERK refusal when the limits drop under a moving
    sequence, e.g. the held limits at the catch or the tilt brake of `follow`). Decelerating
    beyond it was already ramped back at the jerk limit."""
    from medportd.motion.brake import JerkLimitedBrake
    brake = JerkLimitedBrake.from_steps([1.0] * 6, [0.5] * 6)
    for sign in (1.0, -1.0):
        # increments 10 then 13 (in the direction of motion): change +3, beyond 1; and a
        # deceleration beyond it: increments 13 then 10 (change -3)
        for d1, d2 in ((13.0, 10.0), (10.0, 13.0)):
            q3 = [0.0] * 6
            q2 = [sign * d2] * 6
            q1 = [sign * (d2 + d1)] * 6
            nxt = brake.next(q1, q2, q3)
            change = sign * (nxt[0] - q1[0]) - d1
            assert abs(change - (d1 - d2)) <= 0.5 + 1e-12     # one jerk step from the last
            assert abs(change) < abs(d1 - d2)                  # back toward the limit
