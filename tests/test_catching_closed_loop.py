"""The state machine closed around an idealised station: the paper's hover model (approach, then
hover; medportd.sim.aircraft) predicted exactly one latency ahead, a TCP that executes each
target one latency late (catch_rig). Every seed must reach the close, and the jaws must meet the
fuselage with the aircraft inside every position tolerance (gripper frame, README signs).
This checks the timing of the capture (rise, latency, jaw travel) and the aim, not the
station's physics (that is `medportd sim`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from catch_rig import PERIOD_S, Rig
from medportd.catching.phases import GripperRequest, Phase
from medportd.config import Config
from medportd.sim.aircraft import HoverAircraft


# Seed 4: the aircraft sweeps across T at ~0.8 m/s; the capture F_t's room check let start at
# 6.85 s (its end points inside T) left T at the -x face during the rise (xfail until F_t's room
# checked the capture target's whole path, with its clearance growing over the horizon).


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6, 7, 8])
def test_the_jaws_meet_the_fuselage_inside_the_tolerances(seed):
    config = Config().catch
    latency = config.robot_latency_s
    aircraft = HoverAircraft(seed=seed, approach_duration_s=8.0)
    times = np.arange(0.0, 25.0, PERIOD_S)
    truth = aircraft.sample(times)
    position, velocity = truth["position_m"], truth["velocity_mps"]
    acceleration, euler = truth["acceleration_mps2"], truth["euler_rad"]

    def at(t):
        return min(int(round(t / PERIOD_S)), len(times) - 1)

    rig = Rig(aircraft=lambda t: (position[at(t + latency)], velocity[at(t + latency)],
                                  acceleration[at(t + latency)]))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.004 ** 2
    rig.inputs.catch_velocity_cov[:] = np.eye(3) * 0.02 ** 2
    rig.inputs.attitude_sigma_rad[:] = 0.003
    assert rig.arm() is None
    closed_at = None
    while rig.t < 20.0:
        k = at(rig.t + latency)
        rig.inputs.roll_rad, rig.inputs.pitch_rad, rig.inputs.yaw_rad = euler[k]
        rig.inputs.tcp_yaw_rad = rig.inputs.yaw_rad      # yaw tracked (not under test here)
        command = rig.tick()
        assert rig.machine.phase != Phase.ABORT, rig.machine.abort_reason
        if command.gripper == GripperRequest.CLOSE:
            closed_at = rig.t - PERIOD_S
        if closed_at is not None and rig.t - PERIOD_S >= closed_at + rig.machine.gripper_contact_s:
            break
    assert closed_at is not None, f"no capture in 20 s (phase {rig.machine.phase.name})"
    contact = at(rig.t - PERIOD_S)
    jaws = rig.inputs.tcp_position_m + np.array([0.0, 0.0, config.grip_offset_m])
    d = position[contact] - jaws
    yaw = euler[contact, 2]
    c, s = math.cos(yaw), math.sin(yaw)
    delta = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
    for value, (lo, hi) in zip(delta, (config.tolerance_x_m, config.tolerance_y_m,
                                       config.tolerance_z_m)):
        assert lo <= value <= hi, (seed, delta)
