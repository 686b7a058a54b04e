"""`medportd robot-check` against a healthy simulated controller, many times in a row.

Issue 9 §3: robot-check failed about two runs in three at start-up ("missed": 1,
"superseded": 1), and any probe of 0.05 rad or more was reported as DEMO_MODE. Here the
controller simulator runs as its own program and `medportd robot-check --json` as another, as an
operator would run them, for --runs consecutive runs of --seconds each, without a probe and with
one (cycling through --probes), first at normal priority, then with both programs under
SCHED_FIFO (chrt; needs root or CAP_SYS_NICE). Every run of a healthy controller must exit 0.

Prints each configuration's pass count, the failed checks of any run that failed (with the
times of its missed deadlines), the number of runs with the start-up signature of the issue
(every miss within STARTUP_S of the start-up's state; misses spread over a run are the
machine's scheduling, not the link's start-up), the runs in which any state was superseded (the
old start-up superseded the first IDLE state in every run), and a verdict computed from the
counts (aim: every run exits 0).

    python benchmarks/robot_check_repeat.py [--runs 20] [--seconds 3] [--modes normal,fifo]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
STARTUP_S = 0.05          # a missed deadline this soon after the start-up's state: start-up


def chrt_prefix(mode: str, priority: int) -> list[str]:
    if mode == "normal":
        return []
    chrt = shutil.which("chrt")
    if chrt is None:
        raise SystemExit("robot_check_repeat: chrt not found (util-linux) for --modes fifo")
    return [chrt, "-f", str(priority)]


def start_simulator(prefix: list[str]):
    proc = subprocess.Popen(
        [*prefix, sys.executable, "-m", "medportd.sim.yrc_controller", "--motion-port", "0",
         "--status-port", "0", "--udp-port", "0"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    m = re.search(r"motion_port=(\d+) status_port=(\d+) udp_port=(\d+)", line)
    if not m:
        proc.kill()
        raise SystemExit(f"robot_check_repeat: the simulator did not start: {line!r} "
                         f"{proc.stderr.read()!r}")
    return proc, tuple(map(int, m.groups()))


def stop_simulator(proc) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def one_run(prefix, ports, seconds, probe_rad) -> tuple[int, dict | None, str]:
    motion, status, udp = ports
    command = [*prefix, sys.executable, "-m", "medportd", "robot-check", "--host", "127.0.0.1",
               "--motion-port", str(motion), "--status-port", str(status), "--udp-port",
               str(udp), "--seconds", str(seconds), "--json"]
    if probe_rad:
        command += ["--probe-rad", str(probe_rad)]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True,
                          timeout=seconds + 60)
    report = None
    for line in reversed(done.stdout.strip().splitlines()):
        try:
            report = json.loads(line)
            break
        except ValueError:
            continue
    errors = done.stderr.strip().splitlines()
    return done.returncode, report, errors[-1] if errors else ""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="consecutive runs per configuration")
    parser.add_argument("--seconds", type=float, default=3.0, help="robot-check --seconds")
    parser.add_argument("--probes", default="0.05,0.2,-0.05",
                        help="probe sizes [rad] the probe runs cycle through")
    parser.add_argument("--modes", default="normal,fifo",
                        help="normal (SCHED_OTHER) and/or fifo (both programs under chrt -f)")
    parser.add_argument("--priority", type=int, default=90,
                        help="SCHED_FIFO priority for fifo (default 90: above the daemon's 80, "
                             "so that a daemon left running on the machine cannot preempt it)")
    args = parser.parse_args(argv)
    probes = [float(p) for p in args.probes.split(",") if p.strip()]
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    print(f"robot_check_repeat: {args.runs} runs x {args.seconds:g} s per configuration, "
          f"modes {modes}, probes {probes}; {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    total = passed_total = startup_total = 0
    for mode in modes:
        prefix = chrt_prefix(mode, args.priority)
        for probe_runs in (False, True):
            proc, ports = start_simulator(prefix)
            passed = 0
            startup_misses = 0
            superseded_runs = 0
            failures = []
            started = time.monotonic()
            try:
                for k in range(args.runs):
                    probe = probes[k % len(probes)] if probe_runs else 0.0
                    rc, report, last_err = one_run(prefix, ports, args.seconds, probe)
                    if report and report.get("superseded"):
                        superseded_runs += 1
                    if rc == 0:
                        passed += 1
                    else:
                        checks = report["failed_checks"] if report else [last_err]
                        at = report.get("missed_at_s", []) if report else []
                        if at and report["missed"] == len(at) and max(at) <= STARTUP_S:
                            startup_misses += 1
                        failures.append(f"run {k + 1} (probe {probe:g}): rc {rc}: "
                                        + "; ".join(checks)
                                        + (f" (missed at {at} s)" if at else ""))
            finally:
                stop_simulator(proc)
            name = f"{mode:6s} {'probe ' + args.probes if probe_runs else 'no probe':>22s}"
            print(f"{name}: {passed}/{args.runs} exit 0, start-up failures {startup_misses}, "
                  f"runs with a superseded state {superseded_runs}  "
                  f"({time.monotonic() - started:.0f} s)", flush=True)
            for line in failures:
                print(f"    {line}", flush=True)
            total += args.runs
            passed_total += passed
            startup_total += startup_misses
    ok = passed_total == total and startup_total == 0
    print(f"robot_check_repeat: {passed_total}/{total} runs exit 0, {startup_total} with the "
          f"start-up signature: {'meets' if ok else 'MISSES'} the aim (every run of a healthy "
          f"controller exits 0)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
