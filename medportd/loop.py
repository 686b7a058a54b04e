"""The tick: read -> update -> write, on absolute deadlines, one exception wall per tick.

`TickLoop` owns time. Each tick it waits until the deadline (or until one of the handler's
device descriptors becomes readable: the robot link's state packet paces the loop when it runs,
DESIGN.md §5), then calls the handler's `read`, `update` and `write`, timing each phase into
the recorder's scratch record, and commits the record.

Scheduling policy (ros2_control's periodic policy, plus the blocking-read policy for a pacing
device):
- Deadlines advance by whole periods on a fixed grid (`deadline += period`), never
  `now + period`.
- A tick woken early by a device re-anchors the grid on the device: the next deadline is the
  wake time plus one period plus `device_slack_ns`, so the next packet, due one period later, is
  waited for with some slack; when it does not come, the local clock ticks, the handler sees
  `woken_by_device == False`, and the miss is counted in `device_misses`. Descriptors are not
  looked at before half a period after the last device wake, so a flooding device cannot spin
  the loop.
- Overrun: if a tick ends after the next deadline, the missed periods are counted and skipped
  whole: no burst of catch-up ticks.

The handler is any object with `wake_fds() -> tuple[int, ...]`, `read(loop)`, `update(loop)`,
`write(loop)` and `on_fault(loop, exc)`, and optionally `after_tick(loop)`: called after the
three timed phases, inside the period (its time counts toward an overrun, not toward the phase
timings), behind the same wall; for work that belongs to no phase (device reconnection,
formatting the operator log on the rare ticks that have something to say). An exception from any phase is caught once, at the
wall in `_tick`; it is counted, passed to `on_fault` (the abort path), and the loop goes on.
Stages must not sleep or block. `request_stop()` (e.g. from a signal handler) only sets a flag;
the loop stops at the next tick boundary.
"""

from __future__ import annotations

import gc

from medportd.rt.recorder import Field, Recorder


class TickLoop:
    def __init__(self, clock, period_ns: int, handler, recorder: Recorder | None = None,
                 device_slack_ns: int | None = None):
        self.clock = clock
        self.period_ns = int(period_ns)
        self.handler = handler
        self.recorder = recorder
        self.device_slack_ns = (self.period_ns // 4 if device_slack_ns is None
                                else int(device_slack_ns))
        # Tick state, read by the handler (no per-tick objects are passed around).
        self.tick = -1
        self.scheduled_ns = 0
        self.wake_ns = 0
        self.woken_by_device = False
        self.overruns = 0
        self.late_streak = 0          # consecutive ticks that overran
        self.device_misses = 0       # ticks with device descriptors that the deadline woke
        self.faults = 0
        self.last_fault: BaseException | None = None
        self.gc_collections = 0
        self.start_ns = 0
        self._next_deadline_ns = 0
        self._stop = False
        self._gc_callback = self._count_collection
        self._after_tick = getattr(handler, "after_tick", None)

    # ---- control -------------------------------------------------------------------------

    def request_stop(self) -> None:
        self._stop = True

    @property
    def stop_requested(self) -> bool:
        return self._stop

    def _count_collection(self, phase, info) -> None:
        if phase == "start":
            self.gc_collections += 1

    # ---- running -------------------------------------------------------------------------

    def start(self) -> None:
        """Anchor the deadline grid one period from now and start counting collections."""
        self.start_ns = self.clock.now_ns()
        self._next_deadline_ns = self.start_ns + self.period_ns
        if self.recorder is not None:
            self.recorder.set_start(self.start_ns)
        if self._gc_callback not in gc.callbacks:
            gc.callbacks.append(self._gc_callback)

    def finish(self) -> None:
        if self._gc_callback in gc.callbacks:
            gc.callbacks.remove(self._gc_callback)

    def run(self, max_ticks: int | None = None, until_ns: int | None = None) -> int:
        """Tick until stopped, `max_ticks` ticks have run, or the deadline passes `until_ns`.
        Returns the number of ticks run."""
        self.start()
        ran = 0
        try:
            while not self._stop:
                if max_ticks is not None and ran >= max_ticks:
                    break
                if until_ns is not None and self._next_deadline_ns > until_ns:
                    break
                self.step()
                ran += 1
        finally:
            self.finish()
        return ran

    def step(self) -> None:
        """Wait for the next deadline (or a device) and run one tick."""
        clock = self.clock
        scheduled = self._next_deadline_ns
        fds = self.handler.wake_fds()
        earliest = self.wake_ns + self.period_ns // 2 if self.woken_by_device else 0
        woken = clock.wait_readable(fds, scheduled, earliest)
        wake = clock.now_ns()
        if fds and not woken:
            self.device_misses += 1
        self.tick += 1
        self.scheduled_ns = scheduled
        self.wake_ns = wake
        self.woken_by_device = woken
        self._tick(wake)
        if self._after_tick is not None:
            self._after(wake)
        end = clock.now_ns()
        if woken:
            next_deadline = wake + self.period_ns + self.device_slack_ns
        else:
            next_deadline = scheduled + self.period_ns
        if end >= next_deadline:
            missed = (end - next_deadline) // self.period_ns + 1
            next_deadline += missed * self.period_ns
            self.overruns += missed
            self.late_streak += 1
        else:
            self.late_streak = 0
        self._next_deadline_ns = next_deadline
        recorder = self.recorder
        if recorder is not None:
            recorder.scratch_i[Field.overruns] = self.overruns
            recorder.commit()

    def _after(self, wake: int) -> None:
        try:
            self._after_tick(self)
        except Exception as exc:     # the same wall
            self.faults += 1
            self.last_fault = exc
            try:
                self.handler.on_fault(self, exc)
            except Exception as second:
                self.last_fault = second

    def _tick(self, wake: int) -> None:
        """The phases behind the wall; timings into the scratch record (committed by step)."""
        clock = self.clock
        handler = self.handler
        recorder = self.recorder
        if recorder is not None:
            recorder.clear_scratch()
        t0 = wake
        t1 = t2 = t3 = t0
        try:
            handler.read(self)
            t1 = clock.now_ns()
            handler.update(self)
            t2 = clock.now_ns()
            handler.write(self)
            t3 = clock.now_ns()
        except Exception as exc:     # the one wall: anything unexpected becomes the abort path
            self.faults += 1
            self.last_fault = exc
            try:
                handler.on_fault(self, exc)
            except Exception as second:
                self.last_fault = second
            now = clock.now_ns()
            t1 = max(t1, t0)
            t2 = max(t2, t1)
            t3 = max(now, t2)
        if recorder is not None:
            scratch = recorder.scratch_i
            scratch[Field.tick] = self.tick
            scratch[Field.scheduled_ns] = self.scheduled_ns
            scratch[Field.wake_ns] = wake
            scratch[Field.read_ns] = t1 - t0
            scratch[Field.update_ns] = t2 - t1
            scratch[Field.write_ns] = t3 - t2
            scratch[Field.woken_by] = 1 if self.woken_by_device else 0
            scratch[Field.faults] = self.faults
            scratch[Field.gc_collections] = self.gc_collections
