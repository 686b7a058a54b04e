"""A scripted station for the catch state machine tests: fills CatchInputs, moves the TCP as
the commanded target one robot latency later (a perfect servo with dead time), and lets the test
script the aircraft and the device states."""

from __future__ import annotations

import math

import numpy as np

from medportd.catching.phases import (CatchInputs, CatchStateMachine, GripperRequest,
                                      MotionRequest, Phase)
from medportd.config import Config

PERIOD_S = 0.004


def ready_inputs(catch_position=(0.6, 0.0, 1.6)) -> CatchInputs:
    """Inputs of a healthy station tracking a still aircraft at `catch_position`."""
    inputs = CatchInputs()
    inputs.not_ready = None
    inputs.qtm_measuring = True
    inputs.estimate_valid = True
    inputs.tracking_age_s = 0.004
    inputs.catch_position_m[:] = catch_position
    inputs.catch_position_cov[:] = np.eye(3) * 0.003 ** 2
    inputs.attitude_sigma_rad[:] = 0.005
    inputs.tcp_position_m[:] = (0.6, 0.0, 1.45)
    inputs.jaw_position = 1.0
    return inputs


class Rig:
    """Step the machine tick by tick. `aircraft(t)` (optional) returns (position, velocity,
    acceleration) of the catch point at t + latency; the TCP follows the commanded target
    (TRACK) `latency` late, stops where it is on STOP/IDLE."""

    def __init__(self, config: Config | None = None, inputs: CatchInputs | None = None,
                 aircraft=None, **kwargs):
        self.config = config or Config()
        self.machine = CatchStateMachine(self.config.catch, period_s=PERIOD_S, **kwargs)
        self.inputs = inputs or ready_inputs()
        self.aircraft = aircraft
        self.t = 0.0
        self.delay = round(self.config.catch.robot_latency_s / PERIOD_S)
        self.sent: list[np.ndarray] = []
        self.phases: list[Phase] = []
        self.commands: list[tuple] = []
        self.auto_grip = False          # the gripper holds once the jaws reach the fuselage
        self._closed_at = None

    def arm(self):
        self.inputs.now_s = self.t
        return self.machine.arm(self.inputs)

    def tick(self):
        inputs = self.inputs
        inputs.now_s = self.t
        if self.aircraft is not None:
            p, v, a = self.aircraft(self.t)
            inputs.catch_position_m[:] = p
            inputs.catch_velocity_mps[:] = v
            inputs.catch_acceleration_mps2[:] = a
        if len(self.sent) > self.delay:
            new = self.sent[-1 - self.delay]
            old = self.sent[-2 - self.delay] if len(self.sent) > self.delay + 1 else new
            inputs.tcp_velocity_mps[:] = (new - old) / PERIOD_S
            inputs.tcp_position_m[:] = new
        if self.auto_grip and self._closed_at is not None:
            contact = self.machine.gripper_contact_s
            elapsed = self.t - self._closed_at
            closing = self.config.catch.gripper_closing_time_s
            inputs.jaw_position = max(self.config.catch.gripper_contact_position,
                                      1.0 - elapsed / closing)
            inputs.gripper_holding = elapsed >= contact
        command = self.machine.step(inputs)
        if command.gripper == GripperRequest.CLOSE:
            self._closed_at = self.t
        if command.motion == MotionRequest.TRACK:
            self.sent.append(command.target_position_m.copy())
        else:
            self.sent.append(self.sent[-1].copy() if self.sent else inputs.tcp_position_m.copy())
        self.phases.append(self.machine.phase)
        self.commands.append((self.t, command.motion, command.gripper,
                              command.target_position_m.copy(),
                              command.target_velocity_mps.copy(),
                              command.target_acceleration_mps2.copy(), command.feed_forward))
        self.t += PERIOD_S
        return command

    def run(self, ticks: int):
        for _ in range(ticks):
            self.tick()

    def run_until(self, phase: Phase, max_ticks: int = 2000):
        for _ in range(max_ticks):
            self.tick()
            if self.machine.phase == phase:
                return
        raise AssertionError(f"{phase.name} not reached in {max_ticks} ticks "
                             f"(at {self.machine.phase.name}, reason {self.machine.abort_reason})")


def hover(center=(0.6, 0.0, 1.6), amplitude=(0.03, 0.02, 0.01), omega=1.0):
    """A gentle hover around `center`: sinusoids per axis."""
    cx, cy, cz = center
    ax, ay, az = amplitude

    def motion(t):
        p = (cx + ax * math.sin(omega * t), cy + ay * math.sin(1.3 * omega * t),
             cz + az * math.sin(0.7 * omega * t))
        v = (ax * omega * math.cos(omega * t), ay * 1.3 * omega * math.cos(1.3 * omega * t),
             az * 0.7 * omega * math.cos(0.7 * omega * t))
        a = (-ax * omega ** 2 * math.sin(omega * t),
             -ay * (1.3 * omega) ** 2 * math.sin(1.3 * omega * t),
             -az * (0.7 * omega) ** 2 * math.sin(0.7 * omega * t))
        return p, v, a
    return motion
