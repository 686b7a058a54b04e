"""Tracking a moving target through IK + Ruckig with a 40 ms dead time (the paper's 116 ms problem).

For each setpoint mode — (a) position only, (b) + target velocity, (c) + target acceleration —
with and without a prediction `--prediction-ms` ahead, the benchmark runs the motion stage at
250 Hz on a hover-like trajectory, delays the commanded joint positions by `--dead-time-ms` (the
controller follows an in-limits stream exactly, then the servo adds the dead time,
`docs/yrc1000-rt-link.md` §6-7), takes the TCP by forward kinematics and prints:

- error p99 [mm]: |catch position(t) - TCP feedback(t)| (3-D and y only), after a settling time;
- lag [ms]: the shift that best aligns the TCP's y with the target's y (least squares, 0.5 ms
  steps) — the paper's "TCP behind aircraft" delay;
- holds: setpoints the validator refused (each replaced by its jerk-limited hold);
- a p99.9: the commanded joint acceleration (second difference of the sent setpoints), p99.9
  of the joint closest to its limit, as a share of `robot.max_acceleration_radps2` (100 %:
  bursts at the limit, which the hover itself, ~8 rad/s^2 at most, does not need).

The truth source is anything with `truth(t_s) -> AircraftTruth` (`medportd.sim.truth`); the
default is `ScriptedHover` below, a sum of sinusoids with the paper's hover statistics scaled to
fit T (y: sigma 0.2 m; x, z: sigma 0.1 m; |v| <= ~1 m/s, |a| <= ~3.5 m/s^2). Pass
`--truth module:Class` to use another (e.g. the estimation area's aircraft model), built with
no arguments. The prediction extrapolates the true state (a noise-free estimator, so the
figures bound what the filter can reach) with constant jerk (p + v t + a t^2/2 + j t^3/6, and
the matching v and a; j from the change of a over one tick); two extra rows use constant
acceleration, whose target acceleration lags the target's real acceleration by j t.

    python benchmarks/tracking.py [--seconds 30] [--dead-time-ms 40] [--prediction-ms 40]
                                  [--servo-payload-kg KG]

`--servo-payload-kg KG`: the TCP feedback comes from the simulated servo instead of the ideal
dead time (`medportd.sim.yrc_servo`, sim.robot.*: dead time, following error and the joint
acceleration limits with KG at the TCP; 2 = the gripper, 9.5 = gripper and aircraft), so the
rows show what commands outside the arm's acceleration limits cost.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from medportd.config import load_config  # noqa: E402
from medportd.motion.ik import IkStatus  # noqa: E402
from medportd.motion.stage import MotionStage  # noqa: E402
from medportd.frames import rotation_from_euler  # noqa: E402
from medportd.sim.truth import AircraftTruth  # noqa: E402
from bench_common import Aim, add_config_arguments, judged  # noqa: E402

CYCLE_S = 0.004
# Aims for case (c) with the constant-jerk prediction (issue 6: "a lag of a few ms"; the paper's
# direct method violated the +-20 mm lateral tolerance at the catch).
LAG_AIM = Aim("<=", 5.0, "ms", absolute=True)
Y_ERROR_AIM = Aim("<=", 10.0, "mm")


class ScriptedHover:
    """A hover-like truth source: per axis a sum of four sinusoids with seeded phases.

    Amplitudes (m) and angular frequencies (rad/s) give sigma ~0.2 m on y (the paper's
    horizontal sigma, on the most constrained axis), ~0.1 m on x and z (to stay inside the
    default T), peak speed ~1 m/s and peak acceleration ~3.5 m/s^2; yaw sigma ~0.1 rad."""

    AMPLITUDES_M = np.array([0.24, 0.13, 0.07, 0.045])
    FREQUENCIES_RADPS = np.array([0.4, 1.1, 2.9, 7.5])
    AXIS_SCALE = np.array([0.5, 1.0, 0.5])

    def __init__(self, center_m=(0.6, 0.0, 1.5), seed: int = 1):
        rng = np.random.default_rng(seed)
        self.center_m = np.array(center_m, dtype=float)
        self.phases = rng.uniform(0.0, 2.0 * math.pi, size=(3, 4))
        self.frequencies = self.FREQUENCIES_RADPS * rng.uniform(0.9, 1.1, size=(3, 4))
        self.yaw_phases = rng.uniform(0.0, 2.0 * math.pi, size=2)

    def truth(self, t_s: float) -> AircraftTruth:
        angle = self.frequencies * t_s + self.phases
        amplitude = self.AMPLITUDES_M * self.AXIS_SCALE[:, None]
        position = self.center_m + (amplitude * np.sin(angle)).sum(axis=1)
        velocity = (amplitude * self.frequencies * np.cos(angle)).sum(axis=1)
        acceleration = -(amplitude * self.frequencies ** 2 * np.sin(angle)).sum(axis=1)
        w = np.array([0.3, 0.9])
        yaw = float(0.12 * math.sin(w[0] * t_s + self.yaw_phases[0]) +
                    0.05 * math.sin(w[1] * t_s + self.yaw_phases[1]))
        yaw_rate = float(0.12 * w[0] * math.cos(w[0] * t_s + self.yaw_phases[0]) +
                         0.05 * w[1] * math.cos(w[1] * t_s + self.yaw_phases[1]))
        euler = np.array([0.0, 0.0, yaw])
        rotation = rotation_from_euler(*euler)
        return AircraftTruth(
            t_s=t_s, position_m=position, velocity_mps=velocity, acceleration_mps2=acceleration,
            rotation=rotation, euler_rad=euler, body_rates_radps=np.array([0.0, 0.0, yaw_rate]),
            specific_force_mps2=rotation.T @ (acceleration + np.array([0.0, 0.0, 9.80665])))


def load_truth(spec: str | None):
    if spec is None:
        return ScriptedHover()
    module_name, _, class_name = spec.partition(":")
    return getattr(importlib.import_module(module_name), class_name)()


def yaw_rate_of(truth: AircraftTruth) -> float:
    """Yaw rate from body rates (Z-Y-X Euler kinematics)."""
    roll, pitch, _ = truth.euler_rad
    _, q, r = truth.body_rates_radps
    return float((q * math.sin(roll) + r * math.cos(roll)) / math.cos(pitch))


def best_lag_s(target: np.ndarray, actual: np.ndarray, max_lag_s: float = 0.3,
               step_s: float = 0.0005) -> float:
    """The delay d minimising the RMS of actual(t) - target(t - d) (linear interpolation)."""
    t = np.arange(len(target)) * CYCLE_S
    best, best_rms = 0.0, math.inf
    inner = t > max_lag_s
    for lag in np.arange(-0.05, max_lag_s, step_s):
        shifted = np.interp(t[inner] - lag, t, target)
        rms = float(np.sqrt(np.mean((actual[inner] - shifted) ** 2)))
        if rms < best_rms:
            best, best_rms = float(lag), rms
    return best


def servo_feedback(config, sent: np.ndarray, payload_kg: float) -> np.ndarray:
    """The encoder positions (n, 6) [rad] of the simulated servo (sim.robot.*) fed `sent`."""
    from medportd.hc10 import PULSES_PER_RAD
    from medportd.sim.yrc_servo import ServoModel, follow_command
    cfg = config.sim.robot
    start = np.round(sent[0] * PULSES_PER_RAD).astype(np.int64)
    servo = ServoModel(start.tolist(), cfg.servo_dead_time_s, cfg.servo_lag_s,
                       acceleration_radps2=cfg.servo_acceleration_radps2,
                       rated_payload_acceleration_radps2=cfg.servo_rated_payload_acceleration_radps2,
                       rated_payload_kg=cfg.rated_payload_kg, payload_kg=payload_kg)
    return follow_command(servo, sent)


def run_case(config, truth_source, seconds: float, dead_time_s: float, prediction_s: float,
             use_velocity: bool, use_acceleration: bool, predictor: str = "jerk",
             settle_s: float = 2.0, servo_payload_kg: float | None = None) -> dict:
    """One row. predictor: 'jerk' extrapolates with constant jerk (jerk from the change of the
    true acceleration over one tick), 'acceleration' with constant acceleration."""
    stage = MotionStage(config)
    ticks = int(round(seconds / CYCLE_S))
    delay_ticks = int(round(dead_time_s / CYCLE_S))
    start = truth_source.truth(0.0)
    ik = stage.ik
    budget = ik.max_iterations
    ik.max_iterations = 200
    middle = 0.5 * (ik.lower_rad + ik.upper_rad)
    result = ik.solve_yaw(start.position_m, float(start.euler_rad[2]), middle)
    if result.status != IkStatus.OK:
        raise SystemExit(f"start pose not solvable: {result.status.name}")
    ik.max_iterations = budget
    stage.reset(result.q_rad.copy())
    sent = np.zeros((ticks, 6))
    target_m = np.zeros((ticks, 3))
    last_acceleration = start.acceleration_mps2.copy()
    ik_failures = 0
    tau = prediction_s
    for k in range(ticks):
        t = k * CYCLE_S
        truth = truth_source.truth(t)
        target_m[k] = truth.position_m
        p, v, a = truth.position_m, truth.velocity_mps, truth.acceleration_mps2
        jerk = (a - last_acceleration) / CYCLE_S if predictor == "jerk" else 0.0 * a
        last_acceleration = a.copy()
        predicted_p = p + v * tau + a * (tau * tau / 2.0) + jerk * (tau ** 3 / 6.0)
        predicted_v = v + a * tau + jerk * (tau * tau / 2.0)
        predicted_a = a + jerk * tau
        yaw_rate = yaw_rate_of(truth)
        yaw = float(truth.euler_rad[2]) + yaw_rate * tau
        stage.track(predicted_p, yaw,
                    predicted_v if use_velocity else None, yaw_rate if use_velocity else 0.0,
                    predicted_a if (use_velocity and use_acceleration) else None, 0.0)
        if stage.ik_status not in (IkStatus.OK, IkStatus.NEAR_SINGULAR):
            ik_failures += 1
        sent[k] = stage.q_setpoint
    # TCP feedback: the commanded joints, dead_time later (or through the simulated servo).
    feedback_m = np.zeros((ticks, 3))
    joints = None if servo_payload_kg is None else servo_feedback(config, sent, servo_payload_kg)
    for k in range(ticks):
        q = sent[max(0, k - delay_ticks)] if joints is None else joints[k]
        feedback_m[k] = stage.model.tcp_position(q)
    settle = int(settle_s / CYCLE_S)
    error = np.linalg.norm(target_m[settle:] - feedback_m[settle:], axis=1)
    error_y = np.abs(target_m[settle:, 1] - feedback_m[settle:, 1])
    # The commanded joint acceleration the servo sees (second difference of the setpoints):
    # p99.9 per joint as a share of the smoother's limit, the largest joint's.
    commanded = np.diff(sent[settle:], n=2, axis=0) / CYCLE_S ** 2
    share = np.percentile(np.abs(commanded), 99.9, axis=0) / stage.limits.acceleration_radps2
    return {
        "accel_p999_share": float(share.max()),
        "error_p99_mm": 1e3 * float(np.percentile(error, 99)),
        "error_y_p99_mm": 1e3 * float(np.percentile(error_y, 99)),
        "lag_ms": 1e3 * best_lag_s(target_m[settle:, 1], feedback_m[settle:, 1]),
        "holds": int(stage.validator.counts.sum()),
        "ik_failures": ik_failures,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    parser.add_argument("--seconds", type=float, default=30.0,
                        help="length of each run [s]; the first 2 s (settling) are not scored, "
                             "so at least 4 s")
    parser.add_argument("--dead-time-ms", type=float, default=40.0)
    parser.add_argument("--prediction-ms", type=float, default=40.0)
    parser.add_argument("--servo-payload-kg", type=float, default=None, metavar="KG",
                        help="TCP feedback through the simulated servo with KG at the TCP "
                             "(sim.robot.*) instead of the ideal dead time")
    parser.add_argument("--truth", metavar="MODULE:CLASS", default=None,
                        help="truth source class with truth(t_s) (default: ScriptedHover)")
    args = parser.parse_args(argv)
    if args.seconds < 4.0:
        parser.error("--seconds must be at least 4 (2 s of settling are not scored)")
    config = load_config(args.config, args.overrides)
    truth_source = load_truth(args.truth)

    samples = [truth_source.truth(k * CYCLE_S) for k in range(int(args.seconds / CYCLE_S))]
    p = np.array([s.position_m for s in samples])
    v = np.array([s.velocity_mps for s in samples])
    a = np.array([s.acceleration_mps2 for s in samples])
    print(f"truth: sigma x/y/z {np.std(p, axis=0).round(3).tolist()} m, |v| max "
          f"{np.linalg.norm(v, axis=1).max():.2f} m/s, |a| max "
          f"{np.linalg.norm(a, axis=1).max():.2f} m/s^2, {args.seconds:g} s at 250 Hz")
    robot = config.robot
    servo = "ideal dead time" if args.servo_payload_kg is None else \
        f"simulated servo with {args.servo_payload_kg:g} kg (sim.robot.*)"
    print(f"limits: jerk {list(robot.max_jerk_radps3)} rad/s^3, INC/ACC factors "
          f"{robot.inc_factor}/{robot.acc_factor}, dead time {args.dead_time_ms:g} ms, "
          f"feedback: {servo}")
    print(f"{'setpoint fed to Ruckig':<34} {'prediction':>14} {'err p99':>8} {'y p99':>7} "
          f"{'lag':>7} {'holds':>6} {'ik fail':>7} {'a p99.9':>8}")
    print(f"{'':<34} {'':>14} {'[mm]':>8} {'[mm]':>7} {'[ms]':>7} {'':>6} {'':>7} "
          f"{'[limit]':>8}")
    cases = [("(a) position only", False, False), ("(b) + target velocity", True, False),
             ("(c) + target acceleration", True, True)]
    ahead = args.prediction_ms
    rows = [(name, v, a, 0.0, "jerk") for name, v, a in cases]
    rows += [(name, v, a, ahead, "jerk") for name, v, a in cases]
    rows += [(name, v, a, ahead, "acceleration") for name, v, a in cases[1:]]
    judged_row = None
    for name, use_velocity, use_acceleration, prediction_ms, predictor in rows:
        row = run_case(config, truth_source, args.seconds, args.dead_time_ms / 1e3,
                       prediction_ms / 1e3, use_velocity, use_acceleration, predictor,
                       servo_payload_kg=args.servo_payload_kg)
        label = "none" if prediction_ms == 0 else \
            f"{prediction_ms:.0f} ms {'c.jerk' if predictor == 'jerk' else 'c.acc'}"
        print(f"{name:<34} {label:>14} {row['error_p99_mm']:>8.1f} "
              f"{row['error_y_p99_mm']:>7.1f} {row['lag_ms']:>7.1f} {row['holds']:>6d} "
              f"{row['ik_failures']:>7d} {row['accel_p999_share']:>7.0%}", flush=True)
        if use_acceleration and prediction_ms > 0 and predictor == "jerk":
            judged_row = row
    print("prediction: c.jerk = constant-jerk extrapolation of the true state (p, v, a and the "
          "change of a over one tick); c.acc = constant acceleration (its target acceleration "
          "is stale by jerk * prediction); a p99.9 = the commanded joint acceleration (second "
          "difference of the setpoints), p99.9 of the joint closest to its limit, as a share of "
          "robot.max_acceleration_radps2")
    if judged_row is not None:
        print(f"(c) + {ahead:g} ms c.jerk prediction: TCP lag [ms] "
              f"{judged(judged_row['lag_ms'], LAG_AIM)}, y error p99 [mm] "
              f"{judged(judged_row['error_y_p99_mm'], Y_ERROR_AIM)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
