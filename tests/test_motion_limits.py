"""Setpoint validation: the last check before write, the jerk-limited hold, and the property
that no sequence of targets can make the motion stage send a bad setpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from medportd import hc10
from medportd.config import Config
from medportd.motion.limits import (JerkLimitedBrake, SetpointValidator, ValidationStatus,
                                    motion_limits, tcp_reach_bounds_m)
from medportd.motion.stage import MotionStage, MotionStatus

CONFIG = Config()
LIMITS = motion_limits(CONFIG.robot)
DT = LIMITS.cycle_s
JERK_STEP = LIMITS.jerk_radps3 * DT ** 3 * 1.01 + 1e-9
LOWER = np.array(CONFIG.robot.joint_lower_rad)
UPPER = np.array(CONFIG.robot.joint_upper_rad)
CENTER = np.array([0.6, 0.0, 1.5])


def controller_pulses(stream: np.ndarray) -> np.ndarray:
    """hc10.rad_to_pulses over many rows at once (C round: half away from zero)."""
    scaled = stream * hc10.PULSES_PER_RAD
    pulses = np.copysign(np.floor(np.abs(scaled) + 0.5), scaled)
    for row in (0, len(stream) // 2, len(stream) - 1):
        assert np.array_equal(pulses[row], hc10.rad_to_pulses(stream[row]))
    return pulses


def assert_safe_stream(q0: np.ndarray, sent: np.ndarray):
    """The controller's view: finite, in range, every increment and increment change inside
    INC_MAX / ACC_MAX (pulses, as the controller rounds them), third difference within the
    jerk limit. The stream starts at rest at q0."""
    stream = np.vstack([q0, q0, q0, sent])
    assert np.isfinite(stream).all()
    assert np.all(stream >= LOWER) and np.all(stream <= UPPER)
    pulses = controller_pulses(stream)
    increment = np.diff(pulses, axis=0)
    assert np.all(np.abs(increment) <= LIMITS.inc_max_pulses)
    assert np.all(np.abs(np.diff(increment, axis=0)) <= LIMITS.acc_max_pulses)
    assert np.all(np.abs(np.diff(stream, n=3, axis=0)) <= JERK_STEP)


# ---- the validator on its own ------------------------------------------------------------

def fresh_validator(model, q0) -> SetpointValidator:
    validator = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, model, LIMITS)
    validator.reset(q0)
    return validator


@pytest.mark.parametrize("make_bad,status", [
    (lambda q: q + np.array([math.nan, 0, 0, 0, 0, 0]), ValidationStatus.NOT_FINITE),
    (lambda q: q + np.array([0, 0, math.inf, 0, 0, 0]), ValidationStatus.NOT_FINITE),
    (lambda q: np.array([0.0, 0.0]), ValidationStatus.NOT_FINITE),
    (lambda q: np.where(np.arange(6) == 4, UPPER[4] + 0.01, q), ValidationStatus.OUT_OF_RANGE),
    (lambda q: q + 2.0 * LIMITS.inc_max_pulses / hc10.PULSES_PER_RAD, ValidationStatus.INCREMENT),
    (lambda q: q + 3.0 * LIMITS.acc_max_pulses / hc10.PULSES_PER_RAD,
     ValidationStatus.INCREMENT_CHANGE),
    (lambda q: q + 0.5 * LIMITS.acc_max_pulses / hc10.PULSES_PER_RAD, ValidationStatus.JERK),
])
def test_violations_are_held_counted_and_never_sent(model, q_center, make_bad, status):
    validator = fresh_validator(model, q_center)
    bad = make_bad(q_center.copy())
    assert validator.validate(bad) == status
    assert validator.counts[status] == 1 and validator.holding
    assert np.isfinite(validator.q_out).all()
    assert np.abs(validator.q_out - q_center).max() < 1e-12     # at rest: the hold stays put


def outside_t_m(model, q) -> float:
    ts, m = CONFIG.catch.task_space, CONFIG.catch.task_space.margin_m
    lower = np.array([ts.x_m[0], ts.y_m[0], ts.z_m[0]]) - m
    upper = np.array([ts.x_m[1], ts.y_m[1], ts.z_m[1]]) + m
    tcp = np.array(model.tcp_position(np.asarray(q, dtype=float)))
    return float(np.linalg.norm(np.maximum(lower - tcp, 0.0) + np.maximum(tcp - upper, 0.0)))


def test_outside_the_task_space_the_tcp_may_only_approach_it(model):
    q = np.array([math.pi / 2, 0.3, 0.0, 0.0, 1.2, 0.0])    # arm along +y: TCP far outside T
    assert outside_t_m(model, q) > 0.2
    step = np.zeros(6)
    step[0] = 0.5 * JERK_STEP[0]                            # a first step from rest
    away, toward = sorted((q + step, q - step), key=lambda c: -outside_t_m(model, c))
    validator = fresh_validator(model, q)
    assert validator.check(away) == ValidationStatus.OUTSIDE_TASK_SPACE
    assert validator.validate(toward) == ValidationStatus.OK


def test_leaving_the_task_space_is_refused(model, q_center):
    stage = MotionStage(CONFIG)
    stage.reset(q_center)
    stage.q_ik[:] = q_center
    exit_point = np.array([0.6, 0.0, 1.85])                 # 0.1 m above T + margin
    statuses = set()
    for _ in range(400):         # 1.6 s: the arm accelerates at its servo's limit (robot.*)
        stage.track(exit_point, 0.0, np.zeros(3), 0.0, None, 0.0)
        statuses.add(stage.validation_status)
    assert ValidationStatus.OUTSIDE_TASK_SPACE in statuses
    assert outside_t_m(model, stage.q_setpoint) < 0.05     # stopped within a margin past it


def test_brake_sample_is_the_hold_a_refusal_sends_and_send_sends_what_check_judged(model,
                                                                                   q_center):
    """`brake_sample()` is the sample a refusal sends; `send(check(q))` is `validate(q)`.
    S starts from rest 3 mm below its upper limit with a jerk-limited ramp toward it."""
    split = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, model, LIMITS)
    whole = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, model, LIMITS)
    q0 = q_center.copy()
    q0[0] = UPPER[0] - 0.003
    split.reset(q0)
    whole.reset(q0)
    statuses = []
    for k in range(1, 6):
        candidate = q0.copy()
        candidate[0] += JERK_STEP[0] * k ** 3 / 6.0
        hold = split.brake_sample()
        status = split.send(split.check(candidate))
        assert whole.validate(candidate) == status
        assert np.array_equal(split.q_out, whole.q_out)
        assert split.q_out.tolist() == (candidate.tolist() if status == ValidationStatus.OK
                                        else hold)
        statuses.append(status)
    assert statuses[0] == ValidationStatus.OK and ValidationStatus.OUT_OF_RANGE in statuses


def test_a_valid_step_passes_and_is_sent(model, q_center):
    validator = fresh_validator(model, q_center)
    step = q_center + 0.4 * JERK_STEP
    assert validator.validate(step) == ValidationStatus.OK
    assert np.array_equal(validator.q_out, step) and not validator.holding


def test_range_check_accounts_for_the_stop(model, q_center):
    """A setpoint just inside the range but moving fast toward the limit is refused: the stop
    that would follow could not stay inside."""
    validator = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, model, LIMITS)
    q = q_center.copy()
    q[0] = UPPER[0] - 0.01
    validator.reset(q - 2 * 0.8 * LIMITS.velocity_radps * DT)
    validator.validate(q - 0.8 * LIMITS.velocity_radps * DT)    # moving up at 0.8 v_max
    assert validator.check(q) == ValidationStatus.OUT_OF_RANGE


def test_brake_stops_a_moving_axis_smoothly():
    brake = JerkLimitedBrake(LIMITS)
    v = (0.9 * LIMITS.velocity_radps).tolist()
    a = (0.8 * LIMITS.acceleration_radps2).tolist()
    q1 = [vi * DT for vi in v]
    q2 = [0.0] * 6
    q3 = [(-(vi * DT) + ai * DT * DT) for vi, ai in zip(v, a)]   # accelerating outward
    sent = [np.array(q3), np.array(q2), np.array(q1)]
    for _ in range(400):
        nxt = brake.next(sent[-1].tolist(), sent[-2].tolist(), sent[-3].tolist())
        sent.append(np.array(nxt))
    stream = np.array(sent)
    increments = np.diff(stream, axis=0)
    assert np.abs(increments[-5:]).max() < 1e-12                 # at rest
    assert np.all(np.abs(np.diff(increments, axis=0)[2:]) <= LIMITS.acceleration_radps2 * DT ** 2
                  * (1 + 1e-9))
    assert np.all(np.abs(np.diff(stream, n=3, axis=0)[2:]) <= JERK_STEP)
    assert np.all(increments[2:] * np.sign(increments[2]) >= -1e-15)   # never reverses


# ---- the property: any target sequence through the whole stage ---------------------------

finite_m = st.floats(-3.0, 3.0)
bad_float = st.sampled_from([math.nan, math.inf, -math.inf, 1e300])
vector3 = st.tuples(finite_m, finite_m, finite_m)

targets = st.one_of(
    st.tuples(st.just("near"), st.tuples(st.floats(-0.3, 0.3), st.floats(-0.5, 0.5),
                                         st.floats(-0.2, 0.2))),        # inside T
    st.tuples(st.just("teleport"), st.tuples(st.floats(0.3, 0.9), st.floats(-0.5, 0.5),
                                             st.floats(1.3, 1.7))),
    st.tuples(st.just("far"), vector3),                                 # far outside T
    st.tuples(st.just("singular"), st.sampled_from([(0.0, 0.0, 1.5), (0.0, 0.0, 2.6),
                                                    (1.5, 0.0, 0.75), (0.05, 0.16, 1.2)])),
    st.tuples(st.just("bad"), st.tuples(st.one_of(finite_m, bad_float), bad_float, finite_m)),
    st.tuples(st.just("stop"), st.just((0.0, 0.0, 0.0))),
)
step = st.tuples(targets, st.floats(-3.0, 3.0), vector3, st.one_of(vector3, st.just(None)),
                 st.integers(1, 8))


def run_sequence(stage: MotionStage, q0: np.ndarray, sequence) -> np.ndarray:
    stage.reset(q0)
    stage.q_ik[:] = q0
    sent = []
    for (kind, xyz), yaw, velocity, acceleration, repeat in sequence:
        position = np.array(xyz) + (CENTER if kind == "near" else 0.0)
        for _ in range(repeat):
            if kind == "stop":
                stage.stop()
            else:
                stage.track(position, yaw, np.array(velocity), 0.5,
                            None if acceleration is None else np.array(acceleration), 0.0)
            sent.append(stage.q_setpoint.copy())
    return np.array(sent)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(st.lists(step, min_size=1, max_size=25))
def test_any_target_sequence_gives_a_safe_setpoint_stream(sequence):
    stage = _STAGE
    sent = run_sequence(stage, _Q0, sequence)
    assert_safe_stream(_Q0, sent)


proposal = st.one_of(
    st.tuples(st.just("step"), st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6)),
    st.tuples(st.just("jump"), st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6)),
    st.tuples(st.just("absolute"), st.lists(st.floats(-7.0, 7.0), min_size=6, max_size=6)),
    st.tuples(st.just("bad"), st.lists(st.one_of(st.floats(-1.0, 1.0), bad_float),
                                       min_size=6, max_size=6)),
)


@settings(derandomize=True, deadline=None, max_examples=150)
@given(st.lists(st.tuples(proposal, st.integers(1, 12)), min_size=1, max_size=30))
def test_validator_output_is_safe_for_any_proposals(proposals):
    """Whatever a (faulty) smoother proposes — steps of up to 1.5x the per-cycle caps, jumps,
    arbitrary positions, NaN and inf — what the validator lets out is a safe stream."""
    validator = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, _STAGE.model, LIMITS)
    validator.reset(_Q0)
    sent = []
    cap = LIMITS.inc_max_pulses / hc10.PULSES_PER_RAD
    for (kind, values), repeat in proposals:
        for _ in range(repeat):
            last = validator.q_out.copy()
            if kind == "step":
                candidate = last + np.array(values) * cap
            elif kind == "jump":
                candidate = last + np.array(values)
            elif kind == "absolute":
                candidate = np.array(values)
            else:
                candidate = last + np.array(values) * cap
            validator.validate(candidate)
            sent.append(validator.q_out.copy())
    assert_safe_stream(_Q0, np.array(sent))


def test_holds_then_recovers_when_the_target_returns(q_center):
    stage = MotionStage(CONFIG)
    sequence = ([(("near", (0.0, 0.0, 0.0)), 0.0, (0.0, 0.0, 0.0), None, 20)]
                + [(("far", (3.0, 3.0, 3.0)), 0.0, (0.0, 0.0, 0.0), None, 20)]
                + [(("near", (0.1, 0.1, 0.0)), 0.0, (0.0, 0.0, 0.0), None, 300)])
    sent = run_sequence(stage, q_center, sequence)
    assert_safe_stream(q_center, sent)
    assert stage.status == MotionStatus.TRACKING
    tcp = np.array(stage.model.tcp_position(stage.q_setpoint))
    assert np.linalg.norm(tcp - (CENTER + np.array([0.1, 0.1, 0.0]))) < 1e-3


def _make_stage():
    stage = MotionStage(CONFIG)
    stage.ik.max_iterations = 200
    middle = 0.5 * (stage.ik.lower_rad + stage.ik.upper_rad)
    q0 = stage.ik.solve_yaw(CENTER, 0.0, middle).q_rad.copy()
    stage.ik.max_iterations = CONFIG.robot.ik.max_iterations
    return stage, q0


_STAGE, _Q0 = _make_stage()


def test_validator_fuzz_100000_proposals_gives_a_safe_stream():
    """100,000 seeded random proposals (small and large steps, jumps, arbitrary positions,
    NaN/inf) straight into the validator: the sent stream is safe. Prints the refusals."""
    rng = np.random.default_rng(2026)
    validator = SetpointValidator(CONFIG.robot, CONFIG.catch.task_space, _STAGE.model, LIMITS)
    validator.reset(_Q0)
    count = 100_000
    cap = LIMITS.inc_max_pulses / hc10.PULSES_PER_RAD
    kinds = rng.integers(0, 10, size=count)
    noise = rng.uniform(-1.0, 1.0, size=(count, 6))
    sent = np.zeros((count, 6))
    accepted = 0
    for i in range(count):
        last = validator.q_out
        kind = kinds[i]
        if kind < 6:                                   # steps up to 0.05 ... 1.5 x INC_MAX
            candidate = last + noise[i] * cap * (0.05 if kind < 3 else 1.5)
        elif kind == 6:
            candidate = last + noise[i] * 0.5          # jumps
        elif kind == 7:
            candidate = noise[i] * 7.0                 # anywhere, also out of range
        elif kind == 8:
            candidate = last.copy()
            candidate[i % 6] = (math.nan, math.inf, -math.inf)[i % 3]
        else:
            candidate = last.copy()                    # hold still
        accepted += validator.validate(candidate) == ValidationStatus.OK
        sent[i] = validator.q_out
    assert_safe_stream(_Q0, sent)
    refused = {ValidationStatus(s).name: int(n) for s, n in enumerate(validator.counts) if n}
    print(f"\nvalidator fuzz: {count} proposals, {accepted} sent as proposed, refused {refused}")
    assert accepted > 1000 and sum(refused.values()) == count - accepted


# ---- the FK skip of the task-space check -------------------------------------------------

def test_reach_bounds_bound_the_tcp_motion(model):
    """|p(q') - p(q)| <= sum_i R_i |q'_i - q_i| for random pairs, small and large moves."""
    rng = np.random.default_rng(11)
    reach = np.array(tcp_reach_bounds_m(model))
    assert np.isfinite(reach).all() and np.all(reach > 0.3)
    worst = 0.0
    for _ in range(3000):
        q = rng.uniform(LOWER, UPPER)
        q2 = q + rng.normal(0.0, 10.0 ** rng.uniform(-4.0, 0.5), 6)
        moved = np.linalg.norm(np.array(model.tcp_position(q2)) - np.array(model.tcp_position(q)))
        bound = float(reach @ np.abs(q2 - q))
        assert moved <= bound + 1e-12
        worst = max(worst, moved / bound)
    assert worst > 0.3          # a bound, but not a vacuous one


def test_skipping_the_fk_gives_the_decisions_the_fk_gives(model):
    """A validator with the FK skip and one that always runs the FK see the same seeded,
    wandering stream (constant-velocity continuation plus jerk-sized noise, leaving and
    re-entering T): same status and same sent value at every tick."""
    rng = np.random.default_rng(5)
    fast = fresh_validator(model, _Q0)
    always = fresh_validator(model, _Q0)
    always._reach_m = [math.inf] * 6            # never proven: the FK runs every time
    noise = rng.uniform(-0.5, 0.5, size=(6000, 6)) * (LIMITS.jerk_radps3 * DT ** 3)
    statuses = []
    for row in noise:
        q1, q2 = fast._q1, fast._q2
        candidate = 2.0 * np.array(q1) - np.array(q2) + row
        status = fast.validate(candidate)
        assert always.validate(candidate) == status
        assert np.array_equal(fast.q_out, always.q_out)
        statuses.append(status)
    assert fast.fk_skipped > 1000 and always.fk_skipped == 0
    assert ValidationStatus.OUTSIDE_TASK_SPACE in statuses
    assert statuses.count(ValidationStatus.OK) > 3000
