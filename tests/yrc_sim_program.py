"""The controller simulator as its own program, for the tests that run `robot-check` or a
client against it in real time (its own process: its own 4 ms clock, no shared GIL)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


class SimProcess:
    def __init__(self, *extra):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "medportd.sim.yrc_controller", "--motion-port", "0",
             "--status-port", "0", "--udp-port", "0", "--startup-delay", "0.05", *extra],
            cwd=REPO, stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        m = re.search(r"motion_port=(\d+) status_port=(\d+) udp_port=(\d+)", line)
        assert m, line
        self.motion_port, self.status_port, self.udp_port = map(int, m.groups())
        self.summary = {}

    def args(self, udp_port=None, status_port=None):
        """robot-check's port flags for this simulator (a port may be overridden)."""
        return ["--host", "127.0.0.1", "--motion-port", str(self.motion_port),
                "--status-port", str(self.status_port if status_port is None else status_port),
                "--udp-port", str(self.udp_port if udp_port is None else udp_port)]

    def stop(self) -> dict:
        """SIGINT, then the counters it printed on the way out (idempotent)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            out, _ = self.proc.communicate(timeout=10)
            self.summary = dict(re.findall(r"(\w+)=(\d+)", out))
        return self.summary
