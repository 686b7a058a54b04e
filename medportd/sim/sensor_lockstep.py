"""Lockstep harness for the sensor chain: the real QTM client and IMU reader against the QTM
server and modem simulators (their latencies and clocks included), over real loopback sockets and
a pty, driven by a virtual clock (DESIGN.md §5) faster than real time.

    with SensorLockstep(config, truth, seed=7) as chain:
        for k in range(n):
            tick = chain.tick()           # advance 4 ms; the newest QTM pose and IMU sample
            tick.t_s, tick.now_ns, tick.pose, tick.imu

Each `tick()` advances simulated time by one period, steps both simulators to it (frames
captured by then, emitted after their latency), waits (bounded) until the modem's bytes reached
the reader's side of the pty, and polls both clients with the virtual clock at the tick time.
Host time is `HOST_EPOCH_NS + t_s * 1e9`.
"""

from __future__ import annotations

import array
import dataclasses
import fcntl
import termios
import time

import numpy as np

from medportd.config import Config
from medportd.devices.imu import ImuReader
from medportd.devices.qtm import QtmClient
from medportd.estimation.filter import TwoStageFilter
from medportd.estimation.sample_age import SampleAge
from medportd.rt.clock import VirtualClock
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmServer

HOST_EPOCH_NS = 5_000_000_000


@dataclasses.dataclass
class SensorTick:
    t_s: float            # simulated time of the tick [s]
    now_ns: int           # host (virtual) time of the tick [ns]
    pose: object          # QtmPose or None (valid until the next tick)
    imu: object           # ImuSample or None (valid until the next tick)


class SensorLockstep:
    """QTM + IMU, simulators and clients, in lockstep. `config` gives sim.qtm, sim.imu,
    devices.qtm, devices.imu and loop.rate_hz; `truth` is a truth source."""

    def __init__(self, config: Config, truth, seed: int = 1):
        self.period_ns = config.period_ns
        self.server = QtmServer.from_config(config.sim.qtm, truth, port=0, realtime=False,
                                            seed=seed)
        self.modem = ImuModem.from_config(config.sim.imu, truth, realtime=False, seed=seed)
        self.clock = VirtualClock(HOST_EPOCH_NS)       # the clients' (the loop's) clock
        self.k = 0
        self.server.start()
        self.modem.start()
        self.qtm = QtmClient(dataclasses.replace(config.devices.qtm, host="127.0.0.1",
                                                 port=self.server.port), clock=self.clock)
        self.imu = ImuReader(dataclasses.replace(config.devices.imu, port=self.modem.url),
                             clock=self.clock)
        self._waiting = array.array("i", [0])
        try:
            self.qtm.open()
            self.imu.open()
            deadline = time.monotonic() + 5.0
            while not self.server.streaming_count and time.monotonic() < deadline:
                time.sleep(0.002)
        except BaseException:
            self.close()
            raise

    @property
    def now_ns(self) -> int:
        return self.clock.now_ns()

    def tick(self) -> SensorTick:
        self.k += 1
        self.clock.advance_to(HOST_EPOCH_NS + self.k * self.period_ns)
        t_s = self.k * self.period_ns / 1e9
        self.server.step_to(t_s)
        self.modem.step_to(t_s)
        self._wait_pty(self.modem.counters.bytes_written - self.imu.counters.bytes)
        return SensorTick(t_s, self.now_ns, self.qtm.poll(), self.imu.poll())

    def _wait_pty(self, outstanding: int) -> None:
        fd = self.imu.fileno()
        for _ in range(2000):
            if fd < 0:
                return
            fcntl.ioctl(fd, termios.FIONREAD, self._waiting, True)
            if self._waiting[0] >= outstanding:
                return
            time.sleep(0.0002)

    def close(self) -> None:
        """Close clients and simulators. Idempotent."""
        self.qtm.close()
        self.imu.close()
        self.server.close()
        self.modem.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def age_compensation_run(config: Config, aircraft, seed: int, ticks: int) -> dict:
    """The same samples through two filters, one told each sample's age (`SampleAge` with
    devices.qtm/imu.latency_s) and one not. Returns arrays: `t_s` (n,), `compensated`,
    `plain` (n, 3) estimated positions at each tick, and `qtm_age_s` (the ages estimated)."""
    period_s = config.period_ns / 1e9
    compensated = TwoStageFilter(config.filter, period_s)
    plain = TwoStageFilter(config.filter, period_s)
    qtm_age = SampleAge(config.devices.qtm.latency_s)
    imu_age = SampleAge(config.devices.imu.latency_s)
    out = {"t_s": np.zeros(ticks), "compensated": np.zeros((ticks, 3)),
           "plain": np.zeros((ticks, 3))}
    ages = []
    with SensorLockstep(config, aircraft, seed=seed) as chain:
        for k in range(ticks):
            tick = chain.tick()
            qtm = imu = None
            qa = ia = 0.0
            pose, sample = tick.pose, tick.imu
            if pose is not None and pose.tracked:
                qtm = (pose.position_m, pose.rotation)
                qa = qtm_age.age_s(pose.timestamp_us, pose.rx_ns, tick.now_ns)
                ages.append(qa)
            if sample is not None:
                imu = (sample.gyro_radps, sample.accel_mps2)
                ia = imu_age.age_s(sample.timestamp_us, sample.rx_ns, tick.now_ns)
            compensated.tick(tick.t_s, qtm, imu, qtm_age_s=qa, imu_age_s=ia)
            plain.tick(tick.t_s, qtm, imu)
            out["t_s"][k] = tick.t_s
            out["compensated"][k] = compensated.estimate.position_m
            out["plain"][k] = plain.estimate.position_m
    out["qtm_age_s"] = np.array(ages)
    return out


def lag_s(estimate: np.ndarray, truth: np.ndarray, velocity: np.ndarray) -> float:
    """The delay tau of est(t) ~ truth(t - tau) ~ truth - tau v, by least squares [s]."""
    error = estimate - truth
    return float(-np.sum(error * velocity) / np.sum(velocity * velocity))
