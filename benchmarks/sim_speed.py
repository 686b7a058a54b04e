"""`medportd sim --fast`: how much faster than real time, and what a few seeds give.

For each seed: one fast run of the scenario (default `paper`), its outcome, catch time,
tracking error in SYNC (y p99), lag, Δ at the catch and the force; then the wall-clock and CPU
time it took and the speed against real time (simulated seconds / wall seconds). The aim: at
least 5x real time per process, so that a 200-run campaign of 10-15 s runs on two cores
(`--jobs 2`) fits 10 minutes (issue 11); the last line projects that campaign's length from the
measured speed. On a shared machine the wall figure depends on the neighbours: the CPU figure
(simulated seconds / this process's CPU seconds) says what an idle core would give, less the
kernel's pty hand-overs. Compare two trees with wall-clock A/B pairs, not one figure alone.

    python benchmarks/sim_speed.py [--seeds 1 2 3] [--scenario paper] [--method predictive]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_common import Aim, add_config_arguments, judged  # noqa: E402
from medportd.config import load_config  # noqa: E402

SPEED_AIM = Aim(">=", 5.0, "x")
CAMPAIGN_AIM = Aim("<=", 10.0, "min")     # 200 runs, --jobs 2 (issue 11)
CAMPAIGN_RUNS, CAMPAIGN_JOBS = 200, 2


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--scenario", default="paper")
    parser.add_argument("--method", default="predictive", choices=("predictive", "direct"))
    parser.add_argument("--seconds", type=float, default=None,
                        help="run length (default: until the outcome plus settle_s)")
    args = parser.parse_args(argv)
    from medportd.sim.scenarios import scenario_config
    from medportd.sim.world import simulate
    config = scenario_config(load_config(args.config), args.scenario, args.overrides)
    print(f"medportd sim --fast, scenario {args.scenario}, method {args.method}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print(f"{'seed':>5} {'outcome':>8} {'catch':>7} {'y p99':>7} {'lag':>6} {'dy@catch':>9} "
          f"{'F max':>7} {'sim':>6} {'wall':>6} {'cpu':>6} {'x wall':>7} {'x cpu':>6}  detail")
    print(f"{'':>5} {'':>8} {'[s]':>7} {'[mm]':>7} {'[ms]':>6} {'[mm]':>9} {'[N]':>7} "
          f"{'[s]':>6} {'[s]':>6} {'[s]':>6}")
    simulated = wall = cpu = 0.0
    for seed in args.seeds:
        w0, c0 = time.monotonic(), time.process_time()
        r = simulate(config, seed=seed, method=args.method, seconds=args.seconds, fast=True,
                     scenario=args.scenario)
        dw, dc = time.monotonic() - w0, time.process_time() - c0
        simulated, wall, cpu = simulated + r["simulated_s"], wall + dw, cpu + dc
        y99 = (r["tracking_error_mm"]["y"] or {}).get("p99")
        dy = (r["capture_delta"] or {}).get("y_mm")
        print(f"{seed:>5} {r['outcome']:>8} {_f(r['catch_time_s'], 2):>7} {_f(y99, 1):>7} "
              f"{_f(r['lag_ms'], 1):>6} {_f(dy, 1):>9} {r['max_force_n']:>7.1f} "
              f"{r['simulated_s']:>6.1f} {dw:>6.1f} {dc:>6.1f} {r['simulated_s'] / dw:>7.2f} "
              f"{r['simulated_s'] / dc:>6.2f}  {r['outcome_detail'] or ''}", flush=True)
    print(f"speed against real time (wall, all seeds): {judged(simulated / wall, SPEED_AIM, 2)}")
    print(f"speed against real time (CPU of this process): "
          f"{judged(simulated / cpu, SPEED_AIM, 2)}")
    per_run_s = simulated / len(args.seeds)
    for label, seconds in (("wall", wall), ("CPU", cpu)):
        minutes = CAMPAIGN_RUNS * per_run_s / (simulated / seconds) / CAMPAIGN_JOBS / 60.0
        print(f"{CAMPAIGN_RUNS}-run campaign, --jobs {CAMPAIGN_JOBS}, at the {label} speed "
              f"({per_run_s:.1f} s per run): {judged(minutes, CAMPAIGN_AIM, 1)}")
    return 0


def _f(value, decimals: int) -> str:
    return "-" if value is None else f"{value:.{decimals}f}"


if __name__ == "__main__":
    sys.exit(main())
