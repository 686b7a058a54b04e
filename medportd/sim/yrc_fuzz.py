"""Fuzzing of every robot-link decoder (YRC1000 codec, the client's poll(), the gripper codec)
with random and mutated inputs. Each decoder must never raise; every input is counted as
accepted or rejected (`accepted + rejected == inputs`, `exceptions == 0`).

Used by tests/test_robotlink_fuzz.py (a smaller run) and benchmarks/robot_link_fuzz.py (the
100,000-input run, printed).
"""

from __future__ import annotations

import random
import struct

import numpy as np

from medportd.devices import gripper_codec as gcodec
from medportd.devices import yrc_codec as codec

_SPECIAL_F32 = [struct.pack("<f", v) for v in (float("nan"), float("inf"), float("-inf"),
                                                3.4e38, -0.0, 1e-45)]


def _valid_state(rng: random.Random) -> bytes:
    z = lambda: np.array([rng.uniform(-3, 3) for _ in range(6)])  # noqa: E731
    return codec.encode_state(codec.StateFields(
        rng.choice([3, 4, 10, 11]), rng.choice([0, 10, 11]), rng.randrange(256), z(), z(), z(),
        z(), z(), z(), z(), z(), np.array([rng.randrange(5) for _ in range(6)])))


def seeds(rng: random.Random) -> list[bytes]:
    return [
        _valid_state(rng),
        codec.encode_command(rng.randrange(256), 4, [rng.uniform(-3, 3) for _ in range(6)],
                             0.5, 0.05),
        codec.encode_hello(),
        codec.encode_motion_ctrl(codec.CMD_START_RT_MODE),
        codec.encode_motion_reply(rng.randrange(4)),
        codec.encode_robot_status(codec.RobotStatus(1, 0, 0, 0, 1, 0, 1, 0)),
        gcodec.encode_feedback(rng.randrange(256), rng.randrange(256), rng.randrange(16),
                               [rng.random() for _ in range(4)],
                               [rng.uniform(-1, 1) for _ in range(4)]),
        gcodec.encode_close(rng.randrange(256), rng.random()),
        gcodec.encode_open(rng.randrange(256)),
    ]


def mutate(rng: random.Random, base: bytes) -> bytes:
    op = rng.randrange(8)
    data = bytearray(base)
    if op == 0:                                       # pure random bytes, random length
        return bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 600)))
    if op == 1 and data:                              # flip some bits
        for _ in range(rng.randrange(1, 8)):
            i = rng.randrange(len(data))
            data[i] ^= 1 << rng.randrange(8)
    elif op == 2:                                     # truncate
        del data[rng.randrange(len(data) + 1):]
    elif op == 3:                                     # extend
        data += bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 64)))
    elif op == 4 and len(data) >= 4:                  # special float32 values
        for _ in range(rng.randrange(1, 4)):
            i = rng.randrange(0, len(data) - 3)
            data[i:i + 4] = rng.choice(_SPECIAL_F32)
    elif op == 5 and data:                            # extreme bytes
        for _ in range(rng.randrange(1, 6)):
            data[rng.randrange(len(data))] = rng.choice([0x00, 0xFF, 0x7F, 0x80, 0xA5, 0x5A])
    elif op == 6:                                     # splice with another seed
        other = rng.choice(seeds(rng))
        cut = rng.randrange(len(data) + 1)
        data = data[:cut] + other[rng.randrange(len(other) + 1):]
    # op 7: unchanged (valid inputs must pass)
    return bytes(data)


def _run(counts, name, fn, data):
    c = counts.setdefault(name, {"inputs": 0, "accepted": 0, "rejected": 0, "exceptions": 0})
    c["inputs"] += 1
    try:
        ok = fn(data)
    except Exception:                                 # noqa: BLE001 - what the fuzz looks for
        c["exceptions"] += 1
        return
    c["accepted" if ok else "rejected"] += 1


def fuzz_decoders(n: int, seed: int = 1) -> dict:
    """Feed n mutated inputs to every decoder; returns per-decoder counts."""
    rng = random.Random(seed)
    counts: dict = {}
    sample = codec.StateSample()
    reader = codec.SimpleMessageReader()
    parser = gcodec.FrameParser()
    base_pool = seeds(rng)

    def state(d):
        return codec.decode_state_into(memoryview(d), len(d), sample)

    def command(d):
        c = codec.decode_command(d)                   # never refuses, like the controller
        return c is not None

    def reader_feed(d):
        nonlocal reader
        reader.feed(d)
        got = False
        while (m := reader.next_message()) is not None:
            got = True
            codec.decode_motion_reply(m)
            codec.decode_robot_status(m)
        if reader.broken:
            reader = codec.SimpleMessageReader()
        return got

    def gripper(d):
        parser.feed(d)
        got = False
        while (f := parser.next_frame()) is not None:
            got = True
            gcodec.decode_feedback(f[1])
            gcodec.decode_command(*f)
        return got

    for i in range(n):
        if i % 500 == 0:
            base_pool = seeds(rng)
        data = mutate(rng, rng.choice(base_pool))
        _run(counts, "yrc_state", state, data)
        _run(counts, "yrc_command", command, data)
        _run(counts, "yrc_motion_ctrl", lambda d: codec.decode_motion_ctrl(d) is not None, data)
        _run(counts, "yrc_motion_reply", lambda d: codec.decode_motion_reply(d) is not None, data)
        _run(counts, "yrc_robot_status", lambda d: codec.decode_robot_status(d) is not None, data)
        _run(counts, "yrc_simple_message_stream", reader_feed, data)
        _run(counts, "gripper_frame_stream", gripper, data)
        _run(counts, "gripper_feedback", lambda d: gcodec.decode_feedback(d) is not None, data)
    return counts


def fuzz_client_poll(client, controller_udp, client_addr, intruder, n: int, seed: int = 1,
                     batch: int = 100) -> dict:
    """Send n mutated state datagrams to a started YrcClient: most from the controller's own
    socket, some from an intruder socket; poll after each batch. Returns sent/counted figures."""
    rng = random.Random(seed)
    c = client.counters
    before = c.as_dict()
    sent_peer = sent_other = exceptions = 0
    base = [_valid_state(rng) for _ in range(8)]
    i = 0
    while i < n:
        for _ in range(min(batch, n - i)):
            data = mutate(rng, rng.choice(base))
            if rng.random() < 0.1:
                intruder.sendto(data, client_addr)
                sent_other += 1
            else:
                controller_udp.sendto(data, client_addr)
                sent_peer += 1
            i += 1
        try:
            while client.poll() is not None:
                pass
        except Exception:                             # noqa: BLE001
            exceptions += 1
    after = c.as_dict()
    d = {k: after[k] - before[k] for k in after}
    counted_peer = d["states"] + d["bad_length"] + d["malformed"] + d["duplicate"] + d["stale"]
    return {"sent_from_controller": sent_peer, "sent_from_intruder": sent_other,
            "counted_from_controller": counted_peer, "bad_source": d["bad_source"],
            "accepted": d["states"], "bad_length": d["bad_length"],
            "malformed": d["malformed"], "duplicate": d["duplicate"], "stale": d["stale"],
            "exceptions": exceptions}
