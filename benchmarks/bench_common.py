"""Helpers shared by the benchmark scripts (run as `python benchmarks/NAME.py`)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """--config (default: the repository's etc/medport.yaml) and repeatable --set."""
    parser.add_argument("--config", default=str(REPO / "etc" / "medport.yaml"))
    parser.add_argument("--set", action="append", default=[], dest="overrides")


RT_HELP = ("run as the daemon does: SCHED_FIFO priority 10 on CPU 1 (needs CAP_SYS_NICE); "
           "without it other processes' time slices show up as ~4 ms outliers on a busy machine")


def realtime_like_the_daemon(priority: int = 10) -> None:
    """SCHED_FIFO on CPU 1 (CPU 0 on a one-CPU machine); says what it got."""
    try:
        os.sched_setaffinity(0, {1 if os.cpu_count() > 1 else 0})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        print(f"scheduling: SCHED_FIFO {priority}, CPU", sorted(os.sched_getaffinity(0)))
    except OSError as exc:
        print(f"scheduling: could not set SCHED_FIFO ({exc.strerror}); timing as a normal "
              "process")
