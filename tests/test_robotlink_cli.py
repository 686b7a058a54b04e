"""`medportd robot-check` and the simulator program, over loopback in real time (short runs:
the simulator runs as its own process with its own 4 ms clock)."""

from __future__ import annotations

import json
import select
import time

import pytest

from medportd.cli.main import main
from medportd.config import Config
from medportd.devices.yrc import YrcClient
from readme_contract import assert_documented
from yrc_sim_program import SimProcess



@pytest.fixture
def sim():
    s = SimProcess()
    yield s
    if s.proc.poll() is None:
        s.stop()


def test_robot_check_json_reports_the_link(sim, capsys):
    rc = main(["robot-check", *sim.args(), "--seconds", "1", "--json",
               "--set", "devices.yrc.hello_delay_s=0.02"])
    report = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)                          # 1 only if the shared machine made us late
    for key in ("states", "commands", "missed", "stall_cycles", "respond_us", "in_sync",
                "demo_mode", "lost_states", "fault", "stop_result", "counters", "late_states",
                "late_allowed", "late_at", "host_late_us", "state_interval_us", "realtime",
                "host_stall_cycles"):
        assert key in report
    assert set(report["respond_us"]) == {"p50", "p99", "p999", "max"}
    assert report["states"] > 100 and report["commands"] >= report["states"] - 3
    assert isinstance(report["in_sync"], bool) and report["demo_mode"] is False
    assert report["demo_mode_checked_by"] == ["robot_status"]
    assert report["stop_result"] == "SUCCESS" and report["counters"]["hellos"] == 1
    assert (rc == 0) == (report["lost_states"] == 0
                         and report["stall_cycles"] == report["host_stall_cycles"]
                         and report["late_states"] <= report["late_allowed"]
                         and report["in_sync"] and report["fault"] is None)
    assert report["arrival_timestamps"] == "kernel" and report["realtime"]
    assert_documented("medportd robot-check", report)
    summary = sim.stop()
    assert summary["hello_datagrams"] == "1"


def test_robot_check_refuses_demo_mode_with_the_reason(capsys):
    s = SimProcess("--demo-mode")
    try:
        rc = main(["robot-check", *s.args(), "--seconds", "0.2",
                   "--set", "devices.yrc.hello_delay_s=0.02"])
        err = capsys.readouterr().err
        assert rc == 2 and "motion_possible = 0" in err and "REMOTE" in err
    finally:
        s.stop()


def test_robot_check_probe_detects_demo_mode_without_the_status_port(capsys):
    s = SimProcess("--demo-mode")
    try:
        rc = main(["robot-check", *s.args(), "--status-port", "0", "--seconds", "0.1",
                   "--probe-rad", "0.05", "--json", "--set", "devices.yrc.hello_delay_s=0.02"])
        report = json.loads(capsys.readouterr().out)
        assert rc == 1 and report["demo_mode"] is True
        assert report["fault"] == "FEEDBACK_NOT_FOLLOWING"
        assert report["demo_mode_checked_by"] == ["probe"]
    finally:
        s.stop()


def test_client_streams_in_real_time_paced_by_the_state_packets(sim):
    import dataclasses
    config = Config()
    yrc = dataclasses.replace(config.devices.yrc, host="127.0.0.1",
                              motion_port=sim.motion_port, status_port=sim.status_port,
                              udp_port=sim.udp_port, hello_delay_s=0.02)
    client = YrcClient(yrc, config.robot)
    first = client.start()
    hold = first.pos_set_rad.copy()
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        select.select([client.fileno()], [], [], 0.006)
        if client.poll() is not None:
            client.command(hold)
    client.close()
    c = client.counters
    assert c.states > 60 and c.commands > 60 and c.hellos == 1
    assert c.bad_source == c.bad_length == c.malformed == 0
    assert client.stop_result is not None and client.stop_result.name == "SUCCESS"
    summary = sim.stop()
    assert summary["hello_datagrams"] == "1"
    # the hello plus every command, but perhaps the last one (the task may exit before it)
    assert c.commands <= int(summary["datagrams_received"]) <= c.commands + 1
