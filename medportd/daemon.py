"""Start-up, lifecycle and shutdown of the daemon (`medportd` with no subcommand)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-rt", action="store_true",
                        help="development only: skip SCHED_FIFO, mlockall and affinity (logged)")
    parser.add_argument("--no-devices", action="store_true",
                        help="run the bare loop with no device opened (host qualification)")
    parser.add_argument("--seconds", type=float, default=None, metavar="N",
                        help="stop after N seconds (default: run until SIGTERM/SIGINT)")


def run(args, config) -> int:
    raise NotImplementedError("the daemon lifecycle lands with the foundation issue")
