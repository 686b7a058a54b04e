"""QTM RT codec: the reference bytes, agreement with the official SDK's decoder, rejects, fuzz."""

from __future__ import annotations

import math
import random
import struct

import qtm_rt
from hypothesis import given, settings, strategies as st

from medportd.devices import qtm_codec as codec
from medportd.devices.qtm_codec import Body6D, BodyEuler, Reject


def test_worked_example_bytes_match_the_protocol_reference():
    packet = codec.pack_data(1234567, 42, [codec.pack_6d([Body6D((100.0, -50.0, 1000.0))])])
    assert packet.hex() == (
        "5800000003000000" "87d6120000000000" "2a000000" "01000000"
        "4000000005000000" "0100000000000000"
        "0000c842000048c200007a44"
        "0000803f0000000000000000" "000000000000803f00000000" "00000000000000000000803f")


def test_fixed_packets():
    assert codec.pack_event(3).hex() == "090000000600000003"
    assert codec.pack_no_more_data().hex() == "0800000004000000"
    assert codec.pack_command("Version 1.25") == bytes.fromhex("1500000001000000") + \
        b"Version 1.25\0"
    assert codec.pack_command(codec.WELCOME_TEXT)[:8].hex() == "2300000001000000"


def test_untracked_body_is_written_as_all_ones_and_decodes_as_nan():
    packet = codec.pack_data(1, 2, [codec.pack_6d([None], residual=True)])
    assert packet[-52:] == b"\xff" * 52
    reject, _, _, values = codec.decode_pose(packet, len(packet), 0)
    assert reject == Reject.OK and all(math.isnan(v) for v in values)


def test_6d_residual_is_preferred_over_6d_and_other_components_are_skipped():
    plain = codec.pack_6d([Body6D((1.0, 2.0, 3.0))])
    with_residual = codec.pack_6d([Body6D((4.0, 5.0, 6.0), residual_mm=0.25)], residual=True)
    unknown = codec.pack_component(99, b"\x01\x02\x03\x04")       # a type we (and 3.x) lack
    packet = codec.pack_data(7, 8, [plain, unknown, with_residual, codec.pack_timecode([(2, 0, 9)])])
    reject, timestamp, frame, values = codec.decode_pose(packet, len(packet), 0)
    assert (reject, timestamp, frame) == (Reject.OK, 7, 8)
    assert values[:3] == (4.0, 5.0, 6.0) and values[12] == 0.25


def test_matrix_goes_on_the_wire_column_major():
    rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]   # yaw +90 deg
    assert codec.matrix_to_wire(rotation) == (0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def test_rejects_name_the_reason():
    good = codec.pack_data(1, 1, [codec.pack_6d([Body6D((1, 2, 3))])])
    assert codec.decode_pose(good[:20], 20, 0)[0] == Reject.TOO_SHORT
    assert codec.decode_pose(good + b"\0", len(good) + 1, 0)[0] == Reject.BAD_SIZE
    assert codec.decode_pose(good[:-4], len(good) - 4, 0)[0] == Reject.BAD_SIZE
    assert codec.decode_pose(codec.pack_no_more_data(), 8, 0)[0] == Reject.NOT_DATA
    assert codec.decode_pose(codec.pack_command("x" * 20), 29, 0)[0] == Reject.NOT_DATA
    no_6d = codec.pack_data(1, 1, [codec.pack_timecode([(2, 0, 1)])])
    assert codec.decode_pose(no_6d, len(no_6d), 0)[0] == Reject.NO_6D
    assert codec.decode_pose(good, len(good), 1)[0] == Reject.NO_BODY
    lying_count = bytearray(good)
    struct.pack_into("<I", lying_count, 32, 2)         # claims 2 bodies, carries 1
    assert codec.decode_pose(lying_count, len(good), 0)[0] == Reject.BAD_BODY_COUNT
    zero_size = bytearray(good)
    struct.pack_into("<I", zero_size, 24, 0)           # a component of size 0 would loop forever
    assert codec.decode_pose(zero_size, len(good), 0)[0] == Reject.BAD_COMPONENT
    too_many = bytearray(good)
    struct.pack_into("<I", too_many, 20, 0xFFFFFFFF)   # component count beyond the bytes
    assert codec.decode_pose(too_many, len(good), 0)[0] == Reject.BAD_COMPONENT


def test_packet_stream_reassembles_split_and_joined_packets():
    packets = [codec.pack_command(codec.WELCOME_TEXT), codec.pack_event(1),
               codec.pack_xml("<a/>"), codec.pack_no_more_data()]
    wire = b"".join(packets)
    stream = codec.PacketStream()
    got = []
    for i in range(0, len(wire), 3):
        stream.feed(wire[i:i + 3])
        got.extend(packet for _, packet in stream.packets())
    assert got == packets and not stream.corrupt
    stream.feed(b"\x04\x00\x00\x00\x01\x00\x00\x00")
    assert list(stream.packets()) == [] and stream.corrupt


def test_parameters_xml_round_trip_and_body_index():
    xml = codec.build_parameters_xml("1.25", ["general", "6d"], ["wand", "aircraft"], 250.0)
    parameters = codec.parse_parameters(xml)
    assert parameters.body_names == ["wand", "aircraft"] and parameters.frequency_hz == 250.0


# ---- agreement with the SDK's decoder -------------------------------------------------------

float32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
SIX_D_KINDS = {5: 12, 11: 13, 6: 6, 12: 7}                  # component type -> floats per body
UNUSED_SDK_TYPES = [1, 2, 3, 4, 7, 8, 9, 10, 13, 14, 15, 16, 17, 18, 19]


@st.composite
def packets(draw):
    n_bodies = draw(st.integers(0, 5))
    untracked = draw(st.lists(st.booleans(), min_size=n_bodies, max_size=n_bodies))
    kinds = draw(st.lists(st.sampled_from(sorted(SIX_D_KINDS)), min_size=0, max_size=4,
                          unique=True))
    unused = draw(st.lists(st.sampled_from(UNUSED_SDK_TYPES), max_size=3, unique=True))
    parts = []
    for kind in kinds:
        n_floats = SIX_D_KINDS[kind]
        records = b""
        for hidden in untracked:
            if hidden:
                records += codec.NAN_FLOAT32 * n_floats
            else:
                records += struct.pack(f"<{n_floats}f", *draw(st.lists(
                    float32, min_size=n_floats, max_size=n_floats)))
        info = codec.SIX_D_INFO.pack(n_bodies, draw(st.integers(0, 1000)),
                                     draw(st.integers(0, 0xFFFF)))
        parts.append(codec.pack_component(kind, info + records))
    for kind in unused:
        parts.append(codec.pack_component(kind, draw(st.binary(max_size=40))))
    order = draw(st.permutations(list(range(len(parts)))))
    timestamp = draw(st.integers(-2**63, 2**63 - 1))
    frame = draw(st.integers(0, 2**32 - 1))
    return codec.pack_data(timestamp, frame, [parts[i] for i in order]), kinds, n_bodies


def _same(a, b):
    return all((math.isnan(x) and math.isnan(y)) or x == y for x, y in zip(a, b, strict=True))


def _sdk_bodies(sdk, kind):
    getter = {5: sdk.get_6d, 11: sdk.get_6d_residual, 6: sdk.get_6d_euler,
              12: sdk.get_6d_euler_residual}[kind]
    info, bodies = getter()
    flat = []
    for body in bodies:
        values = []
        for part in body:
            values.extend(part.matrix if hasattr(part, "matrix") else part)
        flat.append(tuple(values))
    return info, flat


@settings(derandomize=True, deadline=None, max_examples=1000, database=None)
@given(packets())
def test_our_decoder_and_the_sdk_decoder_agree(case):
    _check_agreement(*case)


def _random_packet(rng: random.Random):
    """The same distribution as `packets()`, drawn fast from a seeded generator."""
    n_bodies = rng.randrange(0, 6)
    untracked = [rng.random() < 0.3 for _ in range(n_bodies)]
    kinds = rng.sample(sorted(SIX_D_KINDS), rng.randrange(0, 5))
    specials = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-45, 3.4e38)
    parts = []
    for kind in kinds:
        n_floats = SIX_D_KINDS[kind]
        records = b""
        for hidden in untracked:
            if hidden:
                records += codec.NAN_FLOAT32 * n_floats
            else:
                values = [rng.choice(specials) if rng.random() < 0.05 else rng.uniform(-3e3, 3e3)
                          for _ in range(n_floats)]
                records += struct.pack(f"<{n_floats}f", *values)
        parts.append(codec.pack_component(kind, codec.SIX_D_INFO.pack(
            n_bodies, rng.randrange(0, 1001), rng.randrange(0, 0x10000)) + records))
    for kind in rng.sample(UNUSED_SDK_TYPES, rng.randrange(0, 4)):
        parts.append(codec.pack_component(kind, rng.randbytes(rng.randrange(0, 41))))
    rng.shuffle(parts)
    packet = codec.pack_data(rng.randrange(-2**63, 2**63), rng.randrange(0, 2**32), parts)
    return packet, kinds, n_bodies


def test_decoders_agree_on_5000_seeded_random_packets():
    rng = random.Random(6)
    for _ in range(5000):
        _check_agreement(*_random_packet(rng))


def _check_agreement(packet, kinds, n_bodies):
    sdk = qtm_rt.QRTPacket(packet[8:])
    ours = codec.decode_data(packet)
    assert not isinstance(ours, Reject)
    assert (ours.timestamp_us, ours.frame) == (sdk.timestamp, sdk.framenumber)
    assert sorted(ours.component_types) == sorted(c.value for c in sdk.components)
    for kind in kinds:
        info, sdk_bodies = _sdk_bodies(sdk, kind)
        component = ours.six_d[kind]
        # The SDK reads the two rates as int16; the protocol (and we) read uint16 (0xFFFF is
        # "not available" in the C++ SDK), so compare the bits.
        assert (component.body_count, component.drop_rate, component.out_of_sync_rate) == \
            (info.body_count, info.drop_rate & 0xFFFF, info.out_of_sync_rate & 0xFFFF)
        assert len(sdk_bodies) == len(component.bodies) == n_bodies
        for mine, theirs in zip(component.bodies, sdk_bodies):
            assert _same(mine, theirs)
    # The pose decoder picks 6D residual, else 6D, else 6D-Euler residual, else 6D-Euler, and
    # agrees with the SDK on each body (Euler angles as the matrix of the Qualisys standard).
    preferred = next((kind for kind in (11, 5, 12, 6) if kind in kinds), None)
    for index in range(n_bodies + 1):
        reject, timestamp, frame, values = codec.decode_pose(packet, len(packet), index)
        if preferred is None:
            assert reject == Reject.NO_6D
        elif index == n_bodies:
            assert reject == Reject.NO_BODY
        else:
            assert reject == Reject.OK and (timestamp, frame) == (sdk.timestamp, sdk.framenumber)
            expected = _sdk_bodies(sdk, preferred)[1][index]
            if preferred in (6, 12):
                expected = expected[:3] + codec.euler_to_wire(*expected[3:6]) + expected[6:]
            if preferred in (5, 6):
                expected = expected + (math.nan,)
            assert _same(values, expected)


# ---- fuzz -----------------------------------------------------------------------------------

def test_100k_random_and_mutated_datagrams_never_raise_and_are_all_classified():
    rng = random.Random(20261213)
    seeds = [codec.pack_data(rng.randrange(1 << 40), rng.randrange(1 << 32), parts) for parts in (
        [codec.pack_6d([Body6D((1, 2, 3)), None], residual=True)],
        [codec.pack_6d([Body6D((1, 2, 3))]), codec.pack_timecode([(2, 1, 2)])],
        [codec.pack_6d_euler([BodyEuler((1, 2, 3))]), codec.pack_6d([None, None, None])],
    )]
    outcomes = {reason: 0 for reason in Reject}
    for i in range(100_000):
        if i % 4 == 0:
            datagram = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 120)))
        else:
            datagram = bytearray(rng.choice(seeds))
            for _ in range(rng.randrange(1, 4)):
                action = rng.randrange(4)
                if action == 0 and datagram:
                    datagram[rng.randrange(len(datagram))] = rng.getrandbits(8)
                elif action == 1 and datagram:
                    del datagram[rng.randrange(len(datagram)):]
                elif action == 2:
                    datagram[rng.randrange(len(datagram) + 1):0] = bytes(rng.randrange(1, 9))
                elif datagram and len(datagram) >= 24:
                    offset = rng.choice((0, 4, 16, 20, 24, 28, 32))
                    struct.pack_into("<I", datagram, min(offset, len(datagram) - 4),
                                     rng.choice((0, 1, 7, 8, 0xFFFFFFFF, len(datagram))))
            datagram = bytes(datagram)
        reject, _, _, values = codec.decode_pose(datagram, len(datagram), 0)
        outcomes[reject] += 1
        assert (values is None) == (reject != Reject.OK)
        full = codec.decode_data(datagram)
        assert isinstance(full, (codec.DataFrame, Reject))
    assert sum(outcomes.values()) == 100_000
    print("qtm decoder fuzz outcomes:", {r.name: n for r, n in outcomes.items()})
    assert outcomes[Reject.OK] > 0 and sum(n for r, n in outcomes.items() if r) > 50_000
