"""The robot link's start-up and `robot-check`'s checks (issue 9 §3).

The start-up cause of robot-check's spurious "missed 1, superseded 1": start() returned the first
IDLE state after the status read, unanswered and already several ms old; in IDLE the controller
waits up to one cycle for an answer before it sends the next state, so the caller's first
deadline (counted from when start() returned) could pass before the next state came, and the
first state was superseded. Now start()/open() return an IDLE state at most FRESH_IDLE_NS old,
and the caller answers it at once.
"""

from __future__ import annotations

import dataclasses
import json
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from medportd.cli.main import main
from medportd.cli.robot_check import probe_offset_rad
from medportd.config import Config
from medportd.devices import yrc_codec as codec
from medportd.devices.yrc import FRESH_IDLE_NS, YrcClient, YrcHealth
from medportd.devices.yrc_codec import RtMsgState
from medportd.hc10 import CYCLE_S
from medportd.sim.yrc_lockstep import YrcLockstep
from yrc_sim_program import SimProcess

REPO = Path(__file__).resolve().parent.parent


class SlowStatusServer:
    """A ROBOT_STATUS port that answers `delay_s` after the connection (a busy controller):
    the status read at start-up takes several controller cycles."""

    def __init__(self, delay_s: float):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.delay_s = delay_s
        self.conns = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        try:
            conn, _ = self.server.accept()
        except OSError:
            return
        self.conns.append(conn)
        time.sleep(self.delay_s)
        conn.sendall(codec.encode_robot_status(codec.RobotStatus(
            drives_powered=1, e_stopped=0, error_code=0, in_error=0, in_motion=0, mode=0,
            motion_possible=1, input_direct_in=0)))

    def close(self):
        for conn in self.conns:
            conn.close()
        self.server.close()


def test_start_returns_a_fresh_idle_state_and_answering_it_enters_run_at_once():
    """The controller runs as its own program (its own clock, no shared GIL); its ROBOT_STATUS
    answers 40 ms late, so ~10 IDLE states arrive during the status read."""
    config = Config()
    sim = SimProcess()
    status = SlowStatusServer(delay_s=10 * CYCLE_S)
    yrc = dataclasses.replace(config.devices.yrc, host="127.0.0.1", motion_port=sim.motion_port,
                              status_port=status.port, udp_port=sim.udp_port,
                              hello_delay_s=0.02)
    client = YrcClient(yrc, config.robot)
    try:
        seed = client.start()
        age_ns = client.clock.now_ns() - seed.rx_ns
        seed_seq = seed.seq
        client.command(seed.pos_set_rad.copy())
        assert client.status_available and seed.msg_state == RtMsgState.IDLE
        assert age_ns <= FRESH_IDLE_NS + 2_000_000
        assert client.counters.idle_unanswered >= 5     # the IDLE states of the status read
        select.select([client.fileno()], [], [], 0.5)
        sample = client.poll()
        # the controller took the answer inside the same IDLE cycle: the next state is the
        # first RUN state, one sequence on; nothing was left over, nothing superseded
        assert sample is not None and sample.msg_state == RtMsgState.RUN
        assert sample.seq == (seed_seq + 1) & 0xFF
        assert client.counters.superseded == 0 and client.counters.lost_states == 0
    finally:
        client.close()
        status.close()
        sim.stop()


@pytest.mark.parametrize("probe_rad", [0.01, 0.02, 0.05, 0.2, -0.05])
def test_the_probe_of_a_healthy_robot_is_not_reported_as_demo_mode(probe_rad):
    """robot-check's probe in lockstep (servo dead time 36 ms): the frozen-encoder clock starts
    when pos_set starts to move, not at the last encoder change seconds before."""
    with YrcLockstep() as link:
        first = link.start()
        hold = first.pos_set_rad.copy()
        target = hold.copy()
        for _ in range(250):                       # 1 s at rest: the encoder stands still
            link.tick(hold)
        for k in range(int(1.0 / CYCLE_S) + 50):
            target[5] = hold[5] + probe_offset_rad(k * CYCLE_S, probe_rad)
            link.tick(target)
        assert link.client.fault is None, link.client.link_health.name
        assert link.client.counters.guard_limited == 0     # the probe is within the caps


@pytest.mark.parametrize("probe_rad", [0.05, -0.05])
def test_the_probe_still_finds_demo_mode_within_half_a_second(probe_rad):
    with YrcLockstep(sim_overrides={"demo_mode": True},
                     yrc_overrides={"require_motion_possible": False}) as link:
        first = link.start()
        hold = first.pos_set_rad.copy()
        target = hold.copy()
        for _ in range(250):
            link.tick(hold)
        for k in range(int(0.5 / CYCLE_S)):
            target[5] = hold[5] + probe_offset_rad(k * CYCLE_S, probe_rad)
            link.tick(target)
            if link.client.fault is not None:
                break
        assert link.client.fault == YrcHealth.FEEDBACK_NOT_FOLLOWING


# ---- robot-check against the simulator program ----------------------------------------------

@pytest.fixture
def sim():
    s = SimProcess()
    yield s
    s.stop()


def test_status_port_0_says_demo_mode_was_not_checked(sim, capsys):
    main(["robot-check", *sim.args(status_port=0), "--seconds", "0.2", "--json",
          "--set", "devices.yrc.hello_delay_s=0.02"])
    report = json.loads(capsys.readouterr().out)
    assert report["demo_mode"] is None and report["demo_mode_checked_by"] == []
    main(["robot-check", *sim.args(status_port=0), "--seconds", "0.2",
          "--set", "devices.yrc.hello_delay_s=0.02"])
    assert "DEMO_MODE: NOT CHECKED" in capsys.readouterr().out


def test_first_sequence_is_the_first_idle_states(capsys):
    s = SimProcess("--initial-sequence", "201")
    try:
        main(["robot-check", *s.args(), "--seconds", "0.5", "--json",
              "--set", "devices.yrc.hello_delay_s=0.02"])
        report = json.loads(capsys.readouterr().out)
        assert report["first_sequence"] == 201 and report["states"] > 100
    finally:
        s.stop()


def test_a_wrong_udp_port_says_what_is_wrong_within_seconds(sim, capsys):
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    unused = probe.getsockname()[1]
    probe.close()
    started = time.monotonic()
    rc = main(["robot-check", *sim.args(udp_port=unused), "--seconds", "0.2",
               "--set", "devices.yrc.hello_delay_s=0.02"])
    err = capsys.readouterr().err
    assert rc == 2 and f"nothing listens on UDP port {unused}" in err
    assert "--udp-port" in err and time.monotonic() - started < 10


def test_a_report_names_the_check_that_failed():
    from medportd.cli.robot_check import failed_checks
    clean = {"interrupted": False, "missed": 0, "stall_cycles": 0, "run_out_cycles": 0,
             "host_stall_cycles": 0,
             "lost_states": 0, "states": 750, "late_states": 0, "late_allowed": 7,
             "late_max_us": 0.0, "host_late_us": {"max": 80.0},
             "sync_state_available": True, "in_sync": True, "out_of_sync_cycles": 0,
             "fault": None, "demo_mode": False}
    assert failed_checks(clean) == []
    assert failed_checks({**clean, "demo_mode": None}) == []     # not checked is not failed
    # a deadline of this host without a state is a figure: the controller's states are judged
    assert failed_checks({**clean, "missed": 2}) == []
    assert failed_checks({**clean, "lost_states": 2}) == [
        "lost states: 2 (gaps in the controller's sequence numbers)"]
    assert failed_checks({**clean, "fault": "FEEDBACK_NOT_FOLLOWING", "demo_mode": True}) == [
        "fault: FEEDBACK_NOT_FOLLOWING", "DEMO_MODE: the robot does not move"]
    assert failed_checks({**clean, "in_sync": False, "out_of_sync_cycles": 3}) == [
        "not in sync: 3 out-of-sync cycles"]
    assert failed_checks({**clean, "in_sync": False, "sync_state_available": False}) == []


def test_ctrl_c_prints_the_partial_report(sim):
    proc = subprocess.Popen(
        [sys.executable, "-m", "medportd", "robot-check", *sim.args(), "--seconds", "30",
         "--json", "--set", "devices.yrc.hello_delay_s=0.02"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started = proc.stderr.readline()               # the run has begun (after start-up)
    assert "RT mode started" in started, started
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    report = json.loads(out.strip().splitlines()[-1])
    assert proc.returncode == 1, err
    assert report["interrupted"] is True and report["states"] > 50
    assert report["failed_checks"][0].startswith("interrupted")
    assert report["stop_result"] == "SUCCESS"
