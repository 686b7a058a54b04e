"""Damped-least-squares IK: accuracy, warm start, configuration type, statuses."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from medportd.config import Config
from medportd.motion.ik import IkSolver, IkStatus
from medportd.frames import rotation_from_euler
from medportd.motion.model import Hc10dtpModel

CONFIG = Config()


@pytest.fixture(scope="module")
def model():
    return Hc10dtpModel(CONFIG.robot, CONFIG.frames.station_from_base)


def solver_with(model, **ik_changes) -> IkSolver:
    return IkSolver(model, CONFIG.robot, dataclasses.replace(CONFIG.robot.ik, **ik_changes))


def middle(solver: IkSolver) -> np.ndarray:
    return 0.5 * (solver.lower_rad + solver.upper_rad)


def test_round_trip_from_a_perturbed_seed_converges_to_tolerance(model):
    solver = solver_with(model, max_iterations=50)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(40):
        q_true = rng.uniform(solver.lower_rad + 0.2, solver.upper_rad - 0.2)
        position, rotation = (a.copy() for a in model.fk(q_true))
        seed = q_true + rng.normal(0.0, 0.05, 6)
        result = solver.solve(position, rotation, seed)
        if result.status == IkStatus.NEAR_SINGULAR:
            continue
        assert result.status == IkStatus.OK, result.status
        p, r = model.fk(result.q_rad)
        assert np.linalg.norm(p - position) <= 1e-4
        assert np.linalg.norm(rotation.T @ r - np.eye(3)) <= 2e-4
        checked += 1
    assert checked >= 30


def test_yaw_target_holds_the_gripper_level(model):
    solver = solver_with(model, max_iterations=100)
    status, q, condition = solver.solve_yaw(np.array([0.6, 0.1, 1.5]), 0.25, middle(solver))
    assert status == IkStatus.OK
    assert 1.0 <= condition < CONFIG.robot.ik.max_condition
    position, rotation = model.fk(q)
    assert np.linalg.norm(position - np.array([0.6, 0.1, 1.5])) <= 1e-4
    assert np.abs(rotation - rotation_from_euler(0.0, 0.0, 0.25)).max() <= 1e-4


def test_tracking_a_moving_target_needs_one_or_two_iterations(model):
    solver = solver_with(model, max_iterations=100)
    start = np.array([0.6, 0.0, 1.5])
    q = solver.solve_yaw(start, 0.0, middle(solver)).q_rad.copy()
    tracker = IkSolver(model, CONFIG.robot)       # the tick's budget
    for k in range(250):
        t = 0.004 * k
        target = start + np.array([0.1 * math.sin(2 * t), 0.2 * math.sin(3 * t),
                                   0.05 * math.sin(t)])
        result = tracker.solve_yaw(target, 0.1 * math.sin(t), q)
        assert result.status == IkStatus.OK
        assert result.iterations <= 2
        assert result.position_error_m <= 1e-4 and result.rotation_error_rad <= 1e-4
        q[:] = result.q_rad


def test_solution_stays_in_the_configuration_type(model):
    solver = solver_with(model, max_iterations=100)
    rng = np.random.default_rng(5)
    for _ in range(30):
        target = rng.uniform([0.0, -1.5, 0.5], [1.6, 1.5, 2.5])
        result = solver.solve_yaw(target, rng.uniform(-3, 3), rng.uniform(-3, 3, 6))
        assert np.all(result.q_rad >= solver.lower_rad) and np.all(result.q_rad <= solver.upper_rad)


def test_far_target_is_out_of_range(model):
    solver = solver_with(model, max_iterations=100)
    result = solver.solve_yaw(np.array([3.0, 0.0, 1.5]), 0.0, middle(solver))
    assert result.status == IkStatus.OUT_OF_RANGE


@pytest.mark.parametrize("position,yaw,seed", [
    ((math.nan, 0.0, 1.5), 0.0, None),
    ((0.6, math.inf, 1.5), 0.0, None),
    ((0.6, 0.0, 1.5), math.nan, None),
    ((0.6, 0.0, 1.5), 0.0, (math.nan,) * 6),
    ((0.6, 0.0), 0.0, None),
])
def test_bad_numbers_give_invalid_target_and_a_finite_q(model, position, yaw, seed):
    solver = solver_with(model)
    result = solver.solve_yaw(position, yaw, middle(solver) if seed is None else seed)
    assert result.status == IkStatus.INVALID_TARGET
    assert np.isfinite(result.q_rad).all()


def test_budget_exhausted_is_not_converged(model):
    solver = solver_with(model, max_iterations=1)
    result = solver.solve_yaw(np.array([0.5, 0.3, 1.4]), 0.0, middle(solver))
    assert result.status == IkStatus.NOT_CONVERGED
    assert result.iterations == 1


def test_condition_above_the_threshold_is_near_singular(model):
    strict = solver_with(model, max_iterations=100, max_condition=1.5)
    result = strict.solve_yaw(np.array([0.6, 0.0, 1.5]), 0.0, middle(strict))
    assert result.status == IkStatus.NEAR_SINGULAR
    assert result.condition > 1.5


def test_stretched_arm_is_badly_conditioned(model):
    # U near +pi/2 lines the forearm up with the upper arm (the elbow singularity).
    wide = dataclasses.replace(CONFIG.robot, config_upper_rad=(2.0, 1.4, 1.57, 1.5, 3.0, 3.5))
    solver = IkSolver(model, wide, dataclasses.replace(wide.ik, max_iterations=100))
    q = np.array([0.0, 0.3, 1.565, 0.0, 1.2, 0.0])
    position, rotation = (a.copy() for a in model.fk(q))
    result = solver.solve(position, rotation, q)
    assert result.condition > 100.0
    assert result.status == IkStatus.NEAR_SINGULAR


def test_result_unpacks_as_status_q_condition(model):
    solver = solver_with(model, max_iterations=100)
    status, q, condition = solver.solve_yaw(np.array([0.6, 0.0, 1.5]), 0.0, middle(solver))
    assert status is solver.result.status and q is solver.result.q_rad
    assert condition == solver.result.condition
