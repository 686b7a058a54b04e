"""The simulated world: truth, geometry (tolerances, strike, occlusion), capture, force, outcome,
and lockstep determinism. The daemon side is a bench stand-in (tests/sim_standin.py) that opens
the four real device clients; the station itself is tested in test_sim_cli.py."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from medportd.config import load_config
from medportd.frames import rotation_from_euler
from medportd.sim.catch_geometry import OcclusionModel, StrikeModel, Tolerances
from medportd.sim.lockstep import run_lockstep, with_overrides
from medportd.sim.truth import GRAVITY_MPS2, StillAircraft

sys.path.insert(0, str(Path(__file__).parent))
from sim_standin import HoldStation  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def config():
    return load_config(REPO / "etc" / "medport.yaml")


def _jaws(config):
    """Where the jaws' grip centre starts (the start TCP, level, yaw 0, grip offset)."""
    w = config.sim.world
    return np.array(w.robot_start_tcp_m) + np.array([0.0, 0.0, config.catch.grip_offset_m])


def _run_still(config, delta_m, *, close_at=50, seconds=1.2, move_after=None, seed=1):
    """A run with a still aircraft whose catch point sits at Δ from the jaws, the stand-in
    closing the gripper at tick `close_at`."""
    aircraft = StillAircraft(position_m=_jaws(config) + np.asarray(delta_m))
    stations = []

    class Station(HoldStation):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.close_gripper_at_tick = close_at
            self.move_after_tick = move_after
            stations.append(self)

    import medportd.sim.lockstep as lockstep
    from medportd.sim.world import World

    class StillWorld(World):
        def __init__(self, cfg, **kwargs):
            super().__init__(cfg, aircraft=aircraft, **kwargs)

    original = lockstep.World
    lockstep.World = StillWorld
    try:
        run = run_lockstep(config, seed=seed, seconds=seconds, station_class=Station)
    finally:
        lockstep.World = original
    return run, stations[0]


# ---- geometry ------------------------------------------------------------------------------

def test_tolerances_follow_the_station_config(config):
    tol = Tolerances.from_catch_config(config.catch)
    assert tol.violations(np.array([0.05, -0.019, -0.044]), np.radians([19, -4.9, 9.9])) == []
    broken = tol.violations(np.array([0.061, 0.021, 0.001]), np.radians([21, 0, -11]))
    assert [b.split()[0] for b in broken] == ["dx", "dy", "dz", "droll", "dyaw"]


@pytest.mark.parametrize("delta, struck", [
    ((0.0, 0.0, 0.12), None),                 # SYNC: the fuselage above the open jaws
    ((0.0, 0.0, -0.02), None),                # inside the tolerance
    ((0.0, 0.0, -0.06), "cradle"),            # risen too high: the cradle in the underside
    ((0.0, 0.045, 0.0), None),                # off to one side, still between the open jaws
    ((0.0, 0.06, 0.05), "jaw"),               # came down on a jaw
    ((0.0, 0.3, 0.0), None),                  # far beside the gripper
    ((0.55, 0.06, 0.05), "jaw"),              # the jaw on the fuselage's side near its nose
    ((-0.55, 0.0, -0.06), "cradle"),          # ... the cradle under its tail
    ((0.61, 0.06, 0.05), None),               # beyond the nose (0.55 + 0.05 jaws): clear
    ((-0.61, 0.0, -0.3), None),               # beyond the tail, the fuselage below: clear
    ((0.3, 0.02, -0.3), "body"),              # below the cradle: the gripper's body is there
])
def test_strike_geometry(config, delta, struck):
    reason = StrikeModel(config.sim.world, Tolerances.from_catch_config(config.catch)).check(
        np.array(delta))
    if struck is None:
        assert reason is None
    else:
        assert reason is not None and struck in reason


def test_occlusion_grows_as_the_gripper_closes_in(config):
    occlusion = OcclusionModel(config.sim.world, config.catch.catch_point_body_m)
    aircraft = np.array([0.6, 0.05, 1.6])
    r = rotation_from_euler(0.02, 0.01, 1.0)
    r_tcp = rotation_from_euler(0.0, 0.0, 1.0)
    seen = []
    for offset in (0.6, 0.3, 0.2, 0.12, 0.06, 0.0):
        tcp = aircraft - np.array([0.0, 0.0, offset])
        wrist = tcp - 0.25 * r_tcp[:, 2]
        seen.append(occlusion.visible_markers(aircraft, r, tcp, r_tcp, wrist,
                                              wrist + np.array([-0.5, 0.0, -0.1])))
    counts = [s[0] for s in seen]
    assert all(s[1] == seen[0][1] for s in seen)          # without the arm: always the same
    assert counts == sorted(counts, reverse=True)         # never more markers nearer the catch
    assert counts[0] == seen[0][1] and counts[-1] < occlusion.min_markers   # a gap at the catch
    assert occlusion.view(counts[-1], seen[0][1]) == (False, 1.0)
    tracked, scale = occlusion.view(counts[2], seen[0][1])
    assert tracked and scale > 1.0


# ---- capture, contact, force -------------------------------------------------------------

def test_jaws_close_on_a_fuselage_inside_the_tolerances_and_carry_its_weight(config):
    run, _ = _run_still(config, (0.0, 0.0, -0.02))
    assert run.outcome == "timeout"                       # caught needs the station's HOLD
    assert run.capture_t_s is not None
    dp, _ = run.capture_delta
    assert np.allclose(dp, [0.0, 0.0, -0.02], atol=1e-3)
    log = run.world_log
    assert log["held"][-1] == 1
    assert log["jaw_position"][-1] == pytest.approx(config.sim.gripper.contact_position)
    # thrust cut: the gripper carries the weight (gripper z), nothing sideways
    mass = config.sim.world.aircraft_mass_kg
    assert log["force_z_n"][-1] == pytest.approx(mass * GRAVITY_MPS2, rel=0.03)
    assert abs(log["force_x_n"][-1]) < 2.0 and abs(log["force_y_n"][-1]) < 2.0


def test_jaws_closing_beside_the_fuselage_is_missed(config):
    run, _ = _run_still(config, (0.0, 0.03, -0.02))
    assert run.outcome == "missed"
    assert "outside the tolerances" in run.outcome_detail and "dy +30" in run.outcome_detail
    assert run.capture_t_s is None
    assert run.world_log["jaw_position"][-1] == 0.0          # nothing between them: fully shut


def test_gripper_striking_the_fuselage_before_closing_is_missed(config):
    run, _ = _run_still(config, (0.0, 0.0, -0.07), close_at=None)
    assert run.outcome == "missed"
    assert run.outcome_detail.startswith("strike: the cradle")
    assert run.outcome_t_s == pytest.approx(0.004)


def test_force_over_the_limit_is_missed(config):
    heavy = with_overrides(config, ["sim.world.aircraft_mass_kg=12.0"])     # 118 N > 110 N
    run, _ = _run_still(heavy, (0.0, 0.0, -0.02))
    assert run.outcome == "missed"
    assert run.outcome_detail.startswith("force limit exceeded: z")
    assert run.capture_t_s is not None


def test_held_aircraft_moves_with_the_jaws(config):
    run, _ = _run_still(config, (0.0, 0.0, -0.02), seconds=2.0, move_after=150)
    log = run.world_log
    held = log["held"] == 1
    yaw = log["tcp_yaw_rad"][held]
    d = np.stack([log[f"ac_{a}_m"][held] - log[f"tcp_{a}_m"][held] for a in "xyz"], axis=1)
    local_x = np.cos(yaw) * d[:, 0] + np.sin(yaw) * d[:, 1]
    local_y = -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]
    assert np.ptp(log["tcp_y_m"][held]) > 0.02                   # the arm really turned
    assert np.ptp(local_x) < 1e-6 and np.ptp(local_y) < 1e-6 and np.ptp(d[:, 2]) < 1e-6
    assert np.ptp(log["ac_yaw_rad"][held] - yaw) < 1e-6


# ---- the outcome judge ------------------------------------------------------------------

def test_station_phases_decide_caught_and_aborted(config):
    from medportd.sim.world import World
    world = World(config, aircraft=StillAircraft())
    world.observe_station(1.0, "SYNC", None)
    assert world.outcome is None
    world.held = True
    world.observe_station(2.0, "HOLD", None)
    assert (world.outcome, world.outcome_t_s) == ("caught", 2.0)
    other = World(config, aircraft=StillAircraft())
    other.observe_station(1.5, "ABORT", "tracking lost longer than 0.308 s")
    assert other.outcome == "aborted" and other.abort_reason.startswith("tracking lost")
    assert other.phase_entered == {"ABORT": 1.5}
    never = World(config, aircraft=StillAircraft())
    never.refuse_arm(3.0, "QTM not measuring")
    assert never.outcome == "aborted" and never.abort_reason == "arm refused: QTM not measuring"


# ---- lockstep --------------------------------------------------------------------------

def test_lockstep_runs_are_deterministic_and_device_paced(config):
    runs, polled = [], []
    for _ in range(2):
        stations = []

        class Station(HoldStation):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, **kwargs)
                self.close_gripper_at_tick = 200
                stations.append(self)

        runs.append(run_lockstep(config, seed=7, seconds=1.5, station_class=Station))
        polled.append((stations[0].qtm_poses, stations[0].imu_samples))
    a, b = runs
    for key in a.world_log:
        assert np.array_equal(a.world_log[key], b.world_log[key]), key
    for field in ("wake_ns", "q_feedback_rad", "q_setpoint_rad"):
        assert np.array_equal(a.records[field], b.records[field]), field
    assert polled[0] == polled[1]
    assert (a.outcome, a.outcome_detail) == (b.outcome, b.outcome_detail)
    # the controller's state packet paces every tick: 4 ms apart, woken by the device
    assert set(np.diff(a.records["wake_ns"][5:]).tolist()) == {4_000_000}
    assert a.records["woken_by"][5:].all()
    assert len(polled[0][0]) > 0.9 * len(a.records)      # QTM poses arrive every tick


# ---- the report and its log -----------------------------------------------------------

def _recompute(log, sync_offset_m):
    """The README's recipe ("Recomputing the JSON figures from the log"), from the CSV alone."""
    import csv
    with open(log, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["phase"] == "SYNC"]
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "phase"}
    d = {a: col[f"ac_{a}_m"] - col[f"tcp_{a}_m"] for a in "xyz"}
    psi = col["tcp_yaw_rad"]
    e = {"x": np.cos(psi) * d["x"] + np.sin(psi) * d["y"],
         "y": -np.sin(psi) * d["x"] + np.cos(psi) * d["y"],
         "z": d["z"] - sync_offset_m}
    yaw = np.degrees(np.abs((col["ac_yaw_rad"] - col["tcp_yaw_rad"] + math.pi)
                            % (2 * math.pi) - math.pi))

    def spread(v):
        v = np.abs(v)
        return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
                "max": float(v.max())}
    return {a: spread(e[a] * 1e3) for a in "xyz"}, spread(yaw), len(rows)


def test_the_log_reproduces_the_json_figures(config, tmp_path):
    from medportd.catching.phases import Phase
    from medportd.sim.report import build_report, write_log

    class Station(HoldStation):
        """Says SYNC from tick 250 to 750 while the arm turns under the hovering aircraft."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.move_after_tick = 200

        def write(self, loop):
            self.phase_value = int(Phase.SYNC) if 250 <= loop.tick < 750 else \
                int(Phase.CAPTURE) if 750 <= loop.tick < 800 else int(Phase.ARMED)
            super().write(loop)

    run = run_lockstep(config, seed=4, seconds=4.0, station_class=Station)
    report = build_report(run, config, seed=4, method="predictive", scenario=None, fast=True)
    log = tmp_path / "run.csv"
    write_log(run, config, log)
    tracking, yaw, rows = _recompute(log, report["sync_offset_m"])
    assert rows == 500 and report["sync_s"] == pytest.approx(2.0)
    for axis in "xyz":
        for stat in ("p50", "p99", "max"):
            assert tracking[axis][stat] == pytest.approx(
                report["tracking_error_mm"][axis][stat], abs=1e-3), (axis, stat)
    for stat in ("p50", "p99", "max"):
        assert yaw[stat] == pytest.approx(report["yaw_error_deg"][stat], abs=1e-3)
    assert report["tracking_error_mm"]["y"]["max"] > 10.0      # real errors, not zeros


def test_lag_by_cross_correlation_finds_a_known_delay():
    from medportd.sim.report import lag_s
    t = np.arange(0, 4.0, 0.004)
    aircraft = np.stack([0.1 * np.sin(1.3 * t), 0.2 * np.sin(0.9 * t + 1.0),
                         0.05 * np.sin(2.1 * t)], axis=1)
    for delay in (0.0, 0.042, 0.116):
        tcp = np.stack([0.1 * np.sin(1.3 * (t - delay)), 0.2 * np.sin(0.9 * (t - delay) + 1.0),
                        0.05 * np.sin(2.1 * (t - delay))], axis=1)
        assert lag_s(t, aircraft, tcp) == pytest.approx(delay, abs=0.002)
        assert lag_s(t[:150], aircraft[:150], tcp[:150]) == pytest.approx(delay, abs=0.004)
    assert lag_s(t[:100], aircraft[:100], aircraft[:100]) is None    # under 0.5 s: no figure
    late = np.stack([0.1 * np.sin(1.3 * (t - 0.5)), 0.2 * np.sin(0.9 * (t - 0.5) + 1.0),
                     0.05 * np.sin(2.1 * (t - 0.5))], axis=1)
    assert lag_s(t, aircraft, late) is None          # 500 ms: beyond the range, no edge figure


def test_held_force_is_mass_times_the_acceleration_the_jaws_impose(config):
    from medportd.sim.held import HeldAircraft
    w = config.sim.world
    held = HeldAircraft(w, np.eye(3), np.zeros(3))
    m, a = w.aircraft_mass_kg, 2.0
    r_tcp = rotation_from_euler(0.0, 0.0, math.pi / 2)        # gripper x along station y

    def tcp_at(k):
        t = k * 0.004
        return np.array([0.0, 0.5 * a * t * t, 1.5]), t

    p0, _ = tcp_at(0)
    held.catch(0.0, 0, p0, r_tcp, p0 + [0.0, 0.0, 0.02], r_tcp, np.zeros(3), [0.0, -0.4, 0.0])
    assert held.relative_speed_mps == pytest.approx(0.4)
    impact = held.force(0.0, np.zeros(3), r_tcp)               # 0.4 m/s taken up over impact_s
    assert impact[0] == pytest.approx(m * 0.4 / w.impact_s + 0.0, abs=1e-9)
    for k in range(1, 120):
        p, t = tcp_at(k)
        held.sample(t, k, p, r_tcp)
    f = held.force(t, np.zeros(3), r_tcp)                      # thrust long cut, past the impact
    assert f == pytest.approx([m * a, 0.0, m * GRAVITY_MPS2], abs=1e-6)
    assert held.truth.velocity_mps[1] == pytest.approx(a * t, abs=a * 0.004)
    # body x is station y (yawed 90 deg): the IMU feels the push along its x, and gravity
    assert held.truth.specific_force_mps2 == pytest.approx([a, 0.0, GRAVITY_MPS2], abs=1e-6)
