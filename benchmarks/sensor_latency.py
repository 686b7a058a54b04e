"""Sensor latency and its compensation: the estimate's lag behind the truth, in lockstep.

    python benchmarks/sensor_latency.py [--seconds S] [--seed N] [--config PATH] [--set K=V ...]

The QTM server and IMU modem simulators (sim.qtm/imu latency_s, clock offsets, drift) against
the real clients over loopback sockets and a pty (`medportd.sim.sensor_lockstep`); the same
samples feed a filter told each sample's age (`medportd.estimation.sample_age.SampleAge` with
devices.qtm/imu.latency_s) and one that is not. Lag = the tau of est(t) ~ truth(t - tau), by
least squares over the hover after the first second. Three runs: uncompensated; compensated
with the configured latencies (the lockstep's 2 ms wait for the tick is common to every frame
and stays hidden); compensated with devices.qtm.latency_s set to the capture-to-read latency
(latency + that wait), as commissioning should measure it.
Aims: uncompensated ~ latency + wait (7-9.5 ms); compensated |lag| <= 3 ms; commissioned
capture-to-read |lag| <= 1 ms.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_common import Aim, add_config_arguments, figure_text, verdict_word  # noqa: E402
from medportd.config import load_config  # noqa: E402
from medportd.sim.aircraft import HoverAircraft  # noqa: E402
from medportd.sim.sensor_lockstep import age_compensation_run, lag_s  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=7)
    add_config_arguments(parser)
    args = parser.parse_args()
    config = load_config(args.config, args.overrides)
    ticks = int(args.seconds * config.loop.rate_hz)
    aircraft = HoverAircraft(seed=args.seed)
    period_s = config.period_ns / 1e9
    # the wait of a QTM frame for the tick that reads it, in lockstep (rates locked)
    wait_s = (-config.sim.qtm.latency_s) % period_s
    read_latency = config.sim.qtm.latency_s + wait_s
    commissioned = load_config(args.config, [*args.overrides,
                                             f"devices.qtm.latency_s={read_latency}"])
    plain_run = age_compensation_run(config, aircraft, args.seed, ticks)
    commissioned_run = age_compensation_run(commissioned, aircraft, args.seed, ticks)
    runs = [("uncompensated", plain_run, "plain", [Aim(">=", 7, "ms"), Aim("<=", 9.5, "ms")]),
            (f"compensated, devices.qtm.latency_s {config.devices.qtm.latency_s * 1e3:g} ms",
             plain_run, "compensated", [Aim("<=", 3, "ms", absolute=True)]),
            (f"compensated, capture-to-read latency {read_latency * 1e3:g} ms",
             commissioned_run, "compensated", [Aim("<=", 1, "ms", absolute=True)])]
    print(f"QTM latency {config.sim.qtm.latency_s * 1e3:g} ms, IMU "
          f"{config.sim.imu.latency_s * 1e3:g} ms; {args.seconds:g} s of hover, seed {args.seed}")
    ok = True
    steady = slice(int(config.loop.rate_hz), ticks)         # after the first second
    for label, run, which, aims in runs:
        truth = aircraft.sample(run["t_s"])
        lag_ms = 1e3 * lag_s(run[which][steady], truth["position_m"][steady],
                             truth["velocity_mps"][steady])
        rms_mm = 1e3 * float(np.sqrt(np.mean((run[which][steady]
                                              - truth["position_m"][steady]) ** 2)))
        met = all(aim.met(lag_ms) for aim in aims)
        ok &= met
        print(f"{label}: lag {figure_text(lag_ms, 2, aims[0])} ms (aim "
              f"{' and '.join(str(a) for a in aims)}: {verdict_word(met)}), "
              f"rms error {rms_mm:.2f} mm")
    print("verdict:", verdict_word(ok))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
