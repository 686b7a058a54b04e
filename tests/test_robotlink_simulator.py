"""Controller-simulator behaviours of docs/yrc1000-rt-link.md §4-§9 not covered elsewhere."""

from __future__ import annotations

import dataclasses
import socket
import time

from medportd.config import SimRobotConfig
from medportd.devices import yrc_codec as codec
from medportd.sim.yrc_controller import YrcControllerSim


def start_rt(sim):
    conn = socket.create_connection(("127.0.0.1", sim.motion_port))
    conn.sendall(codec.encode_motion_ctrl(codec.CMD_START_RT_MODE))
    return conn, codec.decode_motion_reply(conn.recv(76)).result


def test_task_exits_without_a_hello_and_start_then_succeeds_again():
    cfg = dataclasses.replace(SimRobotConfig(), hello_timeout_s=0.1, startup_delay_s=0.0)
    with YrcControllerSim(cfg).start() as sim:
        conn, result = start_rt(sim)
        assert result == codec.MotionResult.SUCCESS
        deadline = time.monotonic() + 2.0
        while not sim.task.ended and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sim.task.ended and "failed to receive client information" in sim.events
        conn.sendall(codec.encode_motion_ctrl(codec.CMD_START_RT_MODE))
        assert codec.decode_motion_reply(conn.recv(76)).result == codec.MotionResult.SUCCESS
        conn.close()


def test_one_datagram_is_consumed_per_cycle_and_stale_ones_run_in_run():
    cfg = dataclasses.replace(SimRobotConfig(), startup_delay_s=0.0)
    with YrcControllerSim(cfg, record=True).start() as sim:
        conn, _ = start_rt(sim)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        udp.settimeout(2.0)
        time.sleep(0.05)
        udp.sendto(codec.encode_hello(), ("127.0.0.1", sim.udp_port))
        first = codec.StateSample()
        data = udp.recv(2048)
        assert codec.decode_state_into(memoryview(data), len(data), first)
        pos = first.pos_set_rad
        udp.sendto(codec.encode_command(first.seq, 3, pos, 0.5, 0.05), ("127.0.0.1", sim.udp_port))
        sim.step()                                   # IDLE -> RUN on the trigger
        state = udp.recv(2048)
        s = state[2]
        for _ in range(3):                           # three answers to the same state
            udp.sendto(codec.encode_command(s, 4, pos, 0.5, 0.05), ("127.0.0.1", sim.udp_port))
        time.sleep(0.01)
        before = sim.datagrams_received
        sim.step()
        assert sim.datagrams_received == before + 1
        sim.step()
        sim.step()
        assert sim.datagrams_received == before + 3
        # the later two were stale (old sequence) yet executed: RUN does not check
        assert sim.echo_mismatches == 2 and sim.sequence_fixes == 0
        udp.close()
        conn.close()


def test_sequence_drain_exits_the_task_when_no_matching_command_comes():
    cfg = dataclasses.replace(SimRobotConfig(), startup_delay_s=0.0, initial_sequence=9)
    with YrcControllerSim(cfg).start() as sim:
        conn, _ = start_rt(sim)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        udp.settimeout(2.0)
        time.sleep(0.05)
        udp.sendto(codec.encode_hello(), ("127.0.0.1", sim.udp_port))
        udp.recv(2048)
        pos = [0.0] * 6
        udp.sendto(codec.encode_command(0, 3, pos, 0.5, 0.05), ("127.0.0.1", sim.udp_port))
        sim.step()                                   # trigger: IDLE -> RUN, state seq 10 sent
        udp.sendto(codec.encode_command(3, 4, pos, 0.5, 0.05), ("127.0.0.1", sim.udp_port))
        time.sleep(0.01)
        for _ in range(254):                         # no state is sent while it drains
            sim.step()
        assert sim.sequence_fixes == 1 and sim.task.in_loop
        sim.step()
        assert sim.task.ended and "failed to get latest message" in sim.events
        udp.close()
        conn.close()
