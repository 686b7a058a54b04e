"""Time one step of the catch state machine (F_t included, evaluated every tick).

    python benchmarks/catch_step.py [--ticks N] [--rt]

Cases, each timed over --ticks steps of a scripted hover (the TCP follows the commanded target
one latency late):
- SYNC, the filter's usual covariance (x/y alike, so the gripper-frame covariance is diagonal:
  F_t as a product of interval probabilities);
- SYNC, an anisotropic x/y covariance rotated by 0.7 rad (correlated in the gripper frame: F_t
  by Gauss-Legendre quadrature, the slow path);
- CAPTURE (the rise profile and the shrinking contact horizon), restarted as it ends.
Prints p50 / p99 / p99.9 / max in microseconds and a verdict against the aims: the whole step
well under 50 us p99 normally (issue 10 brief), so p99 <= 50 us for the two normal cases (SYNC
with the filter's covariance, CAPTURE), and p99 <= 100 us for the correlated case, which the
filter's per-axis covariance with x and y alike does not produce. The GC is frozen and disabled
during the timing, as in the daemon. --rt runs it SCHED_FIFO on CPU 1 like the daemon (on a
busy shared host, without it, other processes' time slices show up as ms outliers).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from bench_common import RT_HELP, Aim, judged, realtime_like_the_daemon  # noqa: E402
from catch_rig import ready_inputs  # noqa: E402  (the catch tests' scripted healthy station)
from medportd.catching.phases import (CatchInputs, CatchStateMachine, MotionRequest,  # noqa: E402
                                      Phase)
from medportd.config import Config  # noqa: E402

AIM_P99 = Aim("<=", 50.0, "us")
AIM_CORRELATED_P99 = Aim("<=", 100.0, "us")
PERIOD_S = 0.004


def _inputs(cov) -> CatchInputs:
    """The catch tests' healthy station (tests/catch_rig.py) with the case's covariance."""
    inputs = ready_inputs()
    inputs.catch_position_cov[:] = cov
    inputs.catch_velocity_cov[:] = np.eye(3) * 0.01 ** 2
    return inputs


def _run(machine: CatchStateMachine, inputs: CatchInputs, ticks: int, want: Phase,
         restart) -> np.ndarray:
    delay = round(machine.latency_s / PERIOD_S)
    sent = [np.array(inputs.tcp_position_m)] * (delay + 1)
    out = np.empty(ticks)
    t = 0.0
    clock = time.perf_counter_ns
    i = 0
    while i < ticks:
        inputs.now_s = t
        w = 0.9 * t
        inputs.catch_position_m[0] = 0.6 + 0.03 * math.sin(w)
        inputs.catch_position_m[1] = 0.02 * math.sin(1.3 * w)
        inputs.catch_position_m[2] = 1.6 + 0.01 * math.sin(0.7 * w)
        inputs.catch_velocity_mps[0] = 0.027 * math.cos(w)
        inputs.catch_velocity_mps[1] = 0.0234 * math.cos(1.3 * w)
        inputs.tcp_position_m[:] = sent[-1 - delay]
        start = clock()
        command = machine.step(inputs)
        stop = clock()
        if command.motion == MotionRequest.TRACK:
            sent.append(command.target_position_m.copy())
            del sent[0]
        if machine.phase == want:
            out[i] = stop - start
            i += 1
        elif restart is not None and machine.phase not in (Phase.ARMED, Phase.SYNC):
            restart(machine, inputs)
        t += PERIOD_S
    return out / 1e3


def _stats(us: np.ndarray, aim: Aim) -> tuple[str, bool]:
    p99 = float(np.quantile(us, 0.99))
    return (f"p50 {np.median(us):5.1f}  p99.9 {np.quantile(us, 0.999):5.1f}  "
            f"max {us.max():6.1f} us (n={us.size})  p99 [us] {judged(p99, aim)}"), aim.met(p99)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--rt", action="store_true", help=RT_HELP)
    args = parser.parse_args(argv)
    if args.rt:
        realtime_like_the_daemon()
    config = Config()
    never = dataclasses.replace(config.catch, f_t_hold_ticks=10 ** 9)
    diagonal = np.eye(3) * 0.004 ** 2
    rotation = np.array([[math.cos(0.7), -math.sin(0.7), 0.0],
                         [math.sin(0.7), math.cos(0.7), 0.0], [0.0, 0.0, 1.0]])
    rotated = rotation @ np.diag([0.008, 0.003, 0.004]) ** 2 @ rotation.T

    def capture_again(machine, inputs):
        # Out of CAPTURE (it closed, or went on): re-arm and let it capture again.
        machine.phase = Phase.DISARMED
        inputs.jaw_position = 1.0
        machine.arm(inputs)

    cases = [
        ("SYNC, diagonal covariance (product)", never, diagonal, Phase.SYNC, None, AIM_P99),
        ("SYNC, rotated covariance (quadrature)", never, rotated, Phase.SYNC, None,
         AIM_CORRELATED_P99),
        ("CAPTURE", config.catch, diagonal, Phase.CAPTURE, capture_again, AIM_P99),
    ]
    gc.collect()
    gc.freeze()
    gc.disable()
    verdict = True
    for name, catch, cov, phase, restart, aim in cases:
        machine = CatchStateMachine(catch, period_s=PERIOD_S)
        inputs = _inputs(cov)
        machine.arm(inputs)
        _run(machine, inputs, 500, phase, restart)          # warm-up
        line, met = _stats(_run(machine, inputs, args.ticks, phase, restart), aim)
        verdict &= met
        print(f"{name:38s} {line}")
    gc.enable()
    print(f"every case within its aim: {'yes' if verdict else 'NO'}")
    return 0 if verdict else 1


if __name__ == "__main__":
    sys.exit(main())
