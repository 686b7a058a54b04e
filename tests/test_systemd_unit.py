"""The unit file: systemd-analyze verify, and the settings the issue requires."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from conftest import REPO

UNIT = REPO / "systemd" / "medportd.service"


def test_unit_has_the_required_settings():
    text = UNIT.read_text()
    for setting in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "LimitRTPRIO=",
                    "LimitMEMLOCK=infinity", "CPUAffinity=", "RuntimeDirectory=medport",
                    "User=medport", "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK",
                    "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK", "NoNewPrivileges=yes",
                    "ProtectSystem=strict", "ProtectHome=yes", "PrivateTmp=yes"):
        assert setting in text, setting


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze missing")
def test_systemd_analyze_verify_passes(tmp_path):
    # verify also checks that ExecStart's program exists; on a development machine medportd is
    # not installed at /usr/local/bin, so point ExecStart at this interpreter, changing nothing else.
    text = UNIT.read_text()
    if not (shutil.which("medportd") == "/usr/local/bin/medportd"):
        text = text.replace("ExecStart=/usr/local/bin/medportd",
                            f"ExecStart={sys.executable} -m medportd")
    unit = tmp_path / "medportd.service"
    unit.write_text(text)
    result = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "medportd.service" not in result.stderr, result.stderr
