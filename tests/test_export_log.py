"""`medportd export-log`: recorder ticks with fresh samples become replay-input rows."""

from __future__ import annotations

import csv
import math

from medportd.cli.main import main
from medportd.rt.recorder import Field, Recorder

PERIOD = 4_000_000


def test_export_writes_qtm_and_imu_rows_in_time_order(tmp_path):
    rec = Recorder(tmp_path / "r.bin", 100, PERIOD)
    start = 10 * PERIOD
    rec.set_start(start)
    for tick in range(6):
        rec.clear_scratch()
        wake = start + (tick + 1) * PERIOD
        rec.scratch_i[Field.tick] = tick
        rec.scratch_i[Field.wake_ns] = wake
        rec.scratch_i[Field.scheduled_ns] = wake
        if tick % 2 == 0:
            rec.scratch_i[Field.qtm_fresh] = 1 if tick != 4 else 2
            rec.scratch_i[Field.qtm_age_ns] = 1_000_000
            rec.scratch_f[Field.qtm_position_m:Field.qtm_position_m + 3] = (0.1 * tick, 0.2, 1.5)
            rec.scratch_f[Field.qtm_euler_rad:Field.qtm_euler_rad + 3] = (0.01, 0.02, 0.3)
        rec.scratch_i[Field.imu_fresh] = 1
        rec.scratch_i[Field.imu_age_ns] = 3_000_000
        rec.scratch_f[Field.imu_gyro_radps:Field.imu_gyro_radps + 3] = (0.0, 0.1, tick)
        rec.scratch_f[Field.imu_accel_mps2:Field.imu_accel_mps2 + 3] = (0.0, 0.0, 9.81)
        rec.commit()
    out = tmp_path / "log.csv"
    assert main(["export-log", "--recorder", str(tmp_path / "r.bin"), "--output", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0].keys()) == ["t_s", "source", "x_m", "y_m", "z_m", "roll_rad",
                                    "pitch_rad", "yaw_rad", "p_radps", "q_radps", "r_radps",
                                    "ax_mps2", "ay_mps2", "az_mps2"]
    times = [float(r["t_s"]) for r in rows]
    assert times == sorted(times)
    qtm = [r for r in rows if r["source"] == "qtm"]
    imu = [r for r in rows if r["source"] == "imu"]
    assert len(qtm) == 3 and len(imu) == 6
    assert math.isclose(float(qtm[0]["t_s"]), 0.003, abs_tol=1e-12)   # wake 4 ms - age 1 ms
    assert math.isclose(float(imu[0]["t_s"]), 0.001, abs_tol=1e-12)
    assert qtm[1]["x_m"] == "0.2" and qtm[1]["yaw_rad"] == "0.3" and qtm[1]["p_radps"] == ""
    assert qtm[2]["x_m"] == "" and qtm[2]["roll_rad"] == ""    # untracked frame
    assert imu[5]["r_radps"] == "5.0" and imu[5]["az_mps2"] == "9.81" and imu[5]["x_m"] == ""


def test_exported_flight_replays(tmp_path):
    """export-log output is read by replay without a dropped row."""
    import json
    import subprocess
    import sys
    from conftest import REPO
    rec = Recorder(tmp_path / "r.bin", 1000, PERIOD)
    for tick in range(500):
        rec.clear_scratch()
        wake = (tick + 1) * PERIOD
        rec.scratch_i[Field.tick] = tick
        rec.scratch_i[Field.wake_ns] = rec.scratch_i[Field.scheduled_ns] = wake
        rec.scratch_i[Field.qtm_fresh] = 1
        rec.scratch_i[Field.qtm_age_ns] = 500_000
        rec.scratch_f[Field.qtm_position_m:Field.qtm_position_m + 3] = (0.5, 0.1, 1.5)
        rec.scratch_f[Field.qtm_euler_rad:Field.qtm_euler_rad + 3] = (0.0, 0.0, 0.2)
        rec.scratch_i[Field.imu_fresh] = 1
        rec.scratch_i[Field.imu_age_ns] = 1_000_000
        rec.scratch_f[Field.imu_gyro_radps:Field.imu_gyro_radps + 3] = (0.0, 0.0, 0.0)
        rec.scratch_f[Field.imu_accel_mps2:Field.imu_accel_mps2 + 3] = (0.0, 0.0, 9.80665)
        rec.commit()
    log = tmp_path / "log.csv"
    assert main(["export-log", "--recorder", str(tmp_path / "r.bin"), "--output", str(log)]) == 0
    est = tmp_path / "est.csv"
    result = subprocess.run([sys.executable, "-m", "medportd", "replay", "--input", str(log),
                             "--output", str(est), "--json"], cwd=REPO, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["input"]["rows"] == 1000 and summary["input"]["malformed"] == 0
    assert summary["input"]["out_of_order"] == 0
    rows = list(csv.DictReader(est.open()))
    assert len(rows) > 400
    assert abs(float(rows[-1]["x_m"]) - 0.5) < 0.01 and abs(float(rows[-1]["yaw_rad"]) - 0.2) < 0.01


def test_export_of_a_missing_recorder_says_so(tmp_path, capsys):
    assert main(["export-log", "--recorder", str(tmp_path / "none.bin"), "--output", "-"]) == 2
    assert "no recorder file" in capsys.readouterr().err
