"""The catch campaign of issue 11: the predictive method against the paper's direct baseline.

Runs fast simulated catches (`medportd.sim.campaign`, the code behind `medportd campaign`):

1. `paper` scenario, predictive method, `--runs` runs (default 200) on `--jobs` processes
   (default 2), timed: the wall time of this campaign is the "200 runs in <= 10 minutes" figure;
2. the direct baseline on the same seeds (setpoint = IK of the current filtered pose, no
   prediction, no feed-forward), printed side by side;
3. `rated` and `tracking-gaps`, predictive, `--other-runs` runs each (default: `--runs`).

Prints every figure of issue 11's "What it must show" with its aim and a verdict computed from
the two (the direct column is for comparison: its verdicts say how the baseline would fare).
Figures (medportd.sim.campaign and README "Monte Carlo campaigns"): success rate (the point
estimate, with its 95 % Wilson interval); SYNC tracking error p99 = the p99 of the runs' p99s;
Δz where the jaws meet the fuselage = the range of `capture_delta.z_mm` over the runs that
closed the jaws; yaw p99 = p99 of the runs' p99s; lag = the p99 of the runs' lags (runs whose
lag is not determined, standard error > 2 ms, report none and are left out; the count is printed)
and the lag pooled over every run's fit (inverse-variance weighted, judged on estimate + 2 sigma).

    python benchmarks/catch_campaign.py [--runs 200] [--jobs 2] [--seed 1] [--other-runs N]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_common import Aim, add_config_arguments, figure_text, verdict_word  # noqa: E402
from medportd.config import load_config  # noqa: E402
from medportd.sim import campaign  # noqa: E402
from medportd.sim.scenarios import scenario_config  # noqa: E402

CAMPAIGN_AIM = Aim("<=", 600.0, "s")      # 200 runs with --jobs 2 on a 2-core machine
SUCCESS_PAPER = Aim(">=", 99.0, "%")
SUCCESS_RATED = Aim(">=", 90.0, "%")
NONE_MISSED = Aim("<=", 0)
DY_P99 = Aim("<=", 10.0, "mm")
DX_P99 = Aim("<=", 30.0, "mm")
DZ_TOP, DZ_BOTTOM = Aim("<=", 0.0, "mm"), Aim(">=", -45.0, "mm")
YAW_P99 = Aim("<=", 5.0, "deg")
LAG = Aim("<=", 8.0, "ms")


def run(config, scenario: str, method: str, seeds: list[int], jobs: int, overrides):
    """(summary, details, wall seconds) of one campaign."""
    run_one = campaign.SimulationRun(scenario_config(config, scenario, overrides), method=method)
    print(f"-- {scenario}, {method}: {len(seeds)} runs on {jobs} processes", file=sys.stderr)
    started = time.monotonic()
    records = campaign.run_campaign(run_one, seeds, jobs=jobs)
    wall_s = time.monotonic() - started
    return campaign.summarize(records), campaign.details(records), wall_s


def judge(aims, *values) -> bool | None:
    """Every aim met by every value; None (no verdict) when a figure is missing."""
    if any(v is None for v in values):
        return None
    return all(aim.met(*values) for aim in aims)


def text(value, decimals: int, aim: Aim | None = None) -> str:
    return "-" if value is None else figure_text(value, decimals, aim)


def figures(summary: dict, extra: dict) -> list[tuple[str, str, str, bool | None]]:
    """(figure, value, aim, verdict) rows of the paper scenario (issue 11)."""
    te = summary["tracking_error_mm"]
    lo, hi = summary["success_ci95"]
    rate = 100 * summary["success_rate"]
    capture = extra["capture_mm"]
    z_lo, z_hi = capture["z_min"], capture["z_max"]
    pooled = extra["lag_pooled_ms"]
    return [
        ("success rate [%] [95 % Wilson interval]",
         f"{text(rate, 1, SUCCESS_PAPER)} [{100 * lo:.1f}, {100 * hi:.1f}]", str(SUCCESS_PAPER),
         judge([SUCCESS_PAPER], rate)),
        ("missed (unsafe)", str(summary["missed"]), "= 0", judge([NONE_MISSED],
                                                                 summary["missed"])),
        ("SYNC |dy| p99 [mm]", text(te["y"]["p99"], 1, DY_P99), str(DY_P99),
         judge([DY_P99], te["y"]["p99"])),
        ("SYNC |dx| p99 [mm]", text(te["x"]["p99"], 1, DX_P99), str(DX_P99),
         judge([DX_P99], te["x"]["p99"])),
        (f"dz where the jaws met the fuselage [mm] ({capture['closed']} runs)",
         f"{text(z_lo, 1, DZ_BOTTOM)} .. {text(z_hi, 1, DZ_TOP)}", "-45 .. 0",
         None if z_lo is None else DZ_BOTTOM.met(z_lo) and DZ_TOP.met(z_hi)),
        ("yaw p99 [deg]", text(extra["yaw_error_deg"]["p99"], 2, YAW_P99), str(YAW_P99),
         judge([YAW_P99], extra["yaw_error_deg"]["p99"])),
        (f"lag, p99 of the runs that determine it [ms] ({extra['lag_ms']['runs']} runs)",
         text(extra["lag_ms"]["p99"], 1, LAG), str(LAG),
         judge([LAG], extra["lag_ms"]["p99"])),
        (f"lag pooled over {pooled['runs']} runs, estimate + 2 sigma [ms]",
         f"{text(pooled['estimate'], 1)} +- {text(pooled['sigma'], 1)}", str(LAG),
         None if pooled["estimate"] is None else
         judge([LAG], pooled["estimate"] + 2 * pooled["sigma"])),
    ]


def main(argv=None) -> int:
    from medportd.cli.args import positive_int
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive_int, default=200)
    parser.add_argument("--other-runs", type=positive_int, default=None,
                        help="runs of the rated and tracking-gaps campaigns (default --runs)")
    parser.add_argument("--jobs", type=positive_int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    add_config_arguments(parser)
    args = parser.parse_args(argv)
    config = load_config(args.config, args.overrides)
    seeds = campaign.campaign_seeds(args.seed, args.runs)
    other = campaign.campaign_seeds(args.seed, args.other_runs or args.runs)

    predictive, predictive_extra, wall_s = run(config, "paper", "predictive", seeds, args.jobs,
                                               args.overrides)
    direct, direct_extra, _ = run(config, "paper", "direct", seeds, args.jobs, args.overrides)
    rated, _, _ = run(config, "rated", "predictive", other, args.jobs, args.overrides)
    gaps, _, _ = run(config, "tracking-gaps", "predictive", other, args.jobs, args.overrides)

    print(f"paper scenario, {args.runs} runs (seeds {seeds[0]}..{seeds[-1]})")
    print(f"{'figure':52s} {'predictive':>20s} {'direct':>20s} {'aim':>10s}  verdict "
          f"(predictive / direct)")
    for (name, value, aim, ok), (_, d_value, _, d_ok) in zip(
            figures(predictive, predictive_extra), figures(direct, direct_extra)):
        print(f"{name:52s} {value:>20s} {d_value:>20s} {aim:>10s}  {verdict_word(ok)} / "
              f"{verdict_word(d_ok)}")
    for label, summary in (("predictive", predictive), ("direct", direct)):
        print(f"  {label}: caught {summary['caught']}, missed {summary['missed']}, aborted "
              f"{summary['aborted']} {summary['abort_reasons'] or ''}, timeout "
              f"{summary['timeout']}; not caught: {summary['seeds'][:20]}")
    dy = direct["tracking_error_mm"]["y"]
    print(f"direct baseline against the paper's measurement (~116 ms lag, y outside +-20 mm): "
          f"lag median {text(direct_extra['lag_ms']['p50'], 1)} ms, SYNC |dy| p99 "
          f"{text(dy['p99'], 1)} mm, max {text(dy['max'], 1)} mm")

    lo, hi = rated["success_ci95"]
    rated_rate = 100 * rated["success_rate"]
    print(f"rated scenario, {len(other)} runs: success {text(rated_rate, 1, SUCCESS_RATED)} % "
          f"[{100 * lo:.1f}, {100 * hi:.1f}] (aim {SUCCESS_RATED}: "
          f"{verdict_word(SUCCESS_RATED.met(rated_rate))}); missed {rated['missed']} (aim 0: "
          f"{verdict_word(NONE_MISSED.met(rated['missed']))}); aborted {rated['aborted']} "
          f"{rated['abort_reasons'] or ''}, timeout {rated['timeout']}")
    print(f"tracking-gaps scenario, {len(other)} runs: missed {gaps['missed']} (aim 0, gaps "
          f"over the limit abort cleanly: {verdict_word(NONE_MISSED.met(gaps['missed']))}); "
          f"caught {gaps['caught']}, aborted {gaps['aborted']} {gaps['abort_reasons'] or ''}, "
          f"timeout {gaps['timeout']}")
    judged_time = verdict_word(CAMPAIGN_AIM.met(wall_s)) if args.runs >= 200 and \
        args.jobs == 2 else "- (the aim is for 200 runs with --jobs 2)"
    print(f"wall time of the {args.runs}-run paper campaign with --jobs {args.jobs}: "
          f"{text(wall_s, 0, CAMPAIGN_AIM)} s ({wall_s / args.runs:.2f} s per run; aim "
          f"{CAMPAIGN_AIM} for 200 runs with --jobs 2): {judged_time}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
