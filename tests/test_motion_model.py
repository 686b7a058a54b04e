"""The HC10DT P model: URDF as package data, FK check values, the station mount and the TCP."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medportd.config import Config, Pose, RobotConfig
from medportd.errors import ConfigError
from medportd.frames import rotation_from_euler
from medportd.motion.model import Hc10dtpModel, urdf_text

DEG = math.pi / 180.0

# docs/hc10dtp-kinematics.md §3 "Check values": flange origin in base_link [m].
CHECK_VALUES = [
    ((0, 0, 0, 0, 0, 0), (0.670, 0.162, 0.975)),
    ((90 * DEG, 0, 0, 0, 0, 0), (-0.162, 0.670, 0.975)),
    ((0, 90 * DEG, 0, 0, 0, 0), (0.700, 0.162, -0.395)),
    ((0, 0, 90 * DEG, 0, 0, 0), (0.000, 0.162, 1.645)),
    ((0, 0, 0, 0, 90 * DEG, 0), (0.500, 0.162, 1.145)),
]


def base_link_model(robot: RobotConfig | None = None) -> Hc10dtpModel:
    """A model whose station frame is base_link (the ROBOT frame sits 0.275 m above it)."""
    return Hc10dtpModel(robot or RobotConfig(), Pose(xyz_m=(0.0, 0.0, 0.275)))


def test_urdf_is_package_data_with_the_hc10dtp_joints():
    text = urdf_text()
    for name in ("joint_1_s", "joint_2_l", "joint_3_u", "joint_4_r", "joint_5_b", "joint_6_t",
                 '"flange"', '"tool0"'):
        assert name in text


@pytest.mark.parametrize("q,expected", CHECK_VALUES)
def test_flange_matches_the_reference_check_values(q, expected):
    model = base_link_model()
    position, _ = model.fk(np.array(q, dtype=float), model.frame_id("flange"))
    assert np.abs(position - np.array(expected)).max() < 1e-6


def test_flange_at_the_mixed_check_pose():
    model = base_link_model()
    position, _ = model.fk(np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]), model.frame_id("flange"))
    # The reference gives four decimals for this pose.
    assert np.abs(position - np.array([0.7618, 0.2583, 1.0378])).max() < 5e-5


def test_tool0_axes_at_zero():
    model = base_link_model()
    _, rotation = model.fk(np.zeros(6), model.frame_id("tool0"))
    expected = np.array([[0, 0, 1], [0, -1, 0], [1, 0, 0]], dtype=float)  # columns x, y, z
    assert np.abs(rotation - expected).max() < 1e-9


def test_robot_frame_sits_at_the_mounting_pose():
    mount = Pose(xyz_m=(0.1, -0.2, 0.75), rpy_rad=(0.0, 0.0, 0.3))
    model = Hc10dtpModel(RobotConfig(), mount)
    position, rotation = model.fk(np.zeros(6), model.frame_id("base"))
    assert np.abs(position - np.array(mount.xyz_m)).max() < 1e-12
    assert np.abs(rotation - rotation_from_euler(0.0, 0.0, 0.3)).max() < 1e-12


def test_tcp_is_the_configured_offset_from_the_flange():
    model = Hc10dtpModel(RobotConfig(), Config().frames.station_from_base)
    q = np.array([0.2, 0.3, -0.2, 0.1, 1.8, -0.4])
    flange_p, flange_r = (a.copy() for a in model.fk(q, model.frame_id("flange")))
    tcp_p, tcp_r = model.fk(q)
    tcp = RobotConfig().flange_from_tcp
    assert np.abs(tcp_p - (flange_p + flange_r @ np.array(tcp.xyz_m))).max() < 1e-12
    assert np.abs(tcp_r - flange_r @ rotation_from_euler(*tcp.rpy_rad)).max() < 1e-12


def test_tcp_points_up_when_the_wrist_is_bent_up():
    model = Hc10dtpModel(RobotConfig(), Pose())
    position, rotation = model.fk(np.array([0, 0, 0, 0, 90 * DEG, 0]))
    assert np.abs(rotation - np.eye(3)).max() < 1e-12       # level, TCP z up, x away from the base
    assert np.abs(position - np.array([0.5, 0.162, 0.7 + 0.17 + 0.2])).max() < 1e-12


def test_joint_names_must_match_the_urdf():
    robot = RobotConfig(joint_names=("s", "l", "u", "r", "b", "t"))
    with pytest.raises(ConfigError, match="robot.joint_names"):
        Hc10dtpModel(robot, Pose())


def test_configuration_type_outside_the_joint_ranges_is_a_config_error():
    from medportd.config import parse_config
    text = "robot:\n  config_upper_rad: [2.0, 1.4, 1.4, 1.5, 3.5, 3.5]\n"   # B beyond pi
    with pytest.raises(ConfigError,
                       match=r"^m.yaml:2: robot.config_upper_rad: must not exceed joint_upper"):
        parse_config(text, "m.yaml")


def test_shipped_mount_and_task_space_are_the_analysis_result():
    config = Config()
    assert config.frames.station_from_base.xyz_m == (0.0, 0.0, 0.75)
    ts = config.catch.task_space
    assert (ts.x_m, ts.y_m, ts.z_m) == ((0.3, 0.9), (-0.5, 0.5), (1.3, 1.7))
