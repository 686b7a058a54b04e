"""The YRC1000 codec reproduces the byte layouts of docs/yrc1000-rt-link.md §3."""

from __future__ import annotations

import socket
import time
import struct

import numpy as np

from medportd.devices import yrc_codec as codec
from medportd.sim.yrc_lockstep import YrcLockstep


def test_motion_ctrl_request_is_the_68_byte_layout():
    b = codec.encode_motion_ctrl(codec.CMD_START_RT_MODE)
    assert len(b) == 68
    assert struct.unpack_from("<7i", b) == (64, 2001, 2, 0, 0, 0, 200140)
    assert b[28:] == bytes(40)


def test_motion_reply_carries_the_echo_quirk():
    b = codec.encode_motion_reply(codec.MotionResult.BUSY)
    assert len(b) == 76
    assert struct.unpack_from("<9i", b) == (72, 2002, 3, 1, -1, -1, 2001, 1, 0)
    r = codec.decode_motion_reply(b)
    assert r.result == codec.MotionResult.BUSY
    assert codec.decode_motion_reply(b[:72]) is None          # the reference client's bug


def test_command_packet_offsets():
    b = codec.encode_command(201, 4, [0.5, -0.25, 1.0, 0.0, 2.0, -3.0], 0.5, 0.05)
    assert len(b) == 44 and b[:4] == bytes([4, 0, 201, 0])
    assert struct.unpack_from("<8f", b, 4) == (0.5, -0.25, 1.0, 0.0, 2.0, -3.0, 0.0, 0.0)
    assert struct.unpack_from("<2f", b, 36) == (0.5, np.float32(0.05))
    assert codec.encode_hello() == bytes([1, 0, 0, 0]) + bytes(40)


def test_short_and_long_commands_read_like_the_controller():
    full = codec.encode_command(9, 4, [0.1] * 6, 0.5, 0.05)
    short = codec.decode_command(full[:20])
    assert short.msg_sequence == 9 and short.pos_rad[4:] == (0.0,) * 4 and short.inc_factor == 0
    long = codec.decode_command(full + b"\xff" * 10)
    assert long.acc_factor == np.float32(0.05)


def test_state_packet_offsets_and_validation():
    q = np.arange(6) * 0.1
    fields = codec.StateFields(4, 10, 77, q, q + 1, q + 2, q + 3, q + 4, q + 5, q + 6, q + 7,
                               np.array([4, 4, 3, 2, 1, 0]))
    b = codec.encode_state(fields)
    assert len(b) == 272 and b[:4] == bytes([4, 10, 77, 0])
    assert np.allclose(struct.unpack_from("<6f", b, 68), q + 2)          # pos_fb at 68
    assert np.allclose(struct.unpack_from("<6f", b, 164), q + 5)         # vel_fb at 164
    assert b[260:268] == bytes([4, 4, 3, 2, 1, 0, 0, 0])                 # sync at 260
    s = codec.StateSample()
    assert codec.decode_state_into(memoryview(b), 272, s)
    assert (s.seq, s.msg_state, s.msg_code) == (77, 4, 10)
    assert np.allclose(s.pos_fb_rad, q + 2) and np.allclose(s.pos_set_rad, q + 1)
    assert s.sync_state.tolist() == [4, 4, 3, 2, 1, 0]
    bad = bytearray(b)
    bad[68:72] = struct.pack("<f", float("nan"))
    assert not codec.decode_state_into(memoryview(bad), 272, codec.StateSample())
    bad = bytearray(b)
    bad[0] = 5                                                           # undefined state
    assert not codec.decode_state_into(memoryview(bad), 272, codec.StateSample())
    assert not codec.decode_state_into(memoryview(b), 271, codec.StateSample())


def test_robot_status_round_trip_and_stream_reassembly():
    st = codec.RobotStatus(1, 0, 4321, 1, 0, 0, 0, 5)
    b = codec.encode_robot_status(st)
    assert len(b) == 27 and struct.unpack_from("<4i", b) == (23, 13, 1, 0)
    r = codec.SimpleMessageReader()
    r.feed(b[:10])
    assert r.next_message() is None
    r.feed(b[10:] + codec.encode_motion_reply(0))
    assert codec.decode_robot_status(r.next_message()) == st
    assert codec.decode_motion_reply(r.next_message()).result == 0
    r.feed(struct.pack("<i", 1 << 30))
    assert r.next_message() is None and r.broken


def test_first_idle_packet_has_zeroed_cmd_vel_acc_and_valid_positions():
    q = (0.3, -0.2, 0.4, 0.1, -0.5, 0.2)
    with YrcLockstep(sim_overrides={"initial_joint_rad": q}) as link:
        sim = link.sim
        conn = socket.create_connection(("127.0.0.1", sim.motion_port))
        conn.sendall(codec.encode_motion_ctrl(codec.CMD_START_RT_MODE))
        conn.recv(76)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        udp.settimeout(2.0)
        time.sleep(0.05)                 # a hello before the task binds is lost (the race)
        udp.sendto(codec.encode_hello(), ("127.0.0.1", sim.udp_port))
        data, addr = udp.recvfrom(2048)
        assert addr == ("127.0.0.1", sim.udp_port) and len(data) == 272
        s = codec.StateSample()
        assert codec.decode_state_into(memoryview(data), len(data), s)
        assert s.msg_state == codec.RtMsgState.IDLE
        assert not s.pos_cmd_rad.any() and not s.vel_cmd_rad_s.any() and not s.acc_set_rad_s2.any()
        np.testing.assert_allclose(s.pos_set_rad, q, atol=2e-5)
        np.testing.assert_allclose(s.pos_fb_rad, q, atol=2e-5)
        # the last sender's address is adopted: a datagram from elsewhere redirects the stream
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        other.bind(("127.0.0.1", 0))
        other.settimeout(2.0)
        other.sendto(codec.encode_command(s.seq, 3, s.pos_set_rad, 0.5, 0.05),
                     ("127.0.0.1", sim.udp_port))
        time.sleep(0.01)
        sim.step()
        assert len(other.recvfrom(2048)[0]) == 272
        for sock in (conn, udp, other):
            sock.close()
