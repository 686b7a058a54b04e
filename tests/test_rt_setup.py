"""Real-time set-up errors say what to do; --no-rt is the explicit opt-out."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from medportd.config import RtConfig
from medportd.errors import RealtimeSetupError
from medportd.rt.scheduling import apply_realtime, set_affinity

from conftest import REPO


def test_bad_affinity_names_the_config_key():
    with pytest.raises(RealtimeSetupError, match=r"rt\.cpus"):
        set_affinity((1000,))


def test_no_rt_changes_nothing():
    before = os.sched_getscheduler(0), os.sched_getaffinity(0)
    report = apply_realtime(RtConfig(cpus=(0,)), enforce=False)
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before
    assert report.priority is None and not report.memory_locked


_DROP = ("import os, resource\n"
         "import medportd.rt.scheduling, medportd.errors\n"
         "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
         "resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))\n"
         "os.setgid(65534)\nos.setuid(65534)\n")


def _unprivileged(code: str) -> subprocess.CompletedProcess:
    """Run `code` in a child that imported medportd as root, then became nobody with an
    rtprio limit of 0 and a 64 KiB memlock limit."""
    return subprocess.run([sys.executable, "-c", _DROP + code], cwd=REPO, capture_output=True,
                          text=True, timeout=60)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop privileges in a child")
def test_refused_fifo_priority_says_which_limit_and_capability():
    result = _unprivileged(
        "from medportd.rt.scheduling import set_fifo_priority\n"
        "from medportd.errors import RealtimeSetupError\n"
        "try:\n    set_fifo_priority(80)\nexcept RealtimeSetupError as e:\n    print(e)\n")
    assert "RLIMIT_RTPRIO" in result.stdout and "CAP_SYS_NICE" in result.stdout
    assert "LimitRTPRIO=80" in result.stdout, result.stdout + result.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop privileges in a child")
def test_refused_mlockall_says_which_limit():
    result = _unprivileged(
        "from medportd.rt.scheduling import lock_memory\n"
        "from medportd.errors import RealtimeSetupError\n"
        "try:\n    lock_memory()\nexcept RealtimeSetupError as e:\n    print(e)\n")
    assert "LimitMEMLOCK=infinity" in result.stdout, result.stdout + result.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="needs the privilege to lock memory")
def test_locked_memory_does_not_grow_by_the_blas_buffer_inside_a_tick():
    """The first `a @ a.T` (OpenBLAS SYRK) or `numpy.linalg.solve` of a thread maps a 32 MB
    work buffer; after mlockall(MCL_FUTURE) it would be faulted and locked inside that tick
    (10-12 ms). `lock_memory` maps it before the lock: the locked size stays put."""
    code = ("import numpy as np\n"
            "from medportd.rt.scheduling import lock_memory\n"
            "def locked_kb():\n"
            "    for line in open('/proc/self/status'):\n"
            "        if line.startswith('VmLck:'):\n"
            "            return int(line.split()[1])\n"
            "lock_memory()\n"
            "before = locked_kb()\n"
            "a = np.random.default_rng(1).random((6, 6))\n"
            "a @ a.T\n"
            "np.linalg.solve(a + 6.0 * np.eye(6), np.ones(6))\n"
            "print(locked_kb() - before)\n")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout) < 8 * 1024, f"{result.stdout.strip()} kB more locked"
