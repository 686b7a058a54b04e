"""The device contract itself (`medportd.devices.base.Device`), one parametrised test run
against every client: QTM (lockstep server, UDP), IMU (modem on a pty), robot link (lockstep
controller) and gripper (simulator on a pty), each against its simulator over the real
transport, driven by one `VirtualClock`.

What every client must show: CLOSED and an infinite sample age before open(); OK once samples
flow; DOWN or STALE after the peer goes away; close() idempotent and CLOSED afterwards;
counters as a dict of ints; one `last_error` attribute.
"""

from __future__ import annotations

import dataclasses
import math
import select
import time

import pytest

from medportd.config import Config, GripperConfig, ImuConfig, QtmConfig, SimGripperConfig
from medportd.devices.base import Device, DeviceHealth
from medportd.devices.gripper import GripperClient
from medportd.devices.imu import ImuReader
from medportd.devices.qtm import QtmClient
from medportd.rt.clock import VirtualClock
from medportd.sim.gripper import GripperSim
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmServer
from medportd.sim.yrc_lockstep import CYCLE_NS, YrcLockstep

PERIOD_NS = 4_000_000


def wait_readable(device, timeout_s=0.5) -> None:
    """pty and TCP hand bytes over asynchronously: wait (bounded) for the descriptor."""
    fd = device.fileno()
    if fd >= 0:
        select.select([fd], [], [], timeout_s)


class SimulatorRig:
    """A client (`device`) and its simulator (`peer`) on the test's clock."""

    def open(self):
        self.device.open()

    def peer_away(self):
        self.peer.close()

    def close(self):
        self.device.close()
        self.peer.close()


class SensorRig(SimulatorRig):
    """QTM and IMU: each cycle the clock moves on a period and the simulator steps to it."""

    def __init__(self, clock, peer, device):
        self.clock, self.peer, self.device = clock, peer, device
        self.t_s = 0.0

    def cycle(self):
        self.t_s += PERIOD_NS / 1e9
        self.clock.advance_by(PERIOD_NS)
        self.peer.step_to(self.t_s)
        self.settle()
        return self.device.poll()

    def settle(self):
        """Loopback UDP is delivered by the time sendto() returns."""


class QtmRig(SensorRig):
    def __init__(self, clock):
        peer = QtmServer(port=0, realtime=False, seed=3).start()
        super().__init__(clock, peer, QtmClient(dataclasses.replace(QtmConfig(), port=peer.port),
                                                clock=clock))

    def open(self):
        self.device.open()
        for _ in range(500):
            if self.peer.streaming_count:
                return
            time.sleep(0.002)


class ImuRig(SensorRig):
    def __init__(self, clock):
        peer = ImuModem(realtime=False, seed=3).start()
        super().__init__(clock, peer, ImuReader(dataclasses.replace(ImuConfig(), port=peer.url),
                                                clock=clock))

    def settle(self):
        wait_readable(self.device)


class RobotRig:
    def __init__(self, clock):
        self.link = YrcLockstep()
        self.link.clock = clock          # one clock for everything in the test
        self.device = self.link.new_client()
        self.clock = clock
        self.q = None

    def open(self):
        self.device.open()
        self.q = self.device.latest.pos_set_rad.copy()

    def cycle(self):
        sample = self.device.poll()
        self.device.command(self.q)
        self.link.sim.step()
        self.clock.advance_by(CYCLE_NS)
        return sample

    def peer_away(self):
        self.link.sim.close()

    def ramp_to_rest(self):
        """In lockstep the controller only runs when stepped: ramp to rest here, so close()
        has nothing left to wait for."""
        for _ in range(2000):
            if not self.link.sim.in_loop or self.link.tick_ramp():
                return

    def close(self):
        self.ramp_to_rest()
        self.device.close()
        self.link.sim.close()


class GripperRig(SimulatorRig):
    def __init__(self, clock):
        self.clock = clock
        self.peer = GripperSim(SimGripperConfig()).start()
        self.device = GripperClient(GripperConfig(), clock=clock, port=self.peer.port)

    def cycle(self):
        self.peer.step(PERIOD_NS / 1e9)
        self.clock.advance_by(PERIOD_NS)
        wait_readable(self.device, 0.2)
        return self.device.poll()


RIGS = {"qtm": QtmRig, "imu": ImuRig, "robot": RobotRig, "gripper": GripperRig}


@pytest.fixture(params=sorted(RIGS))
def rig(request):
    rig = RIGS[request.param](VirtualClock(10_000_000_000))
    yield rig
    rig.close()


def run_until_ok(rig, cycles=200):
    for _ in range(cycles):
        rig.cycle()
        if rig.device.health() == DeviceHealth.OK:
            return
    raise AssertionError(f"{rig.device.name}: not OK after {cycles} cycles: "
                         f"{rig.device.health_detail()}")


def test_every_client_is_a_device(rig):
    assert isinstance(rig.device, Device) and rig.device.name in RIGS


def test_closed_before_open_and_age_infinite_before_any_sample(rig):
    device = rig.device
    now = rig.clock.now_ns()
    assert device.health() == DeviceHealth.CLOSED and device.health_detail()
    assert device.last_sample_ns == 0 and device.sample_age_s(now) == math.inf
    assert device.last_error is None and device.fileno() == -1
    rig.open()                 # the robot link's open() waits for its first state; others do not
    assert (device.sample_age_s(rig.clock.now_ns()) == math.inf) == (device.last_sample_ns == 0)
    assert device.health() in (DeviceHealth.STARTING, DeviceHealth.OK)


def test_ok_once_samples_flow_and_age_comes_from_the_device_clock(rig):
    rig.open()
    run_until_ok(rig)
    device = rig.device
    assert device.last_sample_ns > 0
    age = device.sample_age_s(rig.clock.now_ns())
    assert 0.0 <= age <= 0.05
    assert device.sample_age_s(device.last_sample_ns + 250_000_000) == pytest.approx(0.25)


def test_down_or_stale_after_the_peer_goes_away(rig):
    rig.open()
    run_until_ok(rig)
    rig.peer_away()
    seen = set()
    for _ in range(100):                          # 0.4 s of ticks without a peer
        rig.cycle()
        seen.add(rig.device.health())
        if rig.device.health() in (DeviceHealth.DOWN, DeviceHealth.STALE):
            break
    assert rig.device.health() in (DeviceHealth.DOWN, DeviceHealth.STALE), seen
    assert rig.device.health_detail()
    rig.device.maintain(rig.clock.now_ns())      # reconnecting to nobody never raises
    assert rig.device.health() != DeviceHealth.OK


def test_close_is_idempotent_and_closed_afterwards(rig):
    rig.open()
    run_until_ok(rig)
    getattr(rig, "ramp_to_rest", lambda: None)()
    rig.device.close()
    rig.device.close()
    assert rig.device.health() == DeviceHealth.CLOSED
    assert rig.device.fileno() == -1 and rig.device.poll() is None
    rig.device.maintain(rig.clock.now_ns())      # a closed device stays closed
    assert rig.device.health() == DeviceHealth.CLOSED


def test_counters_are_a_dict_of_ints(rig):
    rig.open()
    run_until_ok(rig)
    counts = rig.device.counters.as_dict()
    assert counts and all(isinstance(v, int) for v in counts.values())
    assert any(v > 0 for v in counts.values())


def test_open_with_the_peer_absent_is_down_not_an_exception():
    clock = VirtualClock(10_000_000_000)
    import socket
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    config = Config()
    from medportd.devices.yrc import YrcClient
    devices = [
        QtmClient(dataclasses.replace(QtmConfig(), port=port), clock=clock),
        ImuReader(dataclasses.replace(ImuConfig(), port="/nonexistent/ttyIMU"), clock=clock),
        YrcClient(dataclasses.replace(config.devices.yrc, host="127.0.0.1", motion_port=port),
                  config.robot, clock=clock),
        GripperClient(GripperConfig(port="/nonexistent/ttyGripper"), clock=clock),
    ]
    for device in devices:
        device.open()
        assert device.health() == DeviceHealth.DOWN, device.name
        assert device.last_error and device.health_detail()
        device.maintain(clock.now_ns())
        device.close()
        assert device.health() == DeviceHealth.CLOSED
