"""Every robot-link decoder survives random and mutated input, and every input is counted.
(The 100,000-input run is benchmarks/robot_link_fuzz.py; this is the same code, smaller.)"""

from __future__ import annotations

import socket

from medportd.sim.yrc_fuzz import fuzz_client_poll, fuzz_decoders
from medportd.sim.yrc_lockstep import YrcLockstep


def test_decoders_never_raise_and_count_every_input():
    counts = fuzz_decoders(10_000, seed=3)
    assert set(counts) >= {"yrc_state", "yrc_command", "yrc_motion_ctrl", "yrc_motion_reply",
                           "yrc_robot_status", "yrc_simple_message_stream",
                           "gripper_frame_stream", "gripper_feedback"}
    for name, c in counts.items():
        assert c["exceptions"] == 0, name
        assert c["accepted"] + c["rejected"] == c["inputs"] == 10_000, name
    # the mutations reach both outcomes (valid inputs pass, broken ones are refused)
    for name in ("yrc_state", "yrc_motion_reply", "gripper_frame_stream"):
        assert counts[name]["accepted"] > 100 and counts[name]["rejected"] > 100, name


def test_client_poll_drops_and_counts_every_fuzzed_datagram():
    with YrcLockstep(yrc_overrides={"stop_timeout_s": 0.05}) as link:
        link.start()
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            r = fuzz_client_poll(link.client, link.sim.udp, link.client.local_address,
                                 intruder, 5_000, seed=5)
        finally:
            intruder.close()
        assert r["exceptions"] == 0
        assert r["counted_from_controller"] == r["sent_from_controller"]
        assert r["bad_source"] == r["sent_from_intruder"] > 0
        assert r["accepted"] > 0 and r["bad_length"] > 0 and r["malformed"] > 0
