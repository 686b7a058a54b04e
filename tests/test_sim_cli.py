"""`medportd sim` end to end with the daemon's own Station: the same JSON for the same seed, the
--log agreeing with --json, the readable report, and the figures in the README's terms.

The runs are short: the aircraft's approach is cut to 2 s so that the catch comes early."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIG_PATH, REPO
from readme_contract import assert_documented

SHORT = ["--set", "sim.aircraft.approach_duration_s=2.0"]
FAST = [sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH), "sim", "--fast",
        "--seconds", "5"] + SHORT


def _run(argv, **kwargs):
    done = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=300, **kwargs)
    assert done.returncode == 0, done.stderr
    return done


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    log = tmp / "run.csv"
    done = _run(FAST + ["--seed", "1", "--json", "--log", str(log)])
    return json.loads(done.stdout), log


def test_the_same_seed_gives_the_same_json(logged_run):
    first, _ = logged_run
    second = json.loads(_run(FAST + ["--seed", "1", "--json"]).stdout)
    assert first == second
    other = json.loads(_run(FAST + ["--seed", "2", "--json"]).stdout)
    assert other != first


def test_json_has_the_fields_of_the_issue(logged_run):
    report, _ = logged_run
    for key in ("outcome", "abort_reason", "catch_time_s", "max_force_n", "tracking_error_mm",
                "yaw_error_deg", "lag_ms", "tick", "gc_collections"):
        assert key in report, key
    assert report["outcome"] in ("caught", "missed", "aborted", "timeout")
    assert set(report["tick"]) == {"compute_us", "wake_us", "overruns"}
    assert report["mode"] == "fast" and report["seed"] == 1
    assert report["ticks"] == pytest.approx(5.0 * 250, abs=2)
    assert_documented("medportd sim", report, ("tracking_error_mm", "tick", "force_n"))


def test_the_log_has_the_issue_columns_one_row_per_tick(logged_run):
    report, log = logged_run
    with open(log, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    assert header == [
        "t_s", "phase", "ac_x_m", "ac_y_m", "ac_z_m", "ac_roll_rad", "ac_pitch_rad",
        "ac_yaw_rad", *[f"q{j}_rad" for j in range(1, 7)], "tcp_x_m", "tcp_y_m", "tcp_z_m",
        "tcp_yaw_rad", *[f"q{j}_cmd_rad" for j in range(1, 7)], "jaw_position", "f_t",
        "est_x_m", "est_y_m", "est_z_m"]
    assert len(rows) == report["ticks"]
    phases = {r[1] for r in rows}
    assert "DISARMED" in phases and "ARMED" in phases, phases
    t = np.array([float(r[0]) for r in rows])
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(5.0, abs=0.01)
    # the estimate follows the true aircraft once the filter has settled (catch point = origin)
    est = np.array([[float(r[k]) for k in (26, 27, 28)] for r in rows[100:]])
    ac = np.array([[float(r[k]) for k in (2, 3, 4)] for r in rows[100:]])
    assert np.percentile(np.linalg.norm(est - ac, axis=1), 50) < 0.01


def test_readable_report_says_what_happened(tmp_path):
    done = _run(FAST + ["--seed", "1", "--plot", str(tmp_path / "fig.png")])
    text = done.stdout
    assert text.startswith("medportd sim: seed 1, scenario paper, method predictive, fast")
    assert "  outcome " in text and "  phases " in text and "speed " in text
    assert (tmp_path / "fig.png").stat().st_size > 10_000
