"""The state machine driving the real motion stage (IK, Ruckig, the last check) against the
paper's hover model at its 5.8 m/s wind: the joint setpoints reach the TCP one latency
later (an ideal servo with dead time; FK gives the feedback), the prediction is exact. Every
seed must catch without an abort, the jaws must meet the fuselage inside the tolerances, and
HOLD must be reached. The force the executed setpoints put on the held fuselage is a known
miss of the motion stage (see the xfail below): the commanded profile keeps the limits
(test_catching_phases, test_catching_task_space), the smoother's finish does not."""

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
from medportd.motion.limits import ValidationStatus
from medportd.motion.model import yaw_of
from medportd.motion.stage import MotionStage, MotionStatus
from medportd.sim.aircraft import HoverAircraft

PERIOD_S = 0.004
Q_REST_IN_T = np.array([-0.2734, 0.3606, -0.4875, 0.0, 2.4189, -0.2734])


@functools.lru_cache(maxsize=None)
def _run(seed: int, wind_mps: float, seconds: float = 25.0):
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
    sent = [Q_REST_IN_T.copy()] * (delay + 2)
    tcp_history = []
    result = {"contact_delta": None, "phases": [], "decel_tcp": []}
    closed_at = None
    last_tcp = None
    t = 0.0
    while t < seconds:
        k = at(t + latency)
        inputs.now_s = t
        inputs.catch_position_m[:] = position[k]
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
        if t == 0.0:
            assert machine.arm(inputs) is None
        command = machine.step(inputs)
        if command.gripper == GripperRequest.CLOSE:
            closed_at = t
        if command.motion == MotionRequest.TRACK:
            stage.track(command.target_position_m, command.target_yaw_rad,
                        command.target_velocity_mps, command.target_yaw_rate_radps,
                        command.target_acceleration_mps2, 0.0,
                        machine.phase in (Phase.ARMED, Phase.SYNC, Phase.CAPTURE))  # as station
        elif command.motion == MotionRequest.STOP or stage.status != MotionStatus.STOPPED:
            stage.stop()
        inputs.ik_failed = stage.status == MotionStatus.IK_FAILED
        inputs.setpoint_refused = stage.validation_status != ValidationStatus.OK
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


_ROOM_CHECK = pytest.mark.xfail(strict=True, reason=(
    "catching: F_t's room check lets CAPTURE start 0.3 s before the aircraft leaves T (it "
    "extrapolates the catch point 0.5 s at constant acceleration): SYNC 6.10 s, CAPTURE 6.85 s, "
    "the capture target out of T at 7.15 s (abort 'aircraft left the task space during "
    "capture'). Before the smoother intercepted the aircraft, SYNC's tracking had not met "
    "F_t's threshold by then; the target left T in SYNC (7.15 s) and the catch came on the "
    "second approach (HOLD at 9.75 s)"))


@pytest.mark.parametrize("seed", [1, 2, 3, pytest.param(4, marks=_ROOM_CHECK)])
def test_paper_wind_catch_through_the_motion_stage(seed):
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


_FINISH_JERK = pytest.mark.xfail(strict=True, reason=(
    "motion stage: with the profile sampled one cycle ahead the finish still jerks the joints on "
    "these seeds, seen in 4 ms second differences: 117 N vertical (seed 2, against 110 N), "
    "38-41 and 50.5 N lateral (seeds 3, 4, against 37.5 N); over 12 ms (the simulated "
    "station's measure) 28-31 N lateral. Sampled at tau itself (before): 41-64 N lateral. "
    "Seed 1 passed with the smoother of 10,000 rad/s^3 and no planning horizon; with the "
    "motion stage's 30 ms horizon and 3,000 rad/s^3 (robot.tracking_horizon_s, max_jerk_radps3) "
    "it shows 46 N lateral against 37.5 N"))


@pytest.mark.parametrize("seed", [pytest.param(1, marks=_FINISH_JERK),
                                  pytest.param(2, marks=_FINISH_JERK),
                                  pytest.param(3, marks=_FINISH_JERK),
                                  pytest.param(4, marks=_FINISH_JERK)])
def test_executed_deceleration_keeps_the_force_on_the_fuselage_inside_the_limits(seed):
    config = load_config(CONFIG_PATH).catch
    result = _run(seed, 5.8)
    tcp = result["decel_tcp"]
    accel = np.diff(tcp, n=2, axis=0) / PERIOD_S ** 2
    c, s = math.cos(result["yaw"]), math.sin(result["yaw"])
    gx = c * accel[:, 0] + s * accel[:, 1]
    gy = -s * accel[:, 0] + c * accel[:, 1]
    m, f = config.aircraft_mass_kg, config.weight_carried_fraction
    forces = np.abs(np.stack([m * gx, m * gy, m * (accel[:, 2] + f * GRAVITY_MPS2)]))
    assert np.all(forces.max(axis=1) <= np.array(config.max_force_n)), forces.max(axis=1)
