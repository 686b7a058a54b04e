"""When was a sensor sample captured, in host time? The age of each QTM and IMU sample at the tick.

Each sample carries the sensor's own capture timestamp (QTM: microseconds of QTM's clock since
its measurement started; IMU: microseconds of the aircraft's clock, unwrapped by the reader) and
the host time it was read (`rx_ns`, the daemon's clock). The two clocks share no epoch and may
run at slightly different rates, so neither the offset between them nor the one-way transport
latency can be measured from the samples alone. What can be measured:

    d = rx - timestamp = (clock offset) + (transport latency) + (queueing: waiting in a socket or
                                                                 pty for the tick that reads it)

Its minimum over a window, d_min, is the offset plus the *shortest* latency plus the shortest
wait of that window. The latency's shortest value cannot be told apart from the clock offset
without a shared clock; it is configured instead (`devices.qtm.latency_s`,
`devices.imu.latency_s`: the capture-to-read latency measured at commissioning, e.g. with a
flashing LED seen by the cameras and wired to the host, or the vendor's figure: Qualisys < 6 ms
at 160 Hz, 6-7 ms measured at 200 Hz; the paper's IMU modem < 4 ms). Then

    capture (host) = timestamp + d_min - latency_s,     age = now - capture.

A sample that waited longer than the fastest one of the window (jitter, a stalled port, the
wait for the tick) shows exactly that much more age. What stays invisible is a wait that every
sample of the window shares: when the sensor rate is locked to the tick (lockstep simulation,
250 Hz on both sides), the fixed wait between a datagram's arrival and the tick that reads it
(< 1 tick) is absorbed into d_min; commission `latency_s` as the capture-to-*read* latency (the
shortest seen by the daemon) and it is included.

The window minimum is kept in two blocks of window_s / 2 (the minimum of the current and the
previous block: O(1), no allocation, a window between window_s / 2 and window_s long), so the
offset follows clock drift within a window (20 ppm over 2 s: 40 us). A clock jump is handled
both ways: a sample whose d is lower than the minimum (the sensor clock jumped forward) takes
over at once; one whose d exceeds the minimum by more than `reset_s` (the clock jumped back or
restarted: QTM's frame-number reset, an aircraft reboot) restarts the estimate from it, and the
next faster sample corrects it (a stall longer than `reset_s` does that too, harmlessly).

Use, in the tick (`engineer station`):

    qtm_age = SampleAge(config.devices.qtm.latency_s)
    ...
    pose = qtm.poll()
    if pose is not None:
        age_s = qtm_age.age_s(pose.timestamp_us, pose.rx_ns, now_ns)
        filt.tick(now_s, qtm=(pose.position_m, pose.rotation), qtm_age_s=age_s, ...)

Times are integer nanoseconds (host) and integer microseconds (sensor); nothing allocates and
nothing raises in `age_s`.
"""

from __future__ import annotations

DEFAULT_WINDOW_S = 2.0
DEFAULT_RESET_S = 0.25


class SampleAge:
    """Capture time and age of one sensor's samples in host time (module docstring).

    `latency_s`: the configured shortest capture-to-read latency [s]; `window_s`: how far back
    the minimum of rx - timestamp reaches [s]; `reset_s`: a sample this much slower than that
    minimum restarts the estimate [s]."""

    def __init__(self, latency_s: float, window_s: float = DEFAULT_WINDOW_S,
                 reset_s: float = DEFAULT_RESET_S):
        if not (latency_s >= 0.0 and window_s > 0.0 and reset_s > 0.0):
            raise ValueError("latency_s must be >= 0, window_s and reset_s > 0")
        self.latency_ns = int(round(latency_s * 1e9))
        self._block_ns = int(round(window_s * 1e9 / 2))
        self._reset_ns = int(round(reset_s * 1e9))
        self.samples = 0          # samples seen
        self.restarts = 0         # estimate restarts (clock jumps back, long stalls)
        self.reset()

    def reset(self) -> None:
        """Forget the offset (the sensor's clock restarted and the caller knows it)."""
        self._current_min = None
        self._previous_min = None
        self._block_start_ns = 0
        self.capture_ns = 0       # capture time of the last sample (host clock) [ns]

    @property
    def offset_ns(self) -> int | None:
        """min(rx - timestamp) over the window [ns] (None before the first sample)."""
        if self._current_min is None:
            return None
        if self._previous_min is None or self._current_min < self._previous_min:
            return self._current_min
        return self._previous_min

    def capture_time_ns(self, timestamp_us: int, rx_ns: int) -> int:
        """The capture time of one sample in host time [ns]; feeds the estimate."""
        self.samples += 1
        d = rx_ns - timestamp_us * 1000
        current = self._current_min
        if current is None:
            self._start(d, rx_ns)
        else:
            best = self.offset_ns
            if d > best + self._reset_ns:
                self.restarts += 1
                self._start(d, rx_ns)
            elif rx_ns - self._block_start_ns >= self._block_ns:
                self._previous_min = current
                self._current_min = d
                self._block_start_ns = rx_ns
            elif d < current:
                self._current_min = d
        self.capture_ns = timestamp_us * 1000 + self.offset_ns - self.latency_ns
        return self.capture_ns

    def age_s(self, timestamp_us: int, rx_ns: int, now_ns: int) -> float:
        """The age [s] at host time `now_ns` of a sample stamped `timestamp_us` by the sensor and
        read at `rx_ns` (>= 0; feeds the estimate)."""
        age_ns = now_ns - self.capture_time_ns(timestamp_us, rx_ns)
        return age_ns * 1e-9 if age_ns > 0 else 0.0

    def _start(self, d: int, rx_ns: int) -> None:
        self._current_min = d
        self._previous_min = None
        self._block_start_ns = rx_ns

