"""Bare medportd loop vs cyclictest: wake-up latency on this host, side by side.

Runs `medportd --no-devices --seconds N` (SCHED_FIFO at rt.priority, memory locked, pinned to
rt.cpus, 250 Hz), reads its recorder, then runs `cyclictest` with the same priority, interval,
CPU and count (clock_nanosleep with TIMER_ABSTIME, its default; mlockall), and prints both reports side by side
with the ratios medportd/cyclictest for p50, p99 and max wake latency, and the compute time of
the empty tick.

Usage: python benchmarks/loop_latency.py [--seconds 20] [--priority 80] [--cpu 1]
Needs root (or CAP_SYS_NICE + CAP_IPC_LOCK) and cyclictest (Debian: rt-tests).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from medportd.report.latency import stats_us  # noqa: E402
from medportd.rt.recorder import read_records  # noqa: E402
from bench_common import Aim, judged  # noqa: E402


def run_medportd(seconds: float, priority: int, cpu: int, workdir: Path) -> dict:
    recorder = workdir / "recorder.bin"
    cmd = [sys.executable, "-m", "medportd", "--no-devices", "--seconds", str(seconds),
           "--set", f"rt.priority={priority}", "--set", f"rt.cpus=[{cpu}]",
           "--set", f"recorder.path={recorder}", "--set", f"control.socket={workdir / 'c.sock'}",
           # the ring must hold the run and at least recorder.dump_seconds (10 s)
           "--set", f"recorder.seconds={max(seconds + 5, 10)}", "--set", "loop.rate_hz=250"]
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True, text=True)
    header, records = read_records(recorder)
    wake = records["wake_ns"] - records["scheduled_ns"]
    compute = records["read_ns"] + records["update_ns"] + records["write_ns"]
    return {"ticks": len(records), "overruns": int(records["overruns"][-1]),
            "wake_us": stats_us(wake), "compute_us": stats_us(compute)}


def run_cyclictest(seconds: float, priority: int, cpu: int, workdir: Path) -> dict:
    loops = int(round(seconds * 250))
    hist_max_us = 20000
    cmd = ["cyclictest", "-p", str(priority), "-i", "4000", "-l", str(loops), "-t", "1",
           "-a", str(cpu), "-m", "-q", "-h", str(hist_max_us)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    counts = np.zeros(hist_max_us, dtype=np.int64)
    for line in out.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)$", line)
        if m:
            counts[int(m.group(1))] = int(m.group(2))

    def summary(name):
        m = re.search(rf"# {name} Latencies:\s+(\d+)", out)
        return float(m.group(1)) if m else float("nan")

    overflows = re.search(r"# Histogram Overflows:\s+(\d+)", out)
    cumulative = np.cumsum(counts)
    total = cumulative[-1]

    def percentile(q):
        return float(np.searchsorted(cumulative, q * total))   # 1 us bins

    return {"ticks": int(total), "overflows": int(overflows.group(1)) if overflows else 0,
            "wake_us": {"min": summary("Min"), "mean": summary("Avg"), "p50": percentile(0.5),
                        "p99": percentile(0.99), "p999": percentile(0.999),
                        "max": summary("Max")}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--priority", type=int, default=80)
    parser.add_argument("--cpu", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if shutil.which("cyclictest") is None:
        print("cyclictest not found: apt-get install rt-tests", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        ours = run_medportd(args.seconds, args.priority, args.cpu, Path(tmp))
    ref = run_cyclictest(args.seconds, args.priority, args.cpu, Path("."))
    ratios = {k: (ours["wake_us"][k] / ref["wake_us"][k] if ref["wake_us"][k] else float("inf"))
              for k in ("p50", "p99", "max")}
    if args.json:
        print(json.dumps({"medportd": ours, "cyclictest": ref, "ratio": ratios}))
        return 0
    print(f"wake-up latency, {args.seconds:g} s at 250 Hz, SCHED_FIFO {args.priority}, "
          f"CPU {args.cpu} [us]")
    print(f"{'':>12}{'min':>9}{'mean':>9}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}{'ticks':>8}")
    for name, rep in (("medportd", ours), ("cyclictest", ref)):
        w = rep["wake_us"]
        print(f"{name:>12}" + "".join(f"{w[k]:>9.1f}" for k in
                                     ("min", "mean", "p50", "p99", "p999", "max"))
              + f"{rep['ticks']:>8}")
    print(f"{'ratio':>12}{'':>18}{ratios['p50']:>9.2f}{ratios['p99']:>9.2f}{'':>9}"
          f"{ratios['max']:>9.2f}   (medportd / cyclictest)")
    print(f"wake p99 ratio medportd / cyclictest: {judged(ratios['p99'], Aim('<=', 1.5), 2)}")
    c = ours["compute_us"]
    print(f"empty-tick compute time [us]: p50 {c['p50']:.1f}  p99 {c['p99']:.1f}  "
          f"p99.9 {judged(c['p999'], Aim('<=', 100, 'us'))}  max {c['max']:.1f}")
    print(f"medportd overruns: {ours['overruns']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
