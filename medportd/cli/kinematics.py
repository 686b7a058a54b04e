"""`medportd kinematics fk|ik`: commissioning helpers for the HC10DT P model.

`fk Q1 .. Q6 [--frame flange|tcp]` prints the pose of the frame in the station frame;
`ik X Y Z YAW [--seed Q1 .. Q6]` solves the TCP (gripper level, yawed) in the configuration type.
Joint values in rad, positions in m (station frame), angles in rad. Negative numbers in any
notation (`-1e-09`, as `ik --json` prints them) are numbers; `--config`/`--set` go anywhere.
"""

from __future__ import annotations

import json
import math

from medportd.cli.args import add_config_arguments, finite_float, positive_int

FK_SCHEMA = "medportd.kinematics.fk/2"   # /2: rotation is a nested 3x3 list
IK_SCHEMA = "medportd.kinematics.ik/1"
JOINTS = ("s", "l", "u", "r", "b", "t")


def add_arguments(parser) -> None:
    sub = parser.add_subparsers(dest="kinematics_command", metavar="fk|ik", required=True)
    fk = sub.add_parser("fk", help="forward kinematics: joint angles -> pose (station frame)")
    add_config_arguments(fk, level=2)
    for joint in JOINTS:
        fk.add_argument(joint, type=finite_float, help=f"{joint.upper()} axis angle [rad]")
    fk.add_argument("--frame", choices=("tcp", "flange"), default="tcp",
                    help="which frame (default tcp)")
    fk.add_argument("--json", action="store_true", help="print JSON")
    ik = sub.add_parser("ik", help="inverse kinematics: TCP position + yaw -> joint angles")
    add_config_arguments(ik, level=2)
    for axis in ("x", "y", "z"):
        ik.add_argument(axis, type=finite_float, help=f"TCP {axis} in the station frame [m]")
    ik.add_argument("yaw", type=finite_float, help="TCP yaw (gripper level) [rad]")
    ik.add_argument("--seed", type=finite_float, nargs=6, metavar="Q", default=None,
                    help="start from these joint angles [rad] (default: middle of the "
                         "configuration type)")
    ik.add_argument("--iterations", type=positive_int, default=200, metavar="N",
                    help="iteration budget (default 200; a tick uses robot.ik.max_iterations)")
    ik.add_argument("--json", action="store_true", help="print JSON")


def run(args, config) -> int:
    import dataclasses

    import numpy as np

    from medportd.motion.ik import IkSolver, IkStatus
    from medportd.frames import euler_from_rotation
    from medportd.motion.model import Hc10dtpModel

    model = Hc10dtpModel(config.robot, config.frames.station_from_base)
    if args.kinematics_command == "fk":
        q = np.array([getattr(args, joint) for joint in JOINTS], dtype=float)
        position, rotation = model.fk(q, model.frame_id(args.frame))
        rpy = euler_from_rotation(rotation)
        report = {"schema": FK_SCHEMA, "frame": args.frame, "q_rad": q.tolist(),
                  "position_m": position.tolist(), "rotation": rotation.tolist(),
                  "rpy_rad": rpy.tolist()}
        if args.json:
            print(json.dumps(report))
        else:
            print(f"{args.frame} in the station frame:")
            print("  position_m  " + " ".join(f"{v:+.6f}" for v in position))
            print("  rpy_rad     " + " ".join(f"{v:+.6f}" for v in rpy))
            for row in rotation:
                print("  rotation    " + " ".join(f"{v:+.6f}" for v in row))
        return 0

    x, y, z, yaw = args.x, args.y, args.z, args.yaw
    solver = IkSolver(model, config.robot,
                      dataclasses.replace(config.robot.ik, max_iterations=args.iterations))
    if args.seed is not None:
        seed = np.array(args.seed, dtype=float)
    else:
        seed = 0.5 * (np.array(config.robot.config_lower_rad) +
                      np.array(config.robot.config_upper_rad))
    result = solver.solve_yaw(np.array([x, y, z]), yaw, seed)
    report = {"schema": IK_SCHEMA, "target_m": [x, y, z], "yaw_rad": yaw,
              "status": result.status.name, "q_rad": result.q_rad.tolist(),
              "condition": result.condition if math.isfinite(result.condition) else None,
              "iterations": result.iterations,
              "position_error_m": _finite_or_none(result.position_error_m),
              "rotation_error_rad": _finite_or_none(result.rotation_error_rad)}
    if args.json:
        print(json.dumps(report))
    else:
        print(f"status      {result.status.name}")
        print("q_rad       " + " ".join(f"{v:+.6f}" for v in result.q_rad))
        print(f"condition   {result.condition:.2f}")
        print(f"iterations  {result.iterations}, error {result.position_error_m * 1e3:.4f} mm, "
              f"{result.rotation_error_rad * 1e3:.4f} mrad")
    return 0 if result.status in (IkStatus.OK, IkStatus.NEAR_SINGULAR) else 1


def _finite_or_none(value: float):
    return value if math.isfinite(value) else None
