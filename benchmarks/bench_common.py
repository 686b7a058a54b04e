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


# ---- verdicts: computed from the figure and its aim, never written by hand

class Aim:
    """An aim for a figure: `figure OP limit` (OP one of <=, <, >=, >), optionally on |figure|.

    `met(*figures)` is true only when every figure given meets it (a NaN never does), so a row
    that prints several figures against one aim (x/y/z, median / p95) is judged on all of them.
    """

    _OPS = {"<=": lambda a, b: a <= b, "<": lambda a, b: a < b,
            ">=": lambda a, b: a >= b, ">": lambda a, b: a > b}

    def __init__(self, op: str, limit: float, unit: str = "", *, absolute: bool = False):
        if op not in self._OPS:
            raise ValueError(f"aim operator must be one of {sorted(self._OPS)}, got {op!r}")
        self.op, self.limit, self.unit, self.absolute = op, float(limit), unit, absolute

    def met(self, *figures: float) -> bool:
        if not figures:
            raise ValueError("an aim is judged on at least one figure")
        compare = self._OPS[self.op]
        return all(compare(abs(float(f)) if self.absolute else float(f), self.limit)
                   for f in figures)

    def verdict(self, *figures: float) -> str:
        return verdict_word(self.met(*figures))

    def __str__(self) -> str:
        unit = self.unit if self.unit in ("", "x", "%") else f" {self.unit}"
        return f"{'|x| ' if self.absolute else ''}{self.op} {self.limit:g}{unit}"


def verdict_word(met: bool | None) -> str:
    """'yes' / 'NO'; '-' for a figure that has no aim (None), so nothing unjudged says yes."""
    if met is None:
        return "-"
    return "yes" if met else "NO"


def figure_text(value: float, decimals: int, aim: Aim | None = None) -> str:
    """`value` with `decimals` decimals, more where fewer would print a figure that seems to
    meet (or miss) the aim while the exact one does not (100.04 against <= 100 prints 100.04,
    not 100.0). At most 6 extra decimals."""
    text = f"{value:.{decimals}f}"
    if aim is None or value != value:
        return text
    exact = aim.met(value)
    for extra in range(7):
        text = f"{value:.{decimals + extra}f}"
        if aim.met(float(text)) == exact:
            return text
    return text


def judged(value: float, aim: Aim, decimals: int = 1) -> str:
    """'54.10 (aim <= 50 us: NO)': the figure, its aim and the verdict computed from both."""
    return f"{figure_text(value, decimals, aim)} (aim {aim}: {aim.verdict(value)})"
