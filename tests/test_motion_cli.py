"""`medportd kinematics fk|ik` and `medportd taskspace`: output contracts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from medportd.cli.main import main

from conftest import CONFIG_PATH


def run_json(capsys, *argv) -> tuple[int, dict]:
    code = main(["--config", str(CONFIG_PATH), *argv])
    return code, json.loads(capsys.readouterr().out)


def test_fk_json_gives_position_rotation_and_rpy(capsys):
    code, out = run_json(capsys, "kinematics", "fk", "0", "0", "0", "0", "0", "0",
                         "--frame", "flange", "--json")
    assert code == 0
    assert out["schema"] == "medportd.kinematics.fk/2" and out["frame"] == "flange"
    # Default mount: ROBOT frame at station z 0.75, so base_link at 0.475 (0.975 + 0.475).
    assert np.allclose(out["position_m"], [0.67, 0.162, 1.45], atol=1e-9)
    assert np.array(out["rotation"]).shape == (3, 3) and np.allclose(out["rotation"], np.eye(3))
    assert np.allclose(out["rpy_rad"], [0, 0, 0])


def test_ik_json_round_trips_through_fk(capsys):
    code, out = run_json(capsys, "kinematics", "ik", "0.6", "0.1", "1.5", "0.2", "--json")
    assert code == 0
    assert out["status"] == "OK" and out["condition"] > 1.0 and len(out["q_rad"]) == 6
    code, pose = run_json(capsys, "kinematics", "fk", *map(str, out["q_rad"]), "--json")
    assert np.allclose(pose["position_m"], [0.6, 0.1, 1.5], atol=1e-4)
    assert np.allclose(pose["rpy_rad"], [0.0, 0.0, 0.2], atol=1e-4)


def test_ik_unreachable_target_exits_1(capsys):
    code, out = run_json(capsys, "kinematics", "ik", "3", "0", "1.5", "0", "--json")
    assert code == 1 and out["status"] == "OUT_OF_RANGE"


def test_fk_text_output(capsys):
    assert main(["--config", str(CONFIG_PATH), "kinematics", "fk", "0", "0", "0", "0", "1.5708",
                 "0"]) == 0
    assert "position_m" in capsys.readouterr().out


def test_taskspace_json_reports_reachability_per_slice(capsys, tmp_path):
    plot = tmp_path / "t.png"
    code, out = run_json(capsys, "taskspace", "--step", "0.2", "--json", "--plot", str(plot))
    assert code == 0
    assert out["schema"] == "medportd.taskspace/1"
    assert out["points"] == 4 * 6 * 3
    assert 0.9 <= out["reachable_fraction"] <= 1.0
    assert len(out["slices"]) == 6
    for row in out["slices"]:
        assert set(row) == {"y_m", "reachable_fraction", "well_conditioned_fraction",
                            "condition_median", "condition_max"}
    assert plot.stat().st_size > 1000


def test_taskspace_finds_the_unreachable_part_of_the_papers_volume(capsys):
    code, out = run_json(capsys, "--set", "catch.task_space.x_m=[0.0,1.2]",
                         "--set", "catch.task_space.y_m=[-1.2,1.2]",
                         "--set", "catch.task_space.z_m=[1.0,2.0]",
                         "taskspace", "--step", "0.4", "--json")
    assert code == 0
    assert out["reachable_fraction"] < 0.8
    assert [1.2, 1.2, 2.0] in out["unreachable_m"]


@pytest.mark.parametrize("argv", [["kinematics"], ["kinematics", "fk", "1", "2"]])
def test_bad_arguments_exit_with_usage(argv):
    with pytest.raises(SystemExit):
        main(argv)
