"""The ARMED back-off's clearance search (catching/clearance.py): candidate waiting points
scored by the open gripper's predicted clearance from a low fuselage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medportd.catching.clearance import BETWEEN, LEFT, LEGACY, RIGHT, ClearanceSearch
from medportd.catching.task_space import TaskSpace
from medportd.config import Config

FLOOR = 1.3


def search():
    c = Config().catch
    return ClearanceSearch(c, TaskSpace(c.task_space)), c


def test_beside_a_low_fuselage_inside_the_band_scores_below_zero_between_the_jaws_above():
    """Paper seed 164's geometry: the fuselage 70 mm above the TCP, still; a candidate 75 mm
    across its axis (T's y face clipped the back-off there) has an open jaw in its side; the
    point between the open jaws keeps `jaw_gap_m` less the followed spread; the search takes
    that one over the back-off's own."""
    s, c = search()
    px, py, pz = 0.7, -0.375, FLOOR + 0.07
    s.set_moving(LEGACY, 0.7, -0.45, 0.0, 0.0, follows=False)
    s.set_moving(BETWEEN, px, py, 0.0, 0.0)
    s.set_moving(LEFT, px, py + c.fuselage_clearance_m, 0.0, 0.0)
    s.set_moving(RIGHT, 0.7, -0.45, 0.0, 0.0)
    row = s.choose(px, py, pz, 0.0, 0.0, 0.0, 0.0, px, py, FLOOR, 0.7, -0.45)
    assert s.score[LEGACY] < 0.0
    assert s.score[BETWEEN] > 0.0
    assert row == BETWEEN


def test_a_fuselage_below_the_cradle_is_clear_only_beside_or_beyond_its_ends():
    """Paper seed 17's geometry: the catch point 0.25 m below the TCP. Between the open jaws
    is the gripper's body; beside it (`fuselage_clearance_m` across) is clear."""
    s, c = search()
    px, py, pz = 0.6, 0.0, FLOOR - 0.25
    s.set_moving(LEGACY, px, py + 0.4, 0.0, 0.0, follows=False)
    s.set_moving(BETWEEN, px, py, 0.0, 0.0)
    s.set_moving(LEFT, px, py + c.fuselage_clearance_m + 0.02, 0.0, 0.0)
    s.set_moving(RIGHT, px, py - c.fuselage_clearance_m - 0.02, 0.0, 0.0)
    row = s.choose(px, py, pz, 0.0, 0.0, 0.0, 0.0, px, py + 0.4, FLOOR, px, py + 0.4)
    assert s.score[BETWEEN] < -0.1
    assert s.score[LEGACY] > 0.0
    assert s.score[LEFT] > 0.0             # (RIGHT: the way there passes under it)
    assert row != BETWEEN


def test_a_still_point_ahead_of_a_nose_coming_along_the_axis_scores_the_clearance_left():
    """A still candidate on the fuselage's axis 1.5 m ahead of the catch point, the aircraft
    coming at 0.5 m/s: the nose is nearest at the horizon's end, so the score is the distance
    then less `fuselage_reach_m` and the spread for the unknown acceleration."""
    s, c = search()
    px, py, pz = 2.1, 0.0, FLOOR + 0.05
    for row in (LEGACY, BETWEEN, LEFT, RIGHT):
        s.set_moving(row, 0.6, 0.0, 0.0, 0.0, follows=False)
    s.choose(px, py, pz, -0.5, 0.0, 0.0, 0.0, 0.6, 0.0, FLOOR, 0.6, 0.0)
    h = c.backoff_horizon_s
    expected = 1.5 - 0.5 * h - c.fuselage_reach_m - 0.5 * c.backoff_spread_mps2 * h * h
    assert s.score[LEGACY] == pytest.approx(expected, abs=1e-9)


def test_the_way_there_counts_a_candidate_across_the_fuselage_scores_its_crossing():
    """The TCP beside a low fuselage (0.45 m across) and a candidate on its other side: the
    straight way there crosses the jaw band at the fuselage's height, and the score says so,
    while staying put is clear."""
    s, c = search()
    px, py, pz = 0.6, 0.0, FLOOR + 0.05
    for row in (LEGACY, LEFT, RIGHT):
        s.set_moving(row, px, -0.45, 0.0, 0.0, follows=False)     # stay
    s.set_moving(BETWEEN, px, 0.45, 0.0, 0.0, follows=False)      # the other side
    s.choose(px, py, pz, 0.0, 0.0, 0.0, 0.0, px, -0.45, FLOOR, px, -0.45)
    assert s.score[LEGACY] > 0.0
    assert s.score[BETWEEN] < 0.0


def test_choose_allocates_nothing():
    import tracemalloc
    s, c = search()
    for row in (LEGACY, BETWEEN, LEFT, RIGHT):
        s.set_moving(row, 0.6, 0.1 * row, 0.1, -0.2)
    for _ in range(50):
        s.choose(0.9, 0.1, 1.35, -0.3, 0.2, -0.1, 0.3, 0.6, 0.0, FLOOR, 0.6, 0.0)
    tracemalloc.start()
    base = tracemalloc.take_snapshot()
    for _ in range(2000):
        s.set_moving(BETWEEN, 0.6, 0.0, 0.1, -0.2)
        s.choose(0.9, 0.1, 1.35, -0.3, 0.2, -0.1, 0.3, 0.6, 0.0, FLOOR, 0.6, 0.0)
    grown = sum(stat.size_diff for stat in tracemalloc.take_snapshot().compare_to(base, "filename"))
    tracemalloc.stop()
    assert grown < 4096
