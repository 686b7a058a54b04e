"""One conformance suite per device kind, run against every backend that exists.

Sensor devices (QTM over loopback UDP; the IMU modem over a pty and over socket://) share one
contract: `poll()` never raises and returns None or the newest sample as one preallocated object
overwritten in place, after draining everything queued; `fileno()` is selectable; `counters` is
a plain object of int fields; `close()` is idempotent. All backends run in lockstep with the
simulator so every expectation is exact.
"""

from __future__ import annotations

import array
import dataclasses
import fcntl
import select
import termios
import time

import pytest

from medportd.config import ImuConfig, QtmConfig
from medportd.devices.qtm import QtmClient
from medportd.devices.imu import ImuReader
from medportd.rt.clock import VirtualClock
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmServer

PERIOD_S = 1 / 250


class QtmUdpBackend:
    name = "qtm-udp"

    def __init__(self, clock):
        self.server = QtmServer(port=0, realtime=False, seed=5).start()
        config = dataclasses.replace(QtmConfig(), port=self.server.port)
        self.device = QtmClient(config, clock=clock)
        self.device.open()
        for _ in range(1000):
            if self.server.streaming_count:
                break
            select.select([], [], [], 0.002)
        self.t = 0.0

    def produce(self, n):
        self.t += n * PERIOD_S
        self.server.step_to(self.t)
        return self.server.history[-1].frame

    def garbage(self):
        self.server.inject_datagram(b"\x10\x00\x00\x00\x03\x00\x00\x00garbage!")

    @staticmethod
    def sample_id(sample):
        return sample.frame

    @staticmethod
    def bad_input(counters):
        return counters.rejected

    def settle(self):
        """Loopback UDP is delivered by the time sendto() returns."""

    def stop(self):
        self.device.close()
        self.server.stop()


class ImuBackend:
    def __init__(self, clock, transport):
        self.name = f"imu-{transport}"
        self.modem = ImuModem(realtime=False, transport=transport, seed=5).start()
        self.device = ImuReader(dataclasses.replace(ImuConfig(), port=self.modem.url),
                                clock=clock)
        self.device.open()
        self.modem.step_to(0.0)          # socket://: accept the connection
        self.t = 0.0

    def produce(self, n):
        self.t += n * PERIOD_S
        self.modem.step_to(self.t)
        return self.modem.history[-1][0]

    def settle(self):
        """A pty or TCP socket hands bytes over asynchronously: wait (bounded) until every byte
        written is waiting on the reader's descriptor."""
        outstanding = self.modem.counters.bytes_written - self.device.counters.bytes
        waiting = array.array("i", [0])
        for _ in range(2000):
            fcntl.ioctl(self.device.fileno(), termios.FIONREAD, waiting, True)
            if waiting[0] >= outstanding:
                return
            time.sleep(0.0005)

    def garbage(self):
        self.modem.inject(b"\xa5\x5a\x22\x01" + bytes(range(60)))

    @staticmethod
    def sample_id(sample):
        return sample.seq

    @staticmethod
    def bad_input(counters):
        return counters.garbage_bytes

    def stop(self):
        self.device.close()
        self.modem.stop()


BACKENDS = {
    "qtm-udp": lambda clock: QtmUdpBackend(clock),
    "imu-pty": lambda clock: ImuBackend(clock, "pty"),
    "imu-socket": lambda clock: ImuBackend(clock, "tcp"),
}


@pytest.fixture(params=sorted(BACKENDS))
def backend(request):
    clock = VirtualClock(5_000_000_000)
    instance = BACKENDS[request.param](clock)
    instance.clock = clock
    yield instance
    instance.stop()


def settle(backend):
    backend.settle()


def test_poll_with_nothing_waiting_returns_none(backend):
    assert backend.device.poll() is None
    assert backend.device.poll() is None


def test_poll_drains_everything_and_returns_only_the_newest(backend):
    newest = backend.produce(7)
    settle(backend)
    sample = backend.device.poll()
    assert backend.sample_id(sample) == newest
    assert backend.device.poll() is None


def test_the_sample_is_one_preallocated_object_overwritten_in_place(backend):
    backend.produce(1)
    settle(backend)
    first = backend.device.poll()
    first_id = backend.sample_id(first)
    newest = backend.produce(1)
    settle(backend)
    second = backend.device.poll()
    assert second is first and backend.sample_id(second) == newest != first_id


def test_rx_time_comes_from_the_device_clock(backend):
    backend.clock.advance_to(123_456_789_000)
    backend.produce(1)
    settle(backend)
    assert backend.device.poll().rx_ns == 123_456_789_000


def test_fileno_is_readable_exactly_when_data_waits(backend):
    fd = backend.device.fileno()
    assert fd >= 0
    assert select.select([fd], [], [], 0)[0] == []
    backend.produce(1)
    assert select.select([fd], [], [], 1.0)[0] == [fd]
    backend.device.poll()
    assert select.select([fd], [], [], 0)[0] == []


def test_counters_are_a_plain_object_of_ints(backend):
    counters = backend.device.counters
    fields = dataclasses.fields(counters)
    assert fields and all(isinstance(getattr(counters, f.name), int) for f in fields)


def test_garbage_is_dropped_and_counted_and_the_next_sample_gets_through(backend):
    before = backend.bad_input(backend.device.counters)
    backend.garbage()
    newest = backend.produce(1)
    settle(backend)
    sample = backend.device.poll()
    assert backend.sample_id(sample) == newest
    assert backend.bad_input(backend.device.counters) > before


def test_close_is_idempotent_and_poll_after_close_returns_none(backend):
    backend.produce(1)
    backend.device.close()
    backend.device.close()
    assert backend.device.poll() is None
    assert backend.device.fileno() == -1
