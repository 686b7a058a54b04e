"""The controller's synchronisation / limiting algorithm, in integer pulses, exactly as written.

Reproduces `_Ros_RealTimeMotionServer_SetMotion` (`docs/yrc1000-rt-link.md` §6 "What the
controller does with a setpoint") with its quirks: 32-bit integer pulse arithmetic, C truncation toward zero, the static temporaries
that survive from one axis to the next (they only change the logged `acc_*` after INIT cycles),
the factor fall-backs that push codes onto the LIFO code queue, the factors kept in statics
across task restarts, and the STOP-mode return value that can never be STOP (an array compared
with 0; so RUN_OUT never returns to IDLE).

Modes: SYNC (a command packet was received this cycle), STALL (extrapolate the last command
increment), STOP (brake to a standstill at the current set position and hold).
"""

from __future__ import annotations

import enum
import math

from medportd.devices.yrc_codec import RtMsgCode, SyncState
from medportd.hc10 import MAX_INCREMENT_PULSES, increment_limits, round_half_away

JOINTS = 6
INC_FALLBACK = 0.1
ACC_FALLBACK = 0.01
CODE_QUEUE_SIZE = 100
_INT_MIN = -(1 << 31)


class MotionType(enum.IntEnum):
    """`Ros_RealTimeMotionServer_Motion_t`: requested modes and the routine's return values."""
    UNDEFINED = 0
    SYNC = 1
    STOP = 2
    STALL = 3
    OUT_OF_SYNC = 4
    ERROR = 5


def i32(x: int) -> int:
    """Wrap to a 32-bit signed C long (VxWorks on Atom: 32-bit long)."""
    return ((int(x) + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)


def c_half(x: int) -> int:
    """C integer division by 2 (truncates toward zero)."""
    return -((-x) // 2) if x < 0 else x // 2


def wire_rad_to_pulses(rad: float, pulses_per_rad: float) -> int:
    """`(int)round(rad * pulsesPerRad)` as on the controller: C round (half away from zero);
    NaN, inf and out-of-range values give the x86 'integer indefinite' INT_MIN (undefined in C,
    a huge pulse value the axis then chases)."""
    x = rad * pulses_per_rad
    if not math.isfinite(x) or abs(x) >= 2147483647.5:
        return _INT_MIN
    return round_half_away(x)


class CodeQueue:
    """The 100-entry message-code array used as a stack (LIFO); full: the code is dropped."""

    def __init__(self):
        self.codes: list[int] = []
        self.dropped = 0

    def push(self, code: int) -> None:
        if len(self.codes) < CODE_QUEUE_SIZE:
            self.codes.append(code)
        else:
            self.dropped += 1          # "QUEUE FULL"

    def pop(self) -> int:
        return self.codes.pop() if self.codes else RtMsgCode.UNDEFINED

    def clear(self) -> None:
        self.codes.clear()


class MotionFactors:
    """The `static float MAX_INC_FACTOR / MAX_ACC_FACTOR` of SetMotion: initialised to the
    fall-backs once per controller boot, updated from every packet used in SYNC mode."""

    def __init__(self):
        self.inc = INC_FALLBACK
        self.acc = ACC_FALLBACK

    def take(self, inc_factor: float, acc_factor: float, codes: CodeQueue) -> None:
        """`_get_motion_limits`: a factor outside (0, 1] (NaN included) -> fall-back + code."""
        if 0.0 < inc_factor <= 1.0:
            self.inc = inc_factor
        else:
            self.inc = INC_FALLBACK
            codes.push(RtMsgCode.MAX_INC_ERROR)
        if 0.0 < acc_factor <= 1.0:
            self.acc = acc_factor
        else:
            self.acc = ACC_FALLBACK
            codes.push(RtMsgCode.MAX_ACC_ERROR)


class MoveData:
    """Persistent per-axis state (struct MoveData), zeroed when the RT task starts."""

    def __init__(self):
        self.prev_pos_cmd = [0] * JOINTS
        self.prev_pos_set = [0] * JOINTS
        self.prev_inc_cmd = [0] * JOINTS
        self.prev_inc_set = [0] * JOINTS
        self.prev_acc_cmd = [0] * JOINTS
        self.prev_acc_set = [0] * JOINTS
        self.vel_set = [0.0] * JOINTS
        self.state = [SyncState.INIT_0] * JOINTS


class MotionSync:
    """One control group's SetMotion. `set_motion(mode, pos_cmd_pulses, inc, acc)` computes the
    six pulse increments for this cycle (the caller sends them to the servo when motion is
    ready) and returns the routine's MotionType result."""

    def __init__(self, factors: MotionFactors, codes: CodeQueue):
        self.data = MoveData()
        self.factors = factors
        self.codes = codes
        self.increments = [0] * JOINTS
        # The C temporaries are `static`: they keep their value from the previous axis/cycle.
        self._acc_cmd = 0
        self._acc_set = 0
        self._limits_key = None
        self._inc_max = [0] * JOINTS
        self._acc_max = [0] * JOINTS

    def reset(self) -> None:
        """Task start: memset(&mData, 0)."""
        self.data = MoveData()

    def set_initial_position(self, pulses) -> None:
        """IDLE entry: prevPosCmd = prevPosSet = the controller's commanded pulse position."""
        for a in range(JOINTS):
            self.data.prev_pos_cmd[a] = int(pulses[a])
            self.data.prev_pos_set[a] = int(pulses[a])

    def _limits(self):
        key = (self.factors.inc, self.factors.acc)
        if key != self._limits_key:
            lim = increment_limits(*key)
            self._inc_max = [int(v) for v in lim.inc_max_pulses]
            self._acc_max = [int(v) for v in lim.acc_max_pulses]
            self._limits_key = key
        return self._inc_max, self._acc_max

    def set_motion(self, mode: MotionType, pos_cmd_pulses=None, inc_factor: float = 0.0,
                   acc_factor: float = 0.0) -> MotionType:
        d = self.data
        if mode == MotionType.SYNC:
            self.factors.take(inc_factor, acc_factor, self.codes)
        elif mode not in (MotionType.STALL, MotionType.STOP):
            return MotionType.ERROR
        inc_maxes, acc_maxes = self._limits()
        for a in range(JOINTS):
            if mode == MotionType.SYNC:
                pos_cmd = int(pos_cmd_pulses[a])
                inc_cmd = i32(pos_cmd - d.prev_pos_cmd[a])
                inc_set = i32(pos_cmd - d.prev_pos_set[a])
            elif mode == MotionType.STALL:
                pos_cmd = i32(d.prev_pos_cmd[a] + d.prev_inc_cmd[a])
                inc_cmd = i32(pos_cmd - d.prev_pos_cmd[a])
                inc_set = i32(pos_cmd - d.prev_pos_set[a])
            else:
                pos_cmd = d.prev_pos_set[a]
                inc_cmd = 0
                inc_set = 0

            if d.state[a] > SyncState.INIT_1:
                acc_cmd = i32(inc_cmd - d.prev_inc_cmd[a])
                acc_set = i32(inc_set - d.prev_inc_set[a])
                inc_max = inc_maxes[a]
                acc_max = acc_maxes[a]
                in_sync = True
                if abs(inc_set) > inc_max:
                    in_sync = False
                    inc_set = inc_max if inc_set > 0 else -inc_max
                    acc_set = inc_set - d.prev_inc_set[a]
                if abs(acc_set) > acc_max:
                    in_sync = False
                    acc_set = acc_max if acc_set > 0 else -acc_max
                    inc_set = d.prev_inc_set[a] + acc_set
                if abs(inc_cmd - inc_set) > acc_max:
                    in_sync = False
                if in_sync:
                    d.state[a] = SyncState.IN_SYNC
                elif d.state[a] == SyncState.IN_SYNC:
                    d.state[a] = SyncState.OUT_OF_SYNC

                if d.state[a] == SyncState.OUT_OF_SYNC:
                    acc_clc = float(-acc_max) if inc_set > inc_cmd else float(acc_max)
                    denominator = float(2 * ((d.prev_pos_set[a] + inc_set) - pos_cmd))
                    if denominator != 0:
                        numerator = (inc_set + acc_set / 2.0) - (inc_cmd + acc_cmd / 2.0)
                        acc_itc = numerator * numerator / denominator
                    else:
                        acc_itc = 0.0
                    if (acc_clc > 0 and acc_itc > acc_clc) or (acc_clc < 0 and acc_itc < acc_clc):
                        d.state[a] = SyncState.SYNCHRONIZING
                        d.vel_set[a] = (inc_set + d.prev_inc_set[a]) / 2.0

                if d.state[a] == SyncState.SYNCHRONIZING:
                    denominator = float(2 * (d.prev_pos_set[a] - d.prev_pos_cmd[a]))
                    if denominator != 0:
                        numerator = d.vel_set[a] - (inc_cmd - acc_cmd / 2.0)
                        acc_itc = numerator * numerator / denominator
                    else:
                        acc_itc = 0.0
                    if (((d.vel_set[a] + acc_itc / 2.0) > inc_cmd) != (acc_itc < 0)) \
                            or abs(int(acc_itc)) < 1:
                        d.state[a] = SyncState.OUT_OF_SYNC
                    else:
                        inc_set = int(d.vel_set[a] + acc_itc / 2.0)   # to long: truncation
                        acc_set = inc_set - d.prev_inc_set[a]
                        d.vel_set[a] += acc_itc
                        if abs(inc_set) > inc_max:
                            inc_set = inc_max if inc_set > 0 else -inc_max
                            acc_set = inc_set - d.prev_inc_set[a]
                            d.vel_set[a] = float(inc_set + c_half(acc_set))
                        if abs(acc_set) > acc_max:
                            acc_set = acc_max if acc_set > 0 else -acc_max
                            inc_set = d.prev_inc_set[a] + acc_set
                            d.vel_set[a] = float(inc_set + c_half(acc_set))
                self._acc_cmd = acc_cmd
                self._acc_set = acc_set
            else:
                inc_set = d.prev_inc_set[a]
                d.state[a] = SyncState(d.state[a] + 1)

            self.increments[a] = inc_set
            d.prev_pos_cmd[a] = pos_cmd
            d.prev_inc_cmd[a] = inc_cmd
            d.prev_pos_set[a] = i32(d.prev_pos_set[a] + inc_set)
            d.prev_inc_set[a] = inc_set
            d.prev_acc_cmd[a] = self._acc_cmd
            d.prev_acc_set[a] = self._acc_set

        ret = MotionType.UNDEFINED
        for a in range(JOINTS):
            not_in_sync = d.state[a] != SyncState.IN_SYNC
            if mode == MotionType.SYNC:
                if ret < MotionType.OUT_OF_SYNC and not_in_sync:
                    ret = MotionType.OUT_OF_SYNC
                elif ret < MotionType.SYNC:
                    ret = MotionType.SYNC
            elif mode == MotionType.STOP:
                if ret < MotionType.OUT_OF_SYNC and not_in_sync:
                    ret = MotionType.OUT_OF_SYNC
                # `mData.prevIncSet == 0` compares the array's address with 0: never true, so
                # the STOP result is never produced (RUN_OUT never returns to IDLE).
                elif ret < MotionType.SYNC:
                    ret = MotionType.SYNC
            else:
                if ret < MotionType.OUT_OF_SYNC and not_in_sync:
                    ret = MotionType.OUT_OF_SYNC
                elif ret < MotionType.STALL:
                    ret = MotionType.STALL
        return ret


def max_increment_pulses() -> list[int]:
    return [int(v) for v in MAX_INCREMENT_PULSES]
