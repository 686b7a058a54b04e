"""`medportd qtm-dump`: connect to QTM like the daemon does, stream 6D-residual over UDP and
print each decoded pose (commissioning tool; the black-box handle for tests).

Output (`--json`): one object per pose, then `{"summary": {...}}` (README, section Sensors).
Exit status: 0 after --frames poses, 1 if no pose came for --timeout seconds, 2 on a set-up
error (cannot connect, unknown body, ...). A link lost while it runs is said on stderr
(`qtm-dump: link lost: ...`, `qtm-dump: link back`); the client reconnects on its own.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

from medportd.cli.args import non_negative_int, port, port_or_zero, positive_float


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", help="QTM computer (default devices.qtm.host)")
    parser.add_argument("--port", type=port, help="QTM little-endian RT port "
                        "(default devices.qtm.port, 22223)")
    parser.add_argument("--body", help="6D body name (default devices.qtm.body)")
    parser.add_argument("--udp-port", type=port_or_zero, help="local UDP port for the stream "
                        "(default devices.qtm.udp_port; 0: any)")
    parser.add_argument("--frames", type=non_negative_int, default=10, metavar="N",
                        help="stop after N poses (0: run until interrupted; default 10)")
    parser.add_argument("--timeout", type=positive_float, default=5.0, metavar="S",
                        help="give up when no pose arrives for S seconds (default 5)")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")


def _number(value: float):
    return value if math.isfinite(value) else None


def pose_record(pose) -> dict:
    """The --json object of one pose (the README documents every field)."""
    tracked = pose.tracked
    return {
        "frame": pose.frame,
        "timestamp_us": pose.timestamp_us,
        "rx_ns": pose.rx_ns,
        "tracked": tracked,
        "position_m": [float(v) for v in pose.position_m] if tracked else None,
        "rotation": [[float(v) for v in row] for row in pose.rotation] if tracked else None,
        "residual_mm": _number(float(pose.residual_mm)),
    }


def _print_pose(pose) -> None:
    if pose.tracked:
        p = pose.position_m
        rows = "; ".join(" ".join(f"{v:+.6f}" for v in row) for row in pose.rotation)
        print(f"frame {pose.frame} t {pose.timestamp_us} us  position "
              f"{p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f} m  R [{rows}]  residual "
              f"{pose.residual_mm:.2f} mm")
    else:
        print(f"frame {pose.frame} t {pose.timestamp_us} us  untracked")


def run(args, config) -> int:
    from medportd.cli.dump import LinkWatch, print_summary, stream
    from medportd.devices.qtm import LinkState, QtmClient

    overrides = {key: value for key, value in (("host", args.host), ("port", args.port),
                                               ("body", args.body),
                                               ("udp_port", args.udp_port))
                 if value is not None}
    qtm_config = dataclasses.replace(config.devices.qtm, **overrides)
    client = QtmClient(qtm_config)
    client.open(strict=True)
    printed, status = 0, 1
    try:
        emit = (lambda pose: print(json.dumps(pose_record(pose)))) if args.json else _print_pose
        link = LinkWatch("qtm-dump", up=lambda: client.state == LinkState.STREAMING,
                         why=lambda: str(client.last_error or "") or None,
                         maintain=client.maintain)     # QTM reconnects in maintain()
        printed, status = stream(client, args.frames, args.timeout, emit, link)
    finally:
        summary = dataclasses.asdict(client.counters)
        summary.update(printed=printed, state=client.state.name, body=qtm_config.body,
                       body_index=client.body_index, frequency_hz=client.frequency_hz,
                       protocol_version=client.protocol_version, udp_port=client.udp_port,
                       timed_out=status == 1)
        client.close()
        print_summary(summary, args.json)
    return status
