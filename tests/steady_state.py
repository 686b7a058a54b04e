"""The steady-state harness of the allocation tests: what a tick (or a step) allocates once
warmed up, and whether the garbage collector runs.

- `frozen_gc()`: collect, freeze what exists, enable the collector (as the daemon does at start,
  `rt.scheduling`), and undo it afterwards; `collections()` counts the collections so far.
- `traced_growth(work, frames=1, leave_out=...)`: bytes still allocated after `work()` that
  were not before (snapshot difference), without tracemalloc's own bookkeeping and any
  allocation whose traceback passes through a file whose path contains one of `leave_out`;
  returns (growth, the largest few rows for the assertion message).
- `collections_and_growth(work)`: (collections, growth, top rows) of `work()` with the GC
  frozen and on: what the allocation tests of a step or a tick assert.
- `traced_peak(work)`: (growth, peak above the start) of `work()`: an array made and dropped
  every tick shows in the peak, not in the growth.
- `tracked_growth(work)`: how many more GC-tracked containers exist after `work()` than
  before (the generation-0 count, with automatic collection off meanwhile): what would bring
  on a collection, counted from zero, so the figure does not depend on how close to the
  threshold (700) a warm-up happened to leave the count.
"""

from __future__ import annotations

import contextlib
import gc
import tracemalloc
from typing import Callable, Iterable


@contextlib.contextmanager
def frozen_gc():
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.enable()
    try:
        yield
    finally:
        gc.unfreeze()
        if not was_enabled:
            gc.disable()


def collections() -> int:
    """Collections of every generation so far."""
    return sum(generation["collections"] for generation in gc.get_stats())


def traced_growth(work: Callable[[], object], *, frames: int = 1,
                  leave_out: Iterable[str] = (), collect: bool = False
                  ) -> tuple[int, list[tuple[str, int, int]]]:
    """(bytes grown, top rows) over `work()`; `collect`: empty the free lists before the
    second snapshot (they are not growth)."""
    excluded = ("tracemalloc", *leave_out)
    tracemalloc.start(frames)
    try:
        before = tracemalloc.take_snapshot()
        work()
        if collect:
            gc.collect()
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    rows = [stat for stat in after.compare_to(before, "traceback")
            if not any(part in frame.filename for frame in stat.traceback for part in excluded)]
    top = [(str(stat.traceback[-1]), stat.size_diff, stat.count_diff) for stat in rows[:6]]
    return sum(stat.size_diff for stat in rows), top


def collections_and_growth(work: Callable[[], object]) -> tuple[int, int, list]:
    """(collections, traced growth, top rows) of `work()` inside `frozen_gc()`."""
    with frozen_gc():
        before = collections()
        growth, top = traced_growth(work)
        return collections() - before, growth, top


def traced_peak(warm: Callable[[], object], work: Callable[[], object]) -> tuple[int, int]:
    """(growth, peak above the start) of `work()`, traced from after `warm()` (the first
    traced calls fill tracemalloc's own tables)."""
    tracemalloc.start()
    try:
        warm()
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        work()
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return current - base, peak - base


def tracked_growth(work: Callable[[], object]) -> int:
    """Net GC-tracked allocations of `work()` (module docstring)."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        gc.collect(0)                     # the count starts from 0
        before = gc.get_count()[0]
        work()
        return gc.get_count()[0] - before
    finally:
        if was_enabled:
            gc.enable()
