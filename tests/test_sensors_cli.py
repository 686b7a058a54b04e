"""`medportd qtm-dump` and `medportd imu-dump`: the --json contract, exit codes, and the
simulators' `python -m` entry points end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np

from medportd.cli.main import main
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmFaults, QtmServer
from medportd.sim.truth import StillAircraft

from conftest import CONFIG_PATH, REPO
from readme_contract import assert_documented

QTM_FIELDS = {"frame", "timestamp_us", "rx_ns", "tracked", "position_m", "rotation", "residual_mm"}
QTM_SUMMARY = {"datagrams", "frames", "nan_frames", "drops", "duplicates", "late", "backwards",
               "resets", "rejected", "last_reject", "foreign", "no_more_data", "events",
               "last_event", "restreams", "tcp_errors", "link_losses", "qtm_shutdowns",
               "reconnects", "connect_failures", "printed", "state", "body", "body_index",
               "frequency_hz", "protocol_version", "udp_port", "timed_out"}
IMU_FIELDS = {"seq", "timestamp_us", "rx_ns", "gyro_radps", "accel_mps2", "status",
              "samples_in_poll"}
IMU_SUMMARY = {"bytes", "frames", "samples", "crc_errors", "resyncs", "garbage_bytes", "seq_gaps",
               "duplicates", "seq_resets", "flagged", "samples_since_last_poll", "port_lost",
               "reopens", "reopen_failures", "printed", "skipped_at_start", "port", "lost", "error",
               "timed_out"}


def lines(capsys):
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_qtm_dump_json_lines_and_summary(capsys):
    truth = StillAircraft(position_m=np.array([0.5, 0.1, 1.2]), euler_rad=np.array([0, 0, 0.5]))
    with QtmServer(truth, port=0, bodies=("wand", "aircraft")) as server:
        status = main(["--config", str(CONFIG_PATH), "qtm-dump", "--port", str(server.port),
                       "--body", "wand", "--frames", "4", "--json"])
    records = lines(capsys)
    assert status == 0 and len(records) == 5
    *poses, summary = records
    for pose in poses:
        assert set(pose) == QTM_FIELDS and pose["tracked"]
        assert np.allclose(pose["position_m"], [0.5, 0.1, 1.2], atol=0.03)
        rotation = np.array(pose["rotation"])                       # row-major
        assert abs(rotation[0][1] + math.sin(0.5)) < 1e-3 and abs(rotation[1][0] - math.sin(0.5)) < 1e-3
    frames = [p["frame"] for p in poses]
    assert frames == sorted(frames)
    assert set(summary) == {"summary"} and set(summary["summary"]) == QTM_SUMMARY
    assert summary["summary"]["printed"] == 4 and summary["summary"]["body_index"] == 0
    assert summary["summary"]["frames"] >= 4 and summary["summary"]["state"] == "STREAMING"
    assert_documented("medportd qtm-dump", poses[0])
    assert_documented("medportd qtm-dump", summary["summary"])


def test_qtm_dump_prints_null_for_an_untracked_body(capsys):
    with QtmServer(port=0, faults=QtmFaults(gaps=[(0.0, 1e9)])) as server:
        assert main(["--config", str(CONFIG_PATH), "qtm-dump", "--port", str(server.port),
                     "--frames", "2", "--json"]) == 0
    *poses, summary = lines(capsys)
    assert all(p["position_m"] is None and p["rotation"] is None and p["residual_mm"] is None
               and p["tracked"] is False for p in poses)
    assert summary["summary"]["nan_frames"] == summary["summary"]["frames"] >= 2


def test_qtm_dump_times_out_with_status_1_when_qtm_is_not_measuring(capsys):
    with QtmServer(port=0) as server:
        server.set_measuring(False)
        status = main(["--config", str(CONFIG_PATH), "qtm-dump", "--port", str(server.port),
                       "--frames", "2", "--timeout", "0.3", "--json"])
    (summary,) = lines(capsys)
    assert status == 1 and summary["summary"]["timed_out"] is True
    assert summary["summary"]["no_more_data"] >= 1


def test_qtm_dump_unknown_body_is_status_2_naming_the_key(capsys):
    with QtmServer(port=0) as server:
        status = main(["--config", str(CONFIG_PATH), "qtm-dump", "--port", str(server.port),
                       "--body", "drone", "--json"])
    assert status == 2 and "devices.qtm.body" in capsys.readouterr().err


def test_imu_dump_json_lines_and_summary(capsys):
    with ImuModem(seed=3) as modem:
        status = main(["--config", str(CONFIG_PATH), "imu-dump", "--port", modem.url,
                       "--frames", "5", "--json"])
    records = lines(capsys)
    assert status == 0 and len(records) == 6
    *samples, summary = records
    for sample in samples:
        assert set(sample) == IMU_FIELDS and sample["status"] == 0
        assert abs(sample["accel_mps2"][2] - 9.80665) < 0.2 and len(sample["gyro_radps"]) == 3
    seqs = [s["seq"] for s in samples]
    assert seqs == sorted(seqs)
    assert set(summary["summary"]) == IMU_SUMMARY and summary["summary"]["printed"] == 5
    assert_documented("medportd imu-dump", samples[0])
    assert_documented("medportd imu-dump", summary["summary"])


def test_imu_dump_unopenable_port_is_status_2(capsys, tmp_path):
    status = main(["--config", str(CONFIG_PATH), "imu-dump", "--port", str(tmp_path / "none")])
    assert status == 2 and "devices.imu.port" in capsys.readouterr().err


def _spawn(module, *args):
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_simulator_entry_points_serve_the_dump_tools_in_real_time():
    qtm = _spawn("medportd.sim.qtm_server", "--port", "0", "--seconds", "30", "--seed", "4")
    imu = _spawn("medportd.sim.imu_modem", "--seconds", "30", "--seed", "4")
    try:
        port = qtm.stderr.readline().split("listening on ")[1].split(",")[0].rsplit(":", 1)[1]
        url = imu.stdout.readline().strip()
        qtm_dump = subprocess.run([sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH),
                                   "qtm-dump", "--port", port, "--frames", "3", "--json"],
                                  cwd=REPO, capture_output=True, text=True, timeout=60)
        imu_dump = subprocess.run([sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH),
                                   "imu-dump", "--port", url, "--frames", "3", "--json"],
                                  cwd=REPO, capture_output=True, text=True, timeout=60)
    finally:
        for process in (qtm, imu):
            process.terminate()
            process.wait(timeout=10)
    assert qtm_dump.returncode == 0, qtm_dump.stderr
    assert imu_dump.returncode == 0, imu_dump.stderr
    qtm_records = [json.loads(line) for line in qtm_dump.stdout.splitlines()]
    imu_records = [json.loads(line) for line in imu_dump.stdout.splitlines()]
    assert len(qtm_records) == 4 and qtm_records[-1]["summary"]["printed"] == 3
    assert len(imu_records) == 4 and imu_records[-1]["summary"]["printed"] == 3
    assert all(r["tracked"] for r in qtm_records[:-1])
