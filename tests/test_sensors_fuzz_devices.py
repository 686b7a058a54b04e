"""Fuzz through the real devices: random and mutated datagrams / byte streams over real
sockets and a pty. Nothing raises, and every input ends up in exactly one counter."""

from __future__ import annotations

import dataclasses
import os
import random
import select
import socket
import tty

from medportd.config import ImuConfig, QtmConfig
from medportd.devices import imu_codec, qtm_codec
from medportd.devices.imu import ImuReader
from medportd.devices.qtm import QtmClient
from medportd.sim.qtm_server import QtmServer


def mutated_datagram(rng: random.Random, frame: int) -> bytes:
    good = qtm_codec.pack_data(frame * 4000, frame, [qtm_codec.pack_6d(
        [qtm_codec.Body6D((1.0, 2.0, 3.0)), None], residual=rng.random() < 0.5)])
    kind = rng.randrange(5)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 100))
    data = bytearray(good)
    if kind == 1:
        data[rng.randrange(len(data))] = rng.getrandbits(8)
    elif kind == 2:
        del data[rng.randrange(len(data)):]
    elif kind == 3:
        data += rng.randbytes(rng.randrange(1, 8))
    return bytes(data)


def test_qtm_client_counts_every_fuzzed_datagram_once():
    server = QtmServer(port=0, realtime=False, bodies=("aircraft", "wand")).start()
    client = QtmClient(dataclasses.replace(QtmConfig(), port=server.port))
    client.open()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.bind(("127.0.0.1", 0))
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.2", 0))
    rng = random.Random(7)
    target = ("127.0.0.1", client.udp_port)
    sent = 0
    try:
        for batch in range(2000):             # 100,000 datagrams
            for i in range(50):
                frame = batch * 50 + i + 1
                source = intruder if rng.random() < 0.05 else sender
                source.sendto(mutated_datagram(rng, frame), target)
                sent += 1
            client.poll()      # a mutated frame number may be accepted: QTM has no checksum
        client.poll()
        c = client.counters
        assert c.datagrams == sent
        assert c.datagrams == (c.frames + c.rejected + c.duplicates + c.late + c.backwards
                               + c.no_more_data + c.foreign)
        assert c.rejected > 0 and c.foreign > 0
        # Wild (mutated but well-formed) frame numbers and timestamps never lock the stream out.
        assert c.frames > 10_000 and c.resets > 0
        print(f"qtm device fuzz: {sent} datagrams -> {c.frames} frames, {c.rejected} rejected, "
              f"{c.foreign} foreign, {c.duplicates} duplicates, {c.late} late, "
              f"{c.backwards} backwards, {c.no_more_data} no-more-data")
    finally:
        sender.close()
        intruder.close()
        client.close()
        server.stop()


def test_imu_reader_accounts_for_every_fuzzed_byte():
    master, slave = os.openpty()
    tty.setraw(slave)
    reader = ImuReader(dataclasses.replace(ImuConfig(), port=os.ttyname(slave)))
    reader.open()
    rng = random.Random(8)
    written = 0
    seq = 0
    try:
        for _ in range(20_000):               # about 60,000 frames, mutated or not
            chunk = bytearray()
            for _ in range(rng.randrange(1, 6)):
                seq += 1
                frame = bytearray(imu_codec.pack_frame(seq, seq * 4000, (0, 0, 0), (0, 0, 9.8)))
                kind = rng.randrange(4)
                if kind == 0:
                    frame[rng.randrange(39)] ^= 1 << rng.randrange(8)
                elif kind == 1:
                    del frame[rng.randrange(39)]
                elif kind == 2:
                    frame[0:0] = rng.randbytes(rng.randrange(1, 50))
                chunk += frame
            os.write(master, chunk)
            written += len(chunk)
            select.select([reader.fileno()], [], [], 1.0)
            reader.poll()
        for _ in range(1000):                    # the last bytes may still be on their way
            if reader.counters.bytes == written:
                break
            select.select([reader.fileno()], [], [], 0.01)
            reader.poll()
        c = reader.counters
        buffered = reader._decoder.end - reader._decoder.start
        assert c.bytes == written
        assert c.frames * 39 + c.garbage_bytes + buffered == written
        assert c.samples + c.duplicates == c.frames and c.port_lost == 0
        assert c.crc_errors > 0 and c.resyncs > 0
        print(f"imu device fuzz: {written} bytes -> {c.frames} frames, {c.crc_errors} crc "
              f"errors, {c.resyncs} resyncs, {c.garbage_bytes} garbage bytes")
    finally:
        reader.close()
        os.close(master)
        os.close(slave)
