"""`medportd sim`: the daemon's own tick against the simulated station; prints the report.

    medportd sim [--seed N] [--seconds S] [--fast] [--method predictive|direct]
                 [--scenario NAME] [--json] [--plot FILE.png] [--log FILE.csv] [--set sim.K=V]

The work is `medportd.sim.world.simulate`; this module parses, applies the scenario (then the
command line's --set on top) and prints.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from medportd.cli.args import config_overrides, non_negative_int, output_file, plot_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=non_negative_int, default=None, metavar="N",
                        help="seed of every random process (default sim.seed)")
    parser.add_argument("--seconds", type=_seconds, default=None, metavar="S",
                        help="run exactly S simulated seconds (default: until the outcome plus "
                             "sim.world.settle_s, at most sim.world.max_seconds)")
    parser.add_argument("--fast", action="store_true",
                        help="virtual time, world and daemon in lockstep in one process "
                             "(deterministic for a seed, faster than real time)")
    parser.add_argument("--method", choices=("predictive", "direct"), default="predictive",
                        help="predictive (default) or direct: the paper's baseline (IK of the "
                             "filtered pose, no prediction, no feed-forward)")
    parser.add_argument("--scenario", metavar="NAME", default=None,
                        help="a named scenario: calm, paper (the default), rated, "
                             "tracking-gaps, imu-loss, robot-stall (README); --set applies on "
                             "top")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead")
    parser.add_argument("--plot", metavar="FILE.png", default=None, type=plot_file,
                        help="draw aircraft vs TCP per axis and the y error (the paper's "
                             "Fig. 11/12)")
    parser.add_argument("--log", metavar="FILE.csv", default=None, type=output_file,
                        help="write one CSV row per tick (columns: README)")


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not 0.1 <= value <= 3600.0:
        raise argparse.ArgumentTypeError(f"must be 0.1..3600 s, got {text}")
    return value


def run(args, config) -> int:
    from medportd.sim.report import format_report
    from medportd.sim.world import simulate
    from medportd.sim.scenarios import DEFAULT_SCENARIO, scenario_config
    scenario = args.scenario or DEFAULT_SCENARIO
    config = scenario_config(config, scenario, config_overrides(args))
    seed = config.sim.seed if args.seed is None else args.seed
    started = time.monotonic()
    report = simulate(config, seed=seed, method=args.method, seconds=args.seconds,
                      fast=args.fast, log_path=args.log, plot_path=args.plot,
                      scenario=scenario)
    wall_s = time.monotonic() - started
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report, wall_s))
        if args.log:
            print(f"  log          {args.log}")
        if args.plot:
            print(f"  plot         {args.plot}")
    sys.stdout.flush()
    return 0
