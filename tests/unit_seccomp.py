"""Run a program under the system-call filter of systemd/medportd.service, without systemd.

systemd is not PID 1 on a development or CI machine, so the unit cannot be started there. What
its SystemCallFilter= (and SystemCallArchitectures=native, MemoryDenyWriteExecute=yes,
NoNewPrivileges=yes) does to the process can be reproduced: `systemd-analyze syscall-filter`
expands the unit's groups into system-call names exactly as this systemd version would, the
unit's lines are combined with systemd's rules (the first line sets allow-list mode; a `~` line
removes its calls, a later plain line adds them back), and a small wrapper loads that list with
libseccomp (through ctypes: the Python bindings are not a dependency) before it execs the
program. The wrapper's default action kills the process (SIGSYS), stricter than the unit's
SystemCallErrorNumber=EPERM: any call outside the list fails the run instead of being absorbed.
"""

from __future__ import annotations

import ctypes.util
import functools
import json
import os
import shutil
import subprocess
import sys

SIGSYS_EXIT = -31          # subprocess returncode of a process killed by SIGSYS


def available() -> str | None:
    """None when a filtered run is possible here, else the reason it is not."""
    if shutil.which("systemd-analyze") is None:
        return "systemd-analyze missing (apt-get install systemd)"
    if ctypes.util.find_library("seccomp") is None:
        return "libseccomp missing (apt-get install libseccomp2)"
    return None


@functools.lru_cache(maxsize=None)
def expand(name: str) -> frozenset[str]:
    """System calls of `@group` (recursively), or {name} for a single call."""
    if not name.startswith("@"):
        return frozenset({name})
    out = subprocess.run(["systemd-analyze", "syscall-filter", name], capture_output=True,
                         text=True, check=True, timeout=60).stdout
    calls: set[str] = set()
    for line in out.splitlines()[1:]:
        word = line.strip()
        if word and not word.startswith("#"):
            calls |= expand(word)
    return frozenset(calls)


def unit_settings(text: str, key: str) -> list[str]:
    return [line.split("=", 1)[1].strip() for line in text.splitlines()
            if line.strip().startswith(key + "=")]


def allowed_calls(unit_text: str) -> set[str]:
    """The allow list the unit's SystemCallFilter= lines make (systemd's combination rules)."""
    lines = unit_settings(unit_text, "SystemCallFilter")
    if not lines or lines[0].startswith("~"):
        raise ValueError("the unit has no SystemCallFilter= allow list")
    allowed: set[str] = set()
    for line in lines:
        deny = line.startswith("~")
        for word in line.lstrip("~").split():
            allowed = allowed - expand(word) if deny else allowed | expand(word)
    return allowed


WRAPPER = r"""
import ctypes, ctypes.util, json, os, sys
spec = json.loads(os.environ.pop("UNIT_SECCOMP_SPEC"))
lib = ctypes.CDLL(ctypes.util.find_library("seccomp"), use_errno=True)
lib.seccomp_init.restype = ctypes.c_void_p
lib.seccomp_init.argtypes = [ctypes.c_uint32]
lib.seccomp_syscall_resolve_name.argtypes = [ctypes.c_char_p]
class Cmp(ctypes.Structure):
    _fields_ = [("arg", ctypes.c_uint), ("op", ctypes.c_int), ("a", ctypes.c_uint64),
                ("b", ctypes.c_uint64)]
lib.seccomp_rule_add_array.argtypes = [ctypes.c_void_p, ctypes.c_uint32, ctypes.c_int,
                                       ctypes.c_uint, ctypes.POINTER(Cmp)]
lib.seccomp_load.argtypes = [ctypes.c_void_p]
ALLOW, KILL_PROCESS, MASKED_EQ = 0x7FFF0000, 0x80000000, 7
PROT_WRITE, PROT_EXEC = 0x2, 0x4
libc = ctypes.CDLL(None, use_errno=True)
assert libc.prctl(38, 1, 0, 0, 0) == 0          # PR_SET_NO_NEW_PRIVS (NoNewPrivileges=yes)
ctx = lib.seccomp_init(KILL_PROCESS)             # native architecture only
def allow(name, *conditions):
    nr = lib.seccomp_syscall_resolve_name(name.encode())
    if nr < 0:
        return                                   # not a call on this architecture
    array = (Cmp * max(1, len(conditions)))(*conditions)
    rc = lib.seccomp_rule_add_array(ctx, ALLOW, nr, len(conditions), array)
    assert rc == 0, (name, rc)
mdwe = spec["memory_deny_write_execute"]
for name in spec["allowed"]:
    if mdwe and name == "mmap":                  # never writable and executable at once
        for prot in (0, PROT_WRITE, PROT_EXEC):
            allow(name, Cmp(2, MASKED_EQ, PROT_WRITE | PROT_EXEC, prot))
    elif mdwe and name in ("mprotect", "pkey_mprotect"):   # never made executable later
        allow(name, Cmp(2, MASKED_EQ, PROT_EXEC, 0))
    elif mdwe and name == "shmat":
        allow(name, Cmp(2, MASKED_EQ, 0o100000, 0))        # SHM_EXEC
    else:
        allow(name)
assert lib.seccomp_load(ctx) == 0
argv = spec["argv"]
os.execv(argv[0], argv)
"""


def filtered_argv(unit_text: str, argv: list[str], env: dict | None = None) -> tuple[list, dict]:
    """(argv, env) for subprocess: `argv` run under the unit's filter."""
    spec = {"allowed": sorted(allowed_calls(unit_text)), "argv": list(argv),
            "memory_deny_write_execute":
                unit_settings(unit_text, "MemoryDenyWriteExecute")[-1:] == ["yes"]}
    env = dict(os.environ if env is None else env)
    env["UNIT_SECCOMP_SPEC"] = json.dumps(spec)
    return [sys.executable, "-c", WRAPPER], env
