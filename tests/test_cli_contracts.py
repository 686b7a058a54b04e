"""Command-line contracts a new user runs into: numbers as the tools print them, --set
anywhere, one rotation shape, medportctl for people and for machines, the default-config notice
where it matters, progress, and the dumps saying what their link does."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from medportd.cli.ctl import main as ctl
from medportd.cli.main import main
from medportd.config import DEFAULT_CONFIG_PATH

from conftest import CAN_REALTIME, CONFIG_PATH, REPO


def run_json(capsys, *argv):
    code = main(["--config", str(CONFIG_PATH), *argv])
    return code, json.loads(capsys.readouterr().out)


# ---- kinematics: numbers in any notation, --set after the subcommand, one rotation shape -----

def test_fk_and_ik_take_negative_numbers_in_exponent_notation(capsys):
    code, pose = run_json(capsys, "kinematics", "fk", "0", "0", "0", "0", "1.2", "-1e-09",
                          "--json")
    assert code == 0 and pose["q_rad"][5] == -1e-09
    code, solved = run_json(capsys, "kinematics", "ik", "0.6", "-1e-3", "1.5", "-2E-2", "--json")
    assert code == 0 and solved["target_m"][1] == -1e-3 and solved["yaw_rad"] == -0.02


def test_ik_output_feeds_fk_whatever_the_notation(capsys):
    code, solved = run_json(capsys, "kinematics", "ik", "0.6", "0.0", "1.5", "0.0", "--json")
    assert code == 0
    q = [f"{v:.17e}" for v in solved["q_rad"]]        # every joint in exponent notation
    assert any(v.startswith("-") for v in q)
    code, pose = run_json(capsys, "kinematics", "fk", *q, "--json")
    assert code == 0 and pose["q_rad"] == solved["q_rad"]
    assert np.allclose(pose["position_m"], [0.6, 0.0, 1.5], atol=1e-6)


def test_set_after_fk_and_ik_applies(capsys):
    code, moved = run_json(capsys, "kinematics", "fk", "0", "0", "0", "0", "0", "0", "--json",
                           "--set", "frames.station_from_base.xyz_m=[0, 0, 1.75]")
    code0, base = run_json(capsys, "kinematics", "fk", "0", "0", "0", "0", "0", "0", "--json")
    assert code == code0 == 0
    assert moved["position_m"][2] == pytest.approx(base["position_m"][2] + 1.0)
    assert main(["--config", str(CONFIG_PATH), "kinematics", "ik", "0.6", "0", "1.5", "0",
                 "--set", "rt.priority=120"]) == 2
    assert "rt.priority: must be 1..98" in capsys.readouterr().err


def test_rotation_is_a_nested_3x3_list_in_every_json_contract(capsys):
    from medportd.sim.qtm_server import QtmServer
    code, pose = run_json(capsys, "kinematics", "fk", "0.1", "0.2", "0.3", "0.4", "0.5", "0.6",
                          "--json")
    assert code == 0 and np.array(pose["rotation"]).shape == (3, 3)
    with QtmServer(port=0) as server:
        assert main(["--config", str(CONFIG_PATH), "qtm-dump", "--port", str(server.port),
                     "--frames", "1", "--json"]) == 0
    first = json.loads(capsys.readouterr().out.splitlines()[0])
    assert np.array(first["rotation"]).shape == (3, 3)


# ---- medportctl ---------------------------------------------------------------------------

def test_status_json_without_a_daemon_prints_a_json_error(tmp_path, capsys):
    assert ctl(["status", "--json", "--socket", str(tmp_path / "none.sock")]) == 2
    out, err = capsys.readouterr()
    reply = json.loads(out)
    assert reply["ok"] is False and reply["cmd"] == "status"
    assert "no answer from the daemon" in reply["error"] and str(tmp_path) in reply["error"]
    assert len(err.strip().splitlines()) == 1


def test_status_text_is_for_people():
    from medportd.cli.ctl import format_status
    reply = {"ok": True, "cmd": "status", "state": "disarmed", "realtime": False,
             "devices": {"qtm": {"health": "OK", "age_s": 0.004}, "imu": {"health": "DOWN",
                                                                         "age_s": None}},
             "dumps": ["/a/flight-1.bin", "/a/flight-2.bin"], "uptime_s": 12.345678912,
             "dump_counts": {"written": 2, "failed": 0, "skipped": 1}}
    text = format_status(reply)
    assert "{" not in text and "True" not in text and "False" not in text and "None" not in text
    lines = text.splitlines()
    assert any(line.split() == ["realtime", "no"] for line in lines)
    assert "  qtm  health OK, age_s 0.004" in lines and "  imu  health DOWN, age_s -" in lines
    assert any(line.split() == ["/a/flight-2.bin"] for line in lines)
    assert any(line.split() == ["uptime_s", "12.3457"] for line in lines)
    assert any(line.split() == ["dump_counts", "written", "2,", "failed", "0,", "skipped", "1"]
               for line in lines)


def test_status_text_of_a_running_daemon_has_no_python_literals(daemon, capsys):
    d = daemon()
    assert ctl(["status", "--socket", str(d.socket)]) == 0
    text = capsys.readouterr().out
    assert "state" in text and "True" not in text and "False" not in text and "{" not in text


def test_a_second_daemon_on_a_busy_socket_is_told_another_daemon_listens(daemon, tmp_path):
    first = daemon()
    other = tmp_path / "other"
    args = [sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH), "--no-devices",
            "--seconds", "5", "--set", f"control.socket={first.socket}",
            "--set", f"recorder.path={other / 'recorder.bin'}",
            "--set", f"recorder.dump_dir={other / 'flights'}"]
    if not CAN_REALTIME:
        args.append("--no-rt")
    done = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert f"another medportd is already listening on {first.socket}" in done.stderr
    assert "somewhere writable" not in done.stderr
    assert first.status()["ok"] is True


def test_development_config_serves_medportd_and_medportctl_alike(tmp_path):
    """The development config copied elsewhere: both programs, started from different
    directories, meet at the same files."""
    (tmp_path / "etc").mkdir()
    dev = tmp_path / "etc" / "medport-dev.yaml"
    dev.write_text((REPO / "etc" / "medport-dev.yaml").read_text())
    daemon = subprocess.Popen([sys.executable, "-m", "medportd", "--config", str(dev),
                               "--no-rt", "--no-devices", "--seconds", "30"], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        sock = tmp_path / ".dev" / "control.sock"
        deadline = time.monotonic() + 20
        while not sock.exists() and daemon.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        status = subprocess.run([sys.executable, "-m", "medportd.cli.ctl", "status", "--json",
                                 "--config", str(dev)], cwd=tmp_path, env=env,
                                capture_output=True, text=True, timeout=30)
        assert status.returncode == 0, status.stderr
        assert json.loads(status.stdout)["recorder"] == str(tmp_path / ".dev" / "recorder.bin")
    finally:
        daemon.send_signal(signal.SIGTERM)
        daemon.communicate(timeout=20)
    assert daemon.returncode == 0
    latency = subprocess.run([sys.executable, "-m", "medportd.cli.ctl", "latency", "--json",
                              "--config", str(dev)], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=30)
    assert latency.returncode == 0 and json.loads(latency.stdout)["ticks"] > 0


# ---- the default-config notice: where it matters, once -------------------------------------

needs_no_etc_config = pytest.mark.skipif(DEFAULT_CONFIG_PATH.exists(),
                                         reason=f"{DEFAULT_CONFIG_PATH} exists on this machine")


@needs_no_etc_config
def test_tools_do_not_repeat_the_default_config_notice(capsys):
    assert main(["kinematics", "fk", "0", "0", "0", "0", "0", "0"]) == 0
    assert capsys.readouterr().err == ""
    assert ctl(["latency", "--recorder", "/nonexist/recorder.bin"]) == 2
    assert "packaged default" not in capsys.readouterr().err      # the recorder was given


@needs_no_etc_config
def test_medportctl_says_the_packaged_default_only_when_its_socket_is_not_found(capsys):
    assert ctl(["status", "--timeout", "0.5"]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert "no answer from the daemon" in line and line.count("packaged default") == 1


@needs_no_etc_config
def test_the_daemon_says_it_runs_on_the_packaged_default_once(tmp_path):
    done = subprocess.run([sys.executable, "-m", "medportd", "--no-rt", "--no-devices",
                           "--seconds", "0.3", "--set", f"control.socket={tmp_path / 'c.sock'}",
                           "--set", f"recorder.path={tmp_path / 'r.bin'}",
                           "--set", f"recorder.dump_dir={tmp_path / 'f'}"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stderr.count("not found; using the packaged default") == 1


# ---- progress and link reports ------------------------------------------------------------

def test_taskspace_reports_progress_on_stderr_when_asked(capsys):
    assert main(["--config", str(CONFIG_PATH), "taskspace", "--step", "0.2", "--progress",
                 "--json"]) == 0
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert json.loads(out)["points"] == 72
    assert len(lines) == 6 and lines[-1].startswith("taskspace: 72/72 points (100 %)")
    assert main(["--config", str(CONFIG_PATH), "taskspace", "--step", "0.2", "--json"]) == 0
    assert capsys.readouterr().err == ""          # not a terminal, not asked: quiet


class StderrLines:
    """A child's stderr read line by line with a deadline (raw reads: no buffered text that a
    select() on the descriptor would not see)."""

    def __init__(self, process):
        self.fd = process.stderr.fileno()
        self.pending = b""
        self.seen: list[str] = []

    def until(self, text: str, timeout_s: float = 20.0) -> list[str]:
        import select
        deadline = time.monotonic() + timeout_s
        matched = []
        while time.monotonic() < deadline:
            while b"\n" in self.pending:
                line, self.pending = self.pending.split(b"\n", 1)
                self.seen.append(line.decode())
                if text in self.seen[-1]:
                    matched.append(self.seen[-1])
                    return matched
            ready, _, _ = select.select([self.fd], [], [], 0.1)
            if ready:
                chunk = os.read(self.fd, 4096)
                if not chunk:
                    break
                self.pending += chunk
        raise AssertionError(f"{text!r} not on stderr; saw {self.seen}")


def _stop(process) -> None:
    """Ctrl-C, then (should it not end within 20 s) kill: these tests are about the link
    messages, and a hung child must not hang the suite."""
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=20)


def _wait_for(condition, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.02)


def test_qtm_dump_says_when_the_link_drops_and_comes_back():
    from medportd.sim.qtm_server import QtmServer
    with QtmServer(port=0) as server:
        dump = subprocess.Popen([sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH),
                                 "--set", "devices.qtm.reconnect_interval_s=0.05", "qtm-dump",
                                 "--port", str(server.port), "--frames", "0", "--timeout", "30"],
                                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            stderr = StderrLines(dump)
            _wait_for(lambda: server.streaming_count >= 1)
            server.drop_clients()
            lost = stderr.until("qtm-dump: link lost")
            back = stderr.until("qtm-dump: link back")
        finally:
            _stop(dump)
    assert lost and back and len(stderr.seen) == 2, stderr.seen


def test_imu_dump_says_when_the_port_vanishes_and_is_back(tmp_path):
    from medportd.sim.imu_modem import ImuModem
    link = tmp_path / "imu"
    out = tmp_path / "samples.txt"
    with ImuModem(seed=2, link_path=str(link)) as modem, open(out, "w") as sink:
        dump = subprocess.Popen([sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH),
                                 "--set", "devices.imu.reopen_interval_s=0.05", "imu-dump",
                                 "--port", str(link), "--frames", "0", "--timeout", "30"],
                                cwd=REPO, stdout=sink, stderr=subprocess.PIPE)
        try:
            stderr = StderrLines(dump)
            _wait_for(lambda: out.stat().st_size > 0)           # streaming
            modem.unplug()
            lost = stderr.until("imu-dump: link lost")
            modem.replug()
            back = stderr.until("imu-dump: link back")
        finally:
            _stop(dump)
    assert lost and back and len(stderr.seen) == 2, stderr.seen


def test_imu_dump_starts_with_current_samples_not_the_backlog(capsys):
    from medportd.sim.imu_modem import ImuModem
    with ImuModem(seed=5) as modem:
        time.sleep(1.5)          # nobody reads: ~375 frames queue up (more than one read takes)
        queued_before_start = modem.counters.frames_written       # seq k is frame k
        assert main(["--config", str(CONFIG_PATH), "imu-dump", "--port", modem.url,
                     "--frames", "3", "--json"]) == 0
    *samples, summary = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert queued_before_start > 200
    assert all(s["seq"] > queued_before_start for s in samples), (queued_before_start, samples)
    assert summary["summary"]["skipped_at_start"] >= 0
