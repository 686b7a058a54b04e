"""Whatever the upper layers ask for (NaN, inf, jumps, far outside the ranges), every command on
the wire is finite, in range and within INC_MAX / ACC_MAX, and the controller stays IN_SYNC."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from medportd.config import RobotConfig
from medportd.devices import yrc_codec as codec
from medportd.devices.yrc_codec import SyncState
from medportd.devices.yrc_guard import IncrementClamp
from medportd.hc10 import PULSES_PER_RAD, increment_limits
from medportd.sim.yrc_lockstep import YrcLockstep

ROBOT = RobotConfig()
LIMITS = increment_limits(ROBOT.inc_factor, ROBOT.acc_factor)
INC_MAX = LIMITS.inc_max_pulses
ACC_MAX = LIMITS.acc_max_pulses

wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-8.0, 8.0),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0, 3.66519, -5.06145]),
)
targets = st.lists(st.lists(wild, min_size=6, max_size=6), min_size=1, max_size=40)


def check_wire(datagrams, prev_p, prev_inc):
    """Decode commands as the controller does; check finite, range, INC/ACC. Returns the
    last pulses and increment."""
    lower, upper = np.array(ROBOT.joint_lower_rad), np.array(ROBOT.joint_upper_rad)
    for d in datagrams:
        cmd = codec.decode_command(d)
        q = np.array(cmd.pos_rad[:6])
        assert np.isfinite(q).all()
        assert (q >= lower).all() and (q <= upper).all()
        assert cmd.pos_rad[6:] == (0.0, 0.0)
        assert 0 < cmd.inc_factor <= 1 and 0 < cmd.acc_factor <= 1
        p = np.array([round(q[a] * PULSES_PER_RAD[a]) for a in range(6)])
        inc = p - prev_p
        assert (np.abs(inc) <= INC_MAX).all()
        assert (np.abs(inc - prev_inc) <= ACC_MAX).all()
        prev_p, prev_inc = p, inc
    return prev_p, prev_inc


@pytest.fixture(scope="module")
def link():
    with YrcLockstep(record=True,
                     sim_overrides={"initial_joint_rad": (3.5, -3.0, 4.9, -3.5, 3.0, 0.0)}) as lk:
        first = lk.start()
        lk.state = {"p": np.array([round(first.pos_set_rad[a] * PULSES_PER_RAD[a])
                                   for a in range(6)]), "inc": np.zeros(6, dtype=int),
                    "seen": 1, "cycles": 0}
        yield lk


@settings(derandomize=True, deadline=None, max_examples=100)
@given(targets)
def test_every_command_on_the_wire_is_finite_in_range_and_within_the_limits(link, seq):
    for q in seq:
        link.tick(q)
    logs = link.sim.command_log
    new = logs[link.state["seen"]:]
    link.state["seen"] = len(logs)
    link.state["p"], link.state["inc"] = check_wire(new, link.state["p"], link.state["inc"])
    # and the controller follows exactly: every axis IN_SYNC after the INIT cycles
    for r in link.sim.cycle_log[max(link.state["cycles"], 4):]:
        assert r.sync_state == (SyncState.IN_SYNC,) * 6
        assert r.pos_set_pulses == r.pos_cmd_pulses
    link.state["cycles"] = len(link.sim.cycle_log)
    assert link.client.counters.stall_states == 0


@settings(derandomize=True, deadline=None, max_examples=120)
@given(start=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), seq=targets)
def test_guard_alone_keeps_finite_range_and_limits_from_any_start(start, seq):
    g = IncrementClamp(ROBOT.joint_lower_rad, ROBOT.joint_upper_rad, LIMITS)
    lo, hi = np.array(ROBOT.joint_lower_rad), np.array(ROBOT.joint_upper_rad)
    q0 = lo + (np.array(start) + 1) / 2 * (hi - lo)
    g.rebase(q0, None)
    prev_p, prev_inc = np.array(g.pos_p), np.zeros(6, dtype=int)
    for q in seq * 3:                      # repeat: far targets are approached for a while
        out = np.array(g.next(q))
        assert np.isfinite(out).all() and (out >= lo).all() and (out <= hi).all()
        p = np.array(g.pos_p)
        inc = p - prev_p
        assert (np.abs(inc) <= INC_MAX).all() and (np.abs(inc - prev_inc) <= ACC_MAX).all()
        prev_p, prev_inc = p, inc


def test_guard_brakes_before_a_range_end_at_full_speed():
    g = IncrementClamp(ROBOT.joint_lower_rad, ROBOT.joint_upper_rad, LIMITS)
    g.rebase([0.0] * 6, None)
    far = [100.0] * 6                       # far beyond every upper limit
    top = np.array(g.upper_p)
    for _ in range(4000):
        g.next(far)
        assert (np.array(g.pos_p) <= top).all()
    assert g.at_rest and (np.array(g.pos_p) >= top - ACC_MAX).all()   # parked at the end


def test_nan_target_holds_and_is_counted():
    g = IncrementClamp(ROBOT.joint_lower_rad, ROBOT.joint_upper_rad, LIMITS)
    g.rebase([0.1] * 6, None)
    before = list(g.out_rad)
    out = g.next([math.nan] * 6)
    assert out == before and g.nonfinite == 1


@settings(derandomize=True, deadline=None, max_examples=120)
@given(offset=st.lists(st.floats(-0.3, 0.3), min_size=6, max_size=6),
       speed=st.lists(st.floats(-4.0, 4.0), min_size=6, max_size=6),
       seq=targets)
@example(offset=[-0.28125, 0.0, 0.0, 0.0, 0.0, 0.0], speed=[-1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
         seq=[[0.0] * 6])            # far out, moving further out, one target: a long way back
def test_after_a_rebase_anywhere_the_increment_limits_hold_and_the_range_is_regained(
        offset, speed, seq):
    """A controller state from STALL extrapolation may sit outside the range and move fast:
    the guard never jumps (INC/ACC hold on every step) and brakes back into the range."""
    g = IncrementClamp(ROBOT.joint_lower_rad, ROBOT.joint_upper_rad, LIMITS)
    lo, hi = np.array(ROBOT.joint_lower_rad), np.array(ROBOT.joint_upper_rad)
    start = np.where(np.array(offset) >= 0, hi + np.array(offset), lo + np.array(offset))
    g.rebase(start, speed)
    prev_p, prev_inc = np.array(g.pos_p), np.array(g.inc_p)
    inside = np.zeros(6, dtype=bool)
    for k in range(400):              # 1.6 s: enough to brake and come back from 0.3 rad out
        g.next(seq[k % len(seq)])
        p = np.array(g.pos_p)
        inc = p - prev_p
        assert (np.abs(inc) <= INC_MAX).all() and (np.abs(inc - prev_inc) <= ACC_MAX).all()
        now_inside = (p >= np.array(g.lower_p)) & (p <= np.array(g.upper_p))
        assert not (inside & ~now_inside).any()      # once back in range, it stays there
        inside |= now_inside
        prev_p, prev_inc = p, inc
    assert inside.all()


@settings(derandomize=True, deadline=None, max_examples=60)
@given(axis=st.integers(0, 5), step=st.floats(-1.5, 1.5).filter(lambda s: abs(s) > 1e-4))
def test_a_step_target_is_reached_without_overshoot(axis, step):
    g = IncrementClamp(ROBOT.joint_lower_rad, ROBOT.joint_upper_rad, LIMITS)
    g.rebase([0.0] * 6, None)
    target = [0.0] * 6
    target[axis] = step
    goal = round(step * PULSES_PER_RAD[axis])
    for _ in range(600):
        g.next(target)
        assert (g.pos_p[axis] - goal) * (1 if step > 0 else -1) <= 0     # never past the goal
    assert g.pos_p[axis] == goal and g.at_rest


@pytest.mark.parametrize("bad", [[10 ** 400] * 6, ["x"] * 6, [1.0] * 3, None, object(),
                                 [[1.0]] * 6, {"a": 1}])
def test_anything_that_is_not_six_numbers_holds_without_raising(bad):
    g = IncrementClamp(ROBOT.joint_lower_rad, ROBOT.joint_upper_rad, LIMITS)
    g.rebase([0.2] * 6, None)
    out = g.next(bad)
    assert out == pytest.approx([g.pos_p[a] / PULSES_PER_RAD[a] for a in range(6)])
    assert g.at_rest
