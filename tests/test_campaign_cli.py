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
    (["--runs", "0"], "--runs must be at least 1, got 0"),
    (["--runs", "3", "--jobs", "-1"], "--jobs must be at least 1, got -1"),
    (["--runs", "3", "--jobs", "0"], "--jobs must be at least 1, got 0"),
    (["--runs", "3", "--seconds", "0"], "--seconds must be a positive number"),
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
