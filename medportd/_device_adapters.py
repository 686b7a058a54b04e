"""Interim: today's four device clients seen through the `devices/base.py` contract.

The station talks to its devices only through `Device` (open/close/maintain/poll/fileno/
health/health_detail/last_sample_ns/sample_age_s/counters/last_error). Engineer "devices" is
converting the clients themselves into `Device` subclasses; until that lands, these thin
wrappers adapt the current client APIs (`QtmClient.open(retry_later)`, `ImuReader.open` +
`maintain`, `YrcClient.start`, `GripperClient.start`). Delete this module (and build the
clients directly in `station.build_devices`) once the clients follow the contract.

Reconnection (all in `maintain(now_ns)`, which the station calls outside the read phase):
- QTM reconnects on its own from `poll()` (a non-blocking set-up state machine).
- IMU: `ImuReader.maintain` reopens a vanished port every `reopen_interval_s`.
- Robot: a `YrcClient` serves one start; after any interruption (link lost, RUN_OUT, a latched
  fault) the old client is closed (STOP_RT_MODE sent if the controller still listens) and a new
  one is started only `station.robot_restart_wait_s` later, so the controller has seen the old
  connection close (it serves one connection at a time and resets a second one). The restart
  itself blocks for at most the link's set-up timeouts (connect, reply, first state); the
  station commands nothing meanwhile. The reference says to restart RT mode after any
  interruption rather than resume (an interrupted set trajectory keeps integrating).
- Gripper: a port that reports errors or gives no feedback for `feedback_timeout_s` is closed
  and reopened every `station.gripper_reopen_interval_s`.
"""

from __future__ import annotations

import math

from medportd.devices.base import Device, DeviceHealth
from medportd.devices.gripper import GripperClient, GripperHealth
from medportd.devices.imu import ImuReader
from medportd.devices.qtm import LinkState, QtmClient
from medportd.devices.yrc import FAULTS, YrcClient, YrcHealth
from medportd.errors import DeviceError

_OK, _STARTING, _STALE, _DOWN, _FAULT, _CLOSED = (
    DeviceHealth.OK, DeviceHealth.STARTING, DeviceHealth.STALE, DeviceHealth.DOWN,
    DeviceHealth.FAULT, DeviceHealth.CLOSED)


class QtmDevice(Device):
    """QTM RT stream. A sample is a tracked pose; an untracked frame is counted as a frame but
    is not a sample. "QTM not measuring": No-More-Data packets, or frames arriving below
    `min_rate_hz` (measured over the last `rate_window_s`)."""

    name = "qtm"

    def __init__(self, config, clock, fresh_s: float, min_rate_hz: float,
                 rate_window_s: float = 0.5):
        self.client = QtmClient(config.devices.qtm, clock_ns=clock.now_ns)
        self.counters = self.client.counters
        self._clock = clock
        self.fresh_ns = int(fresh_s * 1e9)
        self.min_rate_hz = float(min_rate_hz)
        self._window_ns = int(rate_window_s * 1e9)
        self._window_start_ns = 0
        self._window_frames = 0
        self._window_nmd = 0
        self.frame_rate_hz = math.nan
        self.measuring = False
        self.last_frame_ns = 0
        self._streamed = False

    @property
    def last_error(self):
        failure = self.client.last_failure
        return None if failure is None else str(failure)

    def open(self) -> None:
        self.client.open(retry_later=True)

    def close(self) -> None:
        self.client.close()

    def fileno(self) -> int:
        return self.client.fileno()

    def poll(self):
        pose = self.client.poll()
        if pose is not None:
            self.last_frame_ns = pose.rx_ns
            if pose.tracked:
                self.last_sample_ns = pose.rx_ns
        return pose

    def maintain(self, now_ns: int) -> None:
        # The effective frame rate over the last window (QTM drops it when markers crowd).
        if now_ns - self._window_start_ns >= self._window_ns:
            c = self.counters
            if self._window_start_ns:
                span = (now_ns - self._window_start_ns) * 1e-9
                self.frame_rate_hz = (c.frames - self._window_frames) / span
                nmd = c.no_more_data - self._window_nmd
                self.measuring = nmd == 0 and self.frame_rate_hz >= self.min_rate_hz
            self._window_start_ns = now_ns
            self._window_frames = c.frames
            self._window_nmd = c.no_more_data
        if self.client.state == LinkState.STREAMING:
            self._streamed = True

    def health(self) -> DeviceHealth:
        state = self.client.state
        if state == LinkState.CLOSED:
            return _CLOSED
        if state != LinkState.STREAMING:
            return _DOWN if self._streamed or self.client.last_failure is not None \
                else _STARTING
        if not self.last_sample_ns:
            return _STALE if self.last_frame_ns else _STARTING
        if self._clock.now_ns() - self.last_sample_ns > self.fresh_ns:
            return _STALE
        return _OK

    def health_detail(self) -> str:
        health = self.health()
        if health == _STARTING:
            return "streaming set up, no frame yet" if self.client.state == LinkState.STREAMING \
                else f"connecting ({self.client.state.name})"
        if health in (_STALE, _OK) and not self.measuring and self.frame_rate_hz == \
                self.frame_rate_hz:
            return (f"QTM not measuring ({self.frame_rate_hz:.0f} Hz, no-more-data "
                    f"{self.counters.no_more_data})")
        if health == _STALE:
            return "no tracked pose (body not seen)"
        if health == _DOWN:
            return f"link {self.client.state.name}: {self.last_error}"
        return health.name


class ImuDevice(Device):
    name = "imu"

    def __init__(self, config, clock, fresh_s: float):
        self.client = ImuReader(config.devices.imu, clock_ns=clock.now_ns)
        self.counters = self.client.counters
        self._clock = clock
        self.fresh_ns = int(fresh_s * 1e9)
        self._opened = False

    @property
    def last_error(self):
        return self.client.last_error

    def open(self) -> None:
        self.client.open(retry_later=True)
        self._opened = True

    def close(self) -> None:
        self.client.close()
        self._opened = False

    def fileno(self) -> int:
        return self.client.fileno()

    def poll(self):
        sample = self.client.poll()
        if sample is not None:
            self.last_sample_ns = sample.rx_ns
        return sample

    def maintain(self, now_ns: int) -> None:
        if self.client.lost:
            self.client.maintain(now_ns)

    def health(self) -> DeviceHealth:
        if not self._opened:
            return _CLOSED
        if self.client.lost:
            return _DOWN
        if not self.last_sample_ns:
            return _STARTING
        if self._clock.now_ns() - self.last_sample_ns > self.fresh_ns:
            return _STALE
        return _OK

    def health_detail(self) -> str:
        health = self.health()
        if health == _DOWN:
            return f"port lost: {self.last_error}"
        if health == _STALE:
            return "no IMU frames"
        return health.name


class RobotDevice(Device):
    """The YRC1000 real-time link (a new YrcClient per start). `client` is None while down."""

    name = "robot"

    def __init__(self, config, clock, restart_wait_s: float):
        self.config = config
        self._clock = clock
        self.restart_wait_ns = int(restart_wait_s * 1e9)
        self.client: YrcClient | None = None
        self.counters = _RobotCounters()
        self.last_error = None
        self.seed = None                      # the first IDLE state of the current start
        self.starts = 0
        self._next_start_ns = 0
        self._opened = False
        self._fd = -1

    def open(self) -> None:
        self._opened = True
        self._start()

    def _start(self) -> None:
        cfg = self.config
        client = YrcClient(cfg.devices.yrc, cfg.robot, clock_ns=self._clock.now_ns)
        try:
            self.seed = client.start()
        except DeviceError as exc:
            client.close()
            self.last_error = str(exc)
            self.counters.start_failures += 1
            self._next_start_ns = self._clock.now_ns() + self.restart_wait_ns
            return
        self.client = client
        self.counters.starts += 1
        self.counters.total = client.counters
        self._fd = client.fileno()
        self.last_sample_ns = client.latest.rx_ns if client.latest is not None else 0

    def close(self) -> None:
        self._opened = False
        self._drop()

    def _drop(self) -> None:
        client, self.client = self.client, None
        self._fd = -1
        if client is not None:
            if client.health in FAULTS or client.health == YrcHealth.STALL:
                # Nothing to ramp on a dead or faulted stream: end it without waiting.
                client._streaming = False
            client.close()

    def fileno(self) -> int:
        return self._fd

    def poll(self):
        client = self.client
        if client is None:
            return None
        state = client.poll()
        if state is not None:
            self.last_sample_ns = state.rx_ns
        return state

    def maintain(self, now_ns: int) -> None:
        if not self._opened:
            return
        client = self.client
        if client is not None:
            client.poll_status()
            if client.fault is not None or not client.streaming:
                self.last_error = f"robot link {(client.fault or client.health).name}"
                self.counters.restarts += 1
                self._drop()
                self._next_start_ns = now_ns + self.restart_wait_ns
            return
        if now_ns >= self._next_start_ns:
            self._start()

    @property
    def robot_status(self):
        return self.client.robot_status if self.client is not None else None

    def health(self) -> DeviceHealth:
        if not self._opened:
            return _CLOSED
        client = self.client
        if client is None:
            return _DOWN
        h = client.health
        if h == YrcHealth.OK:
            return _OK
        if h == YrcHealth.STARTING:
            return _STARTING
        if h in (YrcHealth.OUT_OF_SYNC, YrcHealth.STALL):
            return _STALE
        if h == YrcHealth.LINK_LOST or h == YrcHealth.STOPPED:
            return _DOWN
        return _FAULT

    def health_detail(self) -> str:
        client = self.client
        if client is None:
            return f"link down: {self.last_error}" if self._opened else "CLOSED"
        return client.health.name


class _RobotCounters:
    """Counts across restarts, plus the current link's own counters (`total`)."""

    def __init__(self):
        self.starts = 0
        self.start_failures = 0
        self.restarts = 0
        self.total = None

    def as_dict(self) -> dict:
        out = {"starts": self.starts, "start_failures": self.start_failures,
               "restarts": self.restarts}
        if self.total is not None:
            out["link"] = self.total.as_dict()
        return out


class GripperDevice(Device):
    name = "gripper"

    def __init__(self, config, clock, reopen_interval_s: float):
        self.config = config
        self._clock = clock
        self.reopen_ns = int(reopen_interval_s * 1e9)
        self.client: GripperClient | None = None
        self.counters = None
        self.last_error = None
        self._opened = False
        self._next_open_ns = 0
        self._fd = -1
        self._read_errors = 0

    def open(self) -> None:
        self._opened = True
        self._open_port()

    def _open_port(self) -> None:
        client = GripperClient(self.config.devices.gripper, clock_ns=self._clock.now_ns)
        try:
            client.start()
        except DeviceError as exc:
            self.last_error = str(exc)
            self._next_open_ns = self._clock.now_ns() + self.reopen_ns
            return
        self.client = client
        self.counters = client.counters
        self._fd = client.fileno()
        self._read_errors = 0

    def close(self) -> None:
        self._opened = False
        self._drop()

    def _drop(self) -> None:
        client, self.client = self.client, None
        self._fd = -1
        if client is not None:
            client.close()

    def fileno(self) -> int:
        return self._fd

    def poll(self):
        client = self.client
        if client is None:
            return None
        feedback = client.poll()
        if feedback is not None:
            self.last_sample_ns = feedback.rx_ns
        return feedback

    def maintain(self, now_ns: int) -> None:
        if not self._opened:
            return
        client = self.client
        if client is not None:
            errors = client.counters.read_errors
            if errors != self._read_errors or client.health == GripperHealth.LINK_LOST:
                self.last_error = ("gripper port read errors" if errors != self._read_errors
                                   else "no gripper feedback")
                self._drop()
                self._next_open_ns = now_ns + self.reopen_ns
            return
        if now_ns >= self._next_open_ns:
            self._open_port()

    def open_jaws(self) -> bool:
        return self.client.open_jaws() if self.client is not None else False

    def close_on(self) -> bool:
        return self.client.close_on() if self.client is not None else False

    @property
    def latest(self):
        client = self.client
        return client.latest if client is not None and client._have else None

    def health(self) -> DeviceHealth:
        if not self._opened:
            return _CLOSED
        client = self.client
        if client is None:
            return _DOWN
        h = client.health
        if h == GripperHealth.OK:
            return _OK
        if h == GripperHealth.STARTING:
            return _STARTING
        if h == GripperHealth.FAULT:
            return _FAULT
        return _DOWN

    def health_detail(self) -> str:
        client = self.client
        if client is None:
            return f"port down: {self.last_error}" if self._opened else "CLOSED"
        return client.health.name

