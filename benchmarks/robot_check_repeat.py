"""`medportd robot-check` against a healthy simulated controller, many times in a row.

Issue 9 §3: 20 consecutive 3 s runs, with and without a probe, against the simulator at normal
priority and under SCHED_FIFO, all exit 0. The controller simulator runs as its own program and
`medportd robot-check --json` as another, as an operator would run them, for --runs consecutive
runs of --seconds each, without a probe and with one (cycling through --probes), per mode:

- normal: both programs started as an operator starts them, without chrt. Each takes
  SCHED_FIFO by itself when allowed (robot-check: rt.priority on rt.cpus, as the daemon;
  the simulator: its --rt-priority on the other CPUs, as a real controller's RT task has
  the top priority on its own CPU) and says what it got; without the privilege they stay at
  normal priority;
- fifo: both under chrt (needs root or CAP_SYS_NICE): robot-check at `--priority`, the
  simulator one above (a controller's clock is its own hardware: a program started under
  `chrt -f` runs its start-up, imports included, on whatever CPU it lands, and at the same
  priority it held the simulator's clock off for ~100 ms);
- nort: both with --no-rt: really SCHED_OTHER, unpinned (what a machine without the privilege
  gives; not in the default modes).

Prints each configuration's pass count, what each program ran at, the simulated controller's
own clock lateness (from the simulator: how late its 4 ms clock woke, p99 / max, cycles woken
2 ms late or more), the failed checks of any run that failed with the late states (kernel
arrival time, by the controller's sequence number) and this host's lateness (state arrival ->
read, a figure), the number of runs with the start-up signature of the issue, and a verdict
computed from the counts (aim: every run of a healthy controller exits 0). The controller's
stalls after robot-check's own late answers are the host's (a figure, printed per configuration).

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
    if mode != "fifo":
        return []
    chrt = shutil.which("chrt")
    if chrt is None:
        raise SystemExit("robot_check_repeat: chrt not found (util-linux) for --modes fifo")
    return [chrt, "-f", str(priority)]


def start_simulator(prefix: list[str], extra: list[str]):
    proc = subprocess.Popen(
        [*prefix, sys.executable, "-m", "medportd.sim.yrc_controller", "--motion-port", "0",
         "--status-port", "0", "--udp-port", "0", *extra],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    m = re.search(r"motion_port=(\d+) status_port=(\d+) udp_port=(\d+) clock: (.*)", line)
    if not m:
        proc.kill()
        raise SystemExit(f"robot_check_repeat: the simulator did not start: {line!r} "
                         f"{proc.stderr.read()!r}")
    return proc, tuple(map(int, m.groups()[:3])), m.group(4)


def stop_simulator(proc) -> dict:
    """SIGINT; the counters and clock figures the simulator printed on its way out."""
    out = ""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", out or "")}


def one_run(prefix, extra, ports, seconds, probe_rad) -> tuple[int, dict | None, str]:
    motion, status, udp = ports
    command = [*prefix, sys.executable, "-m", "medportd", "robot-check", "--host", "127.0.0.1",
               "--motion-port", str(motion), "--status-port", str(status), "--udp-port",
               str(udp), "--seconds", str(seconds), "--json", *extra]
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


def describe_failure(k, probe, rc, report, last_err) -> str:
    if not report:
        return f"run {k + 1} (probe {probe:g}): rc {rc}: {last_err}"
    late = report.get("late_at", [])
    host = report.get("host_late_us", {})
    return (f"run {k + 1} (probe {probe:g}): rc {rc}: " + "; ".join(report["failed_checks"])
            + (f"; late states at {[(x['t_s'], x['seq'], x['late_us']) for x in late]}"
               f" (s, seq, us late)" if late else "")
            + f"; this host: arrival -> read max {host.get('max')} us, read -> command max "
              f"{report['respond_us']['max']} us, stalls after its late answers "
              f"{report.get('host_stall_cycles')}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="consecutive runs per configuration")
    parser.add_argument("--seconds", type=float, default=3.0, help="robot-check --seconds")
    parser.add_argument("--probes", default="0.05,0.2,-0.05",
                        help="probe sizes [rad] the probe runs cycle through")
    parser.add_argument("--modes", default="normal,fifo",
                        help="normal (no chrt: each program takes SCHED_FIFO itself when "
                             "allowed), fifo (both under chrt -f), nort (both --no-rt)")
    parser.add_argument("--priority", type=int, default=90,
                        help="robot-check's SCHED_FIFO priority for fifo, the simulator's one "
                             "above (default 90: above the daemon's 80, so that a daemon left "
                             "running on the machine cannot preempt it)")
    args = parser.parse_args(argv)
    probes = [float(p) for p in args.probes.split(",") if p.strip()]
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    unknown = [m for m in modes if m not in ("normal", "fifo", "nort")]
    if unknown or args.runs < 1:
        parser.error(f"--modes takes normal, fifo, nort (got {unknown}); --runs >= 1")
    print(f"robot_check_repeat: {args.runs} runs x {args.seconds:g} s per configuration, "
          f"modes {modes}, probes {probes}; {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    total = passed_total = startup_total = 0
    for mode in modes:
        prefix = chrt_prefix(mode, args.priority)
        sim_prefix = chrt_prefix(mode, args.priority + 1)
        extra = ["--no-rt"] if mode == "nort" else []
        for probe_runs in (False, True):
            proc, ports, sim_clock = start_simulator(sim_prefix, extra)
            passed = 0
            startup_misses = 0
            late_runs = late_total = host_stalls = 0
            late_max = 0.0
            checker = set()
            host_max = 0.0
            failures = []
            started = time.monotonic()
            try:
                for k in range(args.runs):
                    probe = probes[k % len(probes)] if probe_runs else 0.0
                    rc, report, last_err = one_run(prefix, extra, ports, args.seconds, probe)
                    if report:
                        checker.add(report.get("realtime", "?"))
                        host_max = max(host_max, report["host_late_us"]["max"] or 0.0)
                        late_runs += bool(report["late_states"])
                        late_total += report["late_states"]
                        late_max = max(late_max, report["late_max_us"])
                        host_stalls += report.get("host_stall_cycles", 0)
                    if rc == 0:
                        passed += 1
                    else:
                        at = report.get("missed_at_s", []) if report else []
                        if at and report["missed"] == len(at) and max(at) <= STARTUP_S:
                            startup_misses += 1
                        failures.append(describe_failure(k, probe, rc, report, last_err))
            finally:
                clock = stop_simulator(proc)
            name = f"{mode:6s} {'probe ' + args.probes if probe_runs else 'no probe':>22s}"
            print(f"{name}: {passed}/{args.runs} exit 0, runs with late states {late_runs} "
                  f"({late_total} late states in all, the latest {late_max:.0f} us late), "
                  f"start-up failures {startup_misses}  ({time.monotonic() - started:.0f} s, "
                  f"load average {os.getloadavg()[0]:.2f})", flush=True)
            print(f"    simulator ({sim_clock}): its clock woke late p99 "
                  f"{clock.get('clock_late_p99_us')} us, max {clock.get('clock_late_max_us')} "
                  f"us, {clock.get('clock_late_over_2ms')} of {clock.get('clock_cycles')} "
                  f"cycles >= 2 ms late, {clock.get('clock_ticks_skipped')} ticks skipped",
                  flush=True)
            print(f"    robot-check ({'; '.join(sorted(checker))}): state arrival -> read max "
                  f"{host_max:.0f} us over the runs; the controller's stalls after its late "
                  f"answers {host_stalls} (a figure)", flush=True)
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
