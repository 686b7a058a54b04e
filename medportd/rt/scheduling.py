"""Real-time set-up of the process: SCHED_FIFO, mlockall, CPU affinity, and the GC freeze.

Enforced by default (as libfranka's `RealtimeConfig::kEnforce`): any failure raises
`RealtimeSetupError` that says which rlimit, capability or unit setting is missing.
`--no-rt` is the explicit opt-out for development; the daemon logs it loudly.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import resource
from dataclasses import dataclass

import numpy as np

from medportd.errors import RealtimeSetupError

MCL_CURRENT = 1
MCL_FUTURE = 2

_UNIT_HINT = ("under systemd the unit needs LimitRTPRIO=, LimitMEMLOCK=infinity and "
              "AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK (systemd/medportd.service)")


@dataclass
class RealtimeReport:
    priority: int | None = None
    memory_locked: bool = False
    cpus: tuple[int, ...] = ()
    gc_frozen: int = 0

    def describe(self) -> str:
        return f"{self.describe_scheduling()}, {self.gc_frozen} objects frozen out of the GC"

    def describe_scheduling(self) -> str:
        return (f"SCHED_FIFO {self.priority if self.priority is not None else 'off'}, "
                f"memory {'locked' if self.memory_locked else 'not locked'}, "
                f"CPUs {list(self.cpus) if self.cpus else 'any'}")


def set_fifo_priority(priority: int) -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
        raise RealtimeSetupError(
            f"SCHED_FIFO priority {priority} refused: RLIMIT_RTPRIO is {soft} (hard {hard}) and "
            f"the process lacks CAP_SYS_NICE. Raise the rtprio limit to >= {priority} "
            f"(limits.conf 'rtprio', or LimitRTPRIO={priority}) or grant CAP_SYS_NICE; "
            f"{_UNIT_HINT}. For development only: --no-rt.") from None
    except OSError as exc:
        raise RealtimeSetupError(f"SCHED_FIFO priority {priority} failed: {exc.strerror}. "
                                 f"Check rt.priority (1..98) and the kernel's RT support.") from None


def map_blas_buffers() -> None:
    """Have numpy's OpenBLAS map its work buffer now. It maps 32 MB the first time a thread
    calls a level-3 or LAPACK routine (the SYRK behind `a @ a.T`, `numpy.linalg.solve`), and
    under mlockall(MCL_FUTURE) that first call faults and locks all of it: 10-12 ms inside
    the first tick that needs it (the first ARMED tick's two overruns in every real-time
    `medportd sim` before this). Called by `lock_memory` before the lock, so MCL_CURRENT
    locks the buffer at start-up instead."""
    a = np.ones((6, 6))
    a @ a.T
    np.linalg.solve(a + 6.0 * np.eye(6), np.ones(6))


def lock_memory() -> None:
    """mlockall(MCL_CURRENT | MCL_FUTURE), after `map_blas_buffers`."""
    map_blas_buffers()
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return
    err = ctypes.get_errno()
    soft, hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if err == errno.ENOMEM:
        raise RealtimeSetupError(
            f"mlockall failed (ENOMEM): RLIMIT_MEMLOCK is {soft} bytes (hard {hard}), too small. "
            f"Set LimitMEMLOCK=infinity (limits.conf 'memlock unlimited') or grant "
            f"CAP_IPC_LOCK; {_UNIT_HINT}. Or set rt.lock_memory: false (not for operation).")
    if err == errno.EPERM:
        raise RealtimeSetupError(
            f"mlockall failed (EPERM): no privilege to lock memory. Grant CAP_IPC_LOCK or raise "
            f"RLIMIT_MEMLOCK; {_UNIT_HINT}.")
    raise RealtimeSetupError(f"mlockall failed: {os.strerror(err)}")


def set_affinity(cpus: tuple[int, ...]) -> None:
    if not cpus:
        return
    try:
        os.sched_setaffinity(0, set(cpus))
    except OSError as exc:
        available = sorted(os.sched_getaffinity(0))
        raise RealtimeSetupError(
            f"CPU affinity {list(cpus)} failed ({exc.strerror}); this machine offers CPUs "
            f"{available}. Fix rt.cpus in the config (and CPUAffinity= in the unit).") from None


def freeze_gc() -> int:
    """`gc.collect(); gc.freeze(); gc.disable()`: call once set-up is done. Returns the number
    of objects moved to the permanent generation."""
    gc.collect()
    gc.freeze()
    gc.disable()
    return gc.get_freeze_count()


def apply_realtime(rt_config, enforce: bool = True) -> RealtimeReport:
    """Apply rt.* from the config: affinity, mlockall, then SCHED_FIFO. With enforce=False
    (`--no-rt`) nothing is changed. The caller freezes the GC either way."""
    report = RealtimeReport()
    if not enforce:
        return report
    set_affinity(tuple(rt_config.cpus))
    report.cpus = tuple(sorted(os.sched_getaffinity(0)))
    if rt_config.lock_memory:
        lock_memory()
        report.memory_locked = True
    set_fifo_priority(rt_config.priority)
    report.priority = rt_config.priority
    return report


def apply_realtime_when_allowed(priority: int, cpus: tuple[int, ...] = (),
                                lock: bool = True) -> tuple[RealtimeReport, list[str]]:
    """Best effort, for the commissioning tools and simulators (not the daemon, which enforces):
    pin to `cpus` (those of them this process may use; none: leave as is), mlockall when
    `lock`, then SCHED_FIFO `priority`, each step on its own. A process already SCHED_FIFO/RR
    at `priority` or above (started under `chrt`) keeps its priority. Returns the report of
    what was applied and one line per step that was refused (why, from RealtimeSetupError).
    Applies to the calling thread and every thread it starts afterwards."""
    report = RealtimeReport()
    refused: list[str] = []
    wanted = tuple(c for c in cpus if c in os.sched_getaffinity(0))
    if cpus and not wanted:
        refused.append(f"CPU affinity {list(cpus)}: this process may use only CPUs "
                       f"{sorted(os.sched_getaffinity(0))}")
    try:
        set_affinity(wanted)
    except RealtimeSetupError as exc:
        refused.append(str(exc))
    report.cpus = tuple(sorted(os.sched_getaffinity(0)))
    if lock:
        try:
            lock_memory()
            report.memory_locked = True
        except RealtimeSetupError as exc:
            refused.append(str(exc))
    current = os.sched_getscheduler(0)
    if current in (os.SCHED_FIFO, os.SCHED_RR) and os.sched_getparam(0).sched_priority >= priority:
        report.priority = os.sched_getparam(0).sched_priority
        return report, refused
    try:
        set_fifo_priority(priority)
        report.priority = priority
    except RealtimeSetupError as exc:
        refused.append(str(exc))
    return report, refused
