"""The YRC1000 client against the faithful controller simulator over loopback (lockstep: the
controller's 4 ms clock stepped by the test, over the real sockets)."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest

from medportd.devices import yrc_codec as codec
from medportd.devices.yrc import YrcHealth
from medportd.devices.yrc_codec import RtMsgState, SyncState
from medportd.errors import DeviceError, DeviceTimeout
from medportd.hc10 import CYCLE_S, PULSES_PER_RAD, increment_limits
from medportd.sim.yrc_lockstep import YrcLockstep

LIMITS = increment_limits(0.5, 0.05)


def smooth_target(q0, k, amplitude=(0.3, 0.2, 0.25, 0.4, 0.5, 0.6), period_s=4.0):
    """A smooth motion well inside the default INC/ACC caps (peak accel ~0.7 rad/s^2)."""
    t = k * CYCLE_S
    return q0 + np.asarray(amplitude) * 0.5 * (1 - np.cos(2 * np.pi * t / period_s))


def commanded_pulses(datagram: bytes):
    f = codec.decode_command(datagram)
    return [round(f.pos_rad[a] * PULSES_PER_RAD[a]) for a in range(6)], f


def test_ten_seconds_of_streaming_follow_exactly_with_no_miss():
    with YrcLockstep(record=True, sim_overrides={"initial_sequence": 200}) as link:
        first = link.start()
        assert first.msg_state == RtMsgState.IDLE and first.seq == 200
        q0 = first.pos_set_rad.copy()
        for k in range(2500):                                   # 10 s at 250 Hz
            link.tick(smooth_target(q0, k))
        c = link.client.counters
        sim = link.sim
        assert c.states == 2500 and c.commands == 2500   # the first IDLE + 2499 polled
        assert c.lost_states == 0 and c.stall_states == 0 and c.run_out_states == 0
        assert c.out_of_sync_states == 0 and c.guard_limited == 0
        assert sim.echo_mismatches == 0 and sim.sequence_fixes == 0   # every echo right
        assert sim.hello_datagrams == 1 and c.hellos == 1
        assert link.client.link_health == YrcHealth.OK and link.client.fault is None
        run = [r for r in sim.cycle_log if r.rt_state == RtMsgState.RUN]
        assert len(run) == 2500
        for r in run[4:]:                    # after the INIT cycles: followed exactly
            assert r.sync_state == (SyncState.IN_SYNC,) * 6
            assert r.pos_set_pulses == r.pos_cmd_pulses
        # the sequence wrapped and every command echoed the state it answered
        assert link.sample.seq == (200 + 2499) % 256


def test_every_command_echoes_its_state_and_the_stream_has_one_hello():
    with YrcLockstep(record=True, sim_overrides={"initial_sequence": 7}) as link:
        first = link.start()
        for _ in range(50):
            link.tick(first.pos_set_rad)
        logs = link.sim.command_log
        states = [codec.decode_command(d).msg_state for d in logs]
        assert states.count(RtMsgState.INITIALIZE) == 1 and states[0] == RtMsgState.INITIALIZE
        seqs = [codec.decode_command(d).msg_sequence for d in logs[1:]]
        assert seqs == [(7 + k) % 256 for k in range(50)]
        assert all(len(d) == codec.COMMAND_SIZE for d in logs)


def test_recovers_from_injected_stalls_and_rejoins_in_sync():
    with YrcLockstep(record=True) as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        k = 0
        for _ in range(300):
            link.tick(smooth_target(q0, k)); k += 1
        link.sim.faults.drop_next_states = 3                 # the loop gets nothing for 3 ticks
        for _ in range(200):
            link.tick(smooth_target(q0, k)); k += 1
        c = link.client.counters
        assert c.stall_states >= 1 and c.rebases >= 2 and c.lost_states == 3
        log = link.sim.cycle_log
        assert any(r.rt_state == RtMsgState.RUN_STALL for r in log)
        assert log[-1].rt_state == RtMsgState.RUN
        tail = log[-150:]
        assert all(r.sync_state == (SyncState.IN_SYNC,) * 6 for r in tail)
        assert all(r.pos_set_pulses == r.pos_cmd_pulses for r in tail)
        assert link.client.fault is None and link.client.link_health == YrcHealth.OK
        assert link.sim.task.in_loop


def test_missed_commands_stall_then_run_out_brakes_holds_and_is_a_fault():
    with YrcLockstep(record=True) as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        for k in range(250):
            link.tick(smooth_target(q0, k))
        for _ in range(130):
            link.tick(None)                                     # the PC goes quiet
        log = link.sim.cycle_log
        assert [r.rt_state for r in log[-29:]] == [RtMsgState.RUN_OUT] * 29
        held = [r.pos_set_pulses for r in log[-10:]]
        assert all(h == held[0] for h in held)                 # braked to a standstill
        link.tick(None)
        link.client.poll()
        assert link.client.fault == YrcHealth.RUN_OUT
        # RUN_OUT never goes back to IDLE: only a datagram brings it back to RUN
        link.tick(link.sample.pos_set_rad)
        link.tick(link.sample.pos_set_rad)
        assert link.sim.cycle_log[-1].rt_state == RtMsgState.RUN


def test_busy_start_stops_the_stale_loop_and_starts_again():
    with YrcLockstep() as link:
        sim = link.sim
        # a previous client started RT mode, sent its hello and vanished
        stale = socket.create_connection(("127.0.0.1", sim.motion_port))
        stale.sendall(codec.encode_motion_ctrl(codec.CMD_START_RT_MODE))
        reply = codec.decode_motion_reply(stale.recv(76))
        assert reply.result == codec.MotionResult.SUCCESS
        assert (reply.group_no, reply.sequence, reply.command, reply.reply_type) == \
            (-1, -1, 2001, 1)                                    # the echo quirk
        hello = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # (a hello that arrives before the task's first drain of the port is drained: resend)
        for _ in range(20):
            hello.sendto(codec.encode_hello(), ("127.0.0.1", sim.udp_port))
            if sim.wait_ready(0.2):
                break
        assert sim.task.in_loop
        stale.close()
        time.sleep(0.05)
        first = link.start()
        assert link.client.busy_restarts == 1
        assert sim.motion_requests == [codec.CMD_START_RT_MODE, codec.CMD_START_RT_MODE,
                                       codec.CMD_STOP_RT_MODE, codec.CMD_START_RT_MODE]
        for _ in range(20):
            link.tick(first.pos_set_rad)
        assert link.client.counters.stall_states == 0 and sim.sequence_fixes == 0
        hello.close()


def test_demo_mode_is_refused_when_robot_status_says_motion_not_possible():
    with YrcLockstep(sim_overrides={"demo_mode": True}) as link:
        with pytest.raises(DeviceError, match="motion_possible = 0"):
            link.start()
        assert link.sim.motion_requests[-1] == codec.CMD_STOP_RT_MODE


def test_demo_mode_is_refused_when_the_first_state_shows_pos_set_apart_from_pos_fb():
    q = (0.1, 0.2, 0.3, 0.0, 0.5, 0.0)
    with YrcLockstep(sim_overrides={"demo_mode": True, "initial_joint_rad": q},
                     yrc_overrides={"status_port": 0}) as link:
        with pytest.raises(DeviceError, match="DEMO_MODE"):
            link.start()


def test_demo_mode_detected_within_half_a_second_of_commanded_motion():
    with YrcLockstep(sim_overrides={"demo_mode": True},
                     yrc_overrides={"require_motion_possible": False}) as link:
        first = link.start()
        assert link.client.robot_status.motion_possible == 0
        q0 = first.pos_set_rad.copy()
        for _ in range(50):
            link.tick(q0)
        assert link.client.fault is None                     # holding still: nothing to see
        t_motion = None                  # from the first commanded motion (stricter than
        for k in range(500):             # from the first displacement beyond the tolerance)
            target = smooth_target(q0, k, amplitude=(0.1,) * 6, period_s=2.0)
            if t_motion is None and np.max(np.abs(target - q0)) > 0:
                t_motion = link.clock.now_ns()
            link.tick(target)
            if link.client.fault is not None:
                break
        assert link.client.fault == YrcHealth.FEEDBACK_NOT_FOLLOWING
        assert (link.clock.now_ns() - t_motion) / 1e9 <= 0.5
        assert np.allclose(link.sample.pos_fb_rad, q0)          # nothing moved


def test_normal_motion_with_dead_time_is_not_mistaken_for_demo_mode():
    with YrcLockstep() as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        fast = (1.0, 0.8, 1.2, 1.5, 2.0, 2.0)               # peak ~2.5 rad/s on B/T (1.57 cap)
        for k in range(1000):
            link.tick(smooth_target(q0, k, amplitude=fast, period_s=2.5))
        assert link.client.fault is None
        # pos_fb lags pos_set by the dead time (~40 ms) and the derived velocity matches
        s = link.sample
        assert np.max(np.abs(s.pos_set_rad - s.pos_fb_rad)) > 1e-3


def test_stop_ramps_the_velocity_to_zero_before_stop_rt_mode():
    with YrcLockstep(record=True) as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        v = np.array([0.8, -0.6, 0.9, 1.0, 1.2, -1.2])          # rad/s, under INC_MAX
        acc = LIMITS.acceleration_radps2 * 0.5
        t_acc = np.max(v / acc * np.sign(v))
        q = q0.copy()
        vel = np.zeros(6)
        for k in range(int(t_acc / CYCLE_S) + 60):               # accelerate, then cruise
            vel = np.clip(vel + np.sign(v) * acc * CYCLE_S, -np.abs(v), np.abs(v))
            q = q + vel * CYCLE_S
            link.tick(q)
        n_moving = len(link.sim.cycle_log)
        done, n = False, 0
        while not done and n < 1000:
            done = link.tick_ramp()
            n += 1
        assert done
        link.client.close()
        assert link.client.stop_result == codec.MotionResult.SUCCESS
        assert link.sim.task.ended and link.sim.motion_requests[-1] == codec.CMD_STOP_RT_MODE
        ramp = np.array([r.increments for r in link.sim.cycle_log[n_moving - 1:]], dtype=float)
        dv = np.diff(ramp, axis=0)
        jerk = np.diff(dv, axis=0)
        y = link.client.yrc
        decel_cap = np.minimum(y.stop_decel_radps2 * PULSES_PER_RAD * CYCLE_S ** 2,
                               LIMITS.acc_max_pulses)
        # limits of the continuous profile, plus what rounding to whole pulses adds
        assert (np.abs(dv) <= decel_cap + 1).all()
        jerk_cap = y.stop_jerk_radps3 * PULSES_PER_RAD * CYCLE_S ** 3
        assert (np.abs(jerk) <= jerk_cap + 4).all()
        assert (ramp[-y.settle_cycles:] == 0).all()              # at rest when STOP went out
        assert link.client.link_health == YrcHealth.STOPPED


def test_datagrams_from_another_address_are_dropped_and_counted():
    with YrcLockstep() as link:
        first = link.start()
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        port = link.client._udp.getsockname()[1]
        state = codec.encode_state(codec.StateFields(
            4, 0, (first.seq + 1) % 256, *[np.zeros(6)] * 8, np.zeros(6)))
        for _ in range(5):
            intruder.sendto(state, ("127.0.0.1", port))
        time.sleep(0.01)
        assert link.client.poll() is None or link.client.counters.bad_source == 5
        assert link.client.counters.bad_source == 5
        intruder.close()


def test_sequence_persists_across_restarts_and_start_seeds_from_pos_set():
    q = (0.3, -0.2, 0.4, 0.1, -0.5, 0.2)
    with YrcLockstep(sim_overrides={"initial_joint_rad": q}) as link:
        first = link.start()
        np.testing.assert_allclose(first.pos_set_rad, q, atol=2e-5)
        for _ in range(30):
            link.tick(first.pos_set_rad)
        while not link.tick_ramp():
            pass
        link.client.close()
        # The controller serves one motion connection at a time: reconnect only once it has
        # seen the old one close (as a real client must, or its connection is closed at once).
        deadline = time.monotonic() + 5
        while link.sim.motion_connected and time.monotonic() < deadline:
            time.sleep(0.005)
        last_seq = link.sim.sequence
        link.new_client()
        again = link.start()
        # the first IDLE packet carries the counter as it stands (no ++ before it): no reset
        assert last_seq > 30 and again.seq == last_seq
        assert link.sim.hello_datagrams == 2                     # one per start


def test_no_first_state_times_out_with_stop_sent():
    with YrcLockstep(sim_overrides={"startup_delay_s": 0.4},
                     yrc_overrides={"first_state_timeout_s": 0.1}) as link:
        with pytest.raises(DeviceTimeout, match="no state packet"):
            link.start()
        assert link.sim.motion_requests[-1] == codec.CMD_STOP_RT_MODE


def test_connection_refused_is_an_actionable_device_error():
    with YrcLockstep() as link:
        port = link.sim.motion_port
        link.sim.close()
        link.client.yrc = link.client.yrc.__class__(**{**link.client.yrc.__dict__,
                                                       "motion_port": port})
        with pytest.raises(DeviceError, match="devices.yrc.host"):
            link.start()


def test_unhandled_and_malformed_motion_ctrl_get_the_controller_replies():
    with YrcLockstep() as link:
        conn = socket.create_connection(("127.0.0.1", link.sim.motion_port))
        bad_type = struct.pack("<4i3i10f", 64, 1234, 2, 0, 0, 0, 200140, *[0.0] * 10)
        conn.sendall(bad_type)
        r = codec.decode_motion_reply(conn.recv(76))
        assert (r.result, r.subcode) == (codec.MotionResult.INVALID, codec.SUBCODE_INVALID_MSGTYPE)
        conn.sendall(codec.encode_motion_ctrl(codec.CMD_START_RT_MODE)[:40])
        r = codec.decode_motion_reply(conn.recv(76))
        assert (r.result, r.subcode) == (codec.MotionResult.INVALID, codec.SUBCODE_INVALID_MSGSIZE)
        conn.sendall(codec.encode_motion_ctrl(200111))           # STOP_MOTION: not handled
        assert conn.recv(76) == codec.encode_motion_reply(codec.MotionResult.INVALID,
                                                          codec.SUBCODE_INVALID_MSGSIZE)
        second = socket.create_connection(("127.0.0.1", link.sim.motion_port))
        second.settimeout(1.0)
        assert second.recv(10) == b""                            # one connection only
        second.close()
        conn.close()


def test_alarm_mid_run_stops_the_robot_and_is_detected():
    with YrcLockstep(sim_overrides={"alarm_after_s": 0.4}) as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        for k in range(400):
            link.tick(smooth_target(q0, k, amplitude=(0.2,) * 6, period_s=2.0))
            if link.client.fault is not None:
                break
        assert link.client.fault == YrcHealth.FEEDBACK_NOT_FOLLOWING
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and \
                (link.client.poll_status() is None or link.client.robot_status.in_error == 0):
            time.sleep(0.01)
        st = link.client.robot_status
        assert st.in_error == 1 and st.error_code == 4321 and st.motion_possible == 0


def test_silent_controller_is_link_lost_after_the_timeout():
    with YrcLockstep(sim_overrides={"silent_after_s": 0.2}) as link:
        first = link.start()
        for _ in range(50):
            link.tick(first.pos_set_rad)
        assert link.client.link_health == YrcHealth.OK
        for _ in range(int(link.client.yrc.link_timeout_s / CYCLE_S) + 3):
            link.tick(first.pos_set_rad)
        assert link.client.fault == YrcHealth.LINK_LOST
        assert link.client.counters.link_lost == 1
        link.sim.faults.silent_after_s = None


def test_delayed_state_packets_are_answered_late_and_the_stream_recovers():
    with YrcLockstep(record=True) as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        k = 0
        for _ in range(100):
            link.tick(smooth_target(q0, k)); k += 1
        link.sim.faults.delay_state_probability = 1.0        # lockstep: one cycle late
        for _ in range(3):
            link.tick(smooth_target(q0, k)); k += 1
        link.sim.faults.delay_state_probability = 0.0
        for _ in range(100):
            link.tick(smooth_target(q0, k)); k += 1
        assert link.sim.states_delayed == 3
        assert link.client.counters.stall_states >= 1
        assert link.sim.cycle_log[-1].sync_state == (SyncState.IN_SYNC,) * 6
        assert link.client.fault is None and link.sim.task.in_loop


def test_feedback_follows_the_command_after_the_dead_time():
    with YrcLockstep(record=True) as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        sent_at, seen_at = None, None
        target = q0.copy()
        for k in range(60):
            if k == 10:
                target = q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.001])   # one small step
                sent_at = link.clock.now_ns()
            s = link.tick(target)
            if sent_at is not None and seen_at is None and s is not None and \
                    abs(s.pos_fb_rad[5] - q0[5]) > 0.0005:
                seen_at = s.rx_ns
        delay_s = (seen_at - sent_at) / 1e9
        # 4 ms to the controller, 36 ms servo dead time, ~4 ms lag: the measured >= 40 ms chain
        assert 0.040 <= delay_s <= 0.056


def test_velocity_is_derived_from_pos_fb_not_the_suspect_vel_fb():
    with YrcLockstep() as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        for k in range(300):                          # move every joint down, then hold speed
            link.tick(q0 - 0.3 * k * CYCLE_S)
        s = link.sample
        assert (s.wire_vel_fb_rad_s >= 0).all()       # the sign is lost on the wire
        np.testing.assert_allclose(s.vel_fb_rad_s, -0.3, atol=0.01)


def test_no_speed_feedback_feature_zero_sync_state_is_not_out_of_sync():
    with YrcLockstep(sim_overrides={"speed_feedback": False}) as link:
        first = link.start()
        for _ in range(100):
            link.tick(first.pos_set_rad)
        assert link.sample.sync_bytes == bytes(6)
        assert (link.sample.wire_vel_fb_rad_s == 0).all()
        assert link.client.counters.out_of_sync_states == 0
        assert link.client.link_health == YrcHealth.OK


def test_a_stall_in_the_middle_of_the_stop_ramp_replans_without_reversing():
    """Missed cycles mid-ramp: the controller extrapolates (STALL), the client rebases on its
    trajectory and plans the ramp again, so the axes still only slow down."""
    with YrcLockstep(record=True) as link:
        first = link.start()
        q = first.pos_set_rad.copy()
        v = np.array([1.0, -0.6, 0.9, 1.0, 1.2, -1.2])
        vel = np.zeros(6)
        acc = LIMITS.acceleration_radps2 * 0.5
        for _ in range(150):                                     # accelerate, then cruise
            vel = np.clip(vel + np.sign(v) * acc * CYCLE_S, -np.abs(v), np.abs(v))
            q = q + vel * CYCLE_S
            link.tick(q)
        n_moving = len(link.sim.cycle_log)
        for _ in range(10):
            link.tick_ramp()
        for _ in range(5):                                       # five missed answers
            link.tick(None)
        done, n = False, 0
        while not done and n < 2000:
            done = link.tick_ramp()
            n += 1
        assert done
        assert link.client.counters.rebases >= 2
        incs = np.array([r.increments for r in link.sim.cycle_log[n_moving - 1:]], dtype=float)
        direction = np.sign(v)
        assert (incs * direction >= 0).all(), "an axis reversed during the stop"
        speed = np.abs(incs)
        assert (np.diff(speed, axis=0) <= 1).all(), "an axis sped up during the stop"
        assert (np.abs(np.diff(incs, axis=0)) <= LIMITS.acc_max_pulses).all()


def test_states_after_a_long_silence_are_taken_at_once():
    """After > 128 missing states the sequence counter has wrapped past 'older': the first
    state after the silence is accepted (resync), not dropped as stale."""
    with YrcLockstep() as link:
        first = link.start()
        q = first.pos_set_rad.copy()
        for _ in range(10):
            link.tick(q)
        link.sim.faults.drop_next_states = 150
        link.tick(q)                                  # the state sent before the silence
        silent = 0
        while link.tick(q) is None:
            silent += 1
            assert silent < 400, "no state accepted after the silence"
        assert silent >= 149
        assert link.client.counters.resyncs == 1 and link.client.counters.stale == 0


def test_a_start_that_fails_part_way_closes_everything_and_can_be_retried():
    """A server that accepts but never answers START_RT_MODE: start() times out, leaves no
    socket behind, and a second start() is a fresh attempt (not 'already started')."""
    import dataclasses
    import threading
    from medportd.config import Config
    from medportd.devices.yrc import YrcClient

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    accepted = []
    stop = threading.Event()

    def accept():
        server.settimeout(0.1)
        while not stop.is_set():
            try:
                accepted.append(server.accept()[0])
            except OSError:
                pass

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    config = Config()
    yrc = dataclasses.replace(config.devices.yrc, host="127.0.0.1",
                              motion_port=server.getsockname()[1], reply_timeout_s=0.2,
                              connect_timeout_s=0.5)
    client = YrcClient(yrc, config.robot)
    try:
        for _ in range(2):
            with pytest.raises(DeviceError) as err:
                client.start()
            assert "already started" not in str(err.value)
            assert client._tcp is None and client._udp is None and client._status is None
    finally:
        stop.set()
        thread.join(2)
        for s in accepted:
            s.close()
        server.close()
        client.close()
    assert len(accepted) == 2


@pytest.mark.parametrize("speed_radps", [0.002, 0.01, 0.3])
def test_demo_mode_detected_within_half_a_second_even_for_slow_motion(speed_radps):
    with YrcLockstep(sim_overrides={"demo_mode": True},
                     yrc_overrides={"require_motion_possible": False}) as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        for _ in range(50):
            link.tick(q0)
        assert link.client.fault is None
        t_start = link.clock.now_ns()
        direction = np.array([1.0, 0, 0, 0, 0, 0])
        for k in range(1, 250):
            link.tick(q0 + direction * speed_radps * k * CYCLE_S)
            if link.client.fault is not None:
                break
        assert link.client.fault == YrcHealth.FEEDBACK_NOT_FOLLOWING
        assert (link.clock.now_ns() - t_start) / 1e9 <= 0.5


@pytest.mark.parametrize("speed_radps", [0.002, 0.01])
def test_slow_real_motion_is_not_mistaken_for_demo_mode(speed_radps):
    with YrcLockstep() as link:
        first = link.start()
        q0 = first.pos_set_rad.copy()
        direction = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
        for k in range(1, 750):                               # 3 s of slow motion
            link.tick(q0 + direction * speed_radps * k * CYCLE_S)
        assert link.client.fault is None
