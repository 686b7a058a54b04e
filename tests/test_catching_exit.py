"""An aircraft leaving T with the open jaws under it (issue 11: `paper` seed 156, `rated` seed
8, open-jaw strikes as the aircraft left T): once the TCP cannot follow it any more (a face of
T), its escape is down, relative to the aircraft, fast enough for the aircraft's sink rate and
lateral speed. The invariant: while an open jaw is laterally inside the fuselage's extent (the
fuselage neither between the jaws nor clear of them), the jaw tips stay below the fuselage's
surface there with a margin.

Checked in closed loop with the real motion stage (IK, Ruckig, the last check) and an ideal
servo with the robot latency as dead time (FK of the setpoint sent one latency ago is the TCP),
on scripted aircraft paths, against the simulated world's own strike judge
(`sim.catch_geometry.StrikeModel`) and the jaw tips' clearance from the same geometry. Before
the escape the fall-back was a still ARMED target: Ruckig's rest-to-rest joint plan, time-
synchronised with the horizontal braking at the face, held the TCP's height (or raised it)
while the aircraft sank past the jaws."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from catch_rig import PERIOD_S, Rig, ready_inputs
from conftest import CONFIG_PATH
from medportd.catching.phases import CatchStateMachine, MotionRequest, Phase
from medportd.config import load_config
from medportd.motion.limits import ValidationStatus
from medportd.motion.model import yaw_of
from medportd.motion.stage import MotionStage, MotionStatus
from medportd.sim.catch_geometry import StrikeModel, Tolerances

Q_REST_IN_T = np.array([-0.2734, 0.3606, -0.4875, 0.0, 2.4189, -0.2734])   # TCP (0.6, 0, 1.4)
MARGIN_M = 0.01      # the jaw tips at least this far below the fuselage's surface above them


def _smoothstep(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)


def _path(start_m, velocity_mps, move_at_s: float, ramp_s: float, seconds: float):
    """Position, velocity, acceleration (n, 3) on the tick grid: still at `start_m`, then from
    `move_at_s` the velocity ramps (quintic, over `ramp_s`) up to `velocity_mps` and stays."""
    t = np.arange(0.0, seconds + 1.0, PERIOD_S)
    s = _smoothstep((t - move_at_s) / ramp_s)
    v = s[:, None] * np.asarray(velocity_mps, dtype=float)
    p = np.asarray(start_m, dtype=float) + np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * PERIOD_S, axis=0)])
    a = np.gradient(v, PERIOD_S, axis=0)
    return p, v, a


def _jaw_clearance_m(delta, world) -> float:
    """How far the open jaw tips are below the fuselage's surface above them (the ellipse of
    the strike model, centred at Δ), the smaller of the two jaws; +inf while neither jaw is
    within the fuselage's lateral extent or the jaws are beyond its nose or tail."""
    if abs(delta[0]) >= world.fuselage_half_length_m + world.jaw_half_length_m:
        return math.inf
    a, b = world.fuselage_half_width_m, world.fuselage_half_height_m
    lowest = math.inf
    for side in (-1.0, 1.0):
        u = (side * world.jaw_open_half_width_m - delta[1]) / a
        if abs(u) < 1.0:
            underside = delta[2] - b * math.sqrt(1.0 - u * u)
            lowest = min(lowest, underside - world.jaw_height_m)
    return lowest


@functools.lru_cache(maxsize=None)
def _fly(start_m, velocity_mps, yaw_rad: float, move_at_s: float, seconds: float = 4.0):
    """The machine, the motion stage and the ideal servo against a scripted aircraft (F_t kept
    low by a wide covariance: no capture). Returns the phases, the strike judge's verdicts, the
    jaw tips' clearance and the setpoint refusals, per tick."""
    config = load_config(CONFIG_PATH)
    catch, world = config.catch, config.sim.world
    latency = catch.robot_latency_s
    delay = round(latency / PERIOD_S)
    position, velocity, acceleration = _path(start_m, velocity_mps, move_at_s, 0.3, seconds)
    strike = StrikeModel(world, Tolerances.from_catch_config(catch))
    stage = MotionStage(config)
    stage.reset(Q_REST_IN_T)
    machine = CatchStateMachine(catch, None, period_s=PERIOD_S)
    inputs = ready_inputs()
    inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2       # F_t low: it stays in SYNC
    inputs.yaw_rad = yaw_rad
    sent = [Q_REST_IN_T.copy()] * (delay + 2)
    out = {"phases": [], "strikes": [], "clearance_m": [], "refused": 0}
    last_tcp = None
    n = round(seconds / PERIOD_S)
    for k in range(n):
        t = k * PERIOD_S
        ahead = k + delay                                  # the prediction is exact
        inputs.now_s = t
        inputs.catch_position_m[:] = position[ahead]
        inputs.catch_velocity_mps[:] = velocity[ahead]
        inputs.catch_acceleration_mps2[:] = acceleration[ahead]
        tcp, rotation = stage.model.fk(sent[-1 - delay])
        tcp = np.asarray(tcp, dtype=float).ravel().copy()
        rotation = np.asarray(rotation, dtype=float)
        if last_tcp is not None:
            inputs.tcp_velocity_mps[:] = (tcp - last_tcp) / PERIOD_S
        last_tcp = tcp
        inputs.tcp_position_m[:] = tcp
        inputs.tcp_yaw_rad = yaw_of(rotation)
        if k == 0:
            assert machine.arm(inputs) is None
        command = machine.step(inputs)
        if command.motion == MotionRequest.TRACK and command.feed_forward:     # as station
            stage.track(command.target_position_m, command.target_yaw_rad,
                        command.target_velocity_mps, command.target_yaw_rate_radps,
                        command.target_acceleration_mps2, 0.0,
                        machine.phase in (Phase.ARMED, Phase.SYNC, Phase.CAPTURE))
        elif command.motion == MotionRequest.TRACK:
            stage.track(command.target_position_m, command.target_yaw_rad)
        elif command.motion == MotionRequest.STOP or stage.status != MotionStatus.STOPPED:
            stage.stop()
        inputs.ik_failed = stage.status == MotionStatus.IK_FAILED
        inputs.setpoint_refused = stage.validation_status != ValidationStatus.OK
        out["refused"] += inputs.setpoint_refused
        sent.append(stage.q_setpoint.copy())
        del sent[0]
        jaws = tcp + catch.grip_offset_m * rotation[:, 2]
        delta = rotation.T @ (position[k] - jaws)            # the truth now, gripper frame
        out["phases"].append(machine.phase)
        out["strikes"].append(strike.check(delta))
        out["clearance_m"].append(_jaw_clearance_m(delta, world))
    return out


def _assert_escaped(out, passes_over: bool = True):
    phases = out["phases"]
    assert Phase.SYNC in phases or Phase.ARMED in phases
    assert Phase.ABORT not in phases and out["refused"] == 0
    struck = [(k * PERIOD_S, s) for k, s in enumerate(out["strikes"]) if s is not None]
    assert not struck, struck[0]
    clearance = np.array(out["clearance_m"])
    over = np.isfinite(clearance)
    assert over.any() or not passes_over        # the fuselage did pass over a jaw
    if not over.any():
        return
    worst = int(np.argmin(np.where(over, clearance, np.inf)))
    assert clearance[worst] >= MARGIN_M, (worst * PERIOD_S, clearance[worst])


def test_sync_leaving_through_a_side_face_while_sinking_escapes_below_the_jaws():
    """`paper` seed 156: SYNC follows the aircraft out through T's y = -0.5 face while it sinks
    (there at 0.3 m/s: the TCP's height stayed at 1.505 m while the aircraft came down, the jaw
    tips 8 mm into the fuselage's side at dy -81 mm). Here 0.5 m/s across, 0.4 m/s down:
    before, the jaw tips went 8 mm into the fuselage; now they stay 94 mm below it."""
    out = _fly((0.75, -0.2, 1.88), (0.1, -0.5, -0.4), 0.0, 2.5)
    assert Phase.SYNC in out["phases"]
    _assert_escaped(out)


def test_shadowing_leaving_through_a_face_with_a_yawed_aircraft_escapes_below_the_jaws():
    """`rated` seed 8: the aircraft comes down from above T's ceiling (the follow target enters
    T, ARMED shadows it and its offset rises toward the sync offset) and leaves through the
    x = 0.9 face with yaw -0.18 rad, so that its motion has a lateral part in the gripper
    frame (before: the TCP rose 50 mm while its target dropped, 83 mm offset at the strike).
    Here the jaw tips went 19 mm into the fuselage before; now they stay 56 mm below it."""
    out = _fly((0.45, -0.05, 1.92), (0.65, 0.35, -0.25), -0.18, 1.0)
    _assert_escaped(out)


def test_an_aircraft_sinking_out_of_t_is_handed_to_the_back_off_in_time():
    """Out through x = 0.9 (yaw -0.3) at 0.5 m/s while sinking at 0.4 m/s: it will soon be too
    low to pass over the jaws, so the escape hands it to the ARMED back-off where that counts
    it as low (`backoff_lookahead_s` ahead), not once it is (then the jaws were still under
    it, and a jaw struck its side: 34 mm into it)."""
    _assert_escaped(_fly((0.6, 0.0, 1.8), (0.5, 0.0, -0.4), -0.3, 2.5), passes_over=False)


def test_the_fall_back_from_sync_follows_the_sinking_aircraft_with_feed_forward():
    """The command itself (scripted rig, no motion stage): when the follow target leaves T the
    TCP target keeps following the aircraft's vertical motion (velocity fed forward), its offset
    below the catch point never shrinking and deepening at `catch.escape_speed_mps` to
    sync_offset_m + approach_offset_m; across the face it stands still."""
    rig = Rig(aircraft=lambda t: ((0.7, -0.4 - 0.5 * max(t - 1.5, 0.0), 1.85 - 0.1 * t),
                                  (0.0, -0.5 if t > 1.5 else 0.0, -0.1), (0.0, 0.0, 0.0)))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2
    assert rig.arm() is None
    rig.run_until(Phase.SYNC)
    catch = rig.config.catch
    while rig.machine.phase == Phase.SYNC:
        rig.tick()
        assert rig.t < 2.0
    offsets = []
    for _ in range(30):
        t, motion, gripper, target, velocity, accel, ff = rig.commands[-1]
        p, v, a = rig.aircraft(t)
        assert rig.machine.phase == Phase.ARMED
        assert motion == MotionRequest.TRACK and ff
        offsets.append(p[2] - target[2])
        assert target[1] == catch.task_space.y_m[0] and velocity[1] == 0.0
        assert velocity[2] <= v[2] + 1e-12           # down at least as fast as the aircraft
        rig.tick()
    steps = np.diff(offsets)
    assert offsets[0] >= catch.sync_offset_m - 1e-9
    assert np.all(steps >= -1e-9)
    np.testing.assert_allclose(steps.max(), catch.escape_speed_mps * PERIOD_S, rtol=1e-6)
    assert offsets[-1] <= catch.sync_offset_m + catch.approach_offset_m + 1e-9


def _escaping_rig(z_m: float, vz_mps: float = 0.0) -> Rig:
    """A rig just past SYNC's fall-back: the aircraft went out through T's y = -0.5 face at
    0.5 m/s (its height z_m then, sinking at vz_mps)."""
    def aircraft(t):
        out = max(t - 1.5, 0.0)
        return ((0.7, -0.4 - 0.5 * out, z_m + vz_mps * out),
                (0.0, -0.5 if t > 1.5 else 0.0, vz_mps if t > 1.5 else 0.0), (0.0, 0.0, 0.0))
    rig = Rig(aircraft=aircraft)
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2
    assert rig.arm() is None
    rig.run_until(Phase.SYNC)
    while rig.machine.phase == Phase.SYNC:
        rig.tick()
    assert rig.machine._escaping
    return rig


def test_the_escape_keeps_above_t_s_floor_by_the_wait_inset_and_stands_still_there():
    rig = _escaping_rig(1.52)
    catch = rig.config.catch
    lowest = catch.task_space.z_m[0] + catch.wait_inset_m
    rig.run(60)
    t, motion, gripper, target, velocity, accel, ff = rig.commands[-1]
    p, v, a = rig.aircraft(t)
    assert rig.machine._escaping and ff
    assert target[2] == pytest.approx(lowest) and velocity[2] == pytest.approx(0.0)
    assert p[2] - target[2] > catch.sync_offset_m


def test_the_escape_ends_clear_of_the_jaws_and_the_wait_starts_from_its_last_target():
    rig = _escaping_rig(1.65)
    catch = rig.config.catch
    for _ in range(500):
        last = rig.commands[-1][3]
        rig.tick()
        if not rig.machine._escaping:
            break
    assert not rig.machine._escaping and rig.machine.phase == Phase.ARMED
    p, v, a = rig.aircraft(rig.t - PERIOD_S)
    lat = catch.robot_latency_s
    across = abs(p[1] - v[1] * lat - rig.inputs.tcp_position_m[1])
    assert across >= catch.fuselage_clearance_m
    step = np.linalg.norm(rig.commands[-1][3] - last)
    assert step <= catch.wait_speed_mps * PERIOD_S + 1e-9      # the wait moves on from there


def test_an_aircraft_leaving_through_t_s_floor_is_not_escaped_but_waited_for():
    rig = Rig(aircraft=lambda t: ((0.6, 0.0, 1.60 - 0.1 * t), (0.0, 0.0, -0.1), (0.0, 0.0, 0.0)))
    rig.inputs.catch_position_cov[:] = np.eye(3) * 0.05 ** 2
    assert rig.arm() is None
    rig.run_until(Phase.SYNC)
    while rig.machine.phase == Phase.SYNC:
        rig.tick()
    assert rig.machine.phase == Phase.ARMED and not rig.machine._escaping
