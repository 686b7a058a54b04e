"""`medportd replay`: the sensor-log format in, one estimate row per tick out."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from medportd.cli.main import main
from medportd.config import Config
from medportd.cli.replay import replay
from medportd.estimation.sensor_log import (ESTIMATE_COLUMNS, PREDICTION_COLUMNS,
                                            SENSOR_LOG_COLUMNS, SensorLogCounters,
                                            SensorLogFormatError, format_sensor_row,
                                            parse_header, parse_row, read_sensor_log)
from medportd.sim.aircraft import HoverAircraft, ideal_sensor_log

from conftest import CONFIG_PATH
from readme_contract import assert_documented

HEADER = ",".join(SENSOR_LOG_COLUMNS)


def _write_log(path, seconds=6.0, seed=3, untracked=slice(600, 700), extra_lines=()):
    t = np.arange(0.0, seconds, 0.004)
    log = ideal_sensor_log(HoverAircraft(seed=seed), t, np.random.default_rng(seed))
    lines = [HEADER]
    for i in range(t.shape[0]):
        # the IMU a little before the tick, QTM a little after the IMU: both <= the tick time
        lines.append(format_sensor_row(100.0 + t[i] + 0.0005, "imu",
                                       imu=(*log["gyro_radps"][i], *log["accel_mps2"][i])))
        pose = None if untracked.start <= i < untracked.stop else (
            *log["qtm_position_m"][i], *log["qtm_euler_rad"][i])
        lines.append(format_sensor_row(100.0 + t[i] + 0.001, "qtm", pose=pose))
    lines.extend(extra_lines)
    path.write_text("\n".join(lines) + "\n")
    return log


def _read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


def test_replay_writes_one_row_per_tick_that_tracks_the_truth(tmp_path, capsys):
    log = _write_log(tmp_path / "log.csv")
    rc = main(["replay", "--config", str(CONFIG_PATH), "--input", str(tmp_path / "log.csv"),
               "--output", str(tmp_path / "est.csv"), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    header, est = _read_csv(tmp_path / "est.csv")
    assert tuple(header) == ESTIMATE_COLUMNS
    n = log["t_s"].shape[0]
    # the last QTM row comes 0.5 ms after the last IMU row: one more tick consumes it
    assert est.shape[0] == n + 1 == summary["ticks"]
    np.testing.assert_allclose(np.diff(est[:, 0]), 0.004, atol=1e-6)
    assert est[0, 0] == pytest.approx(100.0005)
    truth = log["truth"]["position_m"]
    # a tick at 100 + t_i + 0.0005 sees the IMU row of i and the QTM row of i - 1
    err = np.abs(est[300:n, 1:4] - truth[299:n - 1])
    assert np.quantile(err, 0.99) < 0.01
    assert np.all(est[:, 10:13][np.isfinite(est[:, 10])] > 0)
    assert summary["input"] == {"rows": 2 * n, "qtm": n, "qtm_untracked": 100, "imu": n,
                                "malformed": 0, "out_of_order": 0}
    assert summary["filter"]["gates"]["qtm_position"]["accepted"] >= n - 101 - 2
    assert_documented("medportd replay", summary, ("input", "filter", "filter.gates.*"))


def test_replay_predict_adds_the_prediction_columns(tmp_path, capsys):
    _write_log(tmp_path / "log.csv", seconds=3.0)
    rc = main(["replay", "--config", str(CONFIG_PATH), "--input", str(tmp_path / "log.csv"),
               "--output", str(tmp_path / "est.csv"), "--predict", "0.1"])
    assert rc == 0
    assert "ticks from" in capsys.readouterr().err
    header, est = _read_csv(tmp_path / "est.csv")
    assert tuple(header) == ESTIMATE_COLUMNS + PREDICTION_COLUMNS
    ok = np.isfinite(est[:, 1])
    # p(t + 0.1) = x + v 0.1 + a 0.005: compare against the constant-velocity part
    expected = est[ok, 1:4] + 0.1 * est[ok, 4:7]
    assert np.quantile(np.abs(est[ok, 13:16] - expected), 0.99) < 0.02


def test_each_tick_uses_the_newest_rows_up_to_its_time():
    lines = [HEADER,
             format_sensor_row(0.0, "qtm", pose=(1.0, 2.0, 3.0, 0.0, 0.0, 0.0)),
             format_sensor_row(0.001, "qtm", pose=(1.1, 2.0, 3.0, 0.0, 0.0, 0.0)),
             format_sensor_row(0.003, "qtm", pose=(1.2, 2.0, 3.0, 0.0, 0.0, 0.0)),
             format_sensor_row(0.0041, "qtm", pose=(1.3, 2.0, 3.0, 0.0, 0.0, 0.0))]
    out = io.StringIO()
    summary = replay(lines, out, Config())
    rows = list(csv.reader(io.StringIO(out.getvalue())))[1:]
    # ticks at 0 (row 1), 0.004 (rows 2-3, newest 1.2), 0.008 (row 4)
    assert [float(r[0]) for r in rows] == pytest.approx([0.0, 0.004, 0.008])
    assert summary["superseded"] == 1
    assert float(rows[0][1]) == pytest.approx(1.0)


def test_bad_rows_are_dropped_and_counted(tmp_path, capsys):
    bad = ["x,qtm,1,2,3,0,0,0,,,,,,", "1.0,gps,1,2,3,0,0,0,,,,,,",
           "1.0,qtm,1,2,,0,0,0,,,,,,", "1.0,imu,,,,,,,0,0,,0,0,9.8",
           "1.0,qtm,1,2,inf,0,0,0,,,,,,", "0.5,qtm,1,2,3,0,0,0,,,,,,", "short"]
    _write_log(tmp_path / "log.csv", seconds=1.0, extra_lines=bad)
    rc = main(["replay", "--config", str(CONFIG_PATH), "--input", str(tmp_path / "log.csv"),
               "--output", str(tmp_path / "est.csv"), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["input"]["malformed"] == 6
    assert summary["input"]["out_of_order"] == 1        # t = 0.5 after t = 100.x


def test_not_a_sensor_log_is_an_error_with_exit_status_2(tmp_path, capsys):
    (tmp_path / "x.csv").write_text("a,b,c\n1,2,3\n")
    rc = main(["replay", "--config", str(CONFIG_PATH), "--input", str(tmp_path / "x.csv"),
               "--output", str(tmp_path / "est.csv")])
    assert rc == 2
    assert "missing column" in capsys.readouterr().err
    rc = main(["replay", "--config", str(CONFIG_PATH), "--input", str(tmp_path / "none.csv"),
               "--output", str(tmp_path / "est.csv")])
    assert rc == 2
    with pytest.raises(SensorLogFormatError):
        list(read_sensor_log([], SensorLogCounters()))


def test_a_long_gap_in_the_log_restarts_the_tick_grid():
    lines = [HEADER, format_sensor_row(0.0, "qtm", pose=(1.0, 2.0, 3.0, 0.0, 0.0, 0.0)),
             format_sensor_row(1000.0, "qtm", pose=(1.0, 2.0, 3.0, 0.0, 0.0, 0.0))]
    out = io.StringIO()
    summary = replay(lines, out, Config())
    assert summary["discontinuities"] == 1 and summary["ticks"] == 2


def test_untracked_rows_mean_no_measurement():
    index = parse_header(list(SENSOR_LOG_COLUMNS))
    for pose in ("", "nan"):
        row = ["1.5", "qtm"] + [pose] * 6 + [""] * 6
        record = parse_row(row, index)
        assert record is not None and record.values is None


_field = st.one_of(st.just(""), st.just("nan"), st.just("inf"), st.just("qtm"), st.just("imu"),
                   st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.text(max_size=6))


@settings(derandomize=True, deadline=None, max_examples=300)
@given(st.lists(_field, min_size=0, max_size=16))
def test_row_parser_never_raises_and_returns_only_finite_samples(row):
    index = parse_header(list(SENSOR_LOG_COLUMNS))
    record = parse_row(row, index)
    if record is not None:
        assert math.isfinite(record.t_s) and record.source in ("qtm", "imu")
        if record.values is not None:
            assert len(record.values) == 6 and all(math.isfinite(v) for v in record.values)


def test_formatted_rows_parse_back():
    index = parse_header(list(SENSOR_LOG_COLUMNS))
    line = format_sensor_row(1.25, "imu", imu=(0.1, 0.2, 0.3, 0.0, 0.1, 9.81))
    record = parse_row(next(csv.reader([line])), index)
    assert record.source == "imu" and record.values == (0.1, 0.2, 0.3, 0.0, 0.1, 9.81)
    with pytest.raises(ValueError):
        format_sensor_row(0.0, "gps")


def test_replay_equals_the_filter_run_in_process_on_the_same_samples():
    from medportd.estimation.filter import TwoStageFilter

    t = np.arange(0.0, 2.0, 0.004)
    log = ideal_sensor_log(HoverAircraft(seed=6), t, np.random.default_rng(6))
    lines = [HEADER]
    for i in range(t.shape[0]):
        lines.append(format_sensor_row(t[i], "imu",
                                       imu=(*log["gyro_radps"][i], *log["accel_mps2"][i])))
        if i % 7:
            lines.append(format_sensor_row(t[i], "qtm", pose=(*log["qtm_position_m"][i],
                                                              *log["qtm_euler_rad"][i])))
    out = io.StringIO()
    config = Config()
    replay(lines, out, config, predict_s=0.05)
    rows = np.array([[float(v) for v in r] for r in csv.reader(io.StringIO(out.getvalue()))
                     if r[0] != "t_s"])
    filt = TwoStageFilter.from_config(config)
    for i in range(t.shape[0]):
        qtm = (log["qtm_position_m"][i], log["qtm_rotation"][i]) if i % 7 else None
        filt.tick(i * 0.004, qtm, (log["gyro_radps"][i], log["accel_mps2"][i]))
        e = filt.estimate
        expected = [*e.position_m, *e.velocity_mps, *e.euler_rad, *e.position_sigma_m,
                    *filt.predict(0.05).position_m]
        np.testing.assert_allclose(rows[i, 1:], expected, rtol=1e-8, atol=1e-12)


def test_replay_to_stdout_sends_the_json_summary_to_stderr(tmp_path, capsys):
    _write_log(tmp_path / "log.csv", seconds=0.5)
    rc = main(["replay", "--config", str(CONFIG_PATH), "--input", str(tmp_path / "log.csv"),
               "--output", "-", "--json"])
    assert rc == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0] == ",".join(ESTIMATE_COLUMNS)
    assert json.loads(captured.err.strip().splitlines()[-1])["ticks"] == 126
    assert main(["replay", "--config", str(CONFIG_PATH), "--input", str(tmp_path / "log.csv"),
                 "--output", "-", "--predict", "-1"]) == 2
