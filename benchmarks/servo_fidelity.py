"""The simulated servo against the paper's robot facts (DESIGN.md §3).

    python benchmarks/servo_fidelity.py [--config PATH] [--set KEY=VALUE ...]

Feeds `medportd.sim.yrc_servo.ServoModel` (sim.robot.* of the config) joint commands as the
controller hands it increments, one per 4 ms cycle, and prints:
- a command inside the limits (1 - cos, peak 2.2 rad/s^2): the delay of pos_fb behind the
  command (best shift; the controller's cycle adds 4 ms on the wire) and how many cycles any axis
  could not follow exactly (aim: 36-44 ms, 0 cycles);
- a step to 1 rad/s (the hover's top speed at a ~1 m lever) on S and L, with the gripper and with
  the gripper + the 7.5 kg aircraft: the acceleration limit and the extra lag at its peak (aim:
  the paper's "up to ~50 ms" with the gripper: 30-55 ms; more after the catch);
- the cost of one servo cycle (aim: <= 30 us; the lockstep campaign runs it 250 times per
  simulated second).
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_common import add_config_arguments  # noqa: E402
from medportd.config import load_config  # noqa: E402
from medportd.hc10 import CYCLE_S, PULSES_PER_RAD  # noqa: E402
from medportd.sim.yrc_servo import ServoModel  # noqa: E402

AIRCRAFT_KG = 7.5


def servo(cfg, payload_kg: float) -> ServoModel:
    return ServoModel([0] * 6, cfg.servo_dead_time_s, cfg.servo_lag_s,
                      acceleration_radps2=cfg.servo_acceleration_radps2,
                      rated_payload_acceleration_radps2=cfg.servo_rated_payload_acceleration_radps2,
                      rated_payload_kg=cfg.rated_payload_kg, payload_kg=payload_kg)


def follow(model: ServoModel, command: np.ndarray) -> np.ndarray:
    fb = np.empty_like(command)
    sent = np.zeros(6, dtype=np.int64)
    for k, q in enumerate(command):
        pulses = np.round(q * PULSES_PER_RAD).astype(np.int64)
        model.apply_increments((pulses - sent).tolist())
        sent = pulses
        model.step()
        fb[k] = np.array(model.fb_pulses) / PULSES_PER_RAD
    return fb


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    args = parser.parse_args()
    cfg = load_config(args.config, args.overrides).sim.robot
    t = np.arange(1, 901) * CYCLE_S
    rows = []
    ok = True

    command = 0.08 * (1.0 - np.cos(2 * np.pi * t / 1.2))[:, None] * np.ones(6)
    model = servo(cfg, cfg.payload_kg)
    fb = follow(model, command)
    errors = [np.sqrt(np.mean((fb[50 + d:] - command[50:len(t) - d]) ** 2)) for d in range(20)]
    delay_ms = int(np.argmin(errors)) * CYCLE_S * 1e3
    good = 36 <= delay_ms <= 44 and model.limited_cycles == 0
    ok &= good
    rows.append(("inside the limits: delay pos_fb behind the command [ms], cycles limited",
                 f"{delay_ms:.0f}, {model.limited_cycles}", "36-44, 0", good))

    command = np.clip(t - 0.2, 0.0, None)[:, None] * np.ones(6)
    extras = {}
    for label, kg in (("gripper", cfg.payload_kg), ("gripper + aircraft", cfg.payload_kg
                                                      + AIRCRAFT_KG)):
        model = servo(cfg, kg)
        fb = follow(model, command)
        for axis, name in ((0, "S"), (1, "L")):
            moving = fb[:, axis] > 1e-3
            lag = t[moving] - np.interp(fb[moving, axis], command[:, axis], t)
            extra_ms = (lag.max() - lag[-1]) * 1e3
            extras[(label, axis)] = extra_ms
            a = model.acceleration_radps2[axis]
            if label == "gripper":
                good = 30 <= extra_ms <= 55
                aim = "30-55 (paper: up to ~50)"
            else:
                good = extra_ms > extras[("gripper", axis)]
                aim = "> with the gripper"
            ok &= good
            rows.append((f"step to 1 rad/s, {label} ({kg:g} kg), {name}: a_max [rad/s^2], "
                         "extra lag [ms]", f"{a:.1f}, {extra_ms:.1f}", aim, good))

    model = servo(cfg, cfg.payload_kg)
    increments = [10, -20, 5, 3, -4, 5]

    def one_cycle():
        model.apply_increments(increments)
        model.step()
    n = 20000
    cost_us = min(timeit.repeat(one_cycle, number=n, repeat=3)) / n * 1e6
    good = cost_us <= 30.0
    ok &= good
    rows.append(("cost of one servo cycle [us]", f"{cost_us:.1f}", "<= 30", good))

    width = max(len(r[0]) for r in rows)
    for name, figure, aim, good in rows:
        print(f"{name:<{width}}  {figure:>14}  aim {aim:<26} {'PASS' if good else 'FAIL'}")
    print("verdict:", "PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
