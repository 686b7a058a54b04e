"""Real-time `medportd sim`: the daemon's tick under SCHED_FIFO against the simulated station,
for a fixed length (default 60 s): overruns, garbage collections and compute time.

Aims (issue 11): 0 overruns on an idle machine, 0 garbage collections, compute p99.9 <= 1 ms.
The daemon is its own process (`python -m medportd`, SCHED_FIFO on `rt.cpus` where this user
may set it); the world and its simulators run in this process on the other CPUs. The figures
come from the daemon's recorder ring over the whole run, as `medportctl latency` reads it. The
machine's load average is printed with them: on a shared machine other processes' time on the
daemon's CPU, or on the simulated controller's, shows up as overruns.

    python benchmarks/sim_realtime.py [--seconds 60] [--seed 1] [--scenario paper]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_common import Aim, add_config_arguments, judged  # noqa: E402
from medportd.config import load_config  # noqa: E402

OVERRUNS = Aim("<=", 0)
GC = Aim("<=", 0)
COMPUTE_P999 = Aim("<=", 1000.0, "us")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--method", default="predictive", choices=("predictive", "direct"))
    args = parser.parse_args(argv)
    from medportd.sim.realtime import realtime_allowed
    from medportd.sim.report import format_report
    from medportd.sim.scenarios import scenario_config
    from medportd.sim.world import simulate
    config = scenario_config(load_config(args.config), args.scenario, args.overrides)
    load_before = os.getloadavg()[0]
    report = simulate(config, seed=args.seed, method=args.method, seconds=args.seconds,
                      fast=False, scenario=args.scenario)
    print(format_report(report))
    tick = report["tick"]
    print(f"daemon: {'SCHED_FIFO' if realtime_allowed(config.rt.priority) else '--no-rt'} on "
          f"CPUs {list(config.rt.cpus)}; load average before {load_before:.1f}, after "
          f"{os.getloadavg()[0]:.1f}; {report['ticks']} ticks over {report['simulated_s']:.1f} s")
    print(f"overruns:        {judged(tick['overruns'], OVERRUNS, 0)}")
    print(f"gc collections:  {judged(report['gc_collections'], GC, 0)}")
    compute = tick["compute_us"]
    print(f"compute p99.9:   {judged(compute['p999'], COMPUTE_P999, 0)} "
          f"(p50 {compute['p50']:.0f}, p99 {compute['p99']:.0f}, max {compute['max']:.0f} us)")
    wake = tick["wake_us"]
    if wake["p99"] is not None:
        print(f"wake (deadline-woken ticks): p99 {wake['p99']:.0f} us, max {wake['max']:.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
