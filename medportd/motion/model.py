"""The HC10DT P kinematic model (pinocchio), expressed in the station frame, with the gripper TCP.

The URDF (`medportd/data/hc10dtp.urdf`, package data) is the HC10DTP-B00 joint table of
`docs/hc10dtp-kinematics.md` §1 "Joints" and §2 "Fixed frames". Two changes are made to the
loaded model so that every placement pinocchio computes is already in the station frame
(DESIGN.md §6):

- the robot's mounting pose `frames.station_from_base` (the controller's ROBOT frame, 0.275 m
  above `base_link`, expressed in the station frame) is folded into the placement of
  `joint_1_s` and of the fixed frames on the universe joint;
- a frame `tcp` is added on `joint_6_t` at `flange * robot.flange_from_tcp`.

Units: m, rad. Joint order S, L, U, R, B, T (the controller's axis order).
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np
import pinocchio as pin

from medportd.config import Pose, RobotConfig
from medportd.errors import ConfigError
from medportd.frames import rotation_from_euler

URDF_RESOURCE = "hc10dtp.urdf"
BASE_HEIGHT_M = 0.275
"""Height of the controller's ROBOT frame (`base`) above `base_link` (S/L axis height)."""


def urdf_text() -> str:
    """The packaged HC10DT P URDF."""
    return (resources.files("medportd") / "data" / URDF_RESOURCE).read_text(encoding="utf-8")


def se3_from_pose(pose: Pose) -> pin.SE3:
    """A config Pose (parent <- child) as a pinocchio SE3."""
    return pin.SE3(rotation_from_euler(*pose.rpy_rad), np.array(pose.xyz_m, dtype=float))


class Hc10dtpModel:
    """Pinocchio model and data of the HC10DT P in the station frame.

    `fk(q)` fills the preallocated `position_m` (3,) and `rotation` (3, 3) of the requested frame
    (TCP by default) and returns them; the arrays are overwritten by the next call. Raises
    ConfigError at construction when the URDF's joints differ from `robot.joint_names`.
    """

    def __init__(self, robot: RobotConfig, station_from_base: Pose):
        model = pin.buildModelFromXML(urdf_text())
        names = tuple(model.names[1:])
        if names != tuple(robot.joint_names):
            raise ConfigError(f"robot.joint_names: the HC10DT P URDF has {', '.join(names)}, "
                              f"the config names {', '.join(robot.joint_names)}")
        base_link_from_base = pin.SE3(np.eye(3), np.array([0.0, 0.0, BASE_HEIGHT_M]))
        self.station_from_base_link = (se3_from_pose(station_from_base)
                                       * base_link_from_base.inverse())
        model.jointPlacements[1] = self.station_from_base_link * model.jointPlacements[1]
        for index in range(len(model.frames)):
            frame = model.frames[index]
            if frame.parentJoint == 0 and frame.name != "universe":
                frame.placement = self.station_from_base_link * frame.placement
                model.frames[index] = frame
        self.flange_frame_id = model.getFrameId("flange")
        flange = model.frames[self.flange_frame_id]
        tcp_placement = flange.placement * se3_from_pose(robot.flange_from_tcp)
        self.tcp_frame_id = model.addFrame(pin.Frame("tcp", flange.parentJoint,
                                                     self.flange_frame_id, tcp_placement,
                                                     pin.FrameType.OP_FRAME))
        self.model = model
        self.data = model.createData()
        self.joint_lower_rad = np.array(robot.joint_lower_rad, dtype=float)
        self.joint_upper_rad = np.array(robot.joint_upper_rad, dtype=float)
        self.position_m = np.zeros(3)
        self.rotation = np.eye(3)
        self._q = np.zeros(6)

    def frame_id(self, frame: str) -> int:
        """'tcp', 'flange', 'tool0', 'base', ...: the pinocchio frame index (ValueError if none)."""
        if not self.model.existFrame(frame):
            raise ValueError(f"no frame {frame!r} in the HC10DT P model")
        return self.model.getFrameId(frame)

    def fk(self, q_rad, frame_id: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pose of a frame (default the TCP) in the station frame: (position_m, rotation).

        Returns the model's preallocated arrays (valid until the next call)."""
        self._q[:] = q_rad
        fid = self.tcp_frame_id if frame_id is None else frame_id
        pin.forwardKinematics(self.model, self.data, self._q)
        placement = pin.updateFramePlacement(self.model, self.data, fid)
        self.position_m[:] = placement.translation
        self.rotation[:] = placement.rotation
        return self.position_m, self.rotation

    def tcp_position(self, q_rad: np.ndarray) -> list:
        """TCP position in the station frame [m] as a list [x, y, z] (q_rad: float array (6,))."""
        pin.forwardKinematics(self.model, self.data, q_rad)
        return pin.updateFramePlacement(self.model, self.data,
                                        self.tcp_frame_id).translation.tolist()


def yaw_of(rotation: np.ndarray) -> float:
    """Z-Y-X yaw of a rotation matrix [rad]."""
    return math.atan2(rotation[1, 0], rotation[0, 0])
