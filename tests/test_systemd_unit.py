"""The unit file: what it runs, how hard it is, and what can be proven without systemd as PID 1.

Proven here: `systemd-analyze verify` passes (with the peers drop-in written from the config);
`systemd-analyze security --offline=yes` rates it at most 2.0; the daemon starts and ticks, and
the device tools talk to the device simulators, under the unit's system-call filter applied with
libseccomp exactly as this systemd expands it (tests/unit_seccomp.py); the documented install step
installs what `Documentation=` points at. Not provable without a systemd that runs the unit:
IPAddressDeny=/IPAddressAllow= (a cgroup BPF program), DevicePolicy=/DeviceAllow= (the device
cgroup), the namespaces (ProtectSystem=, PrivateTmp=, ProtectProc=, ...).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys

import pytest

import unit_seccomp
from conftest import CAN_REALTIME, CONFIG_PATH, REPO

from medportd.cli.main import main

UNIT = REPO / "systemd" / "medportd.service"
HAVE_ANALYZE = shutil.which("systemd-analyze") is not None
needs_analyze = pytest.mark.skipif(not HAVE_ANALYZE, reason="systemd-analyze missing")
needs_seccomp = pytest.mark.skipif(unit_seccomp.available() is not None,
                                   reason=str(unit_seccomp.available()))
EXPOSURE_AIM = 2.0


def unit_text() -> str:
    return UNIT.read_text()


def settings(key: str) -> list[str]:
    return unit_seccomp.unit_settings(unit_text(), key)


def test_unit_has_the_required_settings():
    text = unit_text()
    for setting in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "LimitRTPRIO=",
                    "LimitMEMLOCK=infinity", "CPUAffinity=", "RuntimeDirectory=medport",
                    "User=medport", "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK",
                    "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK", "NoNewPrivileges=yes",
                    "ProtectSystem=strict", "ProtectHome=yes", "PrivateTmp=yes",
                    "UMask=0027", "ProtectProc=invisible", "IPAddressDeny=any",
                    "DevicePolicy=closed", "SystemCallArchitectures=native",
                    "RestrictAddressFamilies=AF_UNIX AF_INET AF_INET6",
                    "MemoryDenyWriteExecute=yes"):
        pattern = re.escape(setting) + ("" if setting.endswith("=") else "$")
        assert re.search("^" + pattern, text, re.M), setting


def test_unit_runs_the_full_daemon_with_the_explicit_config():
    (exec_start,) = settings("ExecStart")
    argv = exec_start.split()
    assert argv[0] == "/usr/local/bin/medportd"
    assert "--no-devices" not in argv and "--no-rt" not in argv
    assert argv[argv.index("--config") + 1] == "/etc/medport/medport.yaml"


def test_the_filter_permits_the_real_time_set_up_and_nothing_privileged():
    if not HAVE_ANALYZE:
        pytest.skip("systemd-analyze missing")
    allowed = unit_seccomp.allowed_calls(unit_text())
    for call in ("sched_setscheduler", "sched_setaffinity", "mlockall", "clock_nanosleep",
                 "socket", "sendto", "recvfrom", "poll", "mmap", "ioctl", "flock"):
        assert call in allowed, call
    for call in ("setuid", "mount", "reboot", "ptrace", "init_module", "settimeofday",
                 "setrlimit", "chroot", "kexec_load", "swapon"):
        assert call not in allowed, call


# ---- the drop-in written from the config

def dropin(capsys, *overrides) -> tuple[int, str, str]:
    argv = ["--config", str(CONFIG_PATH)]
    for override in overrides:
        argv += ["--set", override]
    code = main([*argv, "systemd-dropin"])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_dropin_allows_exactly_the_configured_peers_and_serial_links(capsys):
    code, out, _ = dropin(capsys, "devices.qtm.host=10.0.0.7", "devices.yrc.host=192.168.255.1",
                          "devices.imu.port=/dev/serial/by-id/usb-modem",
                          "devices.gripper.port=/dev/ttyACM3")
    assert code == 0
    lines = [line for line in out.splitlines() if line and not line.startswith("#")]
    assert lines == ["[Service]", "IPAddressAllow=", "IPAddressAllow=10.0.0.7 192.168.255.1",
                     "DeviceAllow=", "DeviceAllow=/dev/serial/by-id/usb-modem rw",
                     "DeviceAllow=/dev/ttyACM3 rw"]


def test_dropin_allows_the_host_of_a_serial_link_over_tcp(capsys):
    code, out, _ = dropin(capsys, "devices.qtm.host=10.0.0.7", "devices.yrc.host=10.0.0.7",
                          "devices.imu.port=socket://10.0.0.9:7000",
                          "devices.gripper.port=/dev/ttyUSB1")
    assert code == 0
    assert "IPAddressAllow=10.0.0.7 10.0.0.9\n" in out          # each address once
    assert "DeviceAllow=/dev/ttyUSB1 rw\n" in out and "socket" not in out.split("[Service]")[1]


def test_dropin_resolves_a_host_name_to_its_addresses(capsys):
    code, out, _ = dropin(capsys, "devices.qtm.host=localhost")
    assert code == 0
    allow = [line for line in out.splitlines() if line.startswith("IPAddressAllow=1")]
    assert allow and "127.0.0.1" in allow[0].split("=", 1)[1].split()


@pytest.mark.parametrize("override, key", [
    ("devices.imu.port=spy://whatever", "devices.imu.port"),
    ("devices.gripper.port=loop://", "devices.gripper.port"),
    ("devices.yrc.host=no such host!", "devices.yrc.host"),
])
def test_dropin_refuses_what_it_cannot_allow_precisely(capsys, override, key):
    code, out, err = dropin(capsys, override)
    assert code == 2 and out == ""
    assert err.startswith("medportd systemd-dropin: " + key + ":") and err.count("\n") == 1


def test_dropin_refuses_the_packaged_default_config(capsys, tmp_path, monkeypatch):
    import medportd.config
    monkeypatch.setattr(medportd.config, "DEFAULT_CONFIG_PATH", tmp_path / "absent.yaml")
    assert main(["systemd-dropin"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "medportd systemd-dropin: --config:" in captured.err
    assert "packaged default" in captured.err.splitlines()[-1]


def test_dropin_output_writes_the_file_and_refuses_an_unwritable_place(capsys, tmp_path):
    target = tmp_path / "medportd.service.d"
    assert main(["--config", str(CONFIG_PATH), "systemd-dropin", "--output", str(target)]) == 0
    assert (target / "peers.conf").read_text().startswith("# Written by `medportd systemd-dropin`")
    blocker = tmp_path / "file"
    blocker.write_text("")
    capsys.readouterr()
    assert main(["--config", str(CONFIG_PATH), "systemd-dropin", "--output",
                 str(blocker / "d")]) == 2
    err = capsys.readouterr().err
    assert "--output" in err and "Traceback" not in err


# ---- systemd-analyze

def analysable_unit(tmp_path, with_dropin: bool = True):
    # verify also checks that ExecStart's program exists; on a development machine medportd is
    # not installed at /usr/local/bin, so point ExecStart at this interpreter, changing nothing else.
    text = unit_text()
    if shutil.which("medportd") != "/usr/local/bin/medportd":
        text = text.replace("ExecStart=/usr/local/bin/medportd",
                            f"ExecStart={sys.executable} -m medportd")
    unit = tmp_path / "medportd.service"
    unit.write_text(text)
    if with_dropin:
        assert main(["--config", str(CONFIG_PATH), "systemd-dropin", "--output",
                     str(tmp_path / "medportd.service.d")]) == 0
    return unit


@needs_analyze
def test_systemd_analyze_verify_passes(tmp_path):
    unit = analysable_unit(tmp_path)
    result = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "medportd.service" not in result.stderr, result.stderr


def exposure(unit) -> tuple[float, str]:
    result = subprocess.run(["systemd-analyze", "security", "--offline=yes", "--no-pager",
                             str(unit)], capture_output=True, text=True, timeout=60)
    match = re.search(r"Overall exposure level for medportd\.service: (\d+\.\d+)", result.stdout)
    assert match, result.stdout + result.stderr
    return float(match.group(1)), result.stdout


@needs_analyze
@pytest.mark.parametrize("with_dropin", [True, False])
def test_systemd_analyze_security_exposure_is_at_most_the_aim(tmp_path, with_dropin):
    unit = analysable_unit(tmp_path, with_dropin)
    level, table = exposure(unit)
    assert level <= EXPOSURE_AIM, table
    if with_dropin:     # the drop-in's device list is what the assessment saw
        assert "/dev/ttyUSB0:rw" in table, table


# ---- the daemon and the device clients under the unit's system-call filter

def run_filtered(argv, unit=None, timeout=60, **kwargs):
    args, env = unit_seccomp.filtered_argv(unit or unit_text(), argv)
    return subprocess.run(args, env=env, cwd=REPO, capture_output=True, text=True,
                          timeout=timeout, **kwargs)


def daemon_argv(tmp_path, seconds="2"):
    argv = [sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH), "--no-devices",
            "--seconds", seconds, "--set", f"control.socket={tmp_path / 'control.sock'}",
            "--set", f"recorder.path={tmp_path / 'recorder.bin'}",
            "--set", f"recorder.dump_dir={tmp_path / 'flights'}"]
    return argv if CAN_REALTIME else [*argv, "--no-rt"]


@needs_analyze
@needs_seccomp
def test_the_daemon_starts_and_ticks_under_the_units_syscall_filter(tmp_path):
    result = run_filtered(daemon_argv(tmp_path))
    assert result.returncode == 0, result.stderr[-2000:]
    ticks = re.search(r"stopped after (\d+) ticks, (\d+) overruns, (\d+) faults", result.stderr)
    assert ticks and int(ticks.group(1)) >= 250 and ticks.group(3) == "0", result.stderr[-2000:]
    if CAN_REALTIME:
        assert "real-time: SCHED_FIFO" in result.stderr and "memory locked" in result.stderr


@needs_analyze
@needs_seccomp
def test_the_daemon_serves_requests_dumps_and_stops_under_the_units_syscall_filter(tmp_path):
    """The control socket (accept, requests), an abort's flight dump (file writes), SIGTERM."""
    import signal
    import time

    from medportd.devices.control import request

    argv = [a for a in daemon_argv(tmp_path) if a not in ("--seconds", "2")]
    args, env = unit_seccomp.filtered_argv(unit_text(), argv)
    proc = subprocess.Popen(args, env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    sock = tmp_path / "control.sock"
    try:
        deadline = time.monotonic() + 30
        while not sock.exists():
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            assert time.monotonic() < deadline, "no control socket"
            time.sleep(0.05)
        while request(sock, "status", timeout_s=5).get("ticks", 0) < 50:
            time.sleep(0.05)
        assert request(sock, "abort", timeout_s=5)["ok"]
        while request(sock, "status", timeout_s=5)["dump_counts"]["written"] < 1:
            assert time.monotonic() < deadline + 30, "no flight dump"
            time.sleep(0.05)
        status = request(sock, "status", timeout_s=5)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err[-2000:]
    assert status["faults"] == 0 and status["dump_counts"]["failed"] == 0, status
    assert list((tmp_path / "flights").glob("flight-*.bin")), err[-2000:]


@needs_analyze
@needs_seccomp
def test_the_filter_harness_does_filter(tmp_path):
    # The same run with sched_setscheduler taken off the list must die of SIGSYS: the harness
    # applies the list, it does not just run the daemon.
    if not CAN_REALTIME:
        pytest.skip("without SCHED_FIFO the daemon makes no sched_setscheduler call")
    text = unit_text().replace("SystemCallFilter=sched_setscheduler ", "SystemCallFilter=")
    result = run_filtered(daemon_argv(tmp_path, "1"), unit=text)
    assert result.returncode == unit_seccomp.SIGSYS_EXIT, result.stderr[-2000:]


@needs_analyze
@needs_seccomp
def test_the_ticks_stages_run_under_the_units_syscall_filter():
    """What the wired tick adds to the bare loop: the two-stage filter (numpy), IK (pinocchio)
    and Ruckig, run by their benchmarks (SCHED_FIFO when permitted) under the filter."""
    for argv in ([sys.executable, "benchmarks/filter_step.py", "--ticks", "1500"],
                 [sys.executable, "benchmarks/motion_tick.py", "--seconds", "1"]):
        result = run_filtered(argv, timeout=120)
        assert result.returncode == 0, (argv, result.stderr[-2000:])
        assert "aim <= " in result.stdout, result.stdout


def spawn_simulator(module, *args):
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@needs_analyze
@needs_seccomp
def test_the_device_clients_work_under_the_units_syscall_filter():
    """QTM over TCP+UDP, the IMU modem on a pty, the robot link (TCP, UDP, ROBOT_STATUS): the
    daemon's own client code, run by the commissioning tools, against the simulators."""
    qtm = spawn_simulator("medportd.sim.qtm_server", "--port", "0", "--seconds", "60",
                          "--seed", "5")
    imu = spawn_simulator("medportd.sim.imu_modem", "--seconds", "60", "--seed", "5")
    robot = subprocess.Popen([sys.executable, "-m", "medportd.sim.yrc_controller",
                              "--motion-port", "0", "--status-port", "0", "--udp-port", "0",
                              "--startup-delay", "0.05"], cwd=REPO, stdout=subprocess.PIPE,
                             text=True)
    try:
        port = qtm.stderr.readline().split("listening on ")[1].split(",")[0].rsplit(":", 1)[1]
        url = imu.stdout.readline().strip()
        ports = re.search(r"motion_port=(\d+) status_port=(\d+) udp_port=(\d+)",
                          robot.stdout.readline()).groups()
        base = [sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH)]
        qtm_dump = run_filtered([*base, "qtm-dump", "--port", port, "--frames", "20", "--json"])
        imu_dump = run_filtered([*base, "imu-dump", "--port", url, "--frames", "20", "--json"])
        check = run_filtered([*base, "robot-check", "--host", "127.0.0.1",
                              "--motion-port", ports[0], "--status-port", ports[1],
                              "--udp-port", ports[2], "--seconds", "1", "--json"])
    finally:
        for process in (qtm, imu, robot):
            process.terminate()
            process.wait(timeout=10)
    for result in (qtm_dump, imu_dump):
        assert result.returncode == 0, result.stderr[-2000:]
        assert '"printed": 20' in result.stdout.splitlines()[-1]
    assert check.returncode in (0, 1), check.stderr[-2000:]     # 1: a link finding, not a kill
    assert '"states"' in check.stdout and '"commands"' in check.stdout, check.stderr[-2000:]


# ---- installation

def test_the_install_step_installs_what_documentation_points_at(tmp_path):
    destdir = tmp_path / "root"
    result = subprocess.run(["sh", str(REPO / "systemd" / "install.sh")], cwd=tmp_path,
                            env={**os.environ, "DESTDIR": str(destdir)}, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    docs = settings("Documentation")
    assert docs
    for entry in docs:
        for url in entry.split():
            assert url.startswith("file:///"), url
            assert (destdir / url[len("file:///"):]).is_file(), url
    assert (destdir / "etc/medport/medport.yaml").read_text() == \
        (REPO / "etc" / "medport.yaml").read_text()
    assert (destdir / "etc/systemd/system/medportd.service").read_text() == unit_text()
    # a calibrated config is never overwritten
    (destdir / "etc/medport/medport.yaml").write_text("# calibrated\n")
    result = subprocess.run(["sh", str(REPO / "systemd" / "install.sh")], cwd=tmp_path,
                            env={**os.environ, "DESTDIR": str(destdir)}, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0 and "left as it is" in result.stdout
    assert (destdir / "etc/medport/medport.yaml").read_text() == "# calibrated\n"
