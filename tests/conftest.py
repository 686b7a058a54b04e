"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONFIG_PATH = REPO / "etc" / "medport.yaml"


@pytest.fixture(scope="session")
def model():
    """The HC10DT P model of the default config (pinocchio)."""
    from medportd.config import Config
    from medportd.motion.model import Hc10dtpModel
    config = Config()
    return Hc10dtpModel(config.robot, config.frames.station_from_base)


@pytest.fixture(scope="session")
def q_center():
    """The joints with the TCP at (0.6, 0, 1.5), T's centre, yaw 0, in the configuration type
    (the default config); tests copy it before changing it."""
    import numpy as np
    from medportd.config import Config
    from medportd.motion.ik import IkStatus
    from medportd.motion.stage import MotionStage
    stage = MotionStage(Config())
    stage.ik.max_iterations = 200
    result = stage.ik.solve_yaw(np.array([0.6, 0.0, 1.5]), 0.0,
                                0.5 * (stage.ik.lower_rad + stage.ik.upper_rad))
    assert result.status == IkStatus.OK
    return result.q_rad.copy()


@pytest.fixture
def repo_config():
    """The project's etc/medport.yaml, loaded."""
    from medportd.config import load_config
    return load_config(CONFIG_PATH)


def _can_realtime() -> bool:
    import os
    try:
        param = os.sched_getparam(0)
        policy = os.sched_getscheduler(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, policy, param)
        return True
    except (PermissionError, OSError, AttributeError):
        return False


CAN_REALTIME = _can_realtime()


class RunningDaemon:
    """A `python -m medportd --no-devices` subprocess with its files in a temp dir."""

    def __init__(self, tmp_path, *extra, rate_hz=250, env=None):
        import os
        import subprocess
        import sys
        import time
        self.socket = tmp_path / "control.sock"
        self.recorder = tmp_path / "recorder.bin"
        self.dump_dir = tmp_path / "flights"
        args = [sys.executable, "-m", "medportd", "--config", str(CONFIG_PATH), "--no-devices",
                "--set", f"control.socket={self.socket}",
                "--set", f"recorder.path={self.recorder}",
                "--set", f"recorder.dump_dir={self.dump_dir}",
                "--set", f"loop.rate_hz={rate_hz}", *extra]
        if not CAN_REALTIME:
            args.append("--no-rt")
        self.proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, **(env or {})})
        try:
            self._wait_ticking(time.monotonic() + 20)
        except BaseException:
            self.kill()       # a daemon that did not come up must not outlive its test
            raise

    def _wait_ticking(self, deadline: float) -> None:
        import time
        while not self.socket.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"daemon did not start: {self.kill()}")
            time.sleep(0.02)
        # The socket exists before it listens and before READY; wait until the loop ticks.
        while True:
            try:
                if self.status().get("ticks", 0) >= 1:
                    return
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"daemon did not answer: {self.kill()}") from None
            time.sleep(0.02)

    def kill(self) -> str:
        """Kill the daemon (if it still runs) and return what it wrote on stderr."""
        import subprocess
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            _out, err = self.proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            err = ""
        return err or ""

    def status(self) -> dict:
        from medportd.devices.control import request
        return request(self.socket, "status", timeout_s=5)

    def stop(self, timeout_s=10):
        import signal
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        out, err = self.proc.communicate(timeout=timeout_s)
        return self.proc.returncode, out, err


@pytest.fixture
def daemon(tmp_path):
    running = []

    def start(*extra, **kwargs):
        d = RunningDaemon(tmp_path, *extra, **kwargs)
        running.append(d)
        return d

    yield start
    for d in running:
        if d.proc.poll() is None:
            d.stop()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A test skipped because a package is missing is a failure: every package the tests use is
    declared in pyproject.toml's [test] extra (`pip install '.[test]'`), so a skip would only
    hide an incomplete declaration or install."""
    outcome = yield
    report = outcome.get_result()
    excinfo = call.excinfo
    if (report.skipped and excinfo is not None and excinfo.errisinstance(pytest.skip.Exception)
            and "could not import" in str(excinfo.value)):
        report.outcome = "failed"
        report.longrepr = (f"{item.nodeid} skipped for a missing package ({excinfo.value}); "
                           f"declare it in pyproject.toml's [test] extra and pip install '.[test]'")
