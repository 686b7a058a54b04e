"""The two-stage filter: the paper's structure, dropouts, gating, prediction, health."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from medportd.config import Config, FilterConfig
from medportd.estimation.attitude import AttitudeStage
from medportd.frames import wrap_pi
from medportd.estimation.filter import HealthFlag, Prediction, TwoStageFilter
from medportd.estimation.gate import Gate, GateVerdict
from medportd.estimation.position import PositionStage
from medportd.sim.aircraft import HoverAircraft, ideal_sensor_log

PERIOD = 0.004


@pytest.fixture(scope="module")
def flight():
    """20 s of hover at 250 Hz with the paper's sensor noise."""
    t = np.arange(0.0, 20.0, PERIOD)
    return ideal_sensor_log(HoverAircraft(seed=21), t, np.random.default_rng(21))


def run(log, config=None, qtm_ok=None, imu_ok=None, qtm_position=None, upto=None):
    filt = TwoStageFilter(config or FilterConfig(), PERIOD)
    n = log["t_s"].shape[0] if upto is None else upto
    est = np.empty((n, 3))
    qpos = log["qtm_position_m"] if qtm_position is None else qtm_position
    for i in range(n):
        qtm = (qpos[i], log["qtm_rotation"][i]) if qtm_ok is None or qtm_ok[i] else None
        imu = ((log["gyro_radps"][i], log["accel_mps2"][i])
               if imu_ok is None or imu_ok[i] else None)
        filt.tick(float(log["t_s"][i]), qtm, imu)
        est[i] = filt.estimate.position_m
    return filt, est


@pytest.fixture(scope="module")
def clean_run(flight):
    return run(flight)


# ---- basics -------------------------------------------------------------------------------

def test_filter_is_uninitialised_until_the_first_qtm_pose():
    filt = TwoStageFilter(FilterConfig(), PERIOD)
    for i in range(5):
        filt.tick(i * PERIOD, None, (np.zeros(3), np.array([0, 0, 9.81])))
    assert not filt.initialized and not filt.estimate.valid
    assert filt.health.flag_set & HealthFlag.NOT_INITIALIZED
    assert filt.health.imu_before_init == 5
    filt.tick(5 * PERIOD, (np.array([0.6, 0.0, 1.5]), np.eye(3)), None)
    assert filt.initialized and filt.estimate.valid
    np.testing.assert_allclose(filt.estimate.position_m, [0.6, 0.0, 1.5])


def test_from_config_uses_the_loop_rate():
    filt = TwoStageFilter.from_config(Config())
    assert filt.period_s == pytest.approx(0.004)
    with pytest.raises(ValueError):
        TwoStageFilter(FilterConfig(), 0.0)


# ---- the paper's behaviour ----------------------------------------------------------------

def test_estimate_smooths_qtm_without_lag(flight, clean_run):
    _, est = clean_run
    truth = flight["truth"]["position_m"]
    sl = slice(1000, None)
    err = np.sqrt(np.mean((est[sl] - truth[sl]) ** 2, axis=0))
    raw = np.sqrt(np.mean((flight["qtm_position_m"][sl] - truth[sl]) ** 2, axis=0))
    assert np.all(err < raw / 3), f"estimate RMS {err}, raw {raw}"
    # the truth shift that fits the estimate best is 0 ticks (allow 1)
    y_est, y_true = est[sl, 1], truth[sl, 1]
    rms = {k: np.sqrt(np.mean((y_est[k:len(y_est) - 5 + k] - y_true[:len(y_true) - 5]) ** 2))
           for k in range(0, 6)}
    assert min(rms, key=rms.get) <= 1


def test_attitude_follows_qtm_and_rates_follow_the_gyro(flight, clean_run):
    filt, _ = clean_run
    e = filt.estimate
    np.testing.assert_allclose(e.euler_rad, flight["truth"]["euler_rad"][-1], atol=3e-4)
    assert e.euler_cov[2, 2] < (1e-4) ** 2


def test_qtm_gap_with_imu_streaming_keeps_the_position_for_a_second(flight):
    n = flight["t_s"].shape[0]
    qtm_ok = np.ones(n, dtype=bool)
    gap = slice(2500, 2750)                            # 1.0 s
    qtm_ok[gap] = False
    filt, est = run(flight, qtm_ok=qtm_ok, upto=2750)
    err = np.abs(est[gap] - flight["truth"]["position_m"][gap])
    assert err.max() < 0.02, f"max error during a 1 s QTM gap {err.max():.4f} m"
    assert filt.health.flag_set & HealthFlag.QTM_STALE
    assert not filt.health.flag_set & HealthFlag.IMU_STALE
    assert filt.health.qtm_position_age_s == pytest.approx(1.0, abs=PERIOD)


def test_both_sources_gone_predicts_with_growing_covariance(flight):
    n = flight["t_s"].shape[0]
    ok = np.ones(n, dtype=bool)
    ok[2500:2577] = False                              # 308 ms, the paper's figure
    filt, est = run(flight, qtm_ok=ok, imu_ok=ok, upto=2577)
    err = np.abs(est[2576, 1] - flight["truth"]["position_m"][2576, 1])
    assert err < 0.05
    flags = filt.health.flag_set
    assert flags & HealthFlag.QTM_STALE and flags & HealthFlag.IMU_STALE
    assert flags & HealthFlag.POSITION_UNCERTAIN or filt.health.position_sigma_m > 0.005
    assert filt.health.imu_accel_age_s == pytest.approx(0.308, abs=PERIOD)


def test_either_source_can_drop_out_alone_without_disturbing_the_cycle(flight):
    n = 2000
    rng = np.random.default_rng(3)
    qtm_ok = rng.random(n) > 0.3
    imu_ok = rng.random(n) > 0.3
    filt, est = run(flight, qtm_ok=qtm_ok, imu_ok=imu_ok, upto=n)
    err = np.abs(est[500:] - flight["truth"]["position_m"][500:n])
    assert err.max() < 0.01
    assert filt.health.ticks == n


# ---- gating -------------------------------------------------------------------------------

def test_outliers_are_rejected_and_counted(flight, clean_run):
    rng = np.random.default_rng(8)
    n = flight["t_s"].shape[0]
    bad = rng.random(n) < 0.01
    bad[:10] = False
    qpos = flight["qtm_position_m"].copy()
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    qpos[bad] += direction[bad] * rng.uniform(0.05, 0.5, (n, 1))[bad]
    filt, est = run(flight, qtm_position=qpos)
    gate = filt.gates["qtm_position"]
    assert gate.rejected >= bad.sum() and gate.resets == 0
    truth = flight["truth"]["position_m"]
    p99 = np.quantile(np.linalg.norm(est[1000:] - truth[1000:], axis=1), 0.99)
    p99_clean = np.quantile(np.linalg.norm(clean_run[1][1000:] - truth[1000:], axis=1), 0.99)
    assert p99 <= 1.2 * p99_clean


def test_a_real_jump_after_a_long_gap_is_accepted_after_the_reset_count():
    config = FilterConfig()
    filt = TwoStageFilter(config, PERIOD)
    still = np.array([0.6, 0.0, 1.5])
    level = (np.zeros(3), np.array([0.0, 0.0, 9.80665]))
    for i in range(500):
        filt.tick(i * PERIOD, (still, np.eye(3)), level)
    for i in range(500, 1000):                         # 2 s of QTM gap, IMU says "still"
        filt.tick(i * PERIOD, None, level)
    moved = still + np.array([0.0, 0.3, 0.0])           # QTM re-acquires 30 cm away
    verdicts = []
    for i in range(1000, 1000 + config.gate_reset_after + 20):
        filt.tick(i * PERIOD, (moved, np.eye(3)), level)
        verdicts.append(filt.health.flag_set & HealthFlag.QTM_REJECTED)
    gate = filt.gates["qtm_position"]
    assert gate.resets == 1
    assert gate.rejected == config.gate_reset_after - 1
    assert not verdicts[-1]
    np.testing.assert_allclose(filt.estimate.position_m, moved, atol=0.002)


def test_gate_verdicts_and_counters():
    gate = Gate("g", 10.0, 3)
    assert gate.judge(1.0) == GateVerdict.ACCEPT
    assert [gate.judge(50.0) for _ in range(3)] == [GateVerdict.REJECT, GateVerdict.REJECT,
                                                     GateVerdict.RESET]
    assert gate.judge(math.nan) == GateVerdict.REJECT and gate.nonfinite == 1
    assert gate.judge(math.inf) == GateVerdict.REJECT and gate.nonfinite == 2
    assert (gate.accepted, gate.rejected, gate.resets) == (1, 2, 1)
    assert Gate("off", 0.0, 3).judge(1e9) == GateVerdict.ACCEPT


def test_non_finite_samples_are_dropped_and_counted_never_raised(flight):
    filt = TwoStageFilter(FilterConfig(), PERIOD)
    nan3 = np.full(3, np.nan)
    filt.tick(0.0, (nan3, np.eye(3)), (nan3, nan3))     # before init: ignored
    assert not filt.initialized
    for i in range(1, 200):
        filt.tick(i * PERIOD, (flight["qtm_position_m"][i], flight["qtm_rotation"][i]),
                  (flight["gyro_radps"][i], flight["accel_mps2"][i]))
    filt.tick(200 * PERIOD, (nan3, np.full((3, 3), np.inf)), (nan3, np.array([np.inf, 0, 0])))
    e = filt.estimate
    assert np.all(np.isfinite(e.position_m)) and np.all(np.isfinite(e.euler_rad))
    g = filt.gates
    assert g["qtm_position"].nonfinite == 1 and g["qtm_attitude"].nonfinite == 1
    assert g["imu_gyro"].nonfinite == 1 and g["imu_accel"].nonfinite == 1


def test_yaw_wraps_through_pi():
    aircraft = HoverAircraft(seed=2, heading_rad=math.pi)
    t = np.arange(0.0, 10.0, PERIOD)
    log = ideal_sensor_log(aircraft, t, np.random.default_rng(2))
    yaw = log["truth"]["euler_rad"][:, 2]
    assert np.any(yaw > 3.0) and np.any(yaw < -3.0)      # the flight crosses +-pi
    filt = TwoStageFilter(FilterConfig(), PERIOD)
    worst = 0.0
    for i in range(t.shape[0]):
        filt.tick(float(t[i]), (log["qtm_position_m"][i], log["qtm_rotation"][i]),
                  (log["gyro_radps"][i], log["accel_mps2"][i]))
        worst = max(worst, abs(wrap_pi(filt.estimate.euler_rad[2] - yaw[i])))
    assert worst < 1e-3
    assert filt.gates["qtm_attitude"].rejected == 0


# ---- prediction ---------------------------------------------------------------------------

def test_prediction_extrapolates_with_constant_acceleration_and_grows_the_covariance(
        clean_run):
    filt, _ = clean_run
    now = filt.estimate
    p0, v0, a0 = now.position_m.copy(), now.velocity_mps.copy(), now.acceleration_mps2.copy()
    s0 = now.position_sigma_m.copy()
    out = Prediction()
    h = 0.044
    filt.predict(h, out)
    np.testing.assert_allclose(out.position_m, p0 + v0 * h + 0.5 * a0 * h * h, atol=1e-12)
    np.testing.assert_allclose(out.velocity_mps, v0 + a0 * h, atol=1e-12)
    assert out.t_s == pytest.approx(now.t_s + h) and out.horizon_s == h
    assert np.all(out.position_sigma_m > s0)
    assert np.all(np.diag(out.velocity_cov) > np.diag(now.velocity_cov))
    assert np.all(np.diag(out.euler_cov) > np.diag(now.euler_cov))
    longer = filt.predict(0.3)
    assert np.all(longer.position_sigma_m > out.position_sigma_m)
    # predicting does not disturb the filter
    np.testing.assert_array_equal(filt.estimate.position_m, p0)


def test_prediction_covers_the_truth_with_its_covariance(flight):
    """Predict 44 ms ahead at many ticks: the normalised errors are about unit variance."""
    filt = TwoStageFilter(FilterConfig(), PERIOD)
    truth = flight["truth"]["position_m"]
    z = []
    for i in range(4000):
        filt.tick(float(flight["t_s"][i]), (flight["qtm_position_m"][i],
                                            flight["qtm_rotation"][i]),
                  (flight["gyro_radps"][i], flight["accel_mps2"][i]))
        if i > 1000 and i % 10 == 0:
            p = filt.predict(11 * PERIOD)
            z.append((p.position_m - truth[i + 11]) / p.position_sigma_m)
    z = np.array(z)
    assert 0.3 < z.std() < 3.0, f"normalised prediction error std {z.std():.2f}"


# ---- the stages against their definitions -------------------------------------------------

def _kf_reference(x, P, F, Q, H, R, z):
    x = F @ x
    P = F @ P @ F.T + Q
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return x + K @ (z - H @ x), (np.eye(len(x)) - K @ H) @ P


def _position_stage_at_rest() -> PositionStage:
    """The position stage with the default filter config, initialised at (0.6, 0, 1.5) m."""
    cfg = FilterConfig()
    stage = PositionStage(position_sigma_m=cfg.qtm_position_sigma_m,
                          accel_sigma_mps2=cfg.accel_sigma_mps2, jerk_psd=cfg.jerk_psd,
                          offset_psd=cfg.offset_psd, gravity_mps2=cfg.gravity_mps2,
                          initial_velocity_sigma_mps=1.5, initial_accel_sigma_mps2=3.5,
                          initial_offset_sigma_mps2=0.5, position_gate=Gate("p", 0, 1),
                          accel_gate=Gate("a", 0, 1))
    stage.initialize([0.6, 0.0, 1.5])
    return stage


def test_position_stage_is_the_papers_12_state_kalman_filter():
    stage = _position_stage_at_rest()
    m = stage.paper_matrices(PERIOD)
    x, P = stage.paper_state(), stage.paper_covariance()
    rng = np.random.default_rng(4)
    for k in range(300):
        zp = np.array([0.6, 0.0, 1.5]) + rng.normal(0, 0.005, 3)
        za = np.array([0.0, 0.0, 9.80665]) + rng.normal(0, 0.03, 3)
        stage.predict(PERIOD)
        stage.correct_position(zp)
        stage.correct_accel(za)
        # reference: the same, on the paper's 12x12 matrices (predict, then two corrections)
        x, P = _kf_reference(x, P, m["F"], m["Q"], m["H_position"], m["R_position"], zp)
        x, P = _kf_reference(x, P, np.eye(12), np.zeros((12, 12)), m["H_accel"],
                             m["R_accel"], za)
        np.testing.assert_allclose(stage.paper_state(), x, atol=1e-9)
        np.testing.assert_allclose(stage.paper_covariance(), P, atol=1e-9)


def test_position_stage_agrees_with_filterpy():
    import filterpy.kalman as filterpy      # a [test] dependency: never skipped
    stage = _position_stage_at_rest()
    m = stage.paper_matrices(PERIOD)
    kf = filterpy.KalmanFilter(dim_x=12, dim_z=3)
    kf.x, kf.P, kf.F, kf.Q = stage.paper_state(), stage.paper_covariance(), m["F"], m["Q"]
    rng = np.random.default_rng(5)
    for _ in range(200):
        zp = np.array([0.6, 0.0, 1.5]) + rng.normal(0, 0.005, 3)
        za = np.array([0.0, 0.0, 9.80665]) + rng.normal(0, 0.03, 3)
        stage.correct_position(zp)
        stage.correct_accel(za)
        stage.predict(PERIOD)
        kf.update(zp, R=m["R_position"], H=m["H_position"])
        kf.update(za, R=m["R_accel"], H=m["H_accel"])
        kf.predict()
    np.testing.assert_allclose(stage.paper_state(), kf.x, atol=1e-9)
    np.testing.assert_allclose(stage.paper_covariance(), kf.P, atol=1e-9)


def test_attitude_propagation_jacobian_matches_finite_differences():
    stage = AttitudeStage(gyro_sigma_radps=3e-3, attitude_sigma_rad=5e-5, angular_accel_psd=0.0,
                          initial_rate_sigma_radps=1.0, gyro_gate=Gate("g", 0, 1),
                          attitude_gate=Gate("a", 0, 1))
    x0 = [0.3, -0.2, 0.5, 0.2, -0.3, 1.0]
    dt = 0.004
    eye = [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
    x_out, P_out = [0.0] * 6, [[0.0] * 6 for _ in range(6)]
    stage.propagate(x0, eye, dt, x_out, P_out)          # P_out = F F^T with Q = 0
    F = np.zeros((6, 6))
    h = 1e-7
    for j in range(6):
        xp, xm = list(x0), list(x0)
        xp[j] += h
        xm[j] -= h
        op, om = [0.0] * 6, [0.0] * 6
        stage.propagate(xp, eye, dt, op, [[0.0] * 6 for _ in range(6)])
        stage.propagate(xm, eye, dt, om, [[0.0] * 6 for _ in range(6)])
        F[:, j] = (np.array(op) - np.array(om)) / (2 * h)
    np.testing.assert_allclose(np.array(P_out), F @ F.T, atol=1e-7)


def test_attitude_correction_equals_the_textbook_update():
    stage = AttitudeStage(gyro_sigma_radps=3e-3, attitude_sigma_rad=5e-5, angular_accel_psd=1.0,
                          initial_rate_sigma_radps=1.0, gyro_gate=Gate("g", 0, 1),
                          attitude_gate=Gate("a", 0, 1))
    rng = np.random.default_rng(6)
    A = rng.normal(size=(6, 6))
    P0 = A @ A.T * 1e-4 + np.eye(6) * 1e-6
    x0 = rng.normal(size=6) * 0.1
    for block, sigma, method in ((0, 3e-3, stage.correct_gyro),
                                 (3, 5e-5, stage.correct_attitude)):
        stage.x[:] = list(x0)
        for i in range(6):
            stage.P[i][:] = list(P0[i])
        z = x0[block:block + 3] + rng.normal(size=3) * 1e-4
        assert method(z) == GateVerdict.ACCEPT
        H = np.zeros((3, 6))
        H[:, block:block + 3] = np.eye(3)
        S = H @ P0 @ H.T + np.eye(3) * sigma ** 2
        K = P0 @ H.T @ np.linalg.inv(S)
        np.testing.assert_allclose(stage.x, x0 + K @ (z - H @ x0), atol=1e-12)
        np.testing.assert_allclose(np.array(stage.P), (np.eye(6) - K @ H) @ P0, atol=1e-12)


def test_noise_parameters_come_from_config():
    cfg = dataclasses.replace(FilterConfig(), qtm_position_sigma_m=0.02, accel_sigma_mps2=0.1)
    filt = TwoStageFilter(cfg, PERIOD)
    assert filt.position.r_position == pytest.approx(4e-4)
    assert filt.position.r_accel == pytest.approx(1e-2)
    defaults = FilterConfig()
    assert (defaults.qtm_position_sigma_m, defaults.qtm_attitude_sigma_rad,
            defaults.gyro_sigma_radps, defaults.accel_sigma_mps2) == (5e-3, 5e-5, 3e-3, 3e-2)


def test_ticks_off_the_grid_are_resynchronised_and_a_stalled_loop_restarts(flight):
    filt = TwoStageFilter(FilterConfig(), PERIOD)
    qtm = (flight["qtm_position_m"][0], flight["qtm_rotation"][0])
    imu = (flight["gyro_radps"][0], flight["accel_mps2"][0])
    for i in range(100):
        filt.tick(i * PERIOD, qtm, imu)
    filt.tick(100 * PERIOD + 0.002, qtm, imu)          # half a period late
    assert filt.health.resyncs == 1 and filt.health.restarts == 0
    filt.tick(99 * PERIOD, qtm, imu)                   # time went backwards
    assert filt.health.clock_steps_back == 1
    filt.tick(10.0, None, imu)                         # the loop stalled for ~10 s
    assert filt.health.restarts == 1 and not filt.initialized
    assert filt.health.flag_set & HealthFlag.NOT_INITIALIZED
    filt.tick(10.004, qtm, imu)
    assert filt.initialized
    np.testing.assert_allclose(filt.estimate.position_m, qtm[0])


def test_garbage_input_never_raises_and_the_filter_recovers(flight):
    """Seeded fuzz: NaN, inf, huge, zero and non-orthonormal samples mixed into a flight."""
    rng = np.random.default_rng(99)
    filt = TwoStageFilter(FilterConfig(), PERIOD)
    truth = flight["truth"]["position_m"]
    kinds = ("nan", "inf", "huge", "zero", "skew", "far")

    def garbage(v, kind):
        v = np.array(v, dtype=float)
        if kind == "nan":
            v.flat[rng.integers(v.size)] = np.nan
        elif kind == "inf":
            v.flat[rng.integers(v.size)] = -np.inf
        elif kind == "huge":
            v *= 1e300
        elif kind == "zero":
            v[...] = 0.0
        elif kind == "skew":
            v += rng.normal(0, 1.0, v.shape)
        else:
            v += 1e4
        return v

    for i in range(3000):
        qpos, qrot = flight["qtm_position_m"][i], flight["qtm_rotation"][i]
        gyro, acc = flight["gyro_radps"][i], flight["accel_mps2"][i]
        if 500 <= i < 1500:
            if rng.random() < 0.3:
                qpos = garbage(qpos, kinds[rng.integers(6)])
            if rng.random() < 0.3:
                qrot = garbage(qrot, kinds[rng.integers(6)])
            if rng.random() < 0.3:
                gyro = garbage(gyro, kinds[rng.integers(6)])
            if rng.random() < 0.3:
                acc = garbage(acc, kinds[rng.integers(6)])
        filt.tick(float(flight["t_s"][i]), (qpos, qrot), (gyro, acc))
        e = filt.estimate
        assert np.all(np.isfinite(e.position_m)) and np.all(np.isfinite(e.position_cov))
        assert np.all(np.isfinite(e.euler_rad))
    assert np.abs(filt.estimate.position_m - truth[2999]).max() < 0.01
    assert sum(g.rejected + g.nonfinite for g in filt.gates.values()) > 300


def test_health_as_dict_is_strict_json_before_any_fusion():
    """`medportctl status --json` and `replay --json` carry filt.health.as_dict(): an age or
    sigma not known yet is null there, never Infinity (not JSON; strict parsers reject it)."""
    import json
    filt = TwoStageFilter(FilterConfig(), PERIOD)
    health = filt.health.as_dict()
    for key in ("qtm_position_age_s", "qtm_attitude_age_s", "imu_accel_age_s", "imu_gyro_age_s",
                "position_sigma_m", "attitude_sigma_rad"):
        assert health[key] is None, key
    json.dumps(health, allow_nan=False)
    assert math.isinf(filt.health.qtm_position_age_s)      # the live figure stays inf
