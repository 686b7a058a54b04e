"""`medportctl latency`: the report's figures and its --json contract."""

from __future__ import annotations

import json

import numpy as np
import pytest

from medportd.cli.ctl import main as ctl
from medportd.rt.recorder import Field, Recorder
from readme_contract import assert_documented

PERIOD = 4_000_000


@pytest.fixture
def recorder_file(tmp_path):
    rec = Recorder(tmp_path / "r.bin", 2000, PERIOD)
    rng = np.random.default_rng(7)
    overruns = 0
    for tick in range(1000):
        rec.clear_scratch()
        rec.scratch_i[Field.tick] = tick
        rec.scratch_i[Field.scheduled_ns] = tick * PERIOD
        rec.scratch_i[Field.wake_ns] = tick * PERIOD + 10_000 + tick   # 10.000 .. 10.999 us
        rec.scratch_i[Field.read_ns] = 1_000
        rec.scratch_i[Field.update_ns] = 2_000 + int(rng.integers(0, 10))
        rec.scratch_i[Field.write_ns] = 3_000
        if tick == 500:
            overruns = 3
        rec.scratch_i[Field.overruns] = overruns
        rec.commit()
    rec.close()
    return tmp_path / "r.bin"


def test_latency_json_has_the_contract_fields(recorder_file, capsys):
    assert ctl(["latency", "--json", "--recorder", str(recorder_file)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ticks"] == 1000 and report["overruns"] == 3
    assert report["period_us"] == 4000.0
    shape = {"min", "mean", "p50", "p99", "p999", "max"}
    assert set(report["wake_us"]) == shape and set(report["compute_us"]) == shape
    assert set(report["phases_us"]) == {"read", "update", "write"}
    for phase in report["phases_us"].values():
        assert set(phase) == shape
    assert report["wake_us"]["min"] == pytest.approx(10.0)
    assert report["wake_us"]["max"] == pytest.approx(10.999)
    assert report["wake_us"]["p50"] == pytest.approx(10.4995, abs=1e-3)
    assert report["phases_us"]["read"]["max"] == pytest.approx(1.0)
    assert 6.0 <= report["compute_us"]["min"] <= report["compute_us"]["max"] < 6.01
    assert sum(b["count"] for b in report["wake_histogram_us"]) == 1000
    assert_documented("medportctl latency", report,
                      ("phases_us", "wake_histogram_us", "sensor_age_us"))


def test_latency_text_report_and_last_window(recorder_file, capsys):
    assert ctl(["latency", "--recorder", str(recorder_file), "--last", "1"]) == 0
    text = capsys.readouterr().out
    assert "ticks 250" in text and "wake" in text and "histogram" in text


def test_latency_plot(recorder_file, tmp_path, capsys):
    out = tmp_path / "lat.png"
    assert ctl(["latency", "--recorder", str(recorder_file), "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_latency_without_a_recorder_file_says_so(tmp_path, capsys):
    assert ctl(["latency", "--recorder", str(tmp_path / "none.bin")]) == 2
    assert "no recorder file" in capsys.readouterr().err


def test_latency_of_a_running_daemon(daemon, capsys):
    import time
    d = daemon()
    time.sleep(0.5)
    assert ctl(["latency", "--json", "--recorder", str(d.recorder)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ticks"] >= 50 and report["wake_us"]["min"] >= 0
