"""Simulator fidelity: the servo's acceleration limits and payload, sensor latency and clocks,
and the one way every simulator steps (`step_to`) and closes (`close`)."""

from __future__ import annotations

import array
import dataclasses
import fcntl
import termios
import time

import numpy as np
import pytest

from medportd.config import Config, SimRobotConfig
from medportd.devices import gripper_codec
from medportd.devices.imu import ImuReader
from medportd.devices.qtm import QtmClient
from medportd.hc10 import CYCLE_S, PULSES_PER_RAD
from medportd.rt.clock import VirtualClock
from medportd.sim.gripper import GripperSim
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmServer
from medportd.sim.yrc_controller import YrcControllerSim
from medportd.sim.yrc_lockstep import YrcLockstep
from medportd.sim.yrc_servo import ServoModel, follow_command, payload_acceleration_radps2

ROBOT = SimRobotConfig()
GRIPPER_KG = ROBOT.payload_kg
CAUGHT_KG = GRIPPER_KG + 7.5          # the gripper and the aircraft (DESIGN.md §1)
T = np.arange(1, 901) * CYCLE_S       # 3.6 s of controller cycles


def servo(payload_kg=GRIPPER_KG) -> ServoModel:
    return ServoModel([0] * 6, ROBOT.servo_dead_time_s, ROBOT.servo_lag_s,
                      acceleration_radps2=ROBOT.servo_acceleration_radps2,
                      rated_payload_acceleration_radps2=ROBOT.servo_rated_payload_acceleration_radps2,
                      rated_payload_kg=ROBOT.rated_payload_kg, payload_kg=payload_kg)


def lag_s(command: np.ndarray, fb: np.ndarray, axis: int) -> np.ndarray:
    """For a rising command: how long ago the command was where the encoder is now [s]."""
    out = np.full(len(T), np.nan)
    moving = fb[:, axis] > 1e-3
    out[moving] = T[moving] - np.interp(fb[moving, axis], command[:, axis], T)
    return out


def test_a_command_inside_the_limits_is_followed_after_the_dead_time_exactly():
    # 1 - cos: starts at rest, peak acceleration 0.08 * (2 pi / 1.2 s)^2 = 2.2 rad/s^2, far
    # inside every joint's limit
    command = 0.08 * (1.0 - np.cos(2 * np.pi * T / 1.2))[:, None] * np.ones(6)
    model = servo()
    fb = follow_command(model, command)
    assert model.limited_cycles == 0
    # the ideal chain: 9 cycles of dead time, then the first-order lag (following error)
    pulses = np.round(command * PULSES_PER_RAD)
    delayed = np.vstack([np.zeros((9, 6)), pulses[:-9]])
    alpha = 1.0 - np.exp(-CYCLE_S / ROBOT.servo_lag_s)
    wanted = np.zeros(6)
    for k in range(len(T)):
        wanted = wanted + alpha * (delayed[k] - wanted)
        assert np.all(np.abs(fb[k] * PULSES_PER_RAD - wanted) <= 1.0)   # one pulse
    shifts = range(0, 20)
    errors = [np.sqrt(np.mean((fb[50 + d:] - command[50:len(T) - d]) ** 2)) for d in shifts]
    best = shifts[int(np.argmin(errors))]
    assert 36e-3 <= best * CYCLE_S <= 44e-3        # 36 ms dead time + the 4 ms following error


def test_a_velocity_step_outside_the_limits_costs_up_to_the_papers_50_ms_then_rejoins():
    v = 1.0                          # rad/s: the hover's top speed (~1 m/s) at a ~1 m lever
    command = np.clip(T - 0.2, 0.0, None)[:, None] * v * np.ones(6)
    model = servo(GRIPPER_KG)
    fb = follow_command(model, command)
    for axis in (0, 1):              # S and L carry the arm: their limit decides
        lag = lag_s(command, fb, axis)
        base = lag[-1]
        extra = np.nanmax(lag) - base
        a_max = model.acceleration_radps2[axis]
        assert 0.036 <= base <= 0.044                       # back on the dead time at the end
        assert 0.030 <= extra <= 0.055                      # the paper's "up to ~50 ms"
        assert extra <= v / (2 * a_max) + 1e-3              # the bound of a step to speed v
        assert (fb[:, axis] <= command[:, axis] + 1e-5).all()   # never ahead: no overshoot
    assert model.limited_cycles > 0


def test_the_payload_lowers_the_acceleration_and_lengthens_the_lag():
    limits_gripper = payload_acceleration_radps2(
        GRIPPER_KG, ROBOT.servo_acceleration_radps2, ROBOT.servo_rated_payload_acceleration_radps2,
        ROBOT.rated_payload_kg)
    limits_caught = payload_acceleration_radps2(
        CAUGHT_KG, ROBOT.servo_acceleration_radps2, ROBOT.servo_rated_payload_acceleration_radps2,
        ROBOT.rated_payload_kg)
    assert all(c < g for c, g in zip(limits_caught, limits_gripper))
    at_rated = payload_acceleration_radps2(
        ROBOT.rated_payload_kg, ROBOT.servo_acceleration_radps2,
        ROBOT.servo_rated_payload_acceleration_radps2, ROBOT.rated_payload_kg)
    np.testing.assert_allclose(at_rated, ROBOT.servo_rated_payload_acceleration_radps2)
    command = np.clip(T - 0.2, 0.0, None)[:, None] * np.ones(6)
    peaks, extras = {}, {}
    for kg in (GRIPPER_KG, CAUGHT_KG):
        model = servo(kg)
        fb = follow_command(model, command)
        acceleration = np.diff(fb[:, 0], 2) / CYCLE_S ** 2
        peaks[kg] = np.abs(acceleration).max()
        assert peaks[kg] <= model.acceleration_radps2[0] * 1.05 + 2 / PULSES_PER_RAD[0] / \
            CYCLE_S ** 2                                    # the limit, plus encoder rounding
        lag = lag_s(command, fb, 0)
        extras[kg] = np.nanmax(lag) - lag[-1]
    assert peaks[CAUGHT_KG] < 0.85 * peaks[GRIPPER_KG]
    assert extras[CAUGHT_KG] > extras[GRIPPER_KG] + 0.005


def test_payload_must_be_a_mass():
    model = servo()
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="payload"):
            model.set_payload(bad)


def test_the_protocol_reports_the_limited_axis_as_pos_fb():
    """pos_set is what the controller commanded, pos_fb the encoder of the limited axis; more
    payload set on the running controller, more lag on the wire."""
    lags = {}
    for kg in (GRIPPER_KG, CAUGHT_KG):
        with YrcLockstep() as link:
            first = link.start()
            link.sim.set_payload(kg)
            assert link.sim.payload_kg == kg
            q0 = first.pos_set_rad.copy()
            worst = 0.0
            for k in range(300):
                q = q0.copy()
                q[1] += 0.8 * max(0.0, (k - 10) * CYCLE_S)      # L at 0.8 rad/s
                # the state polled in this tick was sent at the end of the previous cycle
                servo_fb = np.array(link.sim.servo.fb_pulses) / PULSES_PER_RAD
                servo_set = np.array(link.sim.servo.pulse_pos) / PULSES_PER_RAD
                s = link.tick(q)
                if s is None:
                    continue
                np.testing.assert_allclose(s.pos_fb_rad, servo_fb, atol=2e-5)    # float32
                np.testing.assert_allclose(s.pos_set_rad, servo_set, atol=2e-5)
                worst = max(worst, float(np.abs(s.pos_set_rad - s.pos_fb_rad)[1]))
            lags[kg] = worst
            assert link.client.fault is None
    assert lags[CAUGHT_KG] > lags[GRIPPER_KG] + 0.003


# ---- stepping the same way ---------------------------------------------------------------

def test_controller_step_to_runs_every_cycle_due_and_the_servo_keeps_time_without_a_task():
    sim = YrcControllerSim(SimRobotConfig(startup_delay_s=0.0)).start()
    try:
        assert sim.step_to(0.0399) == 9          # cycles at 4, 8, ..., 36 ms
        assert sim.step_to(0.0399) == 0          # nothing new is due
        assert sim.step_to(0.040) == 1
        assert sim.servo.cycles == 10            # no RT task: the servo still ran
    finally:
        sim.close()
        sim.close()                              # idempotent


def test_qtm_frames_leave_after_the_latency_with_qtms_own_clock():
    config = Config()
    cfg = config.sim.qtm
    server = QtmServer.from_config(cfg, port=0, realtime=False, seed=2).start()
    client = QtmClient(dataclasses.replace(config.devices.qtm, host="127.0.0.1",
                                           port=server.port), clock=VirtualClock(10**9))
    try:
        client.open()
        for _ in range(500):
            if server.streaming_count:
                break
            time.sleep(0.002)
        period = 1.0 / cfg.frequency_hz
        server.step_to(period)                              # frame 1 captured, still in flight
        assert server.frames_captured == 1 and client.poll() is None
        server.step_to(period + cfg.latency_s - 1e-4)
        assert client.poll() is None
        server.step_to(period + cfg.latency_s)              # out after exactly the latency
        pose = client.poll()
        assert pose is not None and pose.frame == 1
        assert pose.timestamp_us == round((cfg.clock_offset_s + period) * 1e6)
    finally:
        client.close()
        server.close()
        server.close()


def wait_waiting(fd: int, outstanding: int) -> None:
    waiting = array.array("i", [0])
    for _ in range(2000):
        fcntl.ioctl(fd, termios.FIONREAD, waiting, True)
        if waiting[0] >= outstanding:
            return
        time.sleep(0.0005)


def test_imu_frames_are_written_after_the_latency_with_the_aircraft_clock():
    config = Config()
    cfg = config.sim.imu
    with ImuModem.from_config(cfg, realtime=False) as modem:
        reader = ImuReader(dataclasses.replace(config.devices.imu, port=modem.url))
        reader.open()
        try:
            period = 1.0 / cfg.rate_hz
            modem.step_to(period)
            assert modem.counters.frames == 1 and modem.counters.bytes_written == 0
            modem.step_to(period + cfg.latency_s)
            wait_waiting(reader.fileno(), modem.counters.bytes_written)
            sample = reader.poll()
            assert sample is not None and sample.seq == 0
            t = 100.0                                            # the drift shows over time
            modem.step_to(t)
            expected_us = round((cfg.clock_offset_s + t * (1 + cfg.clock_drift_ppm * 1e-6))
                                * 1e6) & 0xFFFFFFFF
            assert modem.history[-1][1] == expected_us
        finally:
            reader.close()
        modem.close()
    modem.close()                                                # idempotent


def test_gripper_step_to_sends_feedback_at_its_own_rate_and_moves_the_jaws_continuously():
    sim = GripperSim().start()
    try:
        rate = sim.config.feedback_rate_hz
        sim.step_to(0.1)                                         # 20 frames at 200 Hz
        assert sim.fb_seq == round(0.1 * rate)
        sim.step_to(0.1)
        assert sim.fb_seq == round(0.1 * rate)
        import os
        os.write(os.open(sim.port, os.O_WRONLY | os.O_NOCTTY),
                 gripper_codec.encode_close(1, 0.5))
        time.sleep(0.01)
        sim.step_to(0.1 + 0.0025)                                # between two frames
        assert sim.fb_seq == round(0.1 * rate)
        assert sim.commanded_closed and sim.position[0] < 1.0     # the jaws moved anyway
    finally:
        sim.close()
        sim.close()


def test_qtm_timestamps_run_on_qtms_clock_with_its_offset_and_drift():
    server = QtmServer(port=0, realtime=False, clock_offset_s=3.0, clock_drift_ppm=100.0,
                       latency_s=0.006).start()
    try:
        server.step_to(10.0)
        last = server.history[-1]
        assert last.frame == 2500
        assert last.timestamp_us == round((3.0 + 10.0 * (1 + 100e-6)) * 1e6)   # 1 ms fast
    finally:
        server.close()
    with pytest.raises(ValueError):
        QtmServer(port=0, realtime=False, latency_s=-0.001)
