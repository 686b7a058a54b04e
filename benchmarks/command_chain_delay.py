"""The delays the prediction must cover in the simulated station (the estimate behind the
truth, the command -> TCP chain), against the horizon the station predicts the aircraft across
(`catch.robot_latency_s`).

For each seed: one `medportd sim --fast` run; from its tick table, the TCP the daemon commanded
(forward kinematics of the joint setpoint it sent, `q*_cmd_rad`) and the true TCP (forward
kinematics of the simulated encoders), x and y, over the ticks where the station commands the
arm (ARMED to HOLD); the delay of the true TCP behind the commanded one by the least-squares fit
of `medportd sim`'s lag (sim/report.py `lag_fit`, with its standard error). The chain is: the
command waits for the controller's next cycle (4 ms), the servo's dead time
(`sim.robot.servo_dead_time_s`), its first-order following lag (`sim.robot.servo_lag_s`: in
steady motion the axis trails by v x that lag, less in the model's 4 ms steps). Then the delay of the
filter's estimate (the body origin, `est_*_m`) behind the true catch point over ARMED to CAPTURE
(the lever arm between the two is a near-constant offset, which the fit removes): what the
sensors' latency compensation leaves (sample_age.py: a wait every sample shares, such as the
wait for the tick that reads it, cannot be seen). The prediction horizon should be the sum: a
longer one puts the TCP ahead of the aircraft by the difference times its speed, a shorter one
behind. Aim: |horizon - (estimate delay + chain delay)| <= 1 ms, on the inverse-variance mean
over the seeds (the figures for the station PC come from measuring the real arm and sensors the
same way, with QTM watching a marker on the TCP).

    python benchmarks/command_chain_delay.py [--seeds 1 2 3] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_common import Aim, add_config_arguments, judged  # noqa: E402
from medportd.config import load_config  # noqa: E402

COMMANDING = ("ARMED", "SYNC", "CAPTURE", "DECELERATE", "HOLD")
FOLLOWING = ("ARMED", "SYNC", "CAPTURE")
MATCH_AIM = Aim("<=", 1.0, "ms", absolute=True)


def chain_delay(table, config) -> tuple[float | None, float | None]:
    """(delay [s], standard error [s]) of the true TCP behind the commanded TCP over the ticks
    the station commands."""
    from medportd.motion.model import Hc10dtpModel
    from medportd.sim.report import lag_fit, longest_run
    stretch = longest_run(np.isin(table["phase"], COMMANDING))
    model = Hc10dtpModel(config.robot, config.frames.station_from_base)
    q_cmd = np.stack([table[f"q{j + 1}_cmd_rad"] for j in range(6)], axis=1)[stretch]
    commanded = np.array([model.fk(q)[0][:2].copy() for q in q_cmd])
    true = np.stack([table["tcp_x_m"], table["tcp_y_m"]], axis=1)[stretch]
    return lag_fit(table["t_s"][stretch], commanded, true)


def estimate_delay(table) -> tuple[float | None, float | None]:
    """(delay [s], standard error [s]) of the filter's estimate behind the true catch point, x
    and y, over ARMED to CAPTURE (the last 4 s of it at most)."""
    from medportd.sim.report import lag_fit, longest_run
    stretch = longest_run(np.isin(table["phase"], FOLLOWING))
    t = table["t_s"][stretch][-1000:]
    truth = np.stack([table["ac_x_m"], table["ac_y_m"]], axis=1)[stretch][-1000:]
    estimate = np.stack([table["est_x_m"], table["est_y_m"]], axis=1)[stretch][-1000:]
    finite = np.all(np.isfinite(estimate), axis=1)
    return lag_fit(t[finite], truth[finite], estimate[finite])


def pooled(fits) -> tuple[float, float]:
    """The inverse-variance mean [ms] of (delay, sigma) pairs [ms] and its standard error."""
    weights = np.array([1.0 / (s * s) for _, s in fits])
    values = np.array([d for d, _ in fits])
    return float(np.sum(weights * values) / np.sum(weights)), float(np.sum(weights) ** -0.5)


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
    from medportd.sim.report import tick_table
    chains, estimates = [], []
    for seed in args.seeds:
        run = run_lockstep(config, seed=seed, method="predictive")
        table = tick_table(run, config)
        delay, sigma = chain_delay(table, config)
        lag, lag_sigma = estimate_delay(table)
        text = []
        if delay is not None and sigma:
            chains.append((delay * 1e3, sigma * 1e3))
            text.append(f"command -> TCP {delay * 1e3:.2f} +- {sigma * 1e3:.2f} ms")
        if lag is not None and lag_sigma:
            estimates.append((lag * 1e3, lag_sigma * 1e3))
            text.append(f"estimate behind the truth {lag * 1e3:.2f} +- {lag_sigma * 1e3:.2f} ms")
        print(f"seed {seed} ({run.outcome}): " + (", ".join(text) or "nothing to fit"),
              flush=True)
    if not chains or not estimates:
        print("no delay measured")
        return 1
    chain, chain_sigma = pooled(chains)
    est, est_sigma = pooled(estimates)
    total = chain + est
    print(f"command -> TCP {chain:.2f} +- {chain_sigma:.2f} ms, estimate {est:.2f} +- "
          f"{est_sigma:.2f} ms (inverse-variance means over {len(chains)} / {len(estimates)} "
          f"seeds): to cover {total:.2f} +- {math.hypot(chain_sigma, est_sigma):.2f} ms")
    print(f"horizon minus that: {judged(horizon_ms - total, MATCH_AIM, 2)}; horizon minus the "
          f"command -> TCP delay alone: {horizon_ms - chain:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
