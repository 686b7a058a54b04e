"""The state machine driving the real motion stage (IK, Ruckig, the last check) against the
paper's hover model at its 5.8 m/s wind: the joint setpoints reach the TCP one latency
later (an ideal servo with dead time; FK gives the feedback), the prediction is exact. Every
seed must catch without an abort, the jaws must meet the fuselage inside the tolerances, and
HOLD must be reached, and the force the executed setpoints put on the held fuselage must stay
inside `catch.max_force_n` (the stop is planned from the commanded state and sent as planned,
like the station does: `CommandedTcp`, `MotionStage.follow`)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from conftest import CONFIG_PATH
from medportd.catching.deceleration import GRAVITY_MPS2
from medportd.catching.phases import (CatchInputs, CatchStateMachine, GripperRequest,
                                      MotionRequest, Phase)
from medportd.config import load_config
from medportd.motion.commanded import CommandedTcp
from medportd.motion.limits import ValidationStatus
from medportd.motion.model import yaw_of
from medportd.motion.stage import MotionStage, MotionStatus
from medportd.sim.aircraft import HoverAircraft

PERIOD_S = 0.004
Q_REST_IN_T = np.array([-0.2734, 0.3606, -0.4875, 0.0, 2.4189, -0.2734])


@functools.lru_cache(maxsize=None)
def _run(seed: int, wind_mps: float, seconds: float = 25.0, jolt_m: float = 0.0):
    """One catch; `jolt_m`: from the tick the gripper first reports holding, the catch point
    (the prediction) jumps by this much along the gripper's y (the held aircraft's jolt
    reaching the filter, as the simulated station saw it: 2.4 mm in one tick, seed 19)."""
    config = load_config(CONFIG_PATH)
    catch = config.catch
    latency = catch.robot_latency_s
    delay = round(latency / PERIOD_S)
    aircraft = HoverAircraft(seed=seed, approach_duration_s=8.0, wind_mps=wind_mps)
    times = np.arange(0.0, seconds + 1.0, PERIOD_S)
    truth = aircraft.sample(times)
    position, velocity = truth["position_m"], truth["velocity_mps"]
    acceleration, euler = truth["acceleration_mps2"], truth["euler_rad"]

    def at(t):
        return min(int(round(t / PERIOD_S)), len(times) - 1)

    stage = MotionStage(config)
    stage.reset(Q_REST_IN_T)
    machine = CatchStateMachine(catch, None, period_s=PERIOD_S)
    inputs = CatchInputs()
    inputs.not_ready = None
    inputs.qtm_measuring = inputs.estimate_valid = True
    inputs.tracking_age_s = PERIOD_S
    inputs.catch_position_cov[:] = np.eye(3) * 0.004 ** 2
    inputs.catch_velocity_cov[:] = np.eye(3) * 0.02 ** 2
    inputs.attitude_sigma_rad[:] = 0.003
    inputs.commanded_tcp = CommandedTcp(stage)     # as the station gives it
    jolt = np.zeros(3)
    sent = [Q_REST_IN_T.copy()] * (delay + 2)
    tcp_history = []
    result = {"contact_delta": None, "phases": [], "decel_tcp": []}
    closed_at = None
    last_tcp = None
    t = 0.0
    while t < seconds:
        k = at(t + latency)
        inputs.now_s = t
        inputs.catch_position_m[:] = position[k] + jolt
        inputs.catch_velocity_mps[:] = velocity[k]
        inputs.catch_acceleration_mps2[:] = acceleration[k]
        inputs.roll_rad, inputs.pitch_rad, inputs.yaw_rad = euler[k]
        inputs.yaw_rate_radps = (euler[at(t + latency + PERIOD_S), 2] - euler[k, 2]) / PERIOD_S
        tcp, rotation = stage.model.fk(sent[-1 - delay])
        tcp = np.asarray(tcp, dtype=float).ravel().copy()
        if last_tcp is not None:
            inputs.tcp_velocity_mps[:] = (tcp - last_tcp) / PERIOD_S
        last_tcp = tcp
        inputs.tcp_position_m[:] = tcp
        inputs.tcp_yaw_rad = yaw_of(np.asarray(rotation))
        if closed_at is not None:
            elapsed = t - closed_at
            inputs.jaw_position = max(catch.gripper_contact_position,
                                      1.0 - elapsed / catch.gripper_closing_time_s)
            inputs.gripper_holding = elapsed >= machine.gripper_contact_s
            if inputs.gripper_holding and jolt_m and not jolt.any():
                yaw = inputs.tcp_yaw_rad
                jolt[:] = (-math.sin(yaw) * jolt_m, math.cos(yaw) * jolt_m, 0.0)
                inputs.catch_position_m += jolt
        if t == 0.0:
            assert machine.arm(inputs) is None
        command = machine.step(inputs)
        if command.gripper == GripperRequest.CLOSE:
            closed_at = t
        stage.carry(inputs.gripper_holding)          # as the station does
        if command.motion == MotionRequest.TRACK and command.exact:
            stage.follow(command.target_position_m, command.target_yaw_rad)
        elif command.motion == MotionRequest.TRACK:
            stage.track(command.target_position_m, command.target_yaw_rad,
                        command.target_velocity_mps, command.target_yaw_rate_radps,
                        command.target_acceleration_mps2, 0.0,
                        machine.phase in (Phase.ARMED, Phase.SYNC, Phase.CAPTURE))  # as station
        elif command.motion == MotionRequest.STOP or stage.status != MotionStatus.STOPPED:
            stage.stop()
        if machine.phase == Phase.DECELERATE:
            result.setdefault("decel_q", []).append(stage.q_setpoint.copy())
        inputs.ik_failed = stage.status == MotionStatus.IK_FAILED
        inputs.setpoint_refused = stage.validation_status != ValidationStatus.OK
        result["refused"] = int(stage.validator.counts.sum())
        sent.append(stage.q_setpoint.copy())
        del sent[0]
        result["phases"].append(machine.phase)
        if machine.phase == Phase.ABORT:
            result["abort_reason"] = machine.abort_reason
            return result
        if closed_at is not None and result["contact_delta"] is None \
                and t >= closed_at + machine.gripper_contact_s:
            d = position[at(t)] - (tcp + np.array([0.0, 0.0, catch.grip_offset_m]))
            yaw = euler[at(t), 2]
            c, s = math.cos(yaw), math.sin(yaw)
            result["contact_delta"] = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
            result["yaw"] = inputs.tcp_yaw_rad
        if machine.phase in (Phase.DECELERATE, Phase.HOLD):
            tcp_history.append(tcp)
        if machine.phase == Phase.SYNC:         # the TCP against the aircraft (now), x and y
            result.setdefault("sync_error", []).append(position[at(t), :2] - tcp[:2])
        if machine.phase == Phase.HOLD and len(result["phases"]) > 2 \
                and result["phases"][-50:].count(Phase.HOLD) == 50:
            break
        t += PERIOD_S
    result["decel_tcp"] = np.array(tcp_history)
    return result


@pytest.mark.parametrize("seed", range(1, 5))
def test_paper_wind_catch_through_the_motion_stage(seed):
    """Seed 4 was a strict xfail with the intercepting smoother alone (F_t's room check let
    CAPTURE start 0.3 s before the capture target left T); with the approach and deceleration
    changes merged too it is caught (with `catch.capture_z_slack_m` 0 as well)."""
    config = load_config(CONFIG_PATH).catch
    result = _run(seed, 5.8)
    assert "abort_reason" not in result, result.get("abort_reason")
    assert result["phases"][-1] == Phase.HOLD
    delta = result["contact_delta"]
    for value, (lo, hi) in zip(delta, (config.tolerance_x_m, config.tolerance_y_m,
                                       config.tolerance_z_m)):
        assert lo <= value <= hi, (seed, delta)


@pytest.mark.parametrize("seed", range(1, 5))
def test_the_tcp_follows_the_aircraft_in_sync_within_10_mm(seed):
    """SYNC's aim (issue 11: |Δy| p99 <= 10 mm, |Δx| <= 30 mm; here both within 10 mm, station
    x and y): the catch-up from P_T0 ends before SYNC, without crossing the aircraft's path
    (the smoother intercepts it). Before the intercept: x p99 15.7, 11.5, 36.6, 94.7 mm."""
    error = np.abs(np.array(_run(seed, 5.8)["sync_error"]))
    assert len(error) >= 100
    assert np.all(np.percentile(error, 99, axis=0) <= 0.010), np.percentile(error, 99, axis=0)


@pytest.mark.parametrize("seed", range(1, 5))
def test_executed_deceleration_keeps_the_force_on_the_fuselage_inside_the_limits(seed):
    """Changed behaviour (was a strict xfail on all four seeds: the stop re-planned through
    Ruckig's 30 ms horizon jerked the joints, 4 ms second differences up to 46-57 N lateral and
    117 N vertical). The stop now starts from the commanded state and is sent as planned
    (`MotionStage.follow`): the executed accelerations are the profile's, inside
    `force_use_fraction` x `max_force_n` (observed: 30 N lateral, <= 42 N along, <= 88 N
    vertical, in 4 ms second differences)."""
    config = load_config(CONFIG_PATH).catch
    result = _run(seed, 5.8)
    forces = _held_force_n(config, result, 1)
    assert np.all(forces <= np.array(config.max_force_n)), forces


def _held_force_n(config, result, base_ticks: int) -> np.ndarray:
    """Peak |force| on the held fuselage along gripper x, y, z [N] from the executed TCP in
    DECELERATE and HOLD: m times second differences over `base_ticks` ticks (1: 4 ms; 3:
    12 ms, the simulated station's measure), the weight carried as configured."""
    tcp = result["decel_tcp"]
    n, h = base_ticks, base_ticks * PERIOD_S
    accel = (tcp[2 * n:] - 2.0 * tcp[n:-n] + tcp[:-2 * n]) / (h * h)
    c, s = math.cos(result["yaw"]), math.sin(result["yaw"])
    gx = c * accel[:, 0] + s * accel[:, 1]
    gy = -s * accel[:, 0] + c * accel[:, 1]
    m, f = config.aircraft_mass_kg, config.weight_carried_fraction
    return np.abs(np.stack([m * gx, m * gy, m * (accel[:, 2] + f * GRAVITY_MPS2)])).max(axis=1)


@pytest.mark.parametrize("seed", range(1, 5))
def test_a_jolt_of_the_prediction_at_the_hold_does_not_reach_the_held_fuselage(seed):
    """Changed behaviour (was: the stop was planned from the tick's follow target, so a jump
    of the prediction at the hold became a jump of the profile's start, and the smoother's
    catch-up put 40-56 N lateral on the fuselage in the simulated station, seed 19). The stop
    is planned from the commanded TCP state: the executed stop is the same with and without
    the jolt, and its lateral force over 12 ms stays inside the limit."""
    config = load_config(CONFIG_PATH).catch
    calm, jolted = _run(seed, 5.8), _run(seed, 5.8, jolt_m=0.0024)
    assert "abort_reason" not in jolted, jolted.get("abort_reason")
    assert jolted["phases"][-1] == Phase.HOLD
    np.testing.assert_allclose(jolted["decel_tcp"], calm["decel_tcp"], rtol=0.0, atol=1e-9)
    forces = _held_force_n(config, jolted, 3)
    assert forces[1] <= config.max_force_n[1], forces


@pytest.mark.parametrize("seed", range(1, 5))
def test_the_held_stop_keeps_the_joints_inside_their_limits_with_the_aircraft(seed):
    """Changed behaviour (was: the stop was planned with the Cartesian force budget alone and
    asked the loaded joints for more than their torque gives: seeds 2 and 3 reached 1.16 and
    1.17 x `robot.held_max_acceleration_radps2` on U; in the simulated station the axes lagged,
    then braked hard after the stop's last command, paper seed 67: 39 N lateral). The stop is
    planned within `catch.decel_joint_use_fraction` of the held limits (J^-1 at its start);
    the sent setpoints' second differences stay inside the held limits, and the last check,
    which judges them while the gripper holds, refuses none of them."""
    config = load_config(CONFIG_PATH)
    result = _run(seed, 5.8)
    assert "abort_reason" not in result, result.get("abort_reason")
    q = np.array(result["decel_q"])
    assert len(q) > 10
    second = np.abs(q[2:] - 2.0 * q[1:-1] + q[:-2]) / PERIOD_S ** 2
    held = np.array(config.robot.held_max_acceleration_radps2)
    assert np.all(second.max(axis=0) <= held), second.max(axis=0) / held
    assert result["refused"] == 0
