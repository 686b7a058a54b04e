"""The delay of the command -> TCP chain in the simulated station, against the horizon the
station predicts the aircraft across (`catch.robot_latency_s`).

For each seed: one `medportd sim --fast` run; from its tick table, the TCP the daemon commanded
(forward kinematics of the joint setpoint it sent, `q*_cmd_rad`) and the true TCP (forward
kinematics of the simulated encoders), x and y, over the ticks where the station commands the
arm (ARMED to HOLD); the delay of the true TCP behind the commanded one by the least-squares fit
of `medportd sim`'s lag (sim/report.py `lag_fit`, with its standard error). The chain is: the
command waits for the controller's next cycle (4 ms), the servo's dead time
(`sim.robot.servo_dead_time_s`), its first-order following lag (`sim.robot.servo_lag_s`: in
steady motion the axis trails by v x that lag, less in the model's 4 ms steps). The prediction
horizon should be that delay: a longer one puts the TCP ahead of the aircraft by the difference
times its speed, a shorter one behind. Aim: |delay - catch.robot_latency_s| <= 1 ms (a quarter
of a tick; the figures for the station PC come from measuring the real arm the same way, with
QTM watching a marker on the TCP).

    python benchmarks/command_chain_delay.py [--seeds 1 2 3] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_common import Aim, add_config_arguments, judged  # noqa: E402
from medportd.config import load_config  # noqa: E402

COMMANDING = ("ARMED", "SYNC", "CAPTURE", "DECELERATE", "HOLD")
MATCH_AIM = Aim("<=", 1.0, "ms", absolute=True)


def chain_delay(run, config) -> tuple[float | None, float | None]:
    """(delay [s], standard error [s]) of the true TCP behind the commanded TCP over the ticks
    the station commands."""
    from medportd.motion.model import Hc10dtpModel
    from medportd.sim.report import lag_fit, longest_run, tick_table
    table = tick_table(run, config)
    stretch = longest_run(np.isin(table["phase"], COMMANDING))
    model = Hc10dtpModel(config.robot, config.frames.station_from_base)
    q_cmd = np.stack([table[f"q{j + 1}_cmd_rad"] for j in range(6)], axis=1)[stretch]
    commanded = np.array([model.fk(q)[0][:2].copy() for q in q_cmd])
    true = np.stack([table["tcp_x_m"], table["tcp_y_m"]], axis=1)[stretch]
    return lag_fit(table["t_s"][stretch], commanded, true)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--scenario", default="paper")
    args = parser.parse_args(argv)
    from medportd.sim.lockstep import run_lockstep
    from medportd.sim.scenarios import scenario_config
    config = scenario_config(load_config(args.config), args.scenario, args.overrides)
    horizon_ms = config.catch.robot_latency_s * 1e3
    r = config.sim.robot
    print(f"command -> TCP delay, scenario {args.scenario}: servo dead time "
          f"{r.servo_dead_time_s * 1e3:g} ms, following lag {r.servo_lag_s * 1e3:g} ms; "
          f"prediction horizon catch.robot_latency_s {horizon_ms:g} ms")
    delays = []
    for seed in args.seeds:
        run = run_lockstep(config, seed=seed, method="predictive")
        delay, sigma = chain_delay(run, config)
        if delay is None:
            print(f"seed {seed}: no stretch of commanded motion to fit ({run.outcome})")
            continue
        delays.append(delay * 1e3)
        print(f"seed {seed}: delay {delay * 1e3:.2f} +- {sigma * 1e3:.2f} ms "
              f"({run.outcome})", flush=True)
    if not delays:
        print("no delay measured")
        return 1
    mean = float(np.mean(delays))
    print(f"mean delay {mean:.2f} ms over {len(delays)} seeds; horizon minus delay: "
          f"{judged(horizon_ms - mean, MATCH_AIM, 2)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
