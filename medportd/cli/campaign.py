"""`medportd campaign`: many seeded fast simulations (Monte Carlo), aggregated.

Runs `--runs N` fast simulated catches with the seeds S, S+1, ... (`--seed`, default
`sim.seed`) across `--jobs J` local processes, or on a Dask cluster with `--scheduler ADDRESS`,
and reports the success rate with its 95 % Wilson interval, the outcomes by kind and abort
reason, and the distributions of tracking error and catch time (medportd.sim.campaign).
"""

from __future__ import annotations

import json
import os
import time


def _default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:   # not Linux
        return os.cpu_count() or 1


def add_arguments(parser) -> None:
    from medportd.cli.args import non_negative_int, positive_float, positive_int
    from medportd.sim.scenarios import DEFAULT_SCENARIO, SCENARIOS

    parser.add_argument("--runs", type=positive_int, required=True, metavar="N",
                        help="number of simulated catches")
    parser.add_argument("--seed", type=non_negative_int, metavar="S",
                        help="seed of the first run; the others follow S+1, S+2, ... "
                             "(default: sim.seed)")
    parser.add_argument("--jobs", type=positive_int, default=None, metavar="J",
                        help="local worker processes (default: the CPUs this process may use)")
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, metavar="NAME",
                        help=f"simulated conditions: {', '.join(SCENARIOS)} "
                             f"(default {DEFAULT_SCENARIO})")
    parser.add_argument("--method", choices=("predictive", "direct"), default="predictive",
                        help="predictive (default) or the paper's direct baseline")
    parser.add_argument("--seconds", type=positive_float, default=None, metavar="S",
                        help="simulated length of each run (default: the simulator's)")
    parser.add_argument("--json", action="store_true", help="print the aggregate as JSON")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on the Dask distributed scheduler at ADDRESS (e.g. "
                             "tcp://10.0.0.5:8786; needs the [cluster] extra)")
    parser.add_argument("--connect-timeout", type=positive_float, default=10.0, metavar="S",
                        help="how long to wait for the --scheduler to answer (default 10 s)")


def run(args, config) -> int:
    from medportd.cli.args import config_overrides
    from medportd.sim import campaign
    from medportd.sim.scenarios import SCENARIOS, scenario_config

    # the --set overrides are already in `config`; applied again after the scenario they win
    config = scenario_config(config, args.scenario, config_overrides(args))
    first_seed = config.sim.seed if args.seed is None else args.seed
    seeds = campaign.campaign_seeds(first_seed, args.runs)
    jobs = min(args.jobs or _default_jobs(), args.runs)
    run_one = campaign.SimulationRun(config, method=args.method, seconds=args.seconds)
    started = time.monotonic()
    records = campaign.run_campaign(run_one, seeds, jobs=jobs, scheduler=args.scheduler,
                                    connect_timeout_s=args.connect_timeout)
    wall_s = time.monotonic() - started
    summary = campaign.summarize(records)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{jobs} local processes"
    print(f"campaign: {summary['runs']} runs, seeds {seeds[0]}..{seeds[-1]}, scenario "
          f"{args.scenario} ({SCENARIOS[args.scenario][0]}), method {args.method}")
    print(f"ran on {where} in {wall_s:.1f} s")
    print(format_report(summary, campaign.details(records)))
    return 0


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_report(summary: dict, extra: dict) -> str:
    """The readable report of one campaign (summary: the --json object; extra: details())."""
    runs = summary["runs"]
    lo, hi = summary["success_ci95"]
    lines = [f"caught   {summary['caught']:6d}  {100 * summary['success_rate']:5.1f} %  "
             f"(95 % Wilson interval {100 * lo:.1f} ... {100 * hi:.1f} %)"]
    for kind in ("missed", "aborted", "timeout"):
        lines.append(f"{kind:8s} {summary[kind]:6d}  {100 * summary[kind] / runs:5.1f} %")
    if summary["abort_reasons"]:
        lines.append("abort reasons:")
        lines += [f"  {count:6d}  {reason}" for reason, count in summary["abort_reasons"].items()]
    lines.append("tracking error in SYNC, true catch point vs true TCP, gripper frame [mm]")
    lines.append("        median p50   p99 of p99s   max")
    for axis in ("x", "y", "z"):
        row = summary["tracking_error_mm"][axis]
        lines.append(f"  {axis}   {_fmt(row['p50'], '10.1f')}   {_fmt(row['p99'], '11.1f')}   "
                     f"{_fmt(row['max'], '6.1f')}")
    yaw = extra["yaw_error_deg"]
    lines.append(f"yaw error [deg]: median p50 {_fmt(yaw['p50'], '.2f')}, p99 of p99s "
                 f"{_fmt(yaw['p99'], '.2f')}, max {_fmt(yaw['max'], '.2f')}")
    lag = extra["lag_ms"]
    lines.append(f"lag TCP behind aircraft [ms]: median {_fmt(lag['p50'], '.1f')}, p99 "
                 f"{_fmt(lag['p99'], '.1f')}, max {_fmt(lag['max'], '.1f')} (the {lag['runs']} "
                 f"runs that determine it)")
    pooled = extra["lag_pooled_ms"]
    lines.append(f"lag pooled over the {pooled['runs']} runs that fit one [ms]: "
                 f"{_fmt(pooled['estimate'], '.1f')} +- {_fmt(pooled['sigma'], '.1f')} "
                 f"(chi2/dof {_fmt(pooled['chi2_dof'], '.2f')})")
    capture = extra["capture_mm"]
    if capture["closed"]:
        lines.append(f"where the jaws met the fuselage ({capture['closed']} runs), TCP - catch "
                     f"point [mm]: |x| <= {capture['x_abs_max']:.1f}, |y| <= "
                     f"{capture['y_abs_max']:.1f}, z {capture['z_min']:.1f} ... "
                     f"{capture['z_max']:.1f} (tolerance +-60, +-20, -45 ... 0)")
    catch = summary["catch_time_s"]
    lines.append(f"catch time [s]: p50 {_fmt(catch['p50'], '.2f')}, p99 {_fmt(catch['p99'], '.2f')}"
                 f"; largest force on the fuselage {_fmt(extra['max_force_n'], '.1f')} N")
    if summary["seeds"]:
        shown = ", ".join(map(str, summary["seeds"][:20]))
        more = f" and {len(summary['seeds']) - 20} more" if len(summary["seeds"]) > 20 else ""
        lines.append(f"not caught: seeds {shown}{more} (medportd sim --fast --seed N)")
    return "\n".join(lines)
