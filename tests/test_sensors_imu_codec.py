"""IMU modem frame format: exact bytes, resynchronisation, fuzz with full byte accounting."""

from __future__ import annotations

import random
import struct

from hypothesis import given, settings, strategies as st

from medportd.devices import imu_codec as codec


def decode_all(decoder, data: bytes) -> list:
    out = []
    pos = 0
    while pos < len(data):
        pos += decoder.feed(data[pos:])
        while (fields := decoder.next()) is not None:
            out.append(fields)
    return out


def test_frame_bytes_are_exactly_as_documented():
    frame = codec.pack_frame(0x01020304, 0xA0B0C0D0, (1.0, -2.0, 0.5), (0.0, 0.25, 9.80665), 0x05)
    assert len(frame) == codec.FRAME_BYTES == 39
    assert frame[:4] == bytes((0xA5, 0x5A, 34, 1))
    assert frame[4:8] == bytes((4, 3, 2, 1)) and frame[8:12] == bytes((0xD0, 0xC0, 0xB0, 0xA0))
    assert struct.unpack("<6f", frame[12:36]) == (1.0, -2.0, 0.5, 0.0, 0.25,
                                                  struct.unpack("<f", struct.pack("<f", 9.80665))[0])
    assert frame[36] == 0x05
    assert struct.unpack("<H", frame[37:39])[0] == codec.crc16(frame[2:37])


def test_crc_is_crc16_ccitt_false():
    assert codec.crc16(b"123456789") == 0x29B1


def test_seq_and_timestamp_wrap_modulo_2_32():
    frame = codec.pack_frame(2**32 + 5, 2**32 + 7, (0, 0, 0), (0, 0, 0))
    (_, seq, timestamp, *_), = decode_all(codec.FrameDecoder(), frame)
    assert (seq, timestamp) == (5, 7)


def frames(n, start=0):
    return [codec.pack_frame(start + i, 4000 * (start + i), (0.01 * i, 0.0, -0.01),
                             (0.0, 0.1, 9.81), i % 3) for i in range(n)]


def test_a_lost_byte_costs_exactly_the_damaged_frame():
    stream = frames(5)
    for lost in range(39):
        damaged = stream[0] + stream[1] + stream[2][:lost] + stream[2][lost + 1:] + stream[3] + \
            stream[4]
        decoder = codec.FrameDecoder()
        assert [f[1] for f in decode_all(decoder, damaged)] == [0, 1, 3, 4], lost


def test_a_flipped_bit_costs_exactly_the_damaged_frame():
    stream = frames(3)
    for position in range(39):
        for bit in (0, 7):
            damaged = bytearray(b"".join(stream))
            damaged[39 + position] ^= 1 << bit
            decoder = codec.FrameDecoder()
            assert [f[1] for f in decode_all(decoder, bytes(damaged))] == [0, 2]


@settings(derandomize=True, deadline=None, max_examples=400, database=None)
@given(garbage=st.binary(min_size=1, max_size=200), sync_bait=st.booleans(),
       chunk=st.integers(1, 64))
def test_after_garbage_the_next_intact_frame_is_decoded(garbage, sync_bait, chunk):
    if sync_bait:   # garbage that ends in what looks like the start of a frame
        garbage += codec.SYNC + bytes((34, 1)) + garbage[:20]
    real = frames(3, start=100)
    data = garbage + b"".join(real)
    decoder = codec.FrameDecoder(256)
    got = []
    for i in range(0, len(data), chunk):
        got.extend(decode_all(decoder, data[i:i + chunk]))
    assert [f[1] for f in got[-3:]] == [100, 101, 102]     # resynchronised within one frame
    assert decoder.resyncs >= 1
    assert decoder.frames * 39 + decoder.garbage_bytes + (decoder.end - decoder.start) == len(data)


def test_100k_random_and_mutated_inputs_never_raise_and_every_byte_is_accounted_for():
    rng = random.Random(20261213)
    good = frames(64)
    decoder = codec.FrameDecoder(4096)
    total = 0
    intact = 0
    for i in range(100_000):
        if i % 3 == 0:
            data = rng.randbytes(rng.randrange(1, 80))
        else:
            frame = bytearray(rng.choice(good))
            action = rng.randrange(4)
            if action == 0:
                frame[rng.randrange(39)] ^= 1 << rng.randrange(8)
            elif action == 1:
                del frame[rng.randrange(39)]
            elif action == 2:
                frame[rng.randrange(39):rng.randrange(39)] = rng.randbytes(rng.randrange(1, 5))
            else:
                intact += 1
            data = bytes(frame)
        total += len(data)
        decode_all(decoder, data)
    buffered = decoder.end - decoder.start
    assert decoder.frames * 39 + decoder.garbage_bytes + buffered == total
    assert decoder.frames >= intact                # an intact frame survives what precedes it
    print(f"imu decoder fuzz: {total} bytes, {decoder.frames} frames ({intact} sent intact), "
          f"{decoder.crc_errors} crc errors, {decoder.resyncs} resyncs, "
          f"{decoder.garbage_bytes} garbage bytes")
