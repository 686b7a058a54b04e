"""`medportd campaign`: bad arguments are one clear line and exit 2, never a traceback."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from conftest import CONFIG_PATH, REPO


def _unused_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def campaign(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH),
                           "campaign", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize(("args", "message"), [
    (["--runs", "0"], "argument --runs: must be a whole number >= 1, got '0'"),
    (["--runs", "many"], "argument --runs: must be a whole number >= 1, got 'many'"),
    (["--runs", "3", "--jobs", "-1"], "argument --jobs: must be a whole number >= 1, got '-1'"),
    (["--runs", "3", "--jobs", "0"], "argument --jobs: must be a whole number >= 1, got '0'"),
    (["--runs", "3", "--seconds", "0"], "argument --seconds: must be a number > 0, got '0'"),
    (["--runs", "3", "--seed", "-2"], "argument --seed: must be a whole number >= 0, got '-2'"),
    (["--runs", "3", "--scenario", "windy"],
     "--scenario windy: unknown scenario (known: calm, paper, rated, tracking-gaps, imu-loss, "
     "robot-stall"),
    (["--runs", "3", "--set", "sim.aircraft.wind_mps=99"],
     "--set sim.aircraft.wind_mps=99: sim.aircraft.wind_mps: must be 0..15, got 99"),
    (["--runs", "2", "--scheduler", "tcp://127.0.0.1:{port}", "--connect-timeout", "1"],
     "--scheduler tcp://127.0.0.1:{port}: cannot reach the Dask scheduler"),
])
def test_bad_arguments_are_one_line_and_exit_2(args, message):
    port = _unused_port()
    result = campaign(*(a.format(port=port) for a in args))
    assert result.returncode == 2, result.stderr
    assert result.stderr.count("\n") == 1, result.stderr
    assert message.format(port=port) in result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""


def test_the_readable_report_shows_every_figure_of_the_aggregate():
    from medportd.cli.campaign import format_report
    from medportd.sim import campaign as campaign_module
    from test_campaign import FakeRun

    records = {seed: campaign_module.slim(FakeRun()(seed)) for seed in range(1, 41)}
    summary = campaign_module.summarize(records)
    text = format_report(summary, campaign_module.details(records))
    lo, hi = summary["success_ci95"]
    assert f"caught   {summary['caught']:6d}" in text
    assert f"95 % Wilson interval {100 * lo:.1f} ... {100 * hi:.1f} %" in text
    for reason, count in summary["abort_reasons"].items():
        assert f"{count:6d}  {reason}" in text
    assert f"{summary['tracking_error_mm']['y']['p99']:11.1f}" in text
    assert "not caught: seeds " + ", ".join(map(str, summary["seeds"][:20])) in text
