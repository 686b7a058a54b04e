"""A clear error, never a traceback: every bad command line prints ONE line naming the argument
or key and exits 2. The table is one parametrised test; each row runs as its own process, the way
a user types it.

Placeholders in a row: {busy_tcp} / {busy_udp} is a port this test holds bound (a port already in
use), {empty} an empty config file, {comments} a comments-only one, {recorder} a recorder file.
Rows marked NO_MPL run with matplotlib unimportable: a directory put first on PYTHONPATH holds a
`matplotlib` package whose import raises ModuleNotFoundError, as when the plot extra is missing.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from conftest import CONFIG_PATH, REPO

PY = sys.executable
MEDPORTD = [PY, "-m", "medportd", "--config", str(CONFIG_PATH)]
CTL = [PY, "-m", "medportd.cli.ctl"]
NO_MPL = "no-matplotlib"


def sim(name: str) -> list[str]:
    return [PY, "-m", f"medportd.sim.{name}"]


# (argv, what the one error line must name[, NO_MPL])
CASES = {
    # output files and plots
    "latency-plot-no-dir": (CTL + ["latency", "--recorder", "{recorder}", "--plot",
                                   "/nonexist/x.png"], "--plot"),
    "taskspace-plot-no-dir": (MEDPORTD + ["taskspace", "--plot", "/nonexist/x.png"], "--plot"),
    "export-log-output-no-dir": (MEDPORTD + ["export-log", "--recorder", "{recorder}",
                                             "--output", "/nonexist/x.csv"], "--output"),
    "latency-plot-format": (CTL + ["latency", "--recorder", "{recorder}", "--plot", "x.jpgg"],
                            ".jpgg"),
    "taskspace-plot-format": (MEDPORTD + ["taskspace", "--plot", "x.jpgg"], ".jpgg"),
    "latency-plot-no-matplotlib": (CTL + ["latency", "--recorder", "{recorder}", "--plot",
                                          "x.png"], "matplotlib", NO_MPL),
    "taskspace-plot-no-matplotlib": (MEDPORTD + ["taskspace", "--plot", "x.png"], "matplotlib",
                                     NO_MPL),
    # ports
    "qtm-dump-port": (MEDPORTD + ["qtm-dump", "--port", "99999"], "--port"),
    "qtm-dump-udp-port": (MEDPORTD + ["qtm-dump", "--udp-port", "99999"], "--udp-port"),
    "robot-check-motion-port": (MEDPORTD + ["robot-check", "--motion-port", "99999"],
                                "--motion-port"),
    "qtm-server-port": (sim("qtm_server") + ["--port", "99999"], "--port"),
    "qtm-server-port-busy": (sim("qtm_server") + ["--port", "{busy_tcp}"], "--port"),
    "imu-modem-port": (sim("imu_modem") + ["--tcp", "99999"], "--tcp"),
    "imu-modem-port-busy": (sim("imu_modem") + ["--tcp", "{busy_tcp}"], "--tcp"),
    "yrc-motion-port": (sim("yrc_controller") + ["--motion-port", "99999"], "--motion-port"),
    "yrc-rt-priority": (sim("yrc_controller") + ["--rt-priority", "0"], "--rt-priority"),
    "yrc-cpu": (sim("yrc_controller") + ["--cpu", "4096"], "--cpu"),
    "yrc-stall-for": (sim("yrc_controller") + ["--stall-for", "-1"], "--stall-for"),
    "yrc-motion-port-busy": (sim("yrc_controller") + ["--motion-port", "{busy_tcp}",
                                                      "--status-port", "0", "--udp-port", "0"],
                             "--motion-port"),
    "yrc-status-port-busy": (sim("yrc_controller") + ["--motion-port", "0", "--status-port",
                                                      "{busy_tcp}", "--udp-port", "0"],
                             "--status-port"),
    "yrc-udp-port-busy": (sim("yrc_controller") + ["--motion-port", "0", "--status-port", "0",
                                                   "--udp-port", "{busy_udp}"], "--udp-port"),
    "gripper-link-no-dir": (sim("gripper") + ["--link", "/nonexist/gripper"], "--link"),
    # config keys
    "yrc-set-unknown-key": (sim("yrc_controller") + ["--set", "sim.robot.nope=1"],
                            "sim.robot.nope"),
    "empty-config": ([PY, "-m", "medportd", "--config", "{empty}", "kinematics", "fk", "0", "0",
                      "0", "0", "0", "0"], "the configuration is empty"),
    "comments-only-config": ([PY, "-m", "medportd", "--config", "{comments}", "taskspace"],
                             "the configuration is empty"),
    # a grid beyond the stated size
    "taskspace-step-too-fine": (MEDPORTD + ["taskspace", "--step", "1e-4"], "1,000,000"),
    # loose arguments
    "qtm-dump-frames": (MEDPORTD + ["qtm-dump", "--frames", "-3"], "--frames"),
    "latency-last-0": (CTL + ["latency", "--recorder", "{recorder}", "--last", "0"], "--last"),
    "latency-last-negative": (CTL + ["latency", "--recorder", "{recorder}", "--last", "-1"],
                              "--last"),
    "export-log-last": (MEDPORTD + ["export-log", "--recorder", "{recorder}", "--output", "-",
                                    "--last", "-5"], "--last"),
    "qtm-server-frequency": (sim("qtm_server") + ["--port", "0", "--frequency", "-100"],
                             "--frequency"),
    "qtm-server-drop-probability": (sim("qtm_server") + ["--port", "0", "--drop-probability",
                                                         "2"], "--drop-probability"),
    "imu-modem-rate": (sim("imu_modem") + ["--tcp", "0", "--rate", "-5"], "--rate"),
    "yrc-drop-probability": (sim("yrc_controller") + ["--drop", "2"], "--drop"),
    "gripper-feedback-rate": (sim("gripper") + ["--feedback-rate", "-5"], "--feedback-rate"),
    "ctl-timeout": (CTL + ["status", "--socket", "/nonexist/c.sock", "--timeout", "-1"],
                    "--timeout"),
    "daemon-seconds-abc": (MEDPORTD + ["--seconds", "abc"], "--seconds"),
    # medportd sim
    "sim-seconds-negative": (MEDPORTD + ["sim", "--fast", "--seconds", "-1"], "--seconds"),
    "sim-seed-negative": (MEDPORTD + ["sim", "--fast", "--seed", "-3"], "--seed"),
    "sim-method": (MEDPORTD + ["sim", "--fast", "--method", "magic"], "--method"),
    "sim-scenario-unknown": (MEDPORTD + ["sim", "--fast", "--scenario", "storm"], "--scenario"),
    "sim-log-no-dir": (MEDPORTD + ["sim", "--fast", "--log", "/nonexist/x.csv"], "--log"),
    "sim-plot-format": (MEDPORTD + ["sim", "--fast", "--plot", "x.jpgg"], ".jpgg"),
    "sim-set-unknown-key": (MEDPORTD + ["sim", "--fast", "--set", "sim.world.nope=1"],
                            "sim.world.nope"),
    "robot-check-seconds-abc": (MEDPORTD + ["robot-check", "--seconds", "abc"], "--seconds"),
}


@pytest.fixture(scope="module")
def places(tmp_path_factory):
    from medportd.rt.recorder import Recorder
    tmp = tmp_path_factory.mktemp("cli-errors")
    rec = Recorder(tmp / "recorder.bin", 100, 4_000_000)
    for tick in range(50):
        rec.clear_scratch()
        rec.commit()
    rec.close()
    (tmp / "empty.yaml").write_text("")
    (tmp / "comments.yaml").write_text("# only a comment\n\n   # and another\n")
    blocker = tmp / "no-matplotlib" / "matplotlib"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text(
        'raise ModuleNotFoundError("No module named \'matplotlib\'", name="matplotlib")\n')
    tcp = socket.create_server(("127.0.0.1", 0))
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    yield {"recorder": str(tmp / "recorder.bin"), "empty": str(tmp / "empty.yaml"),
           "comments": str(tmp / "comments.yaml"), "busy_tcp": str(tcp.getsockname()[1]),
           "busy_udp": str(udp.getsockname()[1]), "no_mpl": str(blocker.parent)}
    tcp.close()
    udp.close()


@pytest.mark.parametrize("case", list(CASES))
def test_bad_command_line_is_one_line_naming_the_argument_and_exit_2(case, places):
    argv, named, *flags = CASES[case]
    argv = [arg.format(**places) for arg in argv]
    env = dict(os.environ)
    if NO_MPL in flags:
        env["PYTHONPATH"] = os.pathsep.join([places["no_mpl"], env.get("PYTHONPATH", "")])
    done = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=60, env=env)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2, (done.returncode, done.stderr)
    assert "Traceback" not in done.stderr, done.stderr
    assert len(lines) == 1, done.stderr
    assert named in lines[0] and ": error: " in lines[0], lines[0]
    assert "invalid" not in lines[0] or "value" not in lines[0], lines[0]   # no argparse jargon
