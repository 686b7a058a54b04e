"""The bench run of the README, as an operator does it: the daemon with every device against the
four device simulators started as separate programs (QTM server, IMU modem on a pty, the
controller, the gripper on a pty), driven with medportctl. Real time, subprocesses, bounded
waits (--no-rt unless root). ~40 s."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from conftest import CAN_REALTIME, REPO

BENCH_CONFIG = REPO / "etc" / "medport-bench.yaml"


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fifo_below_the_daemon() -> None:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(40))


def wait_for(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = predicate()
        if last:
            return last
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class Bench:
    def __init__(self, tmp_path):
        self.tmp = tmp_path
        self.qtm_port = _free_tcp_port()
        self.motion_port, self.status_port = _free_tcp_port(), _free_tcp_port()
        self.udp_port = _free_udp_port()
        self.imu_link = tmp_path / "imu"
        self.gripper_link = tmp_path / "gripper"
        self.socket = tmp_path / "control.sock"
        self.sets = [
            f"devices.qtm.port={self.qtm_port}", f"sim.qtm.port={self.qtm_port}",
            f"devices.imu.port={self.imu_link}", f"sim.imu.link_path={self.imu_link}",
            f"devices.gripper.port={self.gripper_link}",
            f"devices.yrc.motion_port={self.motion_port}",
            f"devices.yrc.status_port={self.status_port}", f"devices.yrc.udp_port={self.udp_port}",
            "devices.yrc.restart_delay_s=0.3", "devices.yrc.restart_interval_s=0.5",
            f"control.socket={self.socket}", f"recorder.path={tmp_path / 'recorder.bin'}",
            f"recorder.dump_dir={tmp_path / 'flights'}",
            # stay in SYNC (phase 1): a still aircraft, and no fuselage between the jaws
            "catch.f_t_hold_ticks=100000",
            # a shared test machine stalls processes for 100 ms and more (other suites' RT
            # daemons on the same CPU): losses are what the test makes, not what it suffers
            "devices.yrc.link_timeout_s=0.4", "devices.gripper.feedback_timeout_s=0.6",
            "devices.qtm.stale_s=0.3", "devices.imu.stale_s=0.3",
        ]
        self.procs: dict[str, subprocess.Popen] = {}

    def _spawn(self, name: str, args: list[str]) -> subprocess.Popen:
        cmd = [sys.executable, *args, "--config", str(BENCH_CONFIG)]
        for item in self.sets:
            cmd += ["--set", item]
        log = open(self.tmp / f"{name}.log", "ab")
        # On the bench the controller, QTM and the modem are other machines: here they share
        # this one, so where allowed they run SCHED_FIFO (below the daemon's priority) and a
        # busy machine does not starve them into a lost link.
        preexec = _fifo_below_the_daemon if CAN_REALTIME and name != "daemon" else None
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                                preexec_fn=preexec)
        self.procs[name] = proc
        return proc

    def start_qtm(self):
        self._spawn("qtm", ["-m", "medportd.sim.qtm_server", "--port", str(self.qtm_port),
                            "--position", "0.6", "0.0", "1.55"])

    def start_imu(self):
        self._spawn("imu", ["-m", "medportd.sim.imu_modem", "--link", str(self.imu_link)])

    def start_robot(self):
        self._spawn("robot", ["-m", "medportd.sim.yrc_controller",
                              "--motion-port", str(self.motion_port),
                              "--status-port", str(self.status_port),
                              "--udp-port", str(self.udp_port)])

    def start_gripper(self):
        self._spawn("gripper", ["-m", "medportd.sim.gripper", "--link", str(self.gripper_link)])

    def start_daemon(self):
        args = ["-m", "medportd"]
        if not CAN_REALTIME:
            args.append("--no-rt")
        self._spawn("daemon", args)

    def kill(self, name: str) -> None:
        proc = self.procs.pop(name)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)

    def ctl(self, command: str) -> dict:
        out = subprocess.run([sys.executable, "-m", "medportd.cli.ctl", command, "--json",
                              "--socket", str(self.socket), "--timeout", "5"],
                             cwd=REPO, capture_output=True, text=True, timeout=30)
        return json.loads(out.stdout)

    def status(self) -> dict:
        return self.ctl("status") if self.socket.exists() else {}

    def close(self) -> None:
        daemon = self.procs.pop("daemon", None)
        if daemon is not None and daemon.poll() is None:
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(timeout=15)
            except subprocess.TimeoutExpired:
                daemon.kill()
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")


@pytest.fixture
def bench(tmp_path):
    b = Bench(tmp_path)
    yield b
    b.close()


def _arm(bench, timeout_s: float, what: str) -> dict:
    """Arm as an operator does on a loaded machine: again while an input is briefly stale."""
    replies = []

    def accepted():
        reply = bench.ctl("arm")
        replies.append(reply)
        return reply["ok"]
    try:
        wait_for(accepted, timeout_s, what)
    except AssertionError:
        raise AssertionError(f"{what}: {replies[-3:]}") from None
    return replies[-1]


def _devices_ok(status: dict) -> bool:
    devices = status.get("devices") or {}
    return bool(devices) and all(d["health"] == "ok" for d in devices.values())


def test_the_daemon_on_the_bench_arms_follows_aborts_and_survives_every_simulator(bench):
    bench.start_imu()
    bench.start_robot()
    bench.start_gripper()
    wait_for(lambda: bench.imu_link.exists() and bench.gripper_link.exists(), 15, "the ptys")
    bench.start_daemon()              # QTM is not there yet: the daemon starts anyway
    wait_for(lambda: bench.socket.exists(), 30, "the daemon's control socket")
    # arm is refused with a reason until every input is fresh ...
    first = bench.ctl("arm")
    assert first["ok"] is False and first["error"].startswith("refused: qtm down"), first
    assert bench.status()["devices"]["qtm"]["health"] == "down"
    bench.start_qtm()
    wait_for(lambda: bench.status().get("armable"), 20, "every input fresh")
    status = bench.status()
    assert _devices_ok(status), status["devices"]
    # ... then accepted; the arm goes to P_T0 and follows the aircraft (SYNC)
    _arm(bench, 10, "arm accepted")
    wait_for(lambda: bench.status().get("phase") == "sync", 10, "SYNC")
    time.sleep(1.0)
    status = bench.status()
    assert status["phase"] == "sync", status
    assert status["tracking_error_mm"] is not None and status["tracking_error_mm"] < 20, status
    assert status["last_fault"] is None
    # abort: to rest, back to P_T0, disarmed; the fault latched
    assert bench.ctl("abort")["ok"]
    fault = wait_for(lambda: bench.status().get("last_fault"), 5, "the latched fault")
    assert fault["reason"] == "abort command" and fault["time_s"] > 0, fault
    wait_for(lambda: bench.status().get("phase") == "disarmed", 15, "the retreat to P_T0")
    status = bench.status()
    assert status["last_fault"] is not None, status      # still latched after the retreat
    assert "phase ABORT (abort command)" in bench.log("daemon")
    assert status["faults"] == 0, status

    # every simulator killed and restarted: the defined safe state, then reconnected
    _arm(bench, 10, "armed again")
    for name, start in (("qtm", bench.start_qtm), ("imu", bench.start_imu),
                        ("gripper", bench.start_gripper), ("robot", bench.start_robot)):
        device = name
        bench.kill(name)
        wait_for(lambda: bench.status()["devices"][device]["health"] != "ok", 10,
                 f"{name} seen lost")
        if name != "imu":
            # tracking lost / gripper fault / robot fault: never left armed and tracking
            wait_for(lambda: bench.status()["phase"] in ("abort", "fault", "disarmed"), 10,
                     f"the safe state after losing {name}")
        # (the IMU may drop out alone: the filter goes on with QTM, the catch goes on; the
        # station only refuses a new arm until it is back)
        assert bench.status()["armable"] is False
        start()
        wait_for(lambda: _devices_ok(bench.status()), 30, f"{name} reconnected")
        if name != "imu":
            wait_for(lambda: bench.status()["phase"] in ("disarmed", "fault"), 15,
                     f"at rest after losing {name}")
            _arm(bench, 20, f"armed after {name}")
        wait_for(lambda: bench.status().get("phase") in ("armed", "sync"), 10,
                 f"armed and tracking after {name}")
    status = bench.status()
    assert status["faults"] == 0, status
    bench.close()
    log = bench.log("daemon")
    assert "Traceback" not in log, log[-3000:]
    assert "armed" in log and "phase ABORT (abort command)" in log
    assert "flight dump written" in log
    assert "effective config:" in log and "\n  qtm:" in log      # YAML, not one JSON line
