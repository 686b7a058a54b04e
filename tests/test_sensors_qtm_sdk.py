"""The official Qualisys SDK (qtm_rt) as an independent peer of the QTM simulator."""

from __future__ import annotations

import asyncio
import math
import socket
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import qtm_rt
from qtm_rt.packet import QRTComponentType

from medportd.devices import qtm_codec as codec
from medportd.sim.qtm_server import QtmFaults, QtmServer
from medportd.sim.truth import StillAircraft


def run(coroutine):
    return asyncio.run(asyncio.wait_for(coroutine, 20))


def _sent(server, frame):
    matches = [f for f in server.history if f.frame == frame]
    assert matches, f"frame {frame} not in the simulator's history"
    return matches[-1]


def _same32(received, sent):
    return all(math.isnan(r) if math.isnan(s) else r == float(np.float32(s))
               for r, s in zip(received, sent, strict=True))


def test_sdk_connects_reads_6d_parameters_and_streams_over_tcp():
    truth = StillAircraft(position_m=np.array([0.4, -0.2, 1.6]),
                          euler_rad=np.array([0.1, -0.05, 0.7]))
    with QtmServer(truth, port=0, bodies=("aircraft", "wand"), seed=3) as server:
        async def session():
            connection = await qtm_rt.connect("127.0.0.1", port=server.port, version="1.25")
            assert connection is not None
            assert (await connection.qtm_version()).startswith(b"QTM Version is")
            assert await connection.byte_order() == b"Byte order is little endian"
            assert await connection.get_state() == qtm_rt.QRTEvent.EventConnected
            xml = await connection.get_parameters(parameters=["general", "6d"])
            root = ET.fromstring(xml)
            assert root.tag == "QTM_Parameters_Ver_1.25"
            names = [e.text for e in root.findall("*/Body/Name")]
            assert float(root.find("General/Frequency").text) == 250.0
            received = []
            await connection.stream_frames(components=["6dres"], on_packet=received.append)
            while len(received) < 25:
                await asyncio.sleep(0.01)
            await connection.stream_frames_stop()
            current = await connection.get_current_frame(components=["6d"])
            connection.disconnect()
            return names, received, current

        names, received, current = run(session())
    assert names == ["aircraft", "wand"]
    aircraft = names.index("aircraft")
    frames = [p.framenumber for p in received if QRTComponentType.Component6dRes in p.components]
    assert frames == sorted(frames) and len(set(frames)) == len(frames)
    for packet in received[:25]:
        info, bodies = packet.get_6d_residual()
        assert info.body_count == 2
        sent = _sent(server, packet.framenumber)
        assert packet.timestamp == sent.timestamp_us
        position, rotation, residual = bodies[aircraft]
        body = sent.bodies[aircraft]
        assert _same32(position, body.position_mm)
        assert _same32(rotation.matrix, body.matrix_colmajor)
        assert _same32([residual.residual], [body.residual_mm])
        assert all(math.isnan(v) for v in bodies[1][0])           # "wand" is untracked
        # The values are the truth plus the paper's noise (5 mm, 5e-5 rad): within 5 sigma.
        assert np.allclose(np.array(position) / 1e3, truth.position_m, atol=0.025)
        matrix = np.array(rotation.matrix).reshape(3, 3).T          # column-major on the wire
        assert np.allclose(matrix, truth.truth(0).rotation, atol=5e-4)
    assert current.get_6d()[0].body_count == 2


def test_sdk_and_our_decoder_agree_on_streamed_packets_including_euler_and_nan():
    with QtmServer(port=0, bodies=("aircraft",), faults=QtmFaults(gaps=[(0.1, 0.2)])) as server:
        async def session():
            connection = await qtm_rt.connect("127.0.0.1", port=server.port)
            raw = []
            await connection.stream_frames(components=["6d", "6deuler", "timecode"],
                                           on_packet=raw.append)
            while len(raw) < 75:
                await asyncio.sleep(0.01)
            await connection.stream_frames_stop()
            connection.disconnect()
            return raw

        packets = run(session())
    nan_frames = 0
    for packet in packets:
        wire = codec.pack_packet(codec.PacketType.DATA, packet.data)
        ours = codec.decode_data(wire)
        assert (ours.timestamp_us, ours.frame) == (packet.timestamp, packet.framenumber)
        (position, rotation), = packet.get_6d()[1]
        assert codec.decode_data(wire).six_d[5].bodies[0] == pytest.approx(
            tuple(position) + tuple(rotation.matrix), nan_ok=True)
        (_, euler), = packet.get_6d_euler()[1]
        if math.isnan(position.x):
            nan_frames += 1
            assert all(math.isnan(a) for a in euler)
        else:
            matrix = np.array(rotation.matrix).reshape(3, 3).T
            roll, pitch, yaw = np.radians(tuple(euler))
            rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)],
                           [0, math.sin(roll), math.cos(roll)]])
            ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0],
                           [-math.sin(pitch), 0, math.cos(pitch)]])
            rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                           [0, 0, 1]])
            assert np.allclose(rx @ ry @ rz, matrix, atol=1e-5)    # Qualisys standard Euler
    assert nan_frames > 0


def test_sdk_udp_stream_request_is_served_on_udp():
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(5)
    port = receiver.getsockname()[1]
    with QtmServer(port=0) as server:
        async def session():
            connection = await qtm_rt.connect("127.0.0.1", port=server.port, timeout=0.3)
            with pytest.raises(asyncio.TimeoutError):    # the SDK waits for a frame on TCP
                await connection.stream_frames(frames=f"allframes udp:{port}",
                                               components=["6dres"], on_packet=lambda p: None)
            datagrams = [receiver.recv(2048) for _ in range(10)]
            await connection.stream_frames_stop()
            connection.disconnect()
            return datagrams

        datagrams = run(session())
    receiver.close()
    got = []
    sdk_receiver = qtm_rt.Receiver({qtm_rt.packet.QRTPacketType.PacketData: got.append})
    for datagram in datagrams:
        sdk_receiver.data_received(datagram)
    assert len(got) == 10
    assert [p.framenumber for p in got] == sorted(p.framenumber for p in got)
    assert all(p.get_6d_residual()[0].body_count == 1 for p in got)


def test_sdk_connect_fails_cleanly_when_the_version_is_refused():
    with QtmServer(port=0, max_version="1.23") as server:
        async def session():
            refused = await qtm_rt.connect("127.0.0.1", port=server.port, version="1.25")
            accepted = await qtm_rt.connect("127.0.0.1", port=server.port, version="1.23")
            accepted.disconnect()
            return refused, accepted

        refused, accepted = run(session())
    assert refused is None and accepted is not None


def test_no_more_data_resolves_the_sdk_stream_request_while_not_measuring():
    with QtmServer(port=0) as server:
        server.set_measuring(False)

        async def session():
            connection = await qtm_rt.connect("127.0.0.1", port=server.port)
            result = await connection.stream_frames(components=["6d"], on_packet=lambda p: None)
            with pytest.raises(qtm_rt.QRTCommandException):     # Error "Parse Error"
                await connection._protocol.send_command("nonsense command")
            connection.disconnect()
            return result

        assert run(session()) == b"Ok"


def test_sdk_stream_rates_frequency_divisor_and_frequency():
    with QtmServer(port=0, frequency_hz=250.0) as server:
        async def collect(frames):
            connection = await qtm_rt.connect("127.0.0.1", port=server.port)
            received = []
            await connection.stream_frames(frames=frames, components=["6d"],
                                           on_packet=received.append)
            while len(received) < 12:
                await asyncio.sleep(0.01)
            await connection.stream_frames_stop()
            connection.disconnect()
            return [p.framenumber for p in received[:12]]

        divided = run(collect("frequencydivisor:5"))
        approximate = run(collect("frequency:100"))
    assert set(np.diff(divided)) == {5} and all(f % 5 == 0 for f in divided)
    assert set(np.diff(approximate)) == {2, 3}          # 100 of 250 Hz: uneven, as QTM does
