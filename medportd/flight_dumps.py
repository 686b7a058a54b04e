"""The flight-recorder dump manager: on abort or crash, the last seconds of the tick ring go to
a file, written in bounded chunks over the following ticks.

`FlightDumps.start(reason, now_ns)` opens a dump of the last `recorder.dump_seconds` into
`recorder.dump_dir/flight-<time>-<tick>-<reason>.bin`; `step()` (once per tick, in the write
phase) writes at most `DUMP_RECORDS_PER_TICK` records (12.6 KB of file I/O per tick at most) and
returns the path of a dump it completed (None otherwise); `finish()` completes a pending dump
at once (shutdown and crash paths, outside the tick).

Bounds (an abort storm must not fill the disk): at most one dump per `recorder.dump_seconds`
(more are counted as skipped) unless `rate_limited=False` (the crash dump); at most
`recorder.max_dumps` files are kept, the oldest removed; a dump that fails to write (a full
disk) is abandoned and counted, never a fault.
"""

from __future__ import annotations

import time
from pathlib import Path

from medportd.rt.recorder import FlightDump, Recorder

DUMP_RECORDS_PER_TICK = 25          # 12.6 KB of dump I/O per tick at most
DUMP_PATHS_IN_STATUS = 10


class FlightDumps:
    def __init__(self, config, recorder: Recorder):
        self.config = config
        self.recorder = recorder
        self.dump: FlightDump | None = None
        self.written: list[str] = []          # newest last, at most DUMP_PATHS_IN_STATUS
        self.counts = {"written": 0, "failed": 0, "skipped": 0}
        self._last_dump_ns: int | None = None

    def start(self, reason: str, now_ns: int, rate_limited: bool = True) -> None:
        """Start a dump of the last `recorder.dump_seconds` (see the module docstring)."""
        if self.dump is not None or self.recorder.written == 0:
            return
        cfg = self.config
        if (rate_limited and self._last_dump_ns is not None
                and now_ns - self._last_dump_ns < cfg.recorder.dump_seconds * 1e9):
            self.counts["skipped"] += 1
            return
        self._last_dump_ns = now_ns
        records = round(cfg.recorder.dump_seconds * cfg.loop.rate_hz)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        kind = reason.split(":")[0].strip().replace(" ", "_")
        path = (Path(cfg.recorder.dump_dir)
                / f"flight-{stamp}-{self.recorder.written}-{kind}.bin")
        try:
            self.dump = FlightDump(self.recorder, path, records)
        except OSError:
            self.dump = None   # a full disk must not take the loop down; the ring still has it
            self.counts["failed"] += 1

    def step(self) -> str | None:
        """One bounded chunk of the pending dump; the path of a dump completed now, or None."""
        if self.dump is not None and self.dump.step(DUMP_RECORDS_PER_TICK):
            return self._done()
        return None

    def finish(self) -> str | None:
        """Complete a pending dump at once (outside the tick)."""
        if self.dump is None:
            return None
        while not self.dump.step(10_000):
            pass
        return self._done()

    def _done(self) -> str | None:
        dump, self.dump = self.dump, None
        if dump.error is not None:
            self.counts["failed"] += 1
            return None
        self.counts["written"] += 1
        self.written.append(str(dump.path))
        del self.written[:-DUMP_PATHS_IN_STATUS]
        old = sorted(Path(self.config.recorder.dump_dir).glob("flight-*.bin"),
                     key=lambda p: p.stat().st_mtime)
        for stale in old[:-self.config.recorder.max_dumps]:
            try:
                stale.unlink()
            except OSError:
                pass
        return str(dump.path)
