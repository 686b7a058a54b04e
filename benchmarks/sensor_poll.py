"""Cost of one tick's sensor reads: QTM poll() + IMU poll() when a frame waits on each.

Two set-ups, each timing the two polls together with perf_counter_ns once both descriptors are
readable (one new frame waiting on each):

1. as deployed: the QTM server and IMU modem simulators run as their own real-time programs
   (`python -m medportd.sim.qtm_server`, `python -m medportd.sim.imu_modem`), 250 Hz each;
2. in-process lockstep: the simulators run in this process and are stepped each tick. This is
   the pessimistic figure: their Python work between ticks evicts the caches the polls use.

Also times the polls when nothing waits, and each decoder alone. Prints percentiles in
microseconds; the target is p99 <= 50 us for the two polls with a frame waiting.

Run: python benchmarks/sensor_poll.py [--ticks N] [--deployed-ticks N] [--warmup-ticks N]
                                      [--cpu N] [--fifo PRIORITY]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import select
import socket
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from medportd.config import ImuConfig, QtmConfig  # noqa: E402
from medportd.devices import imu_codec, qtm_codec  # noqa: E402
from medportd.devices.imu import ImuReader  # noqa: E402
from medportd.devices.qtm import LinkState, QtmClient  # noqa: E402
from medportd.sim.imu_modem import ImuModem  # noqa: E402
from medportd.sim.qtm_server import QtmServer  # noqa: E402
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import Aim, judged  # noqa: E402

PERIOD_S = 1 / 250


def percentiles(samples_ns):
    values = np.array(samples_ns) / 1e3
    return {name: float(np.percentile(values, q)) for name, q in
            (("p50", 50), ("p90", 90), ("p99", 99), ("p99.9", 99.9))} | {"max": float(values.max())}


def show(label, samples_ns):
    stats = percentiles(samples_ns)
    print(f"{label:<48} n={len(samples_ns):6d}  " +
          "  ".join(f"{k} {v:7.2f}" for k, v in stats.items()) + "  [us]")
    return stats


def realtime(priority: int) -> str:
    """SCHED_FIFO + mlockall for this process (the simulators it spawns are reset to
    SCHED_OTHER); returns what was achieved."""
    import ctypes
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"SCHED_OTHER (SCHED_FIFO refused: {exc.strerror})"
    libc = ctypes.CDLL(None, use_errno=True)
    locked = libc.mlockall(3) == 0          # MCL_CURRENT | MCL_FUTURE
    pinned = ""
    if len(ALL_CPUS) > 1:                   # as rt.cpus does for the daemon
        os.sched_setaffinity(0, {MEASURING_CPU})
        pinned = f", pinned to CPU {MEASURING_CPU}"
    return f"SCHED_FIFO {priority}" + (", memory locked" if locked else ", mlockall refused") \
        + pinned


ALL_CPUS = os.sched_getaffinity(0)
MEASURING_CPU = max(ALL_CPUS)


def _other_scheduling():
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if len(ALL_CPUS) > 1:          # keep the simulators off the measuring CPU
        os.sched_setaffinity(0, ALL_CPUS - {MEASURING_CPU})


def wait_until_both_readable(fds, deadline: float) -> None:
    """Sleep in select() until every descriptor is readable (never spin on one already ready)."""
    waiting = list(fds)
    while waiting:
        if time.monotonic() > deadline:
            raise RuntimeError("no data from a simulator; figures abandoned")
        ready = select.select(waiting, [], [], 1.0)[0]
        waiting = [fd for fd in waiting if fd not in ready]


def deployed(ticks: int, tick_shaped: bool = False, warmup_ticks: int = 0):
    """Both simulators as separate real-time processes; returns the two-poll times (ns).

    Default: wake in select() when both descriptors are readable, then poll (the sensor polls
    are the first syscalls after the wake-up). `tick_shaped`: wake at absolute 4 ms deadlines as
    the daemon's loop does, make one other syscall first (a stand-in for the robot-socket read
    that opens the daemon's read phase), then poll; ticks where either device had nothing new
    are not counted. The first `warmup_ticks` ticks run the same way but are not counted: the
    simulators are still starting (imports, first allocations) on the other CPU."""
    import subprocess
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    qtm_sim = subprocess.Popen([sys.executable, "-m", "medportd.sim.qtm_server", "--port", "0",
                                "--seconds", "600"], cwd=repo, stderr=subprocess.PIPE, text=True,
                               preexec_fn=_other_scheduling)
    imu_sim = subprocess.Popen([sys.executable, "-m", "medportd.sim.imu_modem", "--seconds",
                                "600"], cwd=repo, stdout=subprocess.PIPE, text=True,
                               preexec_fn=_other_scheduling)
    try:
        port = int(qtm_sim.stderr.readline().split("listening on ")[1].split(",")[0]
                   .rsplit(":", 1)[1])
        url = imu_sim.stdout.readline().strip()
        qtm = QtmClient(dataclasses.replace(QtmConfig(), port=port))
        qtm.open()
        imu = ImuReader(dataclasses.replace(ImuConfig(), port=url))
        imu.open()
        fds = [qtm.fileno(), imu.fileno()]
        times = []
        skip = warmup_ticks
        deadline = time.monotonic() + (ticks + warmup_ticks) / 250 * 3 + 10
        robot_stand_in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        robot_stand_in.bind(("127.0.0.1", 0))
        robot_poller = select.poll()
        robot_poller.register(robot_stand_in.fileno(), select.POLLIN)
        next_tick_ns = time.monotonic_ns()
        gc.disable()
        try:
            while len(times) < ticks:
                if imu.lost or qtm.state != LinkState.STREAMING or time.monotonic() > deadline:
                    raise RuntimeError("a simulator stopped delivering; figures abandoned")
                if tick_shaped:
                    next_tick_ns += 4_000_000
                    delay_ns = next_tick_ns - time.monotonic_ns()
                    if delay_ns > 0:
                        time.sleep(delay_ns / 1e9)
                    robot_poller.poll(0)
                else:
                    wait_until_both_readable(fds, deadline)
                start = time.perf_counter_ns()
                pose = qtm.poll()
                sample = imu.poll()
                end = time.perf_counter_ns()
                if pose is not None and sample is not None:
                    if skip:
                        skip -= 1
                    else:
                        times.append(end - start)
        finally:
            gc.enable()
        qtm.close()
        imu.close()
        robot_stand_in.close()
        return times
    finally:
        for process in (qtm_sim, imu_sim):
            process.terminate()
            process.wait(timeout=10)


def main() -> int:
    global MEASURING_CPU
    parser = argparse.ArgumentParser()
    parser.add_argument("--ticks", type=int, default=20000, help="in-process lockstep ticks")
    parser.add_argument("--deployed-ticks", type=int, default=5000,
                        help="ticks against the simulators as separate programs (250 Hz)")
    parser.add_argument("--warmup-ticks", type=int, default=500,
                        help="ticks against the separate programs run first and not counted "
                        "(they are still starting up)")
    parser.add_argument("--cpu", type=int, default=MEASURING_CPU, metavar="N",
                        help="CPU the measuring loop is pinned to (default: the highest one, "
                        "as rt.cpus does for the daemon); the simulators run on the others")
    parser.add_argument("--fifo", type=int, default=50, metavar="PRIORITY",
                        help="run the measuring loop SCHED_FIFO with memory locked, as the "
                        "daemon does (0: stay SCHED_OTHER); the simulators stay SCHED_OTHER")
    args = parser.parse_args()
    if args.cpu not in ALL_CPUS:
        parser.error(f"--cpu {args.cpu}: this process may run on CPUs {sorted(ALL_CPUS)} only")
    MEASURING_CPU = args.cpu
    scheduling = "SCHED_OTHER"
    if args.fifo:
        scheduling = realtime(args.fifo)
    elif len(ALL_CPUS) > 1:
        os.sched_setaffinity(0, {MEASURING_CPU})
        scheduling += f", pinned to CPU {MEASURING_CPU}"
    print(f"sensor_poll: {scheduling}, python {sys.version.split()[0]}, numpy {np.__version__}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    deployed_stats = show("as deployed: QTM poll + IMU poll, frame waiting",
                          deployed(args.deployed_ticks, warmup_ticks=args.warmup_ticks))
    tick_stats = show("as deployed, tick-shaped wake-up", deployed(args.deployed_ticks,
                                                                  tick_shaped=True,
                                                                  warmup_ticks=args.warmup_ticks))

    server = QtmServer(port=0, realtime=False, seed=1).start()
    modem = ImuModem(realtime=False, seed=1).start()
    qtm = QtmClient(dataclasses.replace(QtmConfig(), port=server.port))
    qtm.open()
    while not server.streaming_count:
        time.sleep(0.001)
    imu = ImuReader(dataclasses.replace(ImuConfig(), port=modem.url))
    imu.open()
    fds = [qtm.fileno(), imu.fileno()]

    both, empty = [], []
    gc.disable()               # as in the daemon's tick (gc is frozen/disabled there)
    try:
        for tick in range(1, args.ticks + 1):
            t = tick * PERIOD_S
            server.step_to(t)
            modem.step_to(t)
            wait_until_both_readable(fds, time.monotonic() + 5)
            start = time.perf_counter_ns()
            pose = qtm.poll()
            sample = imu.poll()
            end = time.perf_counter_ns()
            assert pose is not None and sample is not None
            both.append(end - start)
            start = time.perf_counter_ns()
            qtm.poll()
            imu.poll()
            empty.append(time.perf_counter_ns() - start)
    finally:
        gc.enable()

    stats = show("lockstep: QTM poll + IMU poll, frame waiting", both)
    show("lockstep: QTM poll + IMU poll, nothing waiting", empty)

    packet = qtm_codec.pack_data(1, 1, [qtm_codec.pack_6d([qtm_codec.Body6D((1, 2, 3))],
                                                          residual=True)])
    decode = []
    for _ in range(20000):
        start = time.perf_counter_ns()
        qtm_codec.decode_pose(packet, len(packet), 0)
        decode.append(time.perf_counter_ns() - start)
    show("qtm_codec.decode_pose alone", decode)
    frame = imu_codec.pack_frame(1, 2, (0, 0, 0), (0, 0, 9.8))
    decoder = imu_codec.FrameDecoder()
    decode = []
    for _ in range(20000):
        decoder.feed(frame)
        start = time.perf_counter_ns()
        decoder.next()
        decode.append(time.perf_counter_ns() - start)
    show("imu_codec.FrameDecoder.next alone", decode)
    target = Aim("<=", 50, "us")
    for label, figures in (("as deployed", deployed_stats), ("tick-shaped", tick_stats),
                           ("lockstep", stats)):
        print(f"{label}: two-poll p99 [us] {judged(figures['p99'], target, 2)}")
    qtm.close()
    imu.close()
    server.stop()
    modem.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
