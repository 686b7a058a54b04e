"""One conformance suite for the robot link, run against every backend that exists (as
`test_sensors_conformance.py` does for the sensors): the controller simulator on its own 4 ms
clock in real time (a thread, absolute deadlines, the client on CLOCK_MONOTONIC paced by its
socket, as the daemon runs), and the lockstep harness (the same simulator stepped one cycle at a
time, the client on a VirtualClock). Same sockets, same bytes, same expectations; where real
time cannot promise an exact count (a cycle lost to the machine's scheduling), the test asks for
what both must show.
"""

from __future__ import annotations

import dataclasses
import select
import time

import numpy as np
import pytest

from medportd.config import Config
from medportd.devices import yrc_codec as codec
from medportd.devices.base import DeviceHealth
from medportd.devices.yrc import CommandStatus, YrcClient, YrcHealth
from medportd.devices.yrc_codec import RtMsgState
from medportd.sim.yrc_controller import YrcControllerSim
from medportd.sim.yrc_lockstep import YrcLockstep


class LockstepBackend:
    name = "lockstep"

    def __init__(self):
        self.link = YrcLockstep(record=True, sim_overrides={"initial_sequence": 250})
        self.sim = self.link.sim
        self.client = self.link.client
        self.clock = self.link.clock

    def cycle(self, q):
        """One controller cycle: the client polls and answers the newest state with q."""
        return self.link.tick(q)

    def wait(self, seconds):
        """Time passes with no state answered (the controller is not stepped). The
        controller's TCP server and its RT task's pre-loop (hello wait, first IDLE state) run
        in their own threads in real time, as on the robot: give them a moment too."""
        self.clock.advance_by(int(seconds * 1e9))
        time.sleep(0.001)

    def close(self):
        self.link.client = self.client
        self.link.close()


class RealtimeBackend:
    name = "realtime"

    def __init__(self):
        config = Config()
        sim_cfg = dataclasses.replace(config.sim.robot, startup_delay_s=0.02,
                                      initial_sequence=250)
        self.sim = YrcControllerSim(sim_cfg, record=True).start()
        self.sim.start_realtime()
        yrc = dataclasses.replace(config.devices.yrc, host="127.0.0.1",
                                  motion_port=self.sim.motion_port,
                                  status_port=self.sim.status_port, udp_port=self.sim.udp_port,
                                  hello_delay_s=0.005)
        self.client = YrcClient(yrc, config.robot)
        self.clock = self.client.clock

    def cycle(self, q):
        fd = self.client.fileno()
        if fd >= 0:
            select.select([fd], [], [], 0.05)
        sample = self.client.poll()
        if sample is not None and q is not None:
            self.client.command(q)
        return sample

    def wait(self, seconds):
        time.sleep(seconds)

    def close(self):
        self.client.close()
        self.sim.close()


BACKENDS = {"lockstep": LockstepBackend, "realtime": RealtimeBackend}


@pytest.fixture(params=sorted(BACKENDS))
def backend(request):
    instance = BACKENDS[request.param]()
    yield instance
    instance.close()


def open_and_hold(backend):
    backend.client.open()
    first = backend.client.latest
    assert first is not None, backend.client.last_error
    q = first.pos_set_rad.copy()
    backend.client.command(q)                # answer the state open() returned, at once
    return q


def test_open_seeds_from_the_first_idle_state_and_the_link_reaches_ok(backend):
    q = open_and_hold(backend)
    client = backend.client
    assert client.first_state.msg_state == RtMsgState.IDLE
    np.testing.assert_allclose(client.first_state.pos_set_rad, q)
    for _ in range(60):
        backend.cycle(q)
    assert client.link_health == YrcHealth.OK and client.health() == DeviceHealth.OK
    assert client.counters.hellos == 1 and backend.sim.hello_datagrams == 1


def test_first_sequence_is_the_first_idle_states_and_stays_so(backend):
    open_and_hold(backend)
    first_seq = backend.client.first_state.seq
    assert first_seq == 250                 # the counter as it stands: no ++ before it
    q = backend.client.latest.pos_set_rad.copy()
    for _ in range(300):                    # the sequence wraps; the copy is not overwritten
        backend.cycle(q)
    assert backend.client.first_state.seq == first_seq


def test_every_command_echoes_the_state_it_answers(backend):
    q = open_and_hold(backend)
    answered = [backend.client.latest.seq]
    for _ in range(100):
        sample = backend.cycle(q)
        if sample is not None:
            answered.append(sample.seq)
    logged = [codec.decode_command(d) for d in backend.sim.command_log]
    assert logged[0].msg_state == RtMsgState.INITIALIZE         # the one hello
    assert [c.msg_sequence for c in logged[1:]] == answered[:len(logged) - 1]
    assert len(logged) - 1 >= len(answered) - 1 and backend.sim.hello_datagrams == 1


def test_poll_drains_and_nothing_is_left_waiting(backend):
    q = open_and_hold(backend)
    for _ in range(20):
        backend.cycle(q)
    backend.client.poll()                         # whatever waits (lockstep: the next state)
    assert backend.client.poll() is None          # ... was drained: nothing is left
    c = backend.client.counters
    assert c.states - c.commands in (0, 1) and c.superseded == 0 and c.bad_length == 0


def test_counters_are_ints_and_close_is_idempotent_after_the_ramp(backend):
    q = open_and_hold(backend)
    for _ in range(30):
        backend.cycle(q)
    client = backend.client
    for _ in range(2000):
        backend.cycle(None)
        if client.ramp_command():
            break
    else:
        raise AssertionError("the stop ramp never settled")
    client.close()
    client.close()
    assert client.health() == DeviceHealth.CLOSED and client.fileno() == -1
    assert client.stop_result == codec.MotionResult.SUCCESS
    assert backend.sim.motion_requests[-1] == codec.CMD_STOP_RT_MODE
    assert all(isinstance(v, int) for v in client.counters.as_dict().values())


def test_maintain_restarts_a_lost_link_once_the_controller_saw_the_old_connection_close(backend):
    q = open_and_hold(backend)
    client = backend.client
    for _ in range(30):
        backend.cycle(q)
    backend.sim.faults.silent_after_s = 0.0           # the controller goes quiet
    for _ in range(400):
        backend.cycle(q)
        backend.wait(0.004) if backend.name == "lockstep" else None
        client.maintain(backend.clock.now_ns())
        if client.health() == DeviceHealth.DOWN:
            break
    assert client.link_health in (YrcHealth.LINK_LOST, YrcHealth.RESTARTING)
    assert client.counters.link_lost == 1
    backend.sim.faults.silent_after_s = None          # the controller is back
    for _ in range(2000):
        assert client.command(q) == CommandStatus.NOT_STREAMING   # down: nothing is sent
        backend.wait(0.01)
        client.maintain(backend.clock.now_ns())
        if client.streaming:
            break
    assert client.streaming, client.last_error
    assert client.counters.restarts == 1 and client.counters.hellos == 2
    assert client.last_error is None and client.fault is None
    q = client.latest.pos_set_rad.copy()
    client.command(q)
    for _ in range(60):
        backend.cycle(q)
    assert client.health() == DeviceHealth.OK, client.health_detail()
    if backend.name == "realtime":
        # restart_delay_s waited in real time: the new connection was never refused
        assert backend.sim.second_connections_refused == 0
