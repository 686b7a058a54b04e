"""The simulator's synchronisation algorithm (docs/yrc1000-rt-link.md §6) on hand-worked cases,
in pulses.

Factors 0.5 / 0.05 on axis S: INC_MAX 694, ACC_MAX 138 pulses per cycle
(docs/hc10dtp-kinematics.md §4).
"""

from __future__ import annotations

from medportd.devices.yrc_codec import RtMsgCode, SyncState
from medportd.sim.yrc_sync import CodeQueue, MotionFactors, MotionSync, MotionType

INC, ACC = 0.5, 0.05
INC_MAX_S, ACC_MAX_S = 694, 138


def synced_axis(pos: int = 0) -> MotionSync:
    """A MotionSync past its two INIT cycles, at rest at `pos` on every axis."""
    m = MotionSync(MotionFactors(), CodeQueue())
    m.set_initial_position([pos] * 6)
    for _ in range(3):
        m.set_motion(MotionType.SYNC, [pos] * 6, INC, ACC)
    assert m.data.state == [SyncState.IN_SYNC] * 6
    return m


def command(m: MotionSync, pos_s: int, rest: int = 0) -> int:
    m.set_motion(MotionType.SYNC, [pos_s] + [rest] * 5, INC, ACC)
    return m.increments[0]


def test_init_cycles_hold_then_out_of_sync_then_in_sync():
    m = MotionSync(MotionFactors(), CodeQueue())
    m.set_initial_position([0] * 6)
    states = []
    for _ in range(4):
        m.set_motion(MotionType.SYNC, [0] * 6, INC, ACC)
        states.append(m.data.state[0])
    assert states == [SyncState.INIT_1, SyncState.OUT_OF_SYNC, SyncState.IN_SYNC,
                      SyncState.IN_SYNC]


def test_feasible_stream_is_followed_exactly():
    m = synced_axis()
    # accelerate by ACC_MAX per cycle to INC_MAX-ish, cruise, brake: every step feasible
    incs = [min(ACC_MAX_S * k, 690) for k in range(1, 8)] + [690] * 10
    incs += list(range(690 - ACC_MAX_S, 0, -ACC_MAX_S)) + [0] * 3
    pos = 0
    for inc in incs:
        pos += inc
        assert command(m, pos) == inc
        assert m.data.prev_pos_set[0] == pos == m.data.prev_pos_cmd[0]
        assert m.data.state[0] == SyncState.IN_SYNC


def test_step_is_chased_by_bang_bang_interception_and_rejoins():
    m = synced_axis()
    # Worked by hand (docs/yrc1000-rt-link.md §6): step to 1000 pulses and hold.
    # cycle 1: inc_set 1000 -> 694 (INC) -> 138 (ACC); |inc_cmd - inc_set| = 862 > ACC: out of
    #   sync; acc_itc = (207 - 1500)^2 / (2 (138 - 1000)) = -969.8, not beyond +138: stays
    #   OUT_OF_SYNC.
    assert command(m, 1000) == 138
    assert m.data.state[0] == SyncState.OUT_OF_SYNC
    # cycle 2: inc_set 862 -> 694 -> 276; acc_itc = 845^2 / (2 (414 - 1000)) = -609.2 < -138:
    #   SYNCHRONIZING, velSet = (276 + 138) / 2 = 207; then acc_itc' = (207 - 500)^2 /
    #   (2 (138 - 1000)) = -49.80, inc_set = trunc(207 - 24.90) = 182, velSet = 157.20.
    assert command(m, 1000) == 182
    assert m.data.state[0] == SyncState.SYNCHRONIZING
    assert abs(m.data.vel_set[0] - 157.2042) < 1e-3
    # cycle 3: acc_itc' = 157.20^2 / (2 (320 - 1000)) = -18.17; inc_set = trunc(148.12) = 148.
    assert command(m, 1000) == 148
    assert m.data.prev_pos_set[0] == 468
    # It then brakes onto the target and rejoins the stream, within the limits all along.
    prev_inc, pos_trace = 148, [468]
    for _ in range(60):
        inc = command(m, 1000)
        assert abs(inc) <= INC_MAX_S and abs(inc - prev_inc) <= ACC_MAX_S
        prev_inc = inc
        pos_trace.append(m.data.prev_pos_set[0])
    assert m.data.prev_pos_set[0] == 1000 and m.data.prev_inc_set[0] == 0
    assert m.data.state[0] == SyncState.IN_SYNC
    assert max(pos_trace) <= 1000 + ACC_MAX_S       # at most a small overshoot on rejoining


def test_stall_extrapolates_the_last_command_increment():
    m = synced_axis()
    pos = 0
    for k in range(1, 4):                       # ramp to 100 pulses per cycle
        pos += min(100, 50 * k)
        command(m, pos)
    assert m.data.prev_inc_cmd[0] == 100
    for k in range(1, 6):
        ret = m.set_motion(MotionType.STALL)
        assert m.increments[0] == 100
        assert m.data.prev_pos_cmd[0] == pos + 100 * k == m.data.prev_pos_set[0]
        assert ret == MotionType.STALL


def test_run_out_brakes_at_acc_max_and_holds():
    m = synced_axis()
    pos, inc = 0, 0
    while inc < 600:                            # ramp to 600 pulses per cycle
        inc = min(600, inc + ACC_MAX_S)
        pos += inc
        command(m, pos)
    # STOP mode: target = current set position, zero command velocity.
    # Worked by hand: 600 - 138 = 462, 324, 186, 48, then |0 - 48| <= 138 -> 0, IN_SYNC, hold.
    got = []
    for _ in range(8):
        ret = m.set_motion(MotionType.STOP)
        got.append(m.increments[0])
        assert ret != MotionType.STOP           # the array-vs-0 bug: never STOP
    assert got == [462, 324, 186, 48, 0, 0, 0, 0]
    assert m.data.state[0] == SyncState.IN_SYNC


def test_bad_factors_fall_back_and_push_codes_lifo():
    codes = CodeQueue()
    factors = MotionFactors()
    m = MotionSync(factors, codes)
    m.set_motion(MotionType.SYNC, [0] * 6, float("nan"), 0.05)
    m.set_motion(MotionType.SYNC, [0] * 6, 0.5, 2.0)
    assert (factors.inc, factors.acc) == (0.5, 0.01)
    assert [codes.pop(), codes.pop(), codes.pop()] == [RtMsgCode.MAX_ACC_ERROR,
                                                       RtMsgCode.MAX_INC_ERROR,
                                                       RtMsgCode.UNDEFINED]
    for _ in range(80):                          # 2 pushes per cycle: the stack fills up
        m.set_motion(MotionType.SYNC, [0] * 6, 0.0, 0.0)
    assert len(codes.codes) == 100 and codes.dropped == 60


def test_nan_position_becomes_a_huge_pulse_value_chased_at_the_limits():
    m = synced_axis()
    m.set_motion(MotionType.SYNC, [-(1 << 31)] + [0] * 5, INC, ACC)
    assert m.increments[0] == -ACC_MAX_S        # chased, limited only by INC/ACC
