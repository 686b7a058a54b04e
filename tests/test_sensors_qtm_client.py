"""The QTM client against the simulator (lockstep) and against hand-made datagrams."""

from __future__ import annotations

import dataclasses
import math
import select
import socket
import time

import numpy as np
import pytest

from medportd.config import QtmConfig
from medportd.devices import qtm_codec as codec
from medportd.devices.base import DeviceHealth
from medportd.devices.qtm import TCP_CHECK_AT_LATEST, TCP_CHECK_EVERY, LinkState, QtmClient
from medportd.errors import DeviceError
from medportd.frames import rotation_from_euler
from medportd.rt.clock import VirtualClock
from medportd.sim.qtm_server import QtmFaults, QtmServer
from medportd.sim.truth import StillAircraft

PERIOD_S = 1 / 250
PERIOD_NS = 4_000_000


def client_for(server, clock=None, **overrides):
    config = dataclasses.replace(QtmConfig(), host="127.0.0.1", port=server.port,
                                 reply_timeout_s=2.0, **overrides)
    client = QtmClient(config, clock=clock)
    client.open(strict=True)
    wait_for(lambda: server.streaming_count >= 1)
    return client


def wait_for(condition, tries=500):
    for _ in range(tries):
        if condition():
            return
        time.sleep(0.002)
    raise AssertionError("condition not reached")


def exact_server(truth=None, **kwargs):
    return QtmServer(truth, port=0, realtime=False, position_sigma_m=0.0,
                     rotation_sigma_rad=0.0, **kwargs).start()


@pytest.fixture
def qtm():
    """Factory: `qtm(truth=None, clock=None, client={...overrides}, exact=True,
    **server_kwargs)` starts an exact (noise-free unless exact=False) lockstep server and a streaming client on it; both are closed after the
    test, whatever it did to them (close and stop are idempotent)."""
    made = []

    def make(truth=None, clock=None, client=None, exact=True, **server_kwargs):
        server = exact_server(truth, **server_kwargs) if exact else \
            QtmServer(truth, port=0, realtime=False, **server_kwargs).start()
        made.append(server)
        device = client_for(server, clock, **(client or {}))
        made.append(device)
        return server, device

    yield make
    for thing in reversed(made):
        thing.close()


@pytest.fixture
def sender():
    """A UDP socket on 127.0.0.1 (QTM's address): hand-made datagrams pass the source check."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    yield sock
    sock.close()


def datagram(frame, timestamp_us, position_mm=(1.0, 2.0, 3.0)):
    return codec.pack_data(timestamp_us, frame, [codec.pack_6d(
        [codec.Body6D(position_mm, residual_mm=0.5)], residual=True)])


def test_lockstep_stream_returns_the_newest_pose_in_si_units_column_major(qtm):
    truth = StillAircraft(position_m=np.array([0.7, -0.3, 1.4]),
                          euler_rad=np.array([0.05, -0.02, 0.6]))
    server, client = qtm(truth)
    assert client.poll() is None
    server.step_to(5 * PERIOD_S)
    pose = client.poll()
    assert pose.frame == 5 and pose.timestamp_us == 20000 and pose.tracked
    assert np.allclose(pose.position_m, [0.7, -0.3, 1.4], atol=1e-6)
    assert np.allclose(pose.rotation, rotation_from_euler(0.05, -0.02, 0.6), atol=1e-6)
    assert 0.0 < pose.residual_mm < 5.0
    assert client.counters.frames == 5 and client.counters.drops == 0
    assert client.poll() is None
    assert client.body_index == 0 and client.frequency_hz == 250.0
    assert client.protocol_version == "1.25"


def test_pose_is_one_preallocated_object_overwritten_in_place(qtm):
    server, client = qtm()
    server.step_to(PERIOD_S)
    first = client.poll()
    position, rotation = first.position_m, first.rotation
    server.step_to(2 * PERIOD_S)
    second = client.poll()
    assert second is first and second.position_m is position and second.rotation is rotation
    assert second.frame == 2


def test_dropped_duplicated_and_reordered_datagrams_are_counted_exactly(qtm):
    faults = QtmFaults(drop_probability=0.1, duplicate_probability=0.1, reorder_probability=0.1)
    server, client = qtm(exact=False, faults=faults, seed=11)
    t = 0.0
    frames_seen = []
    for tick in range(600):
        if tick == 580:
            server.faults = QtmFaults()        # a clean tail releases any held datagram
        t += PERIOD_S
        server.step_to(t)
        pose = client.poll()
        if pose is not None:
            frames_seen.append(pose.frame)
    c = client.counters
    assert frames_seen == sorted(frames_seen) and len(set(frames_seen)) == len(frames_seen)
    assert c.datagrams == server.datagrams_sent
    assert c.duplicates == server.datagrams_duplicated > 0
    assert c.late == server.datagrams_reordered > 0
    assert c.drops == server.datagrams_dropped + server.datagrams_reordered
    assert c.frames + c.duplicates + c.late == c.datagrams
    assert c.frames + c.drops == 600


def test_frame_number_reset_to_one_is_accepted_as_a_reset(qtm):
    server, client = qtm(faults=QtmFaults(resets_at_s=[0.1]))
    frames = []
    for tick in range(1, 51):
        server.step_to(tick * PERIOD_S)
        frames.append(client.poll().frame)
    assert frames[:24] == list(range(1, 25)) and frames[24:] == list(range(1, 27))
    assert client.counters.resets == 1 and client.counters.late == 0


def test_timestamp_going_backwards_is_dropped_and_gaps_are_counted(qtm, sender):
    server, client = qtm()
    target = ("127.0.0.1", client.udp_port)
    sender.sendto(datagram(10, 1000), target)
    sender.sendto(datagram(11, 900), target)          # newer frame, older timestamp
    sender.sendto(datagram(10, 1000), target)         # duplicate
    sender.sendto(datagram(9, 960), target)           # late
    sender.sendto(datagram(13, 1100), target)
    pose = client.poll()
    c = client.counters
    assert pose.frame == 13 and pose.timestamp_us == 1100
    assert (c.frames, c.backwards, c.duplicates, c.late, c.drops) == (2, 1, 1, 1, 2)


def test_datagrams_from_a_foreign_address_never_reach_the_filter(qtm):
    server, client = qtm()
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.2", 0))                       # another host on the loopback net
    try:
        for frame in range(100, 120):
            intruder.sendto(datagram(frame, frame * 4000, (9e3, 9e3, 9e3)),
                            ("127.0.0.1", client.udp_port))
        assert client.poll() is None
        assert client.counters.foreign == 20 and client.counters.frames == 0
        server.step_to(PERIOD_S)
        intruder.sendto(datagram(500, 2_000_000, (9e3, 9e3, 9e3)), ("127.0.0.1", client.udp_port))
        pose = client.poll()
        assert pose.frame == 1 and pose.position_m[0] < 1.0
        assert client.counters.foreign == 21
    finally:
        intruder.close()


def test_detection_gap_gives_untracked_poses_with_nan(qtm):
    server, client = qtm(faults=QtmFaults(gaps=[(0.02, 0.04)]))
    tracked = []
    for tick in range(1, 15):
        server.step_to(tick * PERIOD_S)
        pose = client.poll()
        tracked.append(pose.tracked)
        if not pose.tracked:
            assert np.isnan(pose.position_m).all() and np.isnan(pose.rotation).all()
            assert math.isnan(pose.residual_mm)
    assert tracked == [True] * 4 + [False] * 5 + [True] * 5
    assert client.counters.nan_frames == 5


def test_malformed_datagrams_from_qtm_are_rejected_and_counted(qtm, sender):
    server, client = qtm()
    good = datagram(5, 20000)
    for bad in (b"", b"\x01" * 7, good[:-1], good + b"\0", codec.pack_command("hi"),
                codec.pack_data(1, 1, [codec.pack_timecode([(2, 0, 0)])])):
        sender.sendto(bad, ("127.0.0.1", client.udp_port))
    assert client.poll() is None
    assert client.counters.rejected == 6 and client.counters.last_reject == codec.Reject.NO_6D
    sender.sendto(codec.pack_no_more_data(), ("127.0.0.1", client.udp_port))
    assert client.poll() is None and client.counters.no_more_data == 1


def test_capture_restart_event_restreams_and_stop_is_reported_as_no_more_data(qtm):
    server, client = qtm()
    server.set_measuring(False)
    wait_for(lambda: client.poll() is None and client.counters.no_more_data >= 1
             and client.counters.last_event == codec.Event.CAPTURE_STOPPED)
    server.set_measuring(True)                        # event 3: the client restreams
    wait_for(lambda: client.poll() is None and client.counters.restreams == 1)
    server.step_to(PERIOD_S)
    wait_for(lambda: client.poll() is not None)
    assert client.state == LinkState.STREAMING


def test_camera_settings_change_rereads_the_body_index(qtm):
    server, client = qtm()
    server.bodies = ("wand", "aircraft")
    server.push_event(codec.Event.CAMERA_SETTINGS_CHANGED)
    wait_for(lambda: client.poll() is None and client.maintain(client.clock.now_ns()) is None
             and client.body_index == 1 and client.state == LinkState.STREAMING)
    assert client.counters.reconnects == 0


def test_qtm_shutting_down_is_reported_and_maintain_brings_the_link_back_step_by_step(qtm):
    clock = VirtualClock(1_000_000_000)
    server, client = qtm(clock=clock)
    server.step_to(PERIOD_S)
    assert client.poll().frame == 1
    server.shut_down_qtm()
    wait_for(lambda: client.poll() is None and client.state == LinkState.DOWN)
    assert client.counters.qtm_shutdowns == 1 and client.counters.link_losses == 1
    assert client.health() == DeviceHealth.DOWN and "lost" in client.last_error
    states = set()
    for _ in range(3):                               # not before reconnect_interval_s
        clock.advance_by(PERIOD_NS)
        client.poll()
        client.maintain(clock.now_ns())
        states.add(client.state)
    assert states == {LinkState.DOWN}
    clock.advance_by(int(client.config.reconnect_interval_s * 1e9))
    for _ in range(20):
        client.poll()                                # poll() alone never reconnects
    assert client.state == LinkState.DOWN

    def streaming():
        client.maintain(clock.now_ns())
        states.add(client.state)
        return client.state == LinkState.STREAMING
    wait_for(streaming)
    assert {LinkState.CONNECTING, LinkState.NEGOTIATING} & states
    assert client.counters.reconnects == 1
    wait_for(lambda: server.streaming_count == 1)
    server.step_to(2 * PERIOD_S)
    assert client.poll().frame == 2 and client.health() == DeviceHealth.OK


def test_a_silent_peer_times_out_on_the_tick_clock_not_by_waiting(qtm):
    clock = VirtualClock(1_000_000_000)
    server, client = qtm(clock=clock)
    port = server.port
    server.close()                                       # the connection drops
    silent = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    silent.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    silent.bind(("127.0.0.1", port))
    silent.listen(4)                                     # accepts in the kernel, never answers
    try:
        wait_for(lambda: client.poll() is None and client.state == LinkState.DOWN)
        clock.advance_by(int(client.config.reconnect_interval_s * 1e9))
        wait_for(lambda: client.maintain(clock.now_ns()) is None
                 and client.state == LinkState.NEGOTIATING)
        for _ in range(50):
            clock.advance_by(PERIOD_NS)
            client.poll()
            client.maintain(clock.now_ns())
        assert client.state == LinkState.NEGOTIATING     # 0.2 s of ticks < reply_timeout_s
        clock.advance_by(int(client.config.reply_timeout_s * 1e9))
        client.maintain(clock.now_ns())
        assert client.state == LinkState.DOWN and client.counters.connect_failures == 1
        assert "did not answer 'version'" in client.last_error
        assert "devices.qtm.reply_timeout_s" in client.last_error
    finally:
        silent.close()


def test_version_negotiation_steps_down_from_1_25(qtm):
    _, client = qtm(exact=False, max_version="1.23")
    assert client.protocol_version == "1.23"


def test_unknown_body_is_a_setup_error_naming_the_key():
    server = exact_server()
    try:
        config = dataclasses.replace(QtmConfig(), port=server.port, body="drone")
        for strict in (False, True):             # a retry cannot fix it: open() raises
            client = QtmClient(config)
            with pytest.raises(DeviceError, match=r"no 6D body 'drone' \(bodies: aircraft\); "
                                                  r"set devices.qtm.body"):
                client.open(strict=strict)
            assert client.health() == DeviceHealth.CLOSED
    finally:
        server.close()


def test_connection_refused_is_a_setup_error_with_strict():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    client = QtmClient(dataclasses.replace(QtmConfig(), port=port))
    with pytest.raises(DeviceError, match="cannot connect to QTM"):
        client.open(strict=True)
    assert client.state == LinkState.CLOSED and client.fileno() == -1


def test_axes_from_config_map_a_y_up_qtm_and_a_rotated_body_definition(qtm):
    qtm_rotation = rotation_from_euler(0.1, 0.2, 0.3)
    truth = StillAircraft(position_m=np.array([0.1, 0.2, 0.3]), euler_rad=np.array([0.1, 0.2, 0.3]))
    server, client = qtm(truth, client=dict(world_axes=("+x", "-z", "+y"), body_axes=("-x", "-y", "+z")))
    server.step_to(PERIOD_S)
    pose = client.poll()
    world = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    body = np.diag([-1.0, -1.0, 1.0])
    assert np.allclose(pose.position_m, [0.1, -0.3, 0.2], atol=1e-6)
    assert np.allclose(pose.rotation, world @ qtm_rotation @ body.T, atol=1e-6)
    assert np.allclose(pose.rotation @ pose.rotation.T, np.eye(3), atol=1e-6)


def test_close_is_idempotent_and_poll_after_close_returns_none(qtm):
    server, client = qtm()
    client.close()
    client.close()
    assert client.poll() is None and client.state == LinkState.CLOSED
    server.close()
    server.close()


def test_one_wild_timestamp_cannot_lock_the_stream_out(qtm, sender):
    server, client = qtm()
    target = ("127.0.0.1", client.udp_port)
    sender.sendto(datagram(10, 4000), target)
    sender.sendto(datagram(11, 2**50), target)        # a wild timestamp, accepted
    assert client.poll().frame == 11
    frames = []
    for frame in range(12, 42):
        sender.sendto(datagram(frame, frame * 4000), target)
        pose = client.poll()
        frames.append(pose.frame if pose is not None else None)
    from medportd.devices.qtm import RESYNC_AFTER_DROPPED
    assert frames[:RESYNC_AFTER_DROPPED] == [None] * RESYNC_AFTER_DROPPED
    assert frames[RESYNC_AFTER_DROPPED:] == list(range(12 + RESYNC_AFTER_DROPPED, 42))
    assert client.counters.backwards == RESYNC_AFTER_DROPPED and client.counters.resets == 1


def test_qtm_absent_at_open_is_down_and_maintain_connects_when_it_appears():
    clock = VirtualClock(1_000_000_000)
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    client = QtmClient(dataclasses.replace(QtmConfig(), port=port), clock=clock)
    client.open()
    assert client.state == LinkState.DOWN and client.health() == DeviceHealth.DOWN
    assert "cannot connect to QTM" in client.last_error
    server = QtmServer(port=port, realtime=False, position_sigma_m=0.0).start()
    try:
        clock.advance_by(int(client.config.reconnect_interval_s * 1e9))
        wait_for(lambda: client.maintain(clock.now_ns()) is None
                 and client.state == LinkState.STREAMING)
        wait_for(lambda: server.streaming_count == 1)
        server.step_to(PERIOD_S)
        assert client.poll().frame == 1 and client.counters.reconnects == 1
    finally:
        client.close()
        server.close()


def test_a_body_count_other_than_the_parameters_is_rejected(qtm):
    server, client = qtm()
    # QTM drops a (disabled) body from the data without new parameters: the index would
    # now point at another body, so such frames are refused.
    server.inject_datagram(codec.pack_data(4000, 1, [codec.pack_6d(
        [codec.Body6D((1, 2, 3)), codec.Body6D((4, 5, 6))], residual=True)]))
    assert client.poll() is None
    assert client.counters.last_reject == codec.Reject.BODY_COUNT_CHANGED
    server.step_to(PERIOD_S)
    assert client.poll().frame == 1


def test_tcp_events_are_seen_at_the_latest_after_tcp_check_at_latest_polls_of_poses(qtm):
    """A stream that never pauses: every poll returns a pose, and the event on TCP is still
    seen, not before TCP_CHECK_EVERY polls and at the latest after TCP_CHECK_AT_LATEST."""
    server, client = qtm()
    server.step_to(PERIOD_S)
    select.select([client.fileno()], [], [], 2.0)
    assert client.poll() is not None
    events = client.counters.events
    server.push_event(codec.Event.CAMERA_SETTINGS_CHANGED)
    wait_for(lambda: select.select([client._tcp], [], [], 0)[0])   # the event has arrived
    polls = 0
    while client.counters.events == events:
        assert polls <= TCP_CHECK_AT_LATEST
        polls += 1
        server.step_to((polls + 1) * PERIOD_S)
        select.select([client.fileno()], [], [], 2.0)
        assert client.poll() is not None        # a pose in every poll
    assert TCP_CHECK_EVERY < polls <= TCP_CHECK_AT_LATEST
    assert client.counters.last_event == codec.Event.CAMERA_SETTINGS_CHANGED


def test_tcp_events_are_seen_within_tcp_check_every_polls_without_a_pose(qtm):
    server, client = qtm()
    events = client.counters.events
    server.push_event(codec.Event.CAMERA_SETTINGS_CHANGED)
    wait_for(lambda: select.select([client._tcp], [], [], 0)[0])
    for _ in range(TCP_CHECK_EVERY):
        assert client.poll() is None
    assert client.counters.events == events + 1


# ---- every component layout the protocol allows, through poll() -------------------------------

ROLL, PITCH, YAW = 10.0, -20.0, 30.0            # degrees, QTM's default "Qualisys standard"
BODY_MM = (120.0, -340.0, 1500.0)


def _qualisys_standard(roll_deg, pitch_deg, yaw_deg):
    """R = Rx(roll) Ry(pitch) Rz(yaw), built independently of the codec."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rx @ ry @ rz


ROTATION = _qualisys_standard(ROLL, PITCH, YAW)
OTHER_MM = (9e3, 9e3, 9e3)                       # the other body: never what we read


def _six_d(kind, residual_mm=0.75):
    """A 6DOF component of kind 5/6/11/12 with two bodies: ("wand", "aircraft")."""
    if kind in (5, 11):
        ours = codec.Body6D(BODY_MM, codec.matrix_to_wire(ROTATION), residual_mm)
        other = codec.Body6D(OTHER_MM)
        return codec.pack_6d([other, ours], residual=kind == 11)
    ours = codec.BodyEuler(BODY_MM, (ROLL, PITCH, YAW), residual_mm)
    return codec.pack_6d_euler([codec.BodyEuler(OTHER_MM), ours], residual=kind == 12)


TIMECODE = codec.pack_timecode([(2, 12, 34567)])
MARKERS_3D = codec.pack_component(codec.ComponentType.C3D, bytes(8 + 12 * 2))
UNKNOWN = codec.pack_component(99, b"future component")
SKELETON = codec.pack_component(codec.ComponentType.SKELETON, (0).to_bytes(4, "little"))

LAYOUTS = {
    "alone": lambda six: [six],
    "timecode-before": lambda six: [TIMECODE, six],
    "timecode-after": lambda six: [six, TIMECODE],
    "3d-timecode-before-skeleton-after": lambda six: [MARKERS_3D, TIMECODE, six, SKELETON],
    "unknown-type-before": lambda six: [UNKNOWN, six],
}
KINDS = {"6d": 5, "6dres": 11, "6deuler": 6, "6deulerres": 12}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_every_component_layout_gives_a_pose_with_frame_and_timestamp(qtm, sender, kind, layout):
    _, client = qtm(bodies=("wand", "aircraft"))
    assert client.body_index == 1
    target = ("127.0.0.1", client.udp_port)
    for frame in (7, 8):
        components = LAYOUTS[layout](_six_d(KINDS[kind]))
        sender.sendto(codec.pack_data(frame * 4000, frame, components), target)
    pose = client.poll()
    assert pose is not None, codec.Reject(client.counters.last_reject).name
    assert pose.frame == 8 and pose.timestamp_us == 32000 and pose.tracked
    assert client.counters.frames == 2 and client.counters.drops == 0
    np.testing.assert_allclose(pose.position_m, np.array(BODY_MM) / 1000, atol=1e-6)
    np.testing.assert_allclose(pose.rotation, ROTATION, atol=1e-6)
    if KINDS[kind] in (11, 12):
        assert pose.residual_mm == pytest.approx(0.75)
    else:
        assert math.isnan(pose.residual_mm)


@pytest.mark.parametrize("components,kind", [
    ([5, 11], 11), ([11, 5], 11), ([6, 5], 5), ([12, 6], 12), ([6, 12, 11, 5], 11),
])
def test_several_6dof_components_take_the_matrix_with_residual_first(qtm, sender, components,
                                                                       kind):
    _, client = qtm(bodies=("wand", "aircraft"))
    parts = [_six_d(k, residual_mm=float(k)) for k in components]
    sender.sendto(codec.pack_data(4000, 1, parts), ("127.0.0.1", client.udp_port))
    pose = client.poll()
    assert pose.frame == 1 and pose.timestamp_us == 4000
    np.testing.assert_allclose(pose.rotation, ROTATION, atol=1e-6)
    assert (math.isnan(pose.residual_mm) if kind in (5, 6) else pose.residual_mm == kind)


def test_untracked_body_in_an_euler_component_is_nan(qtm, sender):
    _, client = qtm(bodies=("wand", "aircraft"))
    component = codec.pack_6d_euler([codec.BodyEuler(OTHER_MM), None], residual=True)
    sender.sendto(codec.pack_data(4000, 1, [TIMECODE, component]), ("127.0.0.1", client.udp_port))
    pose = client.poll()
    assert pose.frame == 1 and not pose.tracked
    assert np.isnan(pose.position_m).all() and np.isnan(pose.rotation).all()


def test_a_timecode_first_in_every_7th_frame_loses_no_frame_number_or_timestamp(qtm, sender):
    """The independent server of issue 9 §2: 28 of 200 poses had neither."""
    _, client = qtm()
    target = ("127.0.0.1", client.udp_port)
    seen = []
    for frame in range(1, 201):
        six = codec.pack_6d([codec.Body6D(BODY_MM, residual_mm=0.5)], residual=True)
        components = [TIMECODE, six] if frame % 7 == 0 else [six]
        sender.sendto(codec.pack_data(frame * 4000, frame, components), target)
        pose = client.poll()
        seen.append((pose.frame, pose.timestamp_us))
    assert seen == [(frame, frame * 4000) for frame in range(1, 201)]
    assert client.counters.frames == 200 and client.counters.rejected == 0


def test_every_accepted_untracked_frame_is_counted_even_when_superseded(qtm, sender):
    _, client = qtm()
    target = ("127.0.0.1", client.udp_port)
    for frame in (1, 2, 3):                         # three untracked frames, one poll
        sender.sendto(codec.pack_data(frame * 4000, frame, [codec.pack_6d([None], residual=True)]),
                      target)
    pose = client.poll()
    assert pose.frame == 3 and not pose.tracked
    assert client.counters.frames == client.counters.nan_frames == 3
