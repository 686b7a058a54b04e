"""Servo and encoder of the simulated HC10: the controller's commanded pulse position and the
encoder feedback that follows it.

`pulse_pos` is what `mpGetPulsePos` returns: the sum of the increments handed to
`mpExRcsIncrementMove`. The encoder position `pos_fb` follows it after a dead time (whole 4 ms
cycles) and a first-order lag, quantised to 1 pulse; together with the one cycle a command
waits on the controller this gives the >= 40 ms command-to-feedback chain of the reference
(§8) and DESIGN.md §3. `vel_fb` is derived from the encoder as the speed-feedback registers
would give it: pulses per second truncated to an integer, optionally without its sign (the
unsigned join of the two 16-bit registers, reference §8 caution).
"""

from __future__ import annotations

import math
from collections import deque

from medportd.hc10 import CYCLE_S

JOINTS = 6


class ServoModel:
    def __init__(self, initial_pulses, dead_time_s: float, lag_s: float,
                 vel_fb_sign_quirk: bool = True):
        self.pulse_pos = [int(p) for p in initial_pulses]
        n = max(0, int(round(dead_time_s / CYCLE_S)))
        self._delay = deque([list(self.pulse_pos) for _ in range(n + 1)], maxlen=n + 1)
        self._alpha = 1.0 if lag_s <= 0 else 1.0 - math.exp(-CYCLE_S / lag_s)
        self._lagged = [float(p) for p in self.pulse_pos]
        self.fb_pulses = list(self.pulse_pos)
        self.fb_speed_pulses_s = [0] * JOINTS
        self.vel_fb_sign_quirk = vel_fb_sign_quirk

    def apply_increments(self, increments) -> None:
        """mpExRcsIncrementMove: add one cycle's pulse increments to the commanded position."""
        for a in range(JOINTS):
            self.pulse_pos[a] += int(increments[a])

    def step(self) -> None:
        """Advance the servo by one 4 ms cycle (called every controller cycle)."""
        self._delay.append(list(self.pulse_pos))
        delayed = self._delay[0]
        prev = self.fb_pulses
        fb = [0] * JOINTS
        for a in range(JOINTS):
            self._lagged[a] += self._alpha * (delayed[a] - self._lagged[a])
            fb[a] = int(round(self._lagged[a]))
        self.fb_speed_pulses_s = [int((fb[a] - prev[a]) / CYCLE_S) for a in range(JOINTS)]
        self.fb_pulses = fb

    def reported_speed_pulses_s(self) -> list[int]:
        if self.vel_fb_sign_quirk:
            return [abs(v) for v in self.fb_speed_pulses_s]
        return list(self.fb_speed_pulses_s)

    def in_motion(self) -> bool:
        """ROBOT_STATUS in_motion: feedback and command differ by more than 30 pulses."""
        return any(abs(self.fb_pulses[a] - self.pulse_pos[a]) > 30 for a in range(JOINTS))
