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

from bench_common import Aim, add_config_arguments, figure_text, verdict_word  # noqa: E402
from medportd.config import load_config  # noqa: E402
from medportd.hc10 import CYCLE_S  # noqa: E402
from medportd.sim.yrc_servo import ServoModel, follow_command  # noqa: E402

AIRCRAFT_KG = 7.5


def servo(cfg, payload_kg: float) -> ServoModel:
    return ServoModel([0] * 6, cfg.servo_dead_time_s, cfg.servo_lag_s,
                      acceleration_radps2=cfg.servo_acceleration_radps2,
                      rated_payload_acceleration_radps2=cfg.servo_rated_payload_acceleration_radps2,
                      rated_payload_kg=cfg.rated_payload_kg, payload_kg=payload_kg)


def judge(label: str, value: float, aims: list, decimals: int = 1) -> tuple[str, bool]:
    """A printed row: the figure, its aims and the verdict computed from both."""
    met = all(aim.met(value) for aim in aims)
    unit = f" {aims[0].unit}" if aims[0].unit else ""
    text = (f"{label}: {figure_text(value, decimals, aims[0])}{unit} (aim "
            f"{' and '.join(str(a) for a in aims)}: {verdict_word(met)})")
    return text, met


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    args = parser.parse_args()
    cfg = load_config(args.config, args.overrides).sim.robot
    t = np.arange(1, 901) * CYCLE_S
    rows = []

    command = 0.08 * (1.0 - np.cos(2 * np.pi * t / 1.2))[:, None] * np.ones(6)
    model = servo(cfg, cfg.payload_kg)
    fb = follow_command(model, command)
    errors = [np.sqrt(np.mean((fb[50 + d:] - command[50:len(t) - d]) ** 2)) for d in range(20)]
    delay_ms = int(np.argmin(errors)) * CYCLE_S * 1e3
    rows.append(judge("inside the limits: delay of pos_fb behind the command", delay_ms,
                      [Aim(">=", 36, "ms"), Aim("<=", 44, "ms")], 0))
    rows.append(judge("inside the limits: cycles an axis could not follow exactly",
                      model.limited_cycles, [Aim("<=", 0)], 0))

    command = np.clip(t - 0.2, 0.0, None)[:, None] * np.ones(6)
    extras = {}
    for label, kg in (("gripper", cfg.payload_kg),
                      ("gripper + aircraft", cfg.payload_kg + AIRCRAFT_KG)):
        model = servo(cfg, kg)
        fb = follow_command(model, command)
        for axis, name in ((0, "S"), (1, "L")):
            moving = fb[:, axis] > 1e-3
            lag = t[moving] - np.interp(fb[moving, axis], command[:, axis], t)
            extra_ms = (lag.max() - lag[-1]) * 1e3
            extras[(label, axis)] = extra_ms
            a = model.acceleration_radps2[axis]
            text = (f"step to 1 rad/s, {label} ({kg:g} kg), {name} "
                    f"(a_max {a:.1f} rad/s^2): extra lag")
            if label == "gripper":            # the paper: "up to ~50 ms"
                aims = [Aim(">=", 30, "ms"), Aim("<=", 55, "ms")]
            else:                             # heavier: more lag than with the gripper alone
                aims = [Aim(">", round(extras[("gripper", axis)], 1), "ms")]
            rows.append(judge(text, extra_ms, aims))

    model = servo(cfg, cfg.payload_kg)
    increments = [10, -20, 5, 3, -4, 5]

    def one_cycle():
        model.apply_increments(increments)
        model.step()
    n = 20000
    cost_us = min(timeit.repeat(one_cycle, number=n, repeat=3)) / n * 1e6
    rows.append(judge("cost of one servo cycle", cost_us, [Aim("<=", 30, "us")]))

    for text, _ in rows:
        print(text)
    ok = all(met for _, met in rows)
    print("verdict:", verdict_word(ok))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
