"""`medportd taskspace`: reachability and Jacobian conditioning over the task space T (Fig. 5b).

Samples T (`catch.task_space`, station frame) on a grid, solves IK in the configuration type
(`robot.config_lower_rad .. config_upper_rad`) for the catch orientation (gripper level, yaw
`--yaw`), and reports the reachable fraction and the condition number per vertical slice
(constant y). `--plot FILE.png` draws the slices like the paper's figure.

A grid of more than MAX_GRID_POINTS points is refused before anything is allocated. Progress
(points done per slice) goes to stderr when stderr is a terminal, or with `--progress`.
"""

from __future__ import annotations

import json
import math
import sys

from medportd.cli.args import (UsageError, finite_float, plot_file, positive_float, positive_int,
                               write_error)

SCHEMA = "medportd.taskspace/1"
MAX_GRID_POINTS = 1_000_000     # ~64 MB of results and a few minutes of IK


def add_arguments(parser) -> None:
    parser.add_argument("--step", type=positive_float, default=0.05, metavar="M",
                        help="grid spacing [m] (default 0.05)")
    parser.add_argument("--yaw", type=finite_float, default=0.0, metavar="RAD",
                        help="catch yaw of the gripper [rad] (default 0)")
    parser.add_argument("--plot", metavar="FILE.png", type=plot_file,
                        help="draw the vertical slices to FILE.png")
    parser.add_argument("--slices", type=positive_int, default=3, metavar="N",
                        help="slices drawn in the plot (default 3, as in the paper)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--progress", action="store_true",
                        help="report progress on stderr (default: only when it is a terminal)")


def grid_points(config, step_m: float) -> int:
    """How many points the grid of T has at `step_m` (nothing allocated)."""
    from medportd.motion.taskspace import grid_count
    task_space = config.catch.task_space
    return math.prod(grid_count(lo_hi, step_m)
                     for lo_hi in (task_space.x_m, task_space.y_m, task_space.z_m))


def _progress_printer(enabled: bool):
    if not enabled:
        return None
    overwrite = sys.stderr.isatty()

    def report(done: int, total: int, y_m: float) -> None:
        text = f"taskspace: {done}/{total} points ({100 * done / total:.0f} %), y = {y_m:+.3f} m"
        if overwrite:
            sys.stderr.write("\r" + text + ("\n" if done == total else ""))
        else:
            sys.stderr.write(text + "\n")
        sys.stderr.flush()
    return report


def run(args, config) -> int:
    import numpy as np

    from medportd.motion.taskspace import analyse
    from medportd.report.figures import percent_text

    points = grid_points(config, args.step)
    if points > MAX_GRID_POINTS:
        raise UsageError(f"--step {args.step:g}: the grid of T would have {points:.3g} points; "
                         f"the limit is {MAX_GRID_POINTS:,} (a coarser --step)")
    result = analyse(config, step_m=args.step, yaw_rad=args.yaw,
                     progress=_progress_printer(args.progress or sys.stderr.isatty()))
    reachable = result.reachable
    cond = result.condition[reachable]
    task_space = config.catch.task_space
    report = {
        "schema": SCHEMA,
        "task_space": {"x_m": list(task_space.x_m), "y_m": list(task_space.y_m),
                       "z_m": list(task_space.z_m)},
        "station_from_base": {"xyz_m": list(config.frames.station_from_base.xyz_m),
                              "rpy_rad": list(config.frames.station_from_base.rpy_rad)},
        "config_lower_rad": list(config.robot.config_lower_rad),
        "config_upper_rad": list(config.robot.config_upper_rad),
        "yaw_rad": args.yaw,
        "step_m": args.step,
        "points": int(reachable.size),
        "reachable_fraction": float(reachable.mean()),
        "well_conditioned_fraction": float(result.well_conditioned.mean()),
        "max_condition": result.max_condition,
        "condition_median": float(np.median(cond)) if cond.size else None,
        "condition_p95": float(np.percentile(cond, 95)) if cond.size else None,
        "condition_max": float(cond.max()) if cond.size else None,
        "unreachable_m": [[float(result.x_m[ix]), float(result.y_m[iy]), float(result.z_m[iz])]
                          for iy, ix, iz in zip(*np.nonzero(~reachable))],
        "slices": result.slice_summary(),
    }
    if args.plot:
        try:
            _plot(result, args.plot, args.slices, args.yaw)
        except OSError as exc:
            raise write_error("--plot", args.plot, exc) from None
        report["plot"] = args.plot
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"task space T: x {task_space.x_m} y {task_space.y_m} z {task_space.z_m} m, "
          f"grid {args.step} m, {report['points']} points, yaw {args.yaw} rad")
    reached, conditioned = int(reachable.sum()), int(result.well_conditioned.sum())
    print(f"reachable {percent_text(report['reachable_fraction'])} % ({reached} of "
          f"{report['points']}), condition <= {result.max_condition:g}: "
          f"{percent_text(report['well_conditioned_fraction'])} % ({conditioned})")
    if cond.size:
        print(f"condition median {report['condition_median']:.1f}, p95 "
              f"{report['condition_p95']:.1f}, max {report['condition_max']:.1f}")
    print(f"{'y [m]':>7} {'reach %':>8} {'ok %':>6} {'cond med':>9} {'cond max':>9}")
    for row in report["slices"]:
        med = "-" if row["condition_median"] is None else f"{row['condition_median']:.1f}"
        top = "-" if row["condition_max"] is None else f"{row['condition_max']:.1f}"
        print(f"{row['y_m']:7.2f} {percent_text(row['reachable_fraction']):>8} "
              f"{percent_text(row['well_conditioned_fraction']):>6} {med:>9} {top:>9}")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0


def _plot(result, path: str, slices: int, yaw_rad: float = 0.0) -> None:
    """One x-z panel per vertical slice (constant y), condition number colour-coded, unreachable
    points grey: the paper's Fig. 5b unfolded into a row of panels (medportd.report)."""
    from medportd.report.taskspace_plot import write_plot

    write_plot(result, path, slices, yaw_rad)
