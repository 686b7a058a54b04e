"""The full wired tick (medportd/station.py): compute time per tick, p99 and p99.9.

The station against the four device simulators in lockstep (`medportd/sim/rig.py`: QTM server,
IMU modem on a pty, controller, gripper, over the real sockets and ptys), ARMED and following
a hovering aircraft in SYNC (F_t's hold made unreachable so that the run stays in phase 1), as
the daemon runs it: GC collected, frozen and disabled first. The loop's own phase timings run
on the virtual clock, so this benchmark times each phase with CLOCK_MONOTONIC around the
station's read / update / write (compute = their sum; `after_tick`, outside the phases, apart)
and each stage inside update (filter, prediction, state machine, motion) to show where the
time goes.

Two modes, both printed: back to back (lockstep as fast as the simulators allow), and paced
(`--paced`, the default also runs it): after each tick the process sleeps to the next 4 ms
boundary of the wall clock, so caches are as cold as in the daemon's 250 Hz loop. The
simulators' own work (between ticks) is not counted.

    python benchmarks/station_tick.py [--seconds 20] [--rt] [--method predictive|direct]
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from medportd.config import load_config  # noqa: E402
from medportd.sim.aircraft import HoverAircraft  # noqa: E402
from medportd.sim.rig import StationRig  # noqa: E402
from bench_common import RT_HELP, Aim, add_config_arguments, judged, realtime_like_the_daemon  # noqa: E402,E501

# The simulated robot rests with its TCP at (0.6, 0, 1.4) m, inside T; the aircraft hovers
# above it with no approach (the tick is measured, not the catch).
BENCH_OVERRIDES = (
    "sim.robot.initial_joint_rad=[-0.2734, 0.3606, -0.4875, 0.0, 2.4189, -0.2734]",
    "sim.aircraft.setpoint_m=[0.6, 0.0, 1.62]", "sim.aircraft.approach_duration_s=0",
    "sim.aircraft.wind_mps=1.0", "catch.f_t_hold_ticks=100000",
    "devices.yrc.stop_timeout_s=0.1",
)
AIM_P999_US = Aim("<=", 500.0, "us")
PERIOD_NS = 4_000_000


class Timed:
    """Wraps a callable; appends its CLOCK_MONOTONIC duration [ns] to a preallocated array."""

    def __init__(self, fn, size: int):
        self.fn = fn
        self.ns = np.zeros(size, dtype=np.int64)
        self.n = 0

    def __call__(self, *args, **kwargs):
        t0 = time.monotonic_ns()
        result = self.fn(*args, **kwargs)
        if self.n < len(self.ns):
            self.ns[self.n] = time.monotonic_ns() - t0
            self.n += 1
        return result

    @property
    def values(self) -> np.ndarray:
        return self.ns[:self.n]


def run(config, ticks: int, paced: bool, method: str, warmup: int = 1500) -> dict:
    with StationRig(config, HoverAircraft.from_config(config), settle_pty=True) as rig:
        station = rig.station(method=method)
        station.open_devices()
        loop = rig.loop
        for _ in range(400):
            loop.step()
            if station.not_ready_reason is None:
                break
        reason = station.arm()
        if reason is not None:
            raise SystemExit(f"arm refused: {reason}")
        loop.run(max_ticks=warmup)
        size = ticks + 10
        phases = {name: Timed(getattr(station, name), size)
                  for name in ("read", "update", "write", "after_tick")}
        for name, timed in phases.items():
            setattr(station, name, timed)
        loop._after_tick = phases["after_tick"]
        stages = {"filter": (station.filter, "tick"), "prediction": (station.predictor, "update"),
                  "state machine": (station.catch, "step"), "motion": (station.motion, "track")}
        stage_timers = {}
        for name, device in station.devices.items():
            stages[f"poll {name}"] = (device, "poll")
        stages["poll control"] = (station.control, "receive")
        for label, (obj, name) in stages.items():
            stage_timers[label] = Timed(getattr(obj, name), size)
            setattr(obj, name, stage_timers[label])
        sync = 0
        gc.collect()
        gc.freeze()
        gc.disable()
        collections = sum(g["collections"] for g in gc.get_stats())
        try:
            next_ns = time.monotonic_ns()
            for _ in range(ticks):
                if paced:
                    next_ns += PERIOD_NS
                    delay = next_ns - time.monotonic_ns()
                    if delay > 0:
                        time.sleep(delay / 1e9)
                    else:
                        next_ns = time.monotonic_ns()
                loop.step()
                sync += station.phase.name == "SYNC"
        finally:
            collections = sum(g["collections"] for g in gc.get_stats()) - collections
            gc.enable()
            gc.unfreeze()
        n = min(t.n for t in phases.values())
        compute = sum(phases[p].values[:n] for p in ("read", "update", "write"))
        result = {"compute": compute, "sync_fraction": sync / ticks, "faults": loop.faults,
                  "collections": collections}
        for name, timed in phases.items():
            result[name] = timed.values
        for label, timed in stage_timers.items():
            result["stage " + label] = timed.values
        station.close_devices()
        return result


def row(name: str, values_ns: np.ndarray) -> str:
    if len(values_ns) == 0:
        return f"  {name:<22} -"
    us = values_ns / 1e3
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    return (f"  {name:<22} p50 {p50:7.1f}  p99 {p99:7.1f}  p99.9 {p999:7.1f}  "
            f"max {us.max():8.1f} us")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    parser.add_argument("--seconds", type=float, default=20.0,
                        help="simulated seconds measured per mode (default 20: 5000 ticks)")
    parser.add_argument("--method", choices=("predictive", "direct"), default="predictive")
    parser.add_argument("--mode", choices=("both", "lockstep", "paced"), default="both")
    parser.add_argument("--rt", action="store_true", help=RT_HELP)
    parser.add_argument("--switch-interval-us", type=float, default=None,
                        help="sys.setswitchinterval for this process: the simulators' threads "
                             "share the GIL with the tick (default: Python's 5000 us)")
    args = parser.parse_args()
    if args.switch_interval_us is not None:
        sys.setswitchinterval(args.switch_interval_us * 1e-6)
    if args.rt:
        realtime_like_the_daemon()
    config = load_config(args.config, [*BENCH_OVERRIDES, *args.overrides])
    ticks = int(round(args.seconds * 250))
    modes = ["lockstep", "paced"] if args.mode == "both" else [args.mode]
    print(f"station tick, method {args.method}, {ticks} ticks per mode, "
          f"load average {os.getloadavg()[0]:.2f}")
    met_all = True
    for mode in modes:
        result = run(config, ticks, paced=mode == "paced", method=args.method)
        print(f"\n{mode}: {100 * result['sync_fraction']:.0f} % of ticks in SYNC, "
              f"faults {result['faults']}, garbage collections {result['collections']}")
        print(row("compute (r+u+w)", result["compute"]))
        for key in ("read", "stage poll qtm", "stage poll imu", "stage poll robot",
                    "stage poll gripper", "stage poll control", "update", "stage filter",
                    "stage prediction", "stage state machine", "stage motion", "write",
                    "after_tick"):
            print(row(key, result[key]))
        us = result["compute"] / 1e3
        p99, p999 = np.percentile(us, [99, 99.9])
        print(f"  compute p99 {p99:.1f} us; p99.9 {judged(p999, AIM_P999_US)}")
        met_all &= AIM_P999_US.met(p999)
    print(f"\nverdict: {'all aims met' if met_all else 'aim missed'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
