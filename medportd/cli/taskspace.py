"""`medportd taskspace`: reachability and Jacobian conditioning over the task space T (Fig. 5b).

Samples T (`catch.task_space`, station frame) on a grid, solves IK in the configuration type
(`robot.config_lower_rad .. config_upper_rad`) for the catch orientation (gripper level, yaw
`--yaw`), and reports the reachable fraction and the condition number per vertical slice
(constant y). `--plot FILE.png` draws the slices like the paper's figure.
"""

from __future__ import annotations

import json
import math

SCHEMA = "medportd.taskspace/1"


def add_arguments(parser) -> None:
    parser.add_argument("--step", type=float, default=0.05, metavar="M",
                        help="grid spacing [m] (default 0.05)")
    parser.add_argument("--yaw", type=float, default=0.0, metavar="RAD",
                        help="catch yaw of the gripper [rad] (default 0)")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the vertical slices to FILE.png")
    parser.add_argument("--slices", type=int, default=3, metavar="N",
                        help="slices drawn in the plot (default 3, as in the paper)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args, config) -> int:
    import numpy as np

    from medportd.motion.taskspace import analyse
    from medportd.report.figures import percent_text

    if not (args.step > 0.0 and math.isfinite(args.step)):
        print("medportd taskspace: --step must be a positive number of metres")
        return 2
    result = analyse(config, step_m=args.step, yaw_rad=args.yaw)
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
        _plot(result, args.plot, args.slices, args.yaw)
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
