"""The gripper: its framed, CRC-checked protocol, the non-blocking client and the pty
simulator (lockstep: the simulator is stepped by the test)."""

from __future__ import annotations

import dataclasses
import select

import pytest

from medportd.config import GripperConfig, SimGripperConfig
from medportd.devices import gripper_codec as codec
from medportd.devices.gripper import GripperClient, GripperHealth
from medportd.errors import DeviceError
from medportd.rt.clock import VirtualClock
from medportd.sim.gripper import GripperSim

DT = 0.005


@pytest.fixture
def rig():
    clock = VirtualClock()
    sim = GripperSim(SimGripperConfig()).start()
    client = GripperClient(GripperConfig(), clock=clock, port=sim.port)
    client.start()
    yield sim, client, clock
    client.close()
    sim.close()


def step(sim, client, clock, n=1, wait_s=0.2):
    fb = None
    for _ in range(n):
        sim.step(DT)
        clock.advance_by(int(DT * 1e9))
        select.select([client.fileno()], [], [], wait_s)   # the pty's line discipline is async
        got = client.poll()
        fb = got if got is not None else fb
    return fb


def test_crc_is_ccitt_false():
    assert codec.crc16(b"123456789") == 0x29B1


def test_frames_round_trip_and_resync_after_garbage():
    frame = codec.encode_feedback(7, 3, codec.FLAG_MOVING, [1.0, 0.5, 0.25, 0.0],
                                  [0.0, 0.1, -0.2, 0.6])
    p = codec.FrameParser()
    p.feed(b"\x00\xA5\x13garbage" + frame[:5])
    assert p.next_frame() is None
    p.feed(frame[5:] + frame)
    t, payload = p.next_frame()
    fb = codec.decode_feedback(payload)
    assert t == codec.FrameType.FEEDBACK and fb.fb_seq == 7 and fb.moving
    assert fb.position == (1.0, 0.5, 0.25, 0.0) and fb.load == (0.0, 0.1, -0.2, 0.6)
    assert p.next_frame() is not None and p.skipped_bytes > 0
    bad = bytearray(frame)
    bad[6] ^= 0x40
    p.feed(bytes(bad))
    assert p.next_frame() is None and p.crc_errors == 1
    q = codec.FrameParser()
    q.feed(codec.encode_close(9, 0.42))
    cmd = codec.decode_command(*q.next_frame())
    assert cmd.kind == codec.FrameType.CLOSE and cmd.cmd_seq == 9 and cmd.torque_fraction == 0.42


def test_close_on_object_stops_at_the_fuselage_within_the_closing_time(rig):
    sim, client, clock = rig
    sim.set_object_between_jaws(True)
    assert client.close_on(0.6)
    fb = step(sim, client, clock, 5)
    assert fb.moving and not fb.closed_on_object and fb.commanded_closed
    # default closing time 0.15 s for full travel: contact at 0.35 after 0.65 * 0.15 = 0.0975 s
    fb = step(sim, client, clock, int(0.0975 / DT) - 5 + 2)
    assert fb.closed_on_object and fb.holding and not fb.moving
    assert all(abs(p - 0.35) < 1e-3 for p in fb.position)
    assert all(abs(q - 0.6) < 1e-3 for q in fb.load)
    assert client.link_health == GripperHealth.OK
    assert sim.commands[-1].torque_fraction == 0.6


def test_close_without_object_closes_fully_and_does_not_hold(rig):
    sim, client, clock = rig
    client.close_on()
    fb = step(sim, client, clock, int(0.15 / DT) + 3)
    assert all(p == 0.0 for p in fb.position)
    assert not fb.closed_on_object and not fb.holding
    client.open_jaws()
    fb = step(sim, client, clock, int(0.15 / DT) + 3)
    assert all(p == 1.0 for p in fb.position) and not fb.commanded_closed


def test_world_hook_decides_whether_an_object_is_between_the_jaws():
    present = {"v": False}
    sim = GripperSim(dataclasses.replace(SimGripperConfig(), closing_time_s=0.05),
                     object_between_jaws=lambda: present["v"]).start()
    clock = VirtualClock()
    client = GripperClient(GripperConfig(), clock=clock, port=sim.port)
    client.start()
    try:
        present["v"] = True
        client.close_on(0.8)
        fb = step(sim, client, clock, 20)
        assert fb.closed_on_object
        present["v"] = False                      # the aircraft slipped out
        fb = step(sim, client, clock, 20)
        assert not fb.closed_on_object and fb.position[0] == 0.0
    finally:
        client.close()
        sim.close()


def test_corrupted_bytes_are_dropped_and_counted_and_silence_is_link_lost(rig):
    sim, client, clock = rig
    sim.faults.corrupt_probability = 0.5
    step(sim, client, clock, 40)
    c = client.counters
    assert c.crc_errors + c.malformed > 5 and c.feedback > 5
    assert c.lost_feedback > 0
    sim.faults.corrupt_probability = 0.0
    sim.faults.silent = True
    step(sim, client, clock, 30, wait_s=0.0)      # 0.15 s without feedback
    assert client.link_health == GripperHealth.LINK_LOST


def test_unknown_port_is_an_actionable_error():
    client = GripperClient(GripperConfig(port="/dev/does-not-exist-gripper"))
    with pytest.raises(DeviceError, match="devices.gripper.port"):
        client.start()
    client.close()
    client.close()                                 # idempotent
