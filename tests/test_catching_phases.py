"""The catch state machine, transition by transition, with scripted inputs (catch_rig.Rig)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from catch_rig import PERIOD_S, Rig, hover, ready_inputs
from steady_state import collections_and_growth
from medportd.catching.phases import (SYNC_ENTRY_TICKS, REASON_IK_FAILED, REASON_JAWS_MISSED,
                                      REASON_JAWS_NOT_OPEN, REASON_LEFT_T,
                                      REASON_QTM_NOT_MEASURING, REASON_SETPOINT_REFUSED,
                                      REASON_WINDOW_LOST, REASON_HOLD_LOST, GripperRequest,
                                      MotionRequest, Phase)
from medportd.config import Config

TRACKING_LOST = "tracking lost longer than 0.308 s"


def armed_rig(**kwargs) -> Rig:
    rig = Rig(aircraft=kwargs.pop("aircraft", hover()), **kwargs)
    assert rig.arm() is None
    return rig


def synced_rig(**kwargs) -> Rig:
    """A rig in SYNC whose F_t is kept low (wide covariance), so it stays in SYNC."""
    rig = armed_rig(**kwargs)
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2
    rig.run_until(Phase.SYNC)
    rig.run(20)
    assert rig.machine.phase == Phase.SYNC
    return rig


def capturing_rig(**kwargs) -> Rig:
    rig = armed_rig(**kwargs)
    rig.run_until(Phase.CAPTURE)
    return rig


# ---- arming ---------------------------------------------------------------------------------

def test_disarmed_commands_nothing_and_still_computes_f_t():
    rig = Rig(aircraft=hover())
    rig.run(30)
    assert set(rig.phases) == {Phase.DISARMED}
    assert all(c[1] == MotionRequest.IDLE and c[2] == GripperRequest.NONE for c in rig.commands)
    assert rig.machine.f_t >= 0.0


@pytest.mark.parametrize("field,value,reason", [
    ("not_ready", "controller not in REMOTE mode", "controller not in REMOTE mode"),
    ("not_ready", "servo off (ROBOT_STATUS drives_powered 0)",
     "servo off (ROBOT_STATUS drives_powered 0)"),
    ("qtm_measuring", False, REASON_QTM_NOT_MEASURING),
    ("robot_fault", "protective stop (safety laser scanner)",
     "robot fault: protective stop (safety laser scanner)"),
    ("gripper_fault", "LINK_LOST", "gripper fault: LINK_LOST"),
    ("jaw_position", 0.5, REASON_JAWS_NOT_OPEN),
    ("gripper_holding", True, REASON_JAWS_NOT_OPEN),
])
def test_arm_is_refused_with_the_reason(field, value, reason):
    rig = Rig()
    setattr(rig.inputs, field, value)
    assert rig.arm() == reason
    assert rig.machine.phase == Phase.DISARMED


def test_arm_passes_the_station_not_ready_reason_verbatim_before_anything_else():
    rig = Rig()
    rig.inputs.not_ready = "ROBOT_STATUS: alarm 4321 active"
    rig.inputs.qtm_measuring = False
    rig.inputs.robot_fault = "link fault"
    assert rig.arm() == "ROBOT_STATUS: alarm 4321 active"


def test_arm_twice_is_refused():
    rig = armed_rig()
    assert rig.arm() == "already armed (ARMED)"


def test_protective_stop_never_arms_while_it_holds():
    rig = Rig()
    rig.inputs.robot_fault = "protective stop"
    for _ in range(5):
        assert rig.arm() == "robot fault: protective stop"
        rig.run(10)
    assert set(rig.phases) == {Phase.DISARMED}
    rig.inputs.robot_fault = None
    assert rig.arm() is None


# ---- ARMED: P_T0 --------------------------------------------------------------------------

def test_armed_waits_at_the_configured_point_without_an_estimate():
    rig = Rig()
    rig.inputs.estimate_valid = False
    assert rig.arm() is None
    rig.run(5)
    assert rig.machine.phase == Phase.ARMED
    t, motion, gripper, target, velocity, accel, ff = rig.commands[-1]
    assert motion == MotionRequest.TRACK and not ff
    np.testing.assert_allclose(target, Config().catch.wait_position_m)
    np.testing.assert_allclose(velocity, 0.0)


def test_armed_waits_below_where_the_predicted_trajectory_enters_t():
    config = Config()
    # Outside T (x > 0.9), flying toward -x at 0.5 m/s, 1.6 m high.
    rig = armed_rig(aircraft=lambda t: ((1.5 - 0.5 * t, 0.1, 1.6), (-0.5, 0.0, 0.0),
                                        (0.0, 0.0, 0.0)))
    rig.run(3)
    inset = config.catch.wait_inset_m
    x_entry = config.catch.task_space.x_m[1] - inset
    p_t0 = (x_entry, 0.1, 1.6 - config.catch.sync_offset_m)
    np.testing.assert_allclose(rig.machine.p_t0_m, p_t0, atol=1e-12)
    # The target moves there from the TCP at arm, at most at wait_speed_mps.
    rig.run(150)
    assert set(rig.phases) == {Phase.ARMED}
    targets = np.array([c[3] for c in rig.commands])
    steps = np.linalg.norm(np.diff(targets, axis=0), axis=1)
    assert steps.max() <= config.catch.wait_speed_mps * PERIOD_S + 1e-12
    np.testing.assert_allclose(targets[-1], p_t0, atol=1e-12)
    assert np.all(np.array([c[4] for c in rig.commands]) == 0.0)


def test_a_non_finite_estimate_never_reaches_the_target():
    rig = armed_rig(aircraft=None)
    rig.inputs.catch_position_m[0] = math.nan
    rig.inputs.tcp_position_m[1] = math.nan
    rig.run(20)
    assert set(rig.phases) == {Phase.ARMED}
    assert all(np.isfinite(c[3]).all() for c in rig.commands)
    rig.inputs.catch_position_m[0] = 0.6
    rig.run_until(Phase.SYNC)
    rig.inputs.catch_velocity_mps[2] = math.inf
    assert _abort_reason_after(rig) == TRACKING_LOST


def test_armed_follows_the_aircraft_in_t_and_enters_sync_once_the_tcp_converged():
    """Changed behaviour (was: SYNC as the aircraft enters T, the TCP still on its way from
    P_T0, ~235 mm p99 of x error in SYNC on the simulated station): once the sync target is in
    T, ARMED follows the aircraft with feed-forward; SYNC starts when the horizontal tracking
    error has stayed within `sync_entry_error_m` for SYNC_ENTRY_TICKS ticks."""
    config = Config().catch
    rig = armed_rig(aircraft=lambda t: ((1.0 - 0.5 * t, 0.0, 1.6), (-0.5, 0.0, 0.0),
                                        (0.0, 0.0, 0.0)))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2      # keep F_t low
    rig.run_until(Phase.SYNC)
    first_sync = len(rig.phases) - 1
    # Following began as the aircraft entered T (x = 0.9), well before SYNC.
    follow = [i for i, c in enumerate(rig.commands) if c[6] and rig.phases[i] == Phase.ARMED]
    assert follow, "ARMED never followed the aircraft"
    t_entry = (1.0 - 0.9) / 0.5
    assert rig.commands[follow[0]][0] == pytest.approx(t_entry, abs=2 * PERIOD_S)
    assert first_sync - follow[0] >= rig.delay + SYNC_ENTRY_TICKS
    for i in follow:
        target = rig.commands[i][3]
        velocity = rig.commands[i][4]
        # the aircraft's velocity, plus the closing of the gap from P_T0 at approach_speed_mps
        relative = np.asarray(velocity) - (-0.5, 0.0, 0.0)
        assert np.linalg.norm(relative) <= config.approach_speed_mps + 1e-9
        assert target[1] == pytest.approx(0.0)
    # SYNC starts only with the gap closed for a latency: the TCP follows the aircraft itself.
    for i in range(first_sync - rig.delay - 1, first_sync):
        assert rig.commands[i][4][0] == pytest.approx(-0.5)
    e = rig.machine.tracking_error_m
    assert math.hypot(e[0], e[1]) <= config.sync_entry_error_m


def test_sync_is_not_entered_while_the_tcp_has_not_converged():
    """A TCP that cannot follow (it stays where it is) keeps the machine ARMED."""
    rig = armed_rig(aircraft=lambda t: ((0.7, 0.1, 1.6), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    rig.delay = 10 ** 6                     # the TCP never executes a target
    rig.run(300)
    assert set(rig.phases) == {Phase.ARMED}
    assert rig.commands[-1][6]              # following, feed-forward on
    # The gate is catch.sync_entry_error_m: wide enough, the same TCP enters SYNC.
    config = Config()
    wide = dataclasses.replace(config, catch=dataclasses.replace(config.catch,
                                                                 sync_entry_error_m=0.5))
    rig = armed_rig(config=wide, aircraft=lambda t: ((0.7, 0.1, 1.6), (0.0, 0.0, 0.0),
                                                     (0.0, 0.0, 0.0)))
    rig.delay = 10 ** 6
    rig.run_until(Phase.SYNC, 300)


def test_an_aircraft_too_low_to_follow_with_the_sync_offset_is_waited_for():
    config = Config().catch
    low = config.task_space.z_m[0] + config.sync_offset_m - 0.03    # sync target below T
    rig = armed_rig(aircraft=lambda t: ((0.6, 0.0, low), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    rig.run(150)
    assert set(rig.phases) == {Phase.ARMED}
    target = rig.commands[-1][3]
    assert target[2] == pytest.approx(config.task_space.z_m[0])     # waiting clipped into T


def _strikes(rig, yaw_rad, config):
    """The sim's strike test (true geometry) on every tick of the rig: the TCP (the target one
    latency late, yaw the commanded one) against the scripted catch point at `yaw_rad`."""
    from medportd.frames import rotation_from_euler
    from medportd.sim.catch_geometry import StrikeModel, Tolerances, relative_pose
    strike = StrikeModel(config.sim.world, Tolerances.from_catch_config(config.catch))
    r_aircraft = rotation_from_euler(0.0, 0.0, yaw_rad)
    delta_m, delta_rad = np.zeros(3), np.zeros(3)
    found = []
    for i, (t, *_rest) in enumerate(rig.commands):
        tcp = rig.sent[max(0, i - rig.delay)]
        catch = np.asarray(rig.aircraft(t)[0])
        relative_pose(tcp, rotation_from_euler(0.0, 0.0, yaw_rad), catch, r_aircraft, delta_m,
                      delta_rad)
        reason = strike.check(delta_m)
        if reason is not None:
            found.append((round(t, 3), reason))
    return found


@pytest.mark.parametrize("yaw", [0.45, -0.5])
def test_open_jaws_never_wait_beside_a_fuselage_too_low_to_pass_under(yaw):
    """Reproduces `medportd sim --fast` seeds 27 and 38 (paper, predictive): the aircraft
    hovers just outside T's +x face, 70 mm above T's floor (too low for the TCP to wait
    `sync_offset_m` below it), yawed. Before: P_T0 was the point of T nearest to it, clipped
    onto the floor, 0.17 m from the catch point with the jaw tips above the fuselage's
    underside; a yaw turns that into an open jaw in the fuselage's side (the world's strike).
    Now P_T0 slides along the fuselage's axis (never across it) to `wait_backoff_m`, or stays
    where it is clear of the fuselage's side (`fuselage_clearance_m`)."""
    config = Config()
    c = config.catch
    floor = c.task_space.z_m[0]
    catch = (1.02, 0.0, floor + 0.07)
    inputs = ready_inputs(catch)
    inputs.tcp_position_m[:] = (0.35, 0.0, floor)         # armed clear of the fuselage
    inputs.yaw_rad = yaw
    rig = armed_rig(inputs=inputs, aircraft=lambda t: (catch, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    rig.run(750)                                          # 3 s: the TCP is where it waits
    assert set(rig.phases) == {Phase.ARMED}
    assert _strikes(rig, yaw, config) == []
    t0 = np.array(rig.machine.p_t0_m)
    assert t0[2] == pytest.approx(floor)
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    along = float((t0[:2] - catch[:2]) @ axis)
    lateral = float((t0[:2] - catch[:2]) @ (-axis[1], axis[0]))
    w = config.sim.world
    # Behind its tail, or clear of its side (the world's geometry, not the station's belief).
    assert along < -(w.fuselage_half_length_m + w.jaw_half_length_m) or \
        abs(lateral) > w.jaw_open_half_width_m + w.fuselage_half_width_m
    np.testing.assert_allclose(rig.commands[-1][3], t0, atol=1e-9)


def test_open_jaws_beside_a_sinking_fuselage_move_out_not_along():
    """`rated` seed 9: the aircraft just outside T's -y face sinks below floor + sync_offset_m
    with the TCP 0.13-0.17 m beside it (its near open jaw under the fuselage's side). Sliding
    along the axis (T allows 0.25 m here, not `wait_backoff_m`) kept the jaw there and it
    struck; beside the fuselage (more than `jaw_gap_m` across) the target moves outward to
    `fuselage_clearance_m`."""
    config = Config()
    c = config.catch
    floor = c.task_space.z_m[0]

    def aircraft(t):
        z = max(floor + 0.06, 1.45 - 0.05 * t)
        return (0.6, -0.6, z), (0.0, 0.0, -0.05 if z > floor + 0.06 else 0.0), (0.0, 0.0, 0.0)
    inputs = ready_inputs(aircraft(0.0)[0])
    inputs.tcp_position_m[:] = (0.6, -0.47, floor)
    rig = armed_rig(inputs=inputs, aircraft=aircraft)
    rig.run(1000)                                          # 4 s: down to floor + 60 mm
    assert set(rig.phases) == {Phase.ARMED}
    assert _strikes(rig, 0.0, config) == []
    assert rig.commands[-1][3][1] == pytest.approx(-0.6 + c.fuselage_clearance_m)


def test_open_jaws_under_a_low_fuselage_crossing_sideways_move_across_with_it():
    """Paper seed 77: the aircraft 90 mm above T's floor (too low to wait `sync_offset_m`
    under), the fuselage between the open jaws, crossing sideways at 0.3 m/s. Before: the
    back-off slid the target along the axis at a fixed station y, the fuselage drifted onto
    an open jaw (the world's strike). Now the target moves across with the aircraft, the
    fuselage centred between the jaws, while it slides along the axis."""
    config = Config()
    floor = config.catch.task_space.z_m[0]

    def aircraft(t):
        return (0.6, -0.1 + 0.3 * t, floor + 0.09), (0.0, 0.3, 0.0), (0.0, 0.0, 0.0)
    inputs = ready_inputs(aircraft(0.0)[0])
    inputs.tcp_position_m[:] = (0.6, -0.1, floor)          # under it, between the jaws
    rig = armed_rig(inputs=inputs, aircraft=aircraft)
    rig.run(375)                                           # 1.5 s: 0.45 m across
    assert set(rig.phases) == {Phase.ARMED}
    assert _strikes(rig, 0.0, config) == []
    t, *_rest = rig.commands[-1]
    tcp = rig.sent[-1 - rig.delay]
    assert abs(tcp[1] - aircraft(t - rig.delay * PERIOD_S)[0][1]) < 0.01    # centred
    assert rig.commands[-1][4][1] == pytest.approx(0.3)   # its velocity fed forward
    assert rig.commands[-1][6]


def test_open_jaws_beside_a_low_fuselage_closing_in_keep_clear_of_it():
    """Paper seed 53: the aircraft below T's floor + `sync_offset_m`, the TCP clear beside it
    (`fuselage_clearance_m` across), the aircraft closing in across its axis at 0.6 m/s. Before:
    P_T0 kept the clearance, but the target followed it at `wait_speed_mps` (0.5 m/s) and the
    fuselage reached the near jaw. Now the target moves with the closing aircraft and the
    clearance grows by its closing speed x `backoff_lookahead_s`."""
    config = Config()
    c = config.catch
    floor = c.task_space.z_m[0]

    def aircraft(t):
        return (0.6, -0.45 + 0.6 * t, floor + 0.05), (0.0, 0.6, 0.0), (0.0, 0.0, 0.0)
    inputs = ready_inputs(aircraft(0.0)[0])
    inputs.tcp_position_m[:] = (0.6, -0.45 + c.fuselage_clearance_m, floor)
    rig = armed_rig(inputs=inputs, aircraft=aircraft)
    rig.run(150)                                           # 0.6 s: 0.36 m across
    assert set(rig.phases) == {Phase.ARMED}
    assert _strikes(rig, 0.0, config) == []
    t, *_rest = rig.commands[-1]
    tcp = rig.sent[-1 - rig.delay]
    gap = tcp[1] - aircraft(t - rig.delay * PERIOD_S)[0][1]
    assert gap >= c.fuselage_clearance_m + 0.6 * c.backoff_lookahead_s - 0.01


def test_the_waiting_target_is_never_higher_than_the_sync_offset_below_a_descending_aircraft():
    """The waiting target drops with the aircraft at once (as low as T allows), not at
    `wait_speed_mps` along its way to P_T0 (seed 27: the jaws rose to the fuselage's height
    while the target moved sideways)."""
    config = Config().catch
    floor = config.task_space.z_m[0]
    rig = armed_rig(aircraft=lambda t: ((0.25, 0.3, 1.55 - 0.15 * t), (0.0, 0.0, -0.15),
                                        (0.0, 0.0, 0.0)))
    rig.run(400)
    assert set(rig.phases) == {Phase.ARMED}
    for t, _, _, target, *_ in rig.commands[1:]:
        catch_z = 1.55 - 0.15 * t
        assert target[2] <= max(catch_z - config.sync_offset_m, floor) + 1e-9


def test_shadowing_closes_the_gap_from_p_t0_at_the_approach_speed():
    """The aircraft enters T far from where the TCP waits: the target does not step there
    (seed 27: a 0.45 m step, refused by the last check), it closes in at
    `approach_speed_mps` relative to the aircraft, deep (the approach offset) while aside."""
    config = Config().catch
    rig = armed_rig(aircraft=lambda t: ((0.5, 0.3, 1.5 if t >= 1.0 else 1.38), (0.0, 0.0, 0.0),
                                        (0.0, 0.0, 0.0)))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2      # keep F_t low
    rig.run(250)                      # too low until t = 1 s: the TCP backs off along x
    before = np.array(rig.commands[-1][3])
    assert np.hypot(before[0] - 0.5, before[1] - 0.3) > 0.2
    rig.run_until(Phase.SYNC, 1000)
    steps = np.array([b[3] - a[3] for a, b in zip(rig.commands[249:], rig.commands[250:])])
    step = config.approach_speed_mps * PERIOD_S
    assert np.hypot(steps[:, 0], steps[:, 1]).max() <= step * 1.01 + 1e-9
    assert steps[:, 2].max() <= step * 1.01 + 1e-9         # rising: at most at that speed too
    follow = [c for c, ph in zip(rig.commands[250:], rig.phases[250:]) if ph == Phase.ARMED]
    for t, _, _, target, *_ in follow:
        aside = math.hypot(target[0] - 0.5, target[1] - 0.3)
        if aside >= config.approach_error_hi_m:
            assert target[2] == pytest.approx(max(1.5 - config.sync_offset_m
                                                  - config.approach_offset_m,
                                                  config.task_space.z_m[0]))


# ---- SYNC --------------------------------------------------------------------------------

def test_sync_follows_the_catch_point_below_with_feed_forward():
    rig = synced_rig()
    t, motion, gripper, target, velocity, accel, ff = rig.commands[-1]
    p, v, a = rig.aircraft(t)
    assert motion == MotionRequest.TRACK and ff
    np.testing.assert_allclose(target, np.array(p) - (0, 0, Config().catch.sync_offset_m))
    np.testing.assert_allclose(velocity, v)
    np.testing.assert_allclose(accel, a)


def test_sync_near_a_face_limits_the_outward_velocity_to_a_stop_inside_t_plus_margin():
    config = Config().catch
    face = config.task_space.x_m[1]
    rig = synced_rig(aircraft=lambda t: ((face - 0.01, 0.0, 1.6), (0.8, 0.3, 0.0),
                                         (2.0, 0.0, 0.0)))
    t, motion, gripper, target, velocity, accel, ff = rig.commands[-1]
    d = face + config.task_space.margin_m - target[0]
    assert velocity[0] == pytest.approx(math.sqrt(2 * config.wall_decel_mps2 * d))
    assert velocity[0] < 0.8 and accel[0] == 0.0
    assert velocity[1] == 0.3                       # far from the y faces: untouched


def test_direct_method_passes_no_feed_forward():
    rig = synced_rig(feed_forward=False)
    assert not rig.commands[-1][6]
    assert rig.commands[-1][1] == MotionRequest.TRACK


def test_sync_tracks_the_aircraft_yaw():
    rig = synced_rig()
    rig.inputs.yaw_rad = 0.3
    rig.inputs.yaw_rate_radps = 0.1
    rig.tick()
    assert rig.machine.command.target_yaw_rad == 0.3
    assert rig.machine.command.target_yaw_rate_radps == 0.1


def test_sync_goes_back_to_armed_when_the_aircraft_leaves_t():
    rig = synced_rig()
    rig.aircraft = lambda t: ((1.2, 0.0, 1.6), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    rig.tick()
    assert rig.machine.phase == Phase.ARMED
    assert rig.machine.abort_reason is None


def test_capture_starts_only_after_f_t_held_above_the_threshold():
    config = Config()
    rig = armed_rig()
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2
    rig.run_until(Phase.SYNC)
    rig.run(200)
    assert rig.machine.phase == Phase.SYNC and rig.machine.f_t < config.catch.f_t_threshold
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.002 ** 2
    ticks_above = 0
    for _ in range(100):
        rig.tick()
        if rig.machine.phase == Phase.CAPTURE:
            break
        ticks_above = ticks_above + 1 if rig.machine.f_t >= config.catch.f_t_threshold else 0
    assert rig.machine.phase == Phase.CAPTURE
    assert ticks_above == config.catch.f_t_hold_ticks - 1


def test_capture_waits_until_the_tcp_has_caught_up_with_the_aircraft():
    """The TCP waits at P_T0 while the aircraft is outside T, then the aircraft appears inside
    T 0.4 m away. The target commanded one latency ago (the waiting point, where the TCP is)
    says nothing about following: F_t measures the TCP against the sync target of now and
    stays low until the TCP is there."""
    config = Config().catch
    rig = armed_rig(aircraft=lambda t: ((1.2, 0.3, 1.6), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    rig.run(300)                                    # waiting at P_T0, on target
    assert set(rig.phases) == {Phase.ARMED}
    inside = (0.6, -0.1, 1.6)
    rig.aircraft = lambda t: (inside, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    appeared = len(rig.phases)
    tcp_at_appearance = rig.inputs.tcp_position_m.copy()
    rig.run_until(Phase.SYNC, 500)
    # Changed: SYNC starts once the TCP has converged on the aircraft (the catch-up from P_T0
    # happens in ARMED), no longer as the aircraft appears in T.
    first_sync = len(rig.phases) - 1
    tcp_at_sync = rig.inputs.tcp_position_m.copy()
    rig.run_until(Phase.CAPTURE, 500)
    sync_target = np.array(inside) - (0.0, 0.0, config.sync_offset_m)
    assert np.linalg.norm(tcp_at_appearance - sync_target) > 0.3
    assert np.linalg.norm((tcp_at_sync - sync_target)[:2]) <= config.sync_entry_error_m
    assert first_sync - appeared >= rig.delay + SYNC_ENTRY_TICKS
    assert np.linalg.norm(rig.inputs.tcp_position_m - sync_target) < 0.01
    assert len(rig.phases) - 1 - first_sync >= rig.delay + config.f_t_hold_ticks


def test_no_capture_while_the_tcp_velocity_does_not_match_the_aircraft():
    """The jaws would meet the fuselage at the TCP's velocity error: above
    catch.max_contact_speed_mps on any gripper axis F_t is 0."""
    limit = Config().catch.max_contact_speed_mps
    rig = armed_rig(aircraft=hover(amplitude=(0.0, 0.0, 0.0)))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2   # stay in SYNC meanwhile
    rig.run_until(Phase.SYNC)
    rig.run(30)
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.002 ** 2
    machine, inputs = rig.machine, rig.inputs
    for vy, expect_zero in ((limit[1] * 0.9, False), (limit[1] * 1.1, True)):
        inputs.now_s = rig.t
        inputs.tcp_velocity_mps[:] = (0.0, vy, 0.0)
        machine.step(inputs)
        assert (machine.f_t == 0.0) == expect_zero, (vy, machine.f_t)
        assert machine.contact_speed_ok == (not expect_zero)
        rig.t += PERIOD_S


def test_no_capture_without_room_to_decelerate():
    """Near T's y face and moving toward it at 0.5 m/s: the stop would end outside T, so F_t is
    0 however well the TCP tracks, and the capture never starts."""
    face = Config().catch.task_space.y_m[1]
    rig = armed_rig(aircraft=lambda t: ((0.6, face - 0.02, 1.6), (0.0, 0.5, 0.0),
                                        (0.0, 0.0, 0.0)))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.001 ** 2
    rig.run(300)
    assert Phase.CAPTURE not in rig.phases and rig.machine.phase == Phase.SYNC
    assert rig.machine.f_t == 0.0 and not rig.machine.success.room_ok
    # At rest, as far inside as the clearance grows to by the contact: room.
    c = Config().catch
    inside = c.capture_clearance_m + 0.5 * c.capture_room_accel_mps2 * \
        rig.machine.contact_horizon_s ** 2 + 0.002
    rig.aircraft = lambda t: ((0.6, face - inside, 1.6), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    rig.run_until(Phase.CAPTURE, 200)


# ---- CAPTURE, DECELERATE, HOLD ---------------------------------------------------------------

def test_capture_rises_then_closes_at_the_planned_moment_then_decelerates_and_holds():
    config = Config().catch
    rig = capturing_rig()
    rig.auto_grip = True
    t0 = rig.t - PERIOD_S
    rig.run_until(Phase.DECELERATE, 400)
    closes = [c for c in rig.commands if c[2] == GripperRequest.CLOSE]
    assert len(closes) == 1
    t_close = closes[0][0]
    planned = t0 + config.capture_rise_s + config.robot_latency_s
    assert planned - 1e-9 <= t_close <= planned + PERIOD_S + 1e-9
    # At the close the target sits at the grip aim: catch point - grip offset + the Δz middle.
    p, _, _ = rig.aircraft(t_close)
    target = closes[0][3]
    z_mid = 0.5 * sum(config.tolerance_z_m)
    assert target[2] == pytest.approx(p[2] - config.grip_offset_m - z_mid, abs=1e-9)
    # The rise is smooth: the vertical target velocity never jumps by more than 0.2 m/s/tick.
    vz = [c[4][2] for c in rig.commands if c[0] >= t0]
    assert max(abs(b - a) for a, b in zip(vz, vz[1:])) < 0.2
    rig.run_until(Phase.HOLD, 500)
    # HOLD tracks the rest point until the TCP is at rest there, then hands over to IDLE.
    rest = np.array(rig.machine.stop.final_position_m)
    rig.run(40)
    holds = [c for c, ph in zip(rig.commands, rig.phases) if ph == Phase.HOLD]
    motions = [c[1] for c in holds]
    first_idle = motions.index(MotionRequest.IDLE)
    assert set(motions[:first_idle]) == {MotionRequest.TRACK}
    assert set(motions[first_idle:]) == {MotionRequest.IDLE}
    for c in holds[:first_idle]:
        np.testing.assert_allclose(c[3], rest)
        np.testing.assert_allclose(c[4], 0.0)
    assert first_idle * PERIOD_S >= Config().catch.robot_latency_s
    np.testing.assert_allclose(rig.inputs.tcp_position_m, rest, atol=1e-9)
    assert rig.machine.abort_reason is None


def test_deceleration_commands_the_profile_one_command_cycle_ahead():
    """Changed behaviour (was: the profile at tau itself, where the motion-loop test and the
    simulated station measured 41-64 N lateral on the held fuselage as Ruckig re-planned a
    target it had passed): the DECELERATE target of the tick tau after the catch is the stop
    profile's state at tau + one period, the state the smoother's one-cycle setpoint reaches."""
    rig = capturing_rig()
    rig.auto_grip = True
    rig.run_until(Phase.DECELERATE, 400)
    first = len(rig.phases) - 1
    rig.run_until(Phase.HOLD, 500)
    machine_stop = rig.machine.stop
    decel = [k for k in range(first, len(rig.phases)) if rig.phases[k] == Phase.DECELERATE]
    assert len(decel) >= 3
    t_catch = rig.commands[first][0]
    for k in decel:
        t, _, _, target, velocity, _, ff = rig.commands[k]
        assert ff
        machine_stop.sample(t - t_catch + PERIOD_S)
        assert target == pytest.approx(machine_stop.position_m, abs=1e-12)
        assert velocity == pytest.approx(machine_stop.velocity_mps, abs=1e-12)
    # ... which is not the profile at tau (the aircraft was moving at the catch).
    machine_stop.sample(0.0)
    assert np.linalg.norm(machine_stop.velocity_mps) > 1e-3
    assert np.linalg.norm(rig.commands[first][3] - np.array(machine_stop.position_m)) > 1e-6


class _Commanded:
    """A commanded TCP state as the station's CommandedTcp gives it (fixed values)."""

    def __init__(self, position, velocity, acceleration, yaw, yaw_rate):
        self.position_m = np.array(position, dtype=float)
        self.velocity_mps = np.array(velocity, dtype=float)
        self.acceleration_mps2 = np.array(acceleration, dtype=float)
        self.yaw_rad, self.yaw_rate_radps = yaw, yaw_rate
        self.yaw_acceleration_radps2 = 0.0
        self.updates = 0

    def update(self):
        self.updates += 1
        return True

    def joint_map(self):
        return False          # no joint map: the force budget alone


def test_deceleration_starts_from_the_commanded_state_and_is_sent_exactly():
    """The stop is planned from `inputs.commanded_tcp` (read once, at the plan), not from the
    tick's follow target; DECELERATE and HOLD's TRACK carry `exact`, the other phases not."""
    rig = capturing_rig()
    rig.auto_grip = True
    exact = []
    while rig.machine.phase != Phase.DECELERATE:
        target = rig.machine.command.target_position_m.copy()
        commanded = _Commanded(target + (0.003, -0.002, 0.001), (0.05, 0.12, -0.02),
                               (0.5, 9.0, 0.0), 0.05, 0.1)
        rig.inputs.commanded_tcp = commanded
        rig.tick()
        exact.append((rig.machine.phase, rig.machine.command.exact))
    assert commanded.updates == 1
    stop = rig.machine.stop
    np.testing.assert_allclose(stop.origin_m, commanded.position_m)
    stop.sample(0.0)
    np.testing.assert_allclose(stop.velocity_mps, commanded.velocity_mps, atol=1e-12)
    assert stop.yaw_rate_radps == pytest.approx(0.1)
    # The lateral 9 m/s^2 commanded is brought back into the 4 m/s^2 budget at the recovery
    # jerk, then kept there.
    c, s = math.cos(0.05), math.sin(0.05)
    a = stop.acceleration_mps2
    assert -s * a[0] + c * a[1] == pytest.approx(9.0 * c - 0.5 * s)
    back = (9.0 * c - 0.5 * s - stop.limits.a_hi[1]) / stop.limits.recover_jerk
    stop.sample(back + 1e-6)
    assert -s * a[0] + c * a[1] <= stop.limits.a_hi[1] + 1e-6
    stop.sample(PERIOD_S)
    np.testing.assert_allclose(rig.commands[-1][3], stop.position_m, atol=1e-12)
    for _ in range(300):
        rig.tick()
        exact.append((rig.machine.phase, rig.machine.command.exact))
        if rig.machine.command.motion == MotionRequest.IDLE:
            break
    assert commanded.updates == 1
    assert all(e for ph, e in exact if ph == Phase.DECELERATE)
    assert not any(e for ph, e in exact if ph == Phase.CAPTURE)
    assert [e for ph, e in exact if ph == Phase.HOLD][:-1] == \
        [True] * (sum(1 for ph, _ in exact if ph == Phase.HOLD) - 1)
    assert rig.machine.command.exact is False       # IDLE: nothing to send exactly


def _hold_report_config() -> Config:
    """`catch.decel_at_contact` false: the stop starts when the gripper reports holding."""
    full = Config()
    return dataclasses.replace(full, catch=dataclasses.replace(full.catch,
                                                               decel_at_contact=False))


def _decel_at_contact_config() -> Config:
    full = Config()
    return dataclasses.replace(full, catch=dataclasses.replace(full.catch,
                                                               decel_at_contact=True))


def test_decel_at_contact_starts_the_stop_one_latency_before_the_planned_contact():
    config = _decel_at_contact_config()
    rig = capturing_rig(config=config)
    rig.auto_grip = True
    rig.run_until(Phase.DECELERATE, 400)
    t_close = next(c[0] for c in rig.commands if c[2] == GripperRequest.CLOSE)
    machine = rig.machine
    planned = t_close + machine.gripper_contact_s - config.catch.robot_latency_s
    assert planned - 1e-9 <= rig.commands[-1][0] <= planned + PERIOD_S + 1e-9
    assert not rig.inputs.gripper_holding            # before the jaws hold
    rig.run_until(Phase.HOLD, 500)                   # the hold arrives: the stop goes on
    assert machine.abort_reason is None


def test_decel_at_contact_aborts_when_the_hold_never_comes():
    rig = capturing_rig(config=_decel_at_contact_config())
    rig.auto_grip = True
    rig.run_until(Phase.DECELERATE, 400)
    rig.auto_grip = False                            # the jaws never report holding
    rig.run_until(Phase.ABORT, 200)
    assert rig.machine.abort_reason == REASON_JAWS_MISSED
    assert rig.commands[-1][2] == GripperRequest.OPEN


def test_every_phase_is_reached():
    # The aircraft approaches from outside T (x > 0.9) and slows into a hover.
    def approach(t):
        if t < 1.0:
            return (1.2 - 0.5 * t + 0.25 * t * t, 0.0, 1.6), (-0.5 + 0.5 * t, 0.0, 0.0), \
                (0.5, 0.0, 0.0)
        return (0.95, 0.0, 1.6), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    rig = Rig(aircraft=lambda t: approach(t - 0.1))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2
    rig.run(25)
    assert rig.arm() is None
    rig.run(2)
    assert rig.machine.phase == Phase.ARMED
    rig.aircraft = hover()
    rig.run_until(Phase.SYNC)
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.002 ** 2
    rig.run_until(Phase.CAPTURE)
    rig.auto_grip = True
    rig.run_until(Phase.HOLD, 800)
    rig.machine.request_abort("medportctl abort")
    rig.run(5)
    rig.inputs.robot_fault = "link fault"
    rig.run(2)
    assert set(rig.phases) == set(Phase)


# ---- aborts, one per cause ------------------------------------------------------------------

def _abort_reason_after(rig: Rig, ticks: int = 1) -> str:
    rig.run(ticks)
    assert rig.machine.phase == Phase.ABORT, rig.machine.phase
    assert rig.machine.last_fault is not None and rig.machine.last_fault[1] == \
        rig.machine.abort_reason
    return rig.machine.abort_reason


def test_tracking_lost_longer_than_the_gap_aborts_and_shorter_does_not():
    rig = synced_rig()
    rig.inputs.tracking_age_s = 0.300
    rig.run(5)
    assert rig.machine.phase == Phase.SYNC
    rig.inputs.tracking_age_s = 0.309
    assert _abort_reason_after(rig) == TRACKING_LOST


def test_invalid_estimate_in_sync_is_tracking_lost():
    rig = synced_rig()
    rig.inputs.estimate_valid = False
    assert _abort_reason_after(rig) == TRACKING_LOST


def test_qtm_not_measuring_in_sync_has_its_own_reason():
    rig = synced_rig()
    rig.inputs.qtm_measuring = False
    assert _abort_reason_after(rig) == REASON_QTM_NOT_MEASURING


def test_qtm_not_measuring_in_armed_does_not_sync_and_does_not_abort():
    rig = armed_rig()
    rig.inputs.qtm_measuring = False
    rig.run(50)
    assert set(rig.phases) == {Phase.ARMED}


def test_tracking_lost_during_capture_aborts():
    rig = capturing_rig()
    rig.inputs.tracking_age_s = 0.4
    assert _abort_reason_after(rig) == TRACKING_LOST


def test_aircraft_leaving_t_during_capture_aborts():
    rig = capturing_rig()
    rig.aircraft = lambda t: ((0.6, 0.6, 1.6), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert _abort_reason_after(rig) == REASON_LEFT_T


@pytest.mark.parametrize("above_mm, aborts", [(10.0, False), (20.0, True)])
def test_a_capture_target_clipped_by_t_s_ceiling_within_the_slack_goes_on(above_mm, aborts):
    """`paper` seeds 29 and 39: the aircraft rose during the rise, the CAPTURE target (22.5 mm
    above the catch point: the grip aim) went 1-8 mm over T's ceiling and the capture aborted,
    once while the jaws closed. The follow target is clipped into T, which costs Δz no more
    than `capture_z_slack_m` (15 mm of the 22.5 mm the aim leaves): it goes on; beyond it,
    the capture still aborts."""
    config = Config().catch
    rig = capturing_rig()
    ceiling = config.task_space.z_m[1]
    catch = (0.6, 0.0, ceiling + rig.machine.grip_aim_offset_m + above_mm * 1e-3)
    rig.aircraft = lambda t: (catch, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    rig.run(120)                         # past the rise: the target at the grip aim
    if aborts:
        assert rig.machine.abort_reason == REASON_LEFT_T
    else:
        assert rig.machine.abort_reason is None and Phase.ABORT not in rig.phases
        assert rig.commands[-1][3][2] == pytest.approx(ceiling)       # clipped into T


@pytest.mark.parametrize("make", [armed_rig, synced_rig, capturing_rig])
def test_ik_failure_aborts(make):
    rig = make()
    rig.inputs.ik_failed = True
    assert _abort_reason_after(rig) == REASON_IK_FAILED


@pytest.mark.parametrize("make", [armed_rig, synced_rig, capturing_rig])
def test_refused_setpoint_aborts(make):
    rig = make()
    rig.inputs.setpoint_refused = True
    assert _abort_reason_after(rig) == REASON_SETPOINT_REFUSED


def test_gripper_fault_aborts():
    rig = synced_rig()
    rig.inputs.gripper_fault = "LINK_LOST"
    assert _abort_reason_after(rig) == "gripper fault: LINK_LOST"


def test_medportctl_abort_aborts_with_its_reason():
    rig = synced_rig()
    rig.machine.request_abort("medportctl abort")
    assert _abort_reason_after(rig) == "medportctl abort"


def test_abort_request_while_disarmed_is_ignored():
    rig = Rig()
    rig.inputs.estimate_valid = False
    rig.machine.request_abort("medportctl abort")
    rig.run(3)
    assert set(rig.phases) == {Phase.DISARMED}
    assert rig.arm() is None
    rig.run(3)
    assert rig.machine.phase == Phase.ARMED


def test_overrun_streak_at_the_limit_aborts_below_it_does_not():
    limit = Config().catch.max_overrun_streak
    rig = synced_rig()
    rig.inputs.overrun_streak = limit - 1
    rig.run(3)
    assert rig.machine.phase == Phase.SYNC
    rig.inputs.overrun_streak = limit
    assert _abort_reason_after(rig) == f"overrun streak of {limit} ticks"


@pytest.mark.parametrize("fault", ["link fault: LINK_LOST", "stall streak: 12 cycles",
                                   "DEMO_MODE (feedback not following)",
                                   "protective stop", "alarm 4321"])
def test_robot_fault_ends_in_fault_latched_until_a_new_arm(fault):
    rig = synced_rig()
    rig.inputs.robot_fault = fault
    rig.tick()
    assert rig.machine.phase == Phase.FAULT
    assert rig.machine.abort_reason == f"robot fault: {fault}"
    assert rig.commands[-1][1] == MotionRequest.STOP
    assert rig.commands[-1][2] == GripperRequest.OPEN      # nothing held
    t_fault = rig.machine.last_fault[0]
    rig.inputs.robot_fault = None                 # the controller flag clears ...
    rig.run(50)
    assert rig.machine.phase == Phase.FAULT       # ... the fault stays latched
    assert rig.machine.last_fault == (t_fault, f"robot fault: {fault}")
    assert rig.arm() is None
    assert rig.machine.last_fault is None and rig.machine.abort_reason is None
    assert rig.machine.phase == Phase.ARMED


def test_arm_from_fault_is_refused_while_the_robot_fault_holds():
    rig = synced_rig()
    rig.inputs.robot_fault = "protective stop"
    rig.tick()
    assert rig.arm() == "robot fault: protective stop"
    assert rig.machine.phase == Phase.FAULT


def test_robot_fault_while_disarmed_is_latched():
    rig = Rig()
    rig.run(3)
    rig.inputs.robot_fault = "alarm 4321"
    rig.run(3)
    assert rig.machine.last_fault[1] == "robot fault: alarm 4321"
    assert rig.machine.last_fault[0] == pytest.approx(3 * PERIOD_S)
    rig.inputs.robot_fault = None
    rig.run(3)
    assert rig.machine.last_fault[1] == "robot fault: alarm 4321"
    assert rig.arm() is None and rig.machine.last_fault is None


def test_robot_fault_during_abort_ends_in_fault():
    rig = synced_rig()
    rig.machine.request_abort("medportctl abort")
    rig.tick()
    rig.inputs.robot_fault = "link fault"
    rig.tick()
    assert rig.machine.phase == Phase.FAULT


def test_jaws_closing_without_holding_aborts_and_opens():
    rig = capturing_rig()
    for _ in range(200):
        rig.tick()
        if rig.machine.gripper_commanded == GripperRequest.CLOSE:
            break
    assert rig.machine.phase == Phase.CAPTURE
    rig.inputs.jaw_position = 0.1                 # closed on nothing
    assert _abort_reason_after(rig) == REASON_JAWS_MISSED
    assert rig.commands[-1][2] == GripperRequest.OPEN


def test_no_hold_reported_in_time_aborts():
    rig = capturing_rig()
    rig.inputs.jaw_position = 0.35                # stuck at the fuselage, never holding
    for _ in range(300):
        rig.tick()
        if rig.machine.phase == Phase.ABORT:
            break
    assert rig.machine.abort_reason == REASON_JAWS_MISSED


def test_capture_window_lost_when_f_t_falls_before_the_close():
    config = Config().catch
    rig = capturing_rig()
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.2 ** 2      # F_t collapses
    for _ in range(300):
        rig.tick()
        if rig.machine.phase == Phase.ABORT:
            break
    assert rig.machine.abort_reason == REASON_WINDOW_LOST
    assert not any(c[2] == GripperRequest.CLOSE for c in rig.commands)
    t_abort = rig.machine.last_fault[0]
    t_capture = next(c[0] for c, ph in zip(rig.commands, rig.phases) if ph == Phase.CAPTURE)
    assert t_abort == pytest.approx(t_capture + config.capture_rise_s + config.robot_latency_s
                                    + config.close_wait_s, abs=2 * PERIOD_S)


def test_losing_the_hold_during_deceleration_aborts_without_opening():
    rig = capturing_rig(aircraft=hover(amplitude=(0.03, 0.02, 0.0), omega=3.0),
                        config=_hold_report_config())
    rig.auto_grip = True
    rig.run_until(Phase.DECELERATE, 400)
    rig.auto_grip = False
    rig.inputs.gripper_holding = False
    assert _abort_reason_after(rig) == REASON_HOLD_LOST


@pytest.mark.parametrize("decel_at_contact", [False, True])
def test_losing_the_hold_in_hold_aborts_without_opening(decel_at_contact):
    rig = capturing_rig(config=_decel_at_contact_config() if decel_at_contact
                        else _hold_report_config())
    rig.auto_grip = True
    rig.run_until(Phase.HOLD, 800)
    for _ in range(100):      # decel_at_contact: the (short) stop can end before the hold
        if rig.inputs.gripper_holding:
            break
        rig.tick()
    rig.tick()
    assert rig.machine.phase == Phase.HOLD and rig.inputs.gripper_holding
    rig.auto_grip = False
    rig.inputs.gripper_holding = False
    assert _abort_reason_after(rig) == REASON_HOLD_LOST
    rig.run(5)
    assert not any(c[2] == GripperRequest.OPEN for c in rig.commands[:-6])


# ---- ABORT: stop, retreat, disarm ---------------------------------------------------------

def test_abort_stops_then_retreats_to_p_t0_then_disarms():
    config = Config().catch
    rig = synced_rig()
    rig.machine.request_abort("medportctl abort")
    rig.tick()
    assert rig.commands[-1][1] == MotionRequest.STOP
    assert rig.commands[-1][2] == GripperRequest.OPEN
    rig.run_until(Phase.DISARMED, 3000)
    motions = [c[1] for c, ph in zip(rig.commands, rig.phases) if ph == Phase.ABORT]
    first_track = motions.index(MotionRequest.TRACK)
    assert set(motions[:first_track]) == {MotionRequest.STOP}
    assert set(motions[first_track:]) == {MotionRequest.TRACK}
    speeds = [np.linalg.norm(c[4]) for c, ph in zip(rig.commands, rig.phases)
              if ph == Phase.ABORT and c[1] == MotionRequest.TRACK]
    assert max(speeds) <= config.retreat_speed_mps + 1e-9
    np.testing.assert_allclose(rig.inputs.tcp_position_m, rig.machine.p_t0_m,
                               atol=config.retreat_tolerance_m)
    assert rig.commands[-1][1] == MotionRequest.IDLE
    assert rig.machine.abort_reason == "medportctl abort"     # kept for status
    opens = [c for c in rig.commands if c[2] == GripperRequest.OPEN]
    assert len(opens) == 1


def test_abort_with_the_aircraft_held_does_not_open_or_retreat():
    rig = capturing_rig(config=_hold_report_config())
    rig.auto_grip = True
    rig.run_until(Phase.HOLD, 800)
    rig.machine.request_abort("medportctl abort")
    rig.run_until(Phase.DISARMED, 500)
    aborting = [c for c, ph in zip(rig.commands, rig.phases) if ph == Phase.ABORT]
    assert aborting and all(c[1] == MotionRequest.STOP for c in aborting)
    assert not any(c[2] == GripperRequest.OPEN for c in rig.commands)


def test_a_failure_during_the_retreat_stops_and_disarms():
    rig = synced_rig()
    rig.machine.request_abort("medportctl abort")
    for _ in range(500):
        rig.tick()
        if rig.commands[-1][1] == MotionRequest.TRACK:
            break
    rig.inputs.ik_failed = True
    rig.tick()
    assert rig.commands[-1][1] == MotionRequest.STOP
    rig.run_until(Phase.DISARMED, 500)
    assert rig.machine.abort_reason == "medportctl abort"


# ---- DECELERATE respects the force limits ----------------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_deceleration_profile_keeps_the_force_on_the_fuselage_inside_the_limits(seed):
    config = Config().catch
    rng = np.random.default_rng(seed)
    velocity = rng.uniform(-0.6, 0.6, 3)
    velocity[2] *= 0.5
    yaw = rng.uniform(-0.5, 0.5)

    def aircraft(t):
        return ((0.6 + velocity[0] * (t - 1.0), velocity[1] * (t - 1.0),
                 1.55 + velocity[2] * (t - 1.0)), tuple(velocity), (0.0, 0.0, 0.0))
    full = Config()
    quick = dataclasses.replace(full, catch=dataclasses.replace(full.catch, min_sync_s=0.0,
                                                                approach_speed_mps=5.0))
    rig = armed_rig(aircraft=aircraft, config=quick)     # it crosses T: capture at once
    rig.t = 1.0 - 0.5
    rig.inputs.yaw_rad = yaw
    rig.inputs.tcp_yaw_rad = yaw
    rig.auto_grip = True
    rig.run_until(Phase.HOLD, 1500)
    decel = [c for c, ph in zip(rig.commands, rig.phases) if ph == Phase.DECELERATE]
    assert len(decel) > 5
    m, u, f = config.aircraft_mass_kg, config.force_use_fraction, config.weight_carried_fraction
    c, s = math.cos(yaw), math.sin(yaw)
    for _, _, _, target, vel, acc, ff in decel[1:]:
        assert ff
        gx = c * acc[0] + s * acc[1]
        gy = -s * acc[0] + c * acc[1]
        forces = (m * abs(gx), m * abs(gy), m * abs(acc[2] + f * 9.80665))
        for force, limit in zip(forces, config.max_force_n):
            assert force <= u * limit + 1e-6
    # At rest inside T at the end (the tick that entered HOLD commanded the profile's end).
    final = next(c for c, ph in zip(rig.commands, rig.phases) if ph == Phase.HOLD)
    np.testing.assert_allclose(final[4], 0.0, atol=1e-9)
    assert rig.machine.task_space.contains(*final[3])


# ---- no allocation in steady state --------------------------------------------------------

def test_steady_state_step_allocates_nothing():
    rig = synced_rig()
    machine, inputs = rig.machine, rig.inputs
    motion = hover()
    clock = {"t": rig.t}

    def steps(n):
        for _ in range(n):
            t = clock["t"]
            inputs.now_s = t
            p, v, a = motion(t)
            inputs.catch_position_m[0] = p[0]
            clock["t"] = t + PERIOD_S
            machine.step(inputs)
    steps(500)                                 # warm-up
    collected, growth, top = collections_and_growth(lambda: steps(2500))
    assert machine.phase == Phase.SYNC
    assert collected == 0
    assert growth < 4096, f"memory grew by {growth} bytes over 2,500 steps: {top}"


@pytest.mark.parametrize("z", [1.37, 1.5])      # too low: the back-off; in T: shadowing, and
def test_armed_back_off_and_shadowing_allocate_nothing(z):     # the escape past x = 0.9
    rig = armed_rig(aircraft=lambda t: ((1.0 - 0.6 * math.sin(0.5 * t), 0.2 * math.sin(t), z),
                                        (-0.3 * math.cos(0.5 * t), 0.2 * math.cos(t), 0.0),
                                        (0.0, 0.0, 0.0)))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2      # keep F_t low: no SYNC
    rig.inputs.yaw_rad = 0.3
    rig.inputs.catch_position_m[2] = z
    machine, inputs = rig.machine, rig.inputs
    clock = {"t": rig.t, "escaping": 0}

    def steps(n):
        for _ in range(n):
            t = clock["t"]
            inputs.now_s = t
            p, v, _ = rig.aircraft(t)
            inputs.catch_position_m[0] = p[0]
            inputs.catch_position_m[1] = p[1]
            inputs.catch_velocity_mps[0] = v[0]
            inputs.catch_velocity_mps[1] = v[1]
            inputs.tcp_position_m[0] = machine.command.target_position_m.item(0)
            clock["t"] = t + PERIOD_S
            machine.step(inputs)
            clock["escaping"] += machine._escaping
    steps(500)                                 # warm-up
    collected, growth, top = collections_and_growth(lambda: steps(2500))
    assert machine.phase in (Phase.ARMED, Phase.SYNC)
    if z < 1.42:                               # the back-off ran: P_T0 on T's floor
        assert machine.p_t0_m[2] == machine.task_space.lower_m[2]
    else:                                      # the escape ran (tests/test_catching_exit.py)
        assert clock["escaping"] > 500
    assert collected == 0
    assert growth < 4096, f"memory grew by {growth} bytes over 2,500 steps: {top}"


def test_config_keys_reach_the_machine():
    config = Config()
    catch = dataclasses.replace(config.catch, f_t_hold_ticks=1, sync_offset_m=0.2)
    rig = Rig(config=dataclasses.replace(config, catch=catch), aircraft=hover())
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2
    assert rig.arm() is None
    rig.run_until(Phase.SYNC)
    t, _, _, target, _, _, _ = rig.commands[-1]
    assert target[2] == pytest.approx(rig.aircraft(t)[0][2] - 0.2)


def _crest_beyond_face(crest_t_s: float, over_m: float = 0.0005):
    """A catch point swinging along x, 0.8 +- 0.1 m at 3 rad/s (0.9 m/s^2 at the crest), its
    crest `over_m` beyond T's +x face at `crest_t_s`: as `paper` seeds 10 and 75, the aircraft
    near a face, moving out, predicted to turn back, briefly just outside T."""
    face = Config().catch.task_space.x_m[1]
    omega = 3.0
    amplitude = face + over_m - 0.8

    def motion(t):
        phase = omega * (t - crest_t_s) + 0.5 * math.pi
        return ((0.8 + amplitude * math.sin(phase), 0.0, 1.55),
                (amplitude * omega * math.cos(phase), 0.0, 0.0),
                (-amplitude * omega * omega * math.sin(phase), 0.0, 0.0))
    return motion


def test_no_capture_starts_whose_path_leaves_t_between_its_end_points():
    """`paper` seeds 10 and 75: F_t high 0.13 s before the catch point's crest 0.5 mm beyond a
    face of T. The end of the rise and the contact are inside T (the old room check: CAPTURE
    started, the crest aborted it "aircraft left the task space during capture" ~60 ms later);
    the path between them is not: the machine waits in SYNC and catches later."""
    crest = 3.0
    rig = armed_rig(aircraft=_crest_beyond_face(crest))
    rig.auto_grip = True
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2      # F_t low: stay in SYNC
    rig.run_until(Phase.SYNC)
    while rig.t < crest - 0.15:
        rig.tick()
    assert rig.machine.phase == Phase.SYNC
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.001 ** 2
    start = len(rig.phases)
    rig.run(round(0.3 / PERIOD_S))                  # past the crest
    assert Phase.CAPTURE not in rig.phases[start:], "a capture started that leaves T"
    assert Phase.ABORT not in rig.phases
    rig.run_until(Phase.DECELERATE, round(4.0 / PERIOD_S))   # caught at a better moment
    assert Phase.ABORT not in rig.phases and rig.machine.abort_reason is None


def test_the_last_latency_before_contact_limits_the_correction_relative_to_the_aircraft():
    """What CAPTURE commands in the last robot latency before the planned contact is executed
    on the held aircraft (`paper` seed 15: the prediction's tick jitter, followed, was +5.8 m/s^2
    lateral, 39 N on the fuselage). A prediction jittering +-0.5 mm and +-0.03 m/s per tick
    from the close on: before the window the target follows it; in the window its horizontal velocity changes by
    the aircraft's predicted acceleration plus at most `capture_final_accel_mps2`."""
    config = _hold_report_config().catch      # the window exists when the hold starts the stop
    base = hover()
    ticks = [0]

    def jittery(t):
        p, v, a = base(t)
        ticks[0] += 1
        sign = 1.0 if ticks[0] % 2 else -1.0
        return ((p[0], p[1] + sign * 5e-4, p[2]), (v[0] - sign * 0.03, v[1] + sign * 0.03, v[2]),
                a)
    rig = capturing_rig(aircraft=base, config=_hold_report_config())
    rig.auto_grip = True
    while rig.machine.gripper_commanded != GripperRequest.CLOSE:
        rig.tick()
    rig.aircraft = jittery                  # from the close on (F_t at the close is not hit)
    rig.run_until(Phase.DECELERATE, 400)
    t_close = next(c[0] for c in rig.commands if c[2] == GripperRequest.CLOSE)
    window = t_close + rig.machine.gripper_contact_s - config.robot_latency_s
    capture = [c for c, ph in zip(rig.commands, rig.phases) if ph == Phase.CAPTURE]
    inside = [(a, b) for a, b in zip(capture, capture[1:]) if b[0] >= window - 1e-9]
    before = [(a, b) for a, b in zip(capture, capture[1:]) if b[0] < window - 1e-9]
    assert len(inside) >= round(config.robot_latency_s / PERIOD_S) - 1

    def relative_accel(a, b):
        return max(abs((b[4][k] - a[4][k]) / PERIOD_S - b[5][k]) for k in range(2))
    assert max(relative_accel(a, b) for a, b in before[-10:]) > 10.0     # the jitter, followed
    assert max(relative_accel(a, b) for a, b in inside) <= \
        config.capture_final_accel_mps2 + 1e-6
