"""Robot link latency: state arrival to command sent, in the YRC1000 client.

Runs the controller simulator as its own process (its own 4 ms clock, real sockets), and in
this process the daemon's loop shape: select on the state socket with a timeout to an absolute
deadline, poll() (drain, decode, health checks), command() (guard, encode, sendto). The figure
is the client's `respond_ns`: from the moment the state datagram is taken off the socket to the
return of sendto for its answer. Also printed: the same path without the simulator process
(lockstep, in-process), which is the pure compute cost.

Target (issue 4): p99 <= 300 us.

    python benchmarks/robot_link_latency.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from medportd.config import Config  # noqa: E402
from medportd.devices.yrc import YrcClient  # noqa: E402
from medportd.hc10 import CYCLE_S  # noqa: E402
from medportd.sim.yrc_lockstep import YrcLockstep  # noqa: E402
from bench_common import Aim, judged  # noqa: E402


def percentiles(ns) -> str:
    us = np.asarray(ns, dtype=float) / 1e3
    return (f"n={len(us)}  p50={np.percentile(us, 50):.1f}  p99={np.percentile(us, 99):.1f}  "
            f"p99.9={np.percentile(us, 99.9):.1f}  max={us.max():.1f}  [us]")


def motion(q0, k):
    t = k * CYCLE_S
    return q0 + 0.2 * (1 - np.cos(2 * np.pi * t / 4.0))


def real_time(seconds: float):
    proc = subprocess.Popen([sys.executable, "-m", "medportd.sim.yrc_controller",
                             "--motion-port", "0", "--status-port", "0", "--udp-port", "0",
                             "--startup-delay", "0.05"], cwd=REPO, stdout=subprocess.PIPE,
                            text=True)
    try:
        m = re.search(r"motion_port=(\d+) status_port=(\d+) udp_port=(\d+)",
                      proc.stdout.readline())
        mp, sp, up = map(int, m.groups())
        config = Config()
        yrc = dataclasses.replace(config.devices.yrc, host="127.0.0.1", motion_port=mp,
                                  status_port=sp, udp_port=up, hello_delay_s=0.02)
        client = YrcClient(yrc, config.robot)
        first = client.start()
        q0 = first.pos_set_rad.copy()
        period = int(CYCLE_S * 1e9)
        deadline = time.monotonic_ns() + period + period // 2
        end = time.monotonic_ns() + int(seconds * 1e9)
        missed = k = 0
        fd = client.fileno()
        while time.monotonic_ns() < end:
            select.select([fd], [], [], max(0.0, (deadline - time.monotonic_ns()) / 1e9))
            s = client.poll()
            if s is None:
                if time.monotonic_ns() >= deadline:
                    missed += 1
                    deadline += period
                continue
            deadline = s.rx_ns + period + period // 2
            client.command(motion(q0, k))
            k += 1
        client.close()
        return client, missed
    finally:
        proc.send_signal(2)
        proc.communicate(timeout=10)


def lockstep(cycles: int):
    with YrcLockstep() as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        client, sim = link.client, link.sim
        out = np.zeros(cycles, dtype=np.int64)
        for k in range(cycles):
            target = motion(q0, k)
            t0 = time.perf_counter_ns()
            client.poll()
            client.command(target)
            out[k] = time.perf_counter_ns() - t0
            sim.step()
            link.clock.advance()
        return out[10:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print(f"robot_link_latency: {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}, "
          f"python {sys.version.split()[0]}")
    client, missed = real_time(args.seconds)
    c = client.counters
    samples = client.respond_samples_ns()
    print(f"real time, simulator process, {args.seconds:.0f} s: states={c.states} "
          f"commands={c.commands} missed={missed} stall_states={c.stall_states} "
          f"lost_states={c.lost_states}")
    print(f"  state arrival -> command sent: {percentiles(samples)}")
    p99 = float(np.percentile(samples, 99)) / 1e3
    print(f"  state arrival -> command sent p99 [us]: {judged(p99, Aim('<=', 300, 'us'))}")
    ls = lockstep(2500)
    print(f"lockstep, in-process, poll() + command() (compute only): {percentiles(ls)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
