"""The wired tick (medportd/station.py) against the device simulators in lockstep (sim/rig.py):
arm gating, tracking, device loss and reconnection, the direct method, the operator log, the
steady-state allocation test of the whole tick, and the daemon's config refusal."""

from __future__ import annotations

import gc
import logging
import math

import numpy as np
import pytest

from medportd.config import load_config
from medportd.devices.base import DeviceHealth
from medportd.devices.yrc_codec import RobotStatus
from medportd.estimation.catch_point import CatchPointPredictor
from medportd.sim.aircraft import HoverAircraft
from medportd.sim.rig import StationRig
from medportd.sim.truth import StillAircraft
from medportd.station import Station, controller_not_ready

from conftest import CONFIG_PATH
from readme_contract import assert_documented
from steady_state import frozen_gc, traced_growth, tracked_growth

# The rest pose of the simulated robot: TCP at (0.6, 0, 1.4) m in the station frame, inside T
# (from the zero pose the joint-space path to P_T0 leaves T + margin, and the validator holds).
REST_IN_T = "sim.robot.initial_joint_rad=[-0.2734, 0.3606, -0.4875, 0.0, 2.4189, -0.2734]"
QUICK_CLOSE = "devices.yrc.stop_timeout_s=0.1"   # lockstep: nothing steps the controller at close
HOVER_IN_T = ("sim.aircraft.setpoint_m=[0.6, 0.0, 1.62]", "sim.aircraft.wind_mps=1.0",
              "sim.aircraft.approach_duration_s=0")
NO_CAPTURE = "catch.f_t_hold_ticks=100000"     # stay in SYNC: the station's own tests track


def _config(*overrides):
    return load_config(CONFIG_PATH, [REST_IN_T, QUICK_CLOSE, *HOVER_IN_T, *overrides])


@pytest.fixture
def rig(tmp_path):
    rigs = []

    def make(*overrides, truth=None, **station_kwargs):
        config = _config(*overrides)
        r = StationRig(config, truth or HoverAircraft.from_config(config),
                       workdir=str(tmp_path)).start()
        rigs.append(r)
        station = r.station(**station_kwargs)
        station.open_devices()
        return r, station

    yield make
    for r in rigs:
        if r.loop is not None:
            r.loop.handler.close_devices()
        r.close()


def _run_until(loop, predicate, max_ticks):
    for _ in range(max_ticks):
        loop.step()
        if predicate():
            return True
    return False


# ---- catch point prediction -------------------------------------------------------------------

class ScriptedFilter:
    """Stands in for the filter's predict(): a body moving with constant jerk, level, with a
    yaw and a yaw rate (a test double of the estimate, no device involved)."""

    def __init__(self, jerk, yaw=0.3, yaw_rate=0.5):
        self.t = 0.0
        self.jerk = np.array(jerk, dtype=float)
        self.yaw, self.yaw_rate = yaw, yaw_rate

    def state(self, t):
        j = self.jerk
        return j * t ** 3 / 6, j * t ** 2 / 2, j * t, self.yaw + self.yaw_rate * t

    def predict(self, h, out):
        # constant-acceleration extrapolation from the state at self.t (the filter's model)
        p, v, a, yaw = self.state(self.t)
        out.valid = True
        out.t_s = self.t + h
        out.position_m[:] = p + v * h + a * h * h / 2
        out.velocity_mps[:] = v + a * h
        out.acceleration_mps2[:] = a
        out.euler_rad[:] = (0.0, 0.0, yaw + self.yaw_rate * h)
        out.body_rates_radps[:] = (0.0, 0.0, self.yaw_rate)
        out.position_cov[:] = np.diag([1e-4, 4e-4, 9e-4])
        out.euler_cov[:] = np.diag([1e-6, 1e-6, 1e-6])
        return out


def test_catch_point_prediction_is_constant_jerk_consistent_and_in_the_station_frame():
    from medportd.config import Pose
    frame = Pose(xyz_m=(1.0, 2.0, 0.5), rpy_rad=(0.0, 0.0, math.pi / 2))
    lever = np.array([0.0, 0.0, -0.1])
    period = 0.004
    predictor = CatchPointPredictor(frame, lever, period, jerk_time_constant_s=0.0)
    filt = ScriptedFilter(jerk=[2.0, -1.0, 0.5])
    h = 0.044
    for k in range(50):
        filt.t = k * period
        assert predictor.update(filt, h)
    p, v, a, yaw = filt.state(filt.t + h)
    r_sw = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    # the lever arm points straight down: no rotation moves it, no angular rate adds speed
    expected_p = r_sw @ p + [1.0, 2.0, 0.5] + lever
    np.testing.assert_allclose(predictor.position_m, expected_p, atol=1e-9)
    np.testing.assert_allclose(predictor.velocity_mps, r_sw @ v, atol=1e-9)
    np.testing.assert_allclose(predictor.acceleration_mps2, r_sw @ a, atol=1e-9)
    assert predictor.euler_rad[2] == pytest.approx(yaw + math.pi / 2)
    assert predictor.yaw_rate_radps == pytest.approx(0.5)
    np.testing.assert_allclose(np.diag(predictor.position_cov), [4e-4, 1e-4, 9e-4], atol=1e-12)
    # the direct method: the current estimate, no prediction at all
    predictor.update(filt, 0.0)
    p0, _, _, _ = filt.state(filt.t)
    np.testing.assert_allclose(predictor.position_m, r_sw @ p0 + [1.0, 2.0, 0.5] + lever,
                               atol=1e-12)


def test_a_constant_acceleration_prediction_would_lag_by_jerk_times_horizon():
    """Why the jerk term: without it the predicted acceleration is stale by j * h."""
    from medportd.config import Pose
    predictor = CatchPointPredictor(Pose(), (0.0, 0.0, 0.0), 0.004, 0.0)
    filt = ScriptedFilter(jerk=[3.0, 0.0, 0.0], yaw_rate=0.0)
    for k in range(20):
        filt.t = k * 0.004
        predictor.update(filt, 0.04, jerk_on=False)
    stale = predictor.acceleration_mps2[0]
    predictor.update(filt, 0.04, jerk_on=True)
    assert predictor.acceleration_mps2[0] - stale == pytest.approx(3.0 * 0.04, rel=1e-6)


def test_a_lever_arm_rotates_with_the_aircraft_and_moves_with_its_rates():
    from medportd.config import Pose
    predictor = CatchPointPredictor(Pose(), (0.2, 0.0, 0.0), 0.004, 0.0)
    filt = ScriptedFilter(jerk=[0.0, 0.0, 0.0], yaw=math.pi / 2, yaw_rate=1.0)
    predictor.update(filt, 0.0)
    np.testing.assert_allclose(predictor.position_m, [0.0, 0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(predictor.velocity_mps, [-0.2, 0.0, 0.0], atol=1e-12)   # w x r
    np.testing.assert_allclose(predictor.acceleration_mps2, [0.0, -0.2, 0.0], atol=1e-12)


# ---- readiness ----------------------------------------------------------------------------------

def _status(**changes):
    fields = dict(drives_powered=1, e_stopped=0, error_code=0, in_error=0, in_motion=0, mode=0,
                  motion_possible=1, input_direct_in=0)
    fields.update(changes)
    return RobotStatus(**fields)


@pytest.mark.parametrize("changes, words", [
    ({"mode": 1}, "not in REMOTE (TEACH)"),
    ({"mode": 2}, "not in REMOTE (PLAY)"),
    ({"drives_powered": 0}, "servo off"),
    ({"e_stopped": 1}, "E-stop"),
    ({"in_error": 1, "error_code": 4107}, "alarm 4107"),
    ({"motion_possible": 0}, "HOLD or protective stop"),
])
def test_the_controller_not_ready_condition_is_named(changes, words):
    assert words in controller_not_ready(_status(**changes))


def test_a_ready_controller_has_no_not_ready_condition():
    assert controller_not_ready(_status()) is None
    assert controller_not_ready(None) is None


def test_arm_is_refused_with_a_reason_until_every_input_is_fresh_then_accepted(rig):
    r, station = rig()
    reason = station.arm()                   # nothing read yet
    assert reason is not None and reason.startswith("refused")
    r.loop.run(max_ticks=5)
    reason = station.arm()
    assert reason is not None and reason.startswith("refused"), reason
    assert _run_until(r.loop, lambda: station.not_ready_reason is None, 400)
    assert station.arm() is None
    assert station.phase.name == "ARMED"
    status = station.status()
    assert status["phase"] == "armed" and status["armable"]
    assert set(status["devices"]) == {"qtm", "imu", "robot", "gripper"}
    for device in status["devices"].values():
        assert device["health"] == "ok" and 0 <= device["age_s"] < 0.1
    assert_documented("medportctl status", status, ("devices.*", "dump_counts", "control"))


def test_arm_is_refused_while_qtm_does_not_see_the_body(rig):
    truth = StillAircraft()
    truth_hidden = _Hidden(truth)
    r, station = rig(truth=truth_hidden)
    r.loop.run(max_ticks=300)
    reason = station.arm()
    assert reason is not None and "QTM does not see the body 'aircraft'" in reason, reason


class _Hidden:
    """A truth source whose markers are never seen."""

    def __init__(self, truth):
        self.inner = truth

    def truth(self, t_s):
        state = self.inner.truth(t_s)
        state.tracked = False
        return state


def test_arm_refusal_names_the_controller_alarm(rig):
    r, station = rig()
    r.loop.run(max_ticks=300)
    r.robot.raise_alarm(4107)
    assert _run_until(r.loop, lambda: station.not_ready_reason is not None
                      and "alarm 4107" in station.not_ready_reason, 100), \
        station.not_ready_reason
    reason = station.arm()
    assert reason is not None and "alarm 4107" in reason


# ---- tracking, abort, faults, reconnection ------------------------------------------------------

def _armed_and_tracking(r, station, ticks=600):
    assert _run_until(r.loop, lambda: station.not_ready_reason is None, 400)
    assert station.arm() is None
    assert _run_until(r.loop, lambda: station.phase.name == "SYNC", ticks), station.phase


def test_armed_station_follows_the_aircraft_and_reports_the_tracking_error(rig):
    r, station = rig(NO_CAPTURE)
    _armed_and_tracking(r, station)
    r.loop.run(max_ticks=150)           # closing in on the aircraft from P_T0 (SYNC at 5 mm)
    errors = []
    for _ in range(250):
        r.loop.step()
        if station.phase.name == "SYNC":
            errors.append(station.tracking_error_mm)
    errors = np.array(errors)
    # SYNC starts once the TCP is within catch.sync_entry_error_m (5 mm) for 5 ticks, later
    # than at 10 mm (once, on the loaded machine, 64 ticks into the window)
    assert len(errors) > 150 and np.isfinite(errors).all()
    assert np.percentile(errors, 99) < 20.0, np.percentile(errors, 99)
    status = station.status()
    assert status["tracking_error_mm"] is not None and status["phase"] == "sync"
    assert r.loop.faults == 0


def test_abort_brings_the_arm_to_rest_and_back_to_p_t0_and_latches_the_fault(rig):
    r, station = rig(NO_CAPTURE)
    _armed_and_tracking(r, station)
    r.loop.run(max_ticks=100)
    station.abort("abort command")
    r.loop.step()
    assert station.phase.name == "ABORT"
    assert _run_until(r.loop, lambda: station.phase.name != "ABORT", 1500)
    assert station.phase.name == "DISARMED"
    r.loop.run(max_ticks=20)
    p_t0 = np.array(station.catch.p_t0_m)
    assert np.linalg.norm(station.tcp_position_m - p_t0) < 0.02, (station.tcp_position_m, p_t0)
    assert np.linalg.norm(station.inputs.tcp_velocity_mps) < 0.01
    fault = station.status()["last_fault"]
    assert fault["reason"] == "abort command" and fault["time_s"] > 0


def test_robot_link_loss_faults_and_the_link_comes_back_on_its_own(rig):
    r, station = rig(NO_CAPTURE, "devices.yrc.restart_delay_s=0.2",
                     "devices.yrc.restart_interval_s=0.2")
    _armed_and_tracking(r, station)
    r.kill_robot()                              # the controller vanishes
    assert _run_until(r.loop, lambda: station.phase.name == "FAULT", 100)
    assert "robot link" in station.catch.abort_reason
    robot = station.devices["robot"]
    assert robot.health() in (DeviceHealth.DOWN, DeviceHealth.FAULT)
    reason = station.arm()
    assert reason is not None and "robot" in reason
    r.loop.run(max_ticks=100)
    r.restart_robot()
    # 6 s of virtual time: the new controller's server threads run in real time, and once in a
    # full-suite run the link was still RESTARTING ("connection refused") after 2 s.
    assert _run_until(r.loop, lambda: robot.health() == DeviceHealth.OK, 1500), \
        robot.health_detail()
    assert robot.counters.restarts == 1
    assert _run_until(r.loop, lambda: station.not_ready_reason is None, 200), \
        station.not_ready_reason
    assert station.status()["last_fault"]["reason"].startswith("robot fault")
    assert station.arm() is None
    assert station.status()["last_fault"] is None


def test_imu_loss_is_seen_and_the_port_reopened(rig):
    r, station = rig("devices.imu.reopen_interval_s=0.05")
    r.loop.run(max_ticks=300)
    r.imu.unplug()
    assert _run_until(r.loop, lambda: station.devices["imu"].health() != DeviceHealth.OK, 50)
    assert _run_until(r.loop, lambda: station.not_ready_reason is not None
                      and "imu" in station.not_ready_reason, 3), station.not_ready_reason
    r.imu.replug()
    assert _run_until(r.loop, lambda: station.devices["imu"].health() == DeviceHealth.OK, 200)


def test_every_state_packet_gets_exactly_one_answer_while_disarmed(rig):
    r, station = rig()
    r.loop.run(max_ticks=100)
    link = station.devices["robot"].counters
    before = link.as_dict()
    r.loop.run(max_ticks=400)
    after = link.as_dict()
    assert station.phase.name == "DISARMED"
    assert after["states"] - before["states"] == 400
    assert after["commands"] - before["commands"] == 400
    for key in ("superseded", "no_state", "lost_states", "stall_states"):
        assert after[key] == before[key], key
    assert r.robot.task.in_loop                # the RT link keeps streaming
    assert station._engaged is False           # nothing commanded: the hold of the seed


def test_the_direct_method_commands_the_current_pose_without_feed_forward(rig):
    r, station = rig(NO_CAPTURE, method="direct")
    _armed_and_tracking(r, station)
    r.loop.step()
    np.testing.assert_allclose(station.inputs.catch_position_m,
                               station.predictor.current_position_m, atol=1e-12)
    assert not station.motion.differential.qd_radps.any()      # no velocity feed-forward


# ---- the operator log ---------------------------------------------------------------------------

class _PhaseGuard(logging.Handler):
    def __init__(self):
        super().__init__()
        self.in_phase = False
        self.violations = []
        self.messages = []

    def emit(self, record):
        self.messages.append(record.getMessage())
        if self.in_phase:
            self.violations.append(record.getMessage())


def test_arm_abort_and_phase_changes_are_logged_outside_the_timed_phases(rig):
    r, station = rig(NO_CAPTURE)
    guard = _PhaseGuard()
    logger = logging.getLogger("medportd")
    logger.addHandler(guard)
    old_level = logger.level
    logger.setLevel(logging.INFO)
    for name in ("read", "update", "write"):
        original = getattr(station, name)

        def phase(loop, original=original):
            guard.in_phase = True
            try:
                original(loop)
            finally:
                guard.in_phase = False
        setattr(station, name, phase)
    try:
        assert _run_until(r.loop, lambda: station.not_ready_reason is None, 400)
        station.control.close()            # requests come through handle_request below
        reply = station.handle_request({"cmd": "arm"})
        assert reply["ok"], reply
        r.loop.run(max_ticks=5)
        station.handle_request({"cmd": "abort"})
        r.loop.run(max_ticks=60)
    finally:
        logger.removeHandler(guard)
        logger.setLevel(old_level)
    assert guard.violations == []
    text = "\n".join(guard.messages)
    assert "armed" in text and "phase ARMED" in text
    assert "abort requested: abort command" in text and "phase ABORT (abort command)" in text
    assert "flight dump written" in text


# ---- the whole tick in steady state -----------------------------------------------------------

def test_steady_state_whole_wired_tick_is_collection_free_and_does_not_grow(rig):
    """The tick with every device, the filter, the catch state machine and the motion stage,
    ARMED and tracking, after a freeze: fewer new GC-tracked objects over 2,000 ticks than
    would bring on a collection (observed: 0-1), and no
    memory growth over 200 traced ticks (a leak of one list per tick is 11 KB; what stays is
    the last value of a few attributes, allocated before the tracing started). The simulators
    run in this process too (their allocations are left out of the growth figure; their
    histories are bounded)."""
    r, station = rig(NO_CAPTURE)
    _armed_and_tracking(r, station)
    loop = r.loop
    engaged = 0

    def ticks():
        nonlocal engaged
        for _ in range(2000):
            loop.step()
            engaged += station._engaged and station.phase.name in ("ARMED", "SYNC")
    with frozen_gc():                   # (the collect also empties the free lists: the warm-up
        loop.run(max_ticks=3000)        # refills them) warm-up: caches, the simulators' histories
        # Counted from zero: with the GC on, a collection runs once this reaches the
        # generation-0 threshold; how close to it the warm-up left the count is chance.
        tracked = tracked_growth(ticks)
        # Objects allocated before tracemalloc started are not traced, so the simulators'
        # bounded histories (rings of the last 1000 frames) show as "growth" as they turn
        # over: leave out every allocation made on behalf of a simulator.
        growth, top = traced_growth(lambda: loop.run(max_ticks=200), frames=4,
                                    leave_out=("/sim/",), collect=True)
    assert engaged > 1900, engaged
    assert tracked < gc.get_threshold()[0], f"{tracked} more GC-tracked objects over 2,000 ticks"
    assert growth < 8192, f"memory grew by {growth} bytes over 200 ticks: {top}"
    assert loop.faults == 0


# ---- the daemon's config ------------------------------------------------------------------------

def test_the_daemon_with_devices_refuses_the_packaged_default_config(capsys, tmp_path):
    from medportd.cli.main import main
    from medportd.config import packaged_config_path
    rc = main(["--config", str(packaged_config_path()), "--no-rt", "--seconds", "1",
               "--set", f"control.socket={tmp_path / 'c.sock'}",
               "--set", f"recorder.path={tmp_path / 'r.bin'}"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "packaged default" in err and "/etc/medport/medport.yaml" in err
    assert "Traceback" not in err
    rc = main(["--config", str(CONFIG_PATH), "--no-rt", "--seconds", "1"])   # the same text
    assert rc == 2 and "packaged default" in capsys.readouterr().err


def test_the_effective_config_is_logged_as_readable_yaml():
    import yaml

    from medportd.config import config_as_dict
    from medportd.daemon import effective_config_yaml
    config = load_config(CONFIG_PATH)
    text = effective_config_yaml(config)
    assert text.count("\n") > 100 and max(len(line) for line in text.splitlines()) <= 120
    assert yaml.safe_load(text) == yaml.safe_load(yaml.safe_dump(config_as_dict(config)))


def test_station_rejects_an_unknown_method(tmp_path):
    from medportd.rt.clock import VirtualClock
    from medportd.rt.recorder import Recorder
    config = load_config(CONFIG_PATH, [f"control.socket={tmp_path / 'c.sock'}"])
    recorder = Recorder(tmp_path / "r.bin", 10, config.period_ns)
    try:
        with pytest.raises(ValueError, match="method"):
            Station(config, VirtualClock(), recorder, method="psychic", devices_enabled=False)
    finally:
        recorder.close()


def test_the_predictors_rotation_is_the_projects_one_convention():
    from medportd.estimation.catch_point import _rotation
    from medportd.frames import rotation_from_euler
    rng = np.random.default_rng(3)
    for roll, pitch, yaw in rng.uniform(-1.5, 1.5, size=(50, 3)):
        np.testing.assert_allclose(np.array(_rotation(roll, pitch, yaw)).reshape(3, 3),
                                   rotation_from_euler(roll, pitch, yaw), atol=1e-15)


def test_the_latency_report_has_sensor_ages_and_state_to_command_time(rig):
    from medportd.report.latency import latency_report
    from medportd.rt.recorder import load_records
    r, station = rig()
    r.loop.run(max_ticks=300)
    header, records = load_records(station.recorder.path)
    report = latency_report(header, records[100:])
    for device in ("qtm", "imu", "robot", "gripper"):
        ages = report["sensor_age_us"][device]
        assert ages["p50"] is not None and 0 <= ages["min"] <= ages["p50"] < 100_000, device
    assert report["respond_us"]["p50"] is not None and report["respond_us"]["min"] >= 0
    assert (records["robot_fresh"][100:] == 1).all()
    assert np.isfinite(records["q_setpoint_rad"][100:]).all()
    assert np.isfinite(records["tcp_position_m"][100:]).all()


def test_a_flapping_device_is_logged_at_most_once_a_second_and_its_final_state_is(rig, caplog):
    r, station = rig("devices.imu.reopen_interval_s=0.05")
    r.loop.run(max_ticks=300)
    caplog.set_level(logging.INFO, logger="medportd")
    for _ in range(3):                          # three losses within ~1 s
        r.imu.unplug()
        assert _run_until(r.loop, lambda: station.devices["imu"].health() != DeviceHealth.OK,
                          30)
        r.imu.replug()
        assert _run_until(r.loop, lambda: station.devices["imu"].health() == DeviceHealth.OK,
                          60)
    r.loop.run(max_ticks=300)                   # > 1 s later
    lines = [rec.getMessage() for rec in caplog.records if rec.getMessage().startswith(
        "device imu")]
    assert 2 <= len(lines) <= 4, lines
    assert lines[-1].startswith("device imu: OK") and "not logged" in lines[-1], lines
