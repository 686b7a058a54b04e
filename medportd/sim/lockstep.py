"""`medportd sim --fast`: the daemon's own tick and the simulated world in lockstep, in virtual
time, in one process, over the same loopback sockets and ptys as in real time.

    clock = LockstepClock(world)                  # an rt.clock.VirtualClock, on_advance = world
    station = Station(config, clock, recorder, devices_enabled=True, method=...)
    loop = TickLoop(clock, period_ns, station, recorder)
    loop.step() ...                               # world.step_to(t) runs inside each wait

Why a subclass of VirtualClock: the controller's state packet paces the tick (DESIGN.md §5). A
plain virtual clock jumps straight to the loop's deadline (the device slack included: 5 ms after
a device wake), so a device-paced loop would tick every 5 ms against a 4 ms controller and stall
it every fifth cycle. `LockstepClock.wait_readable` first advances to the controller's next
cycle (the world's 4 ms grid), where the state packet arrives, and returns as soon as a
descriptor is readable there, as the real wait would; only when nothing came does it go on to the
deadline. Everything the loop sees is then a function of virtual time alone.

Determinism: nothing here or in the world depends on wall time, thread timing, port numbers or
dict order. The world waits (bounded) until bytes in flight have arrived (`World.step_to`), the
controller's pre-loop (hello, start-up, first IDLE state) completes during the blocking device
set-up before virtual time starts, the controller's ROBOT_STATUS checks run on virtual time, and
the garbage collector is frozen as in the daemon. The arm request is made by the driver at fixed
virtual times (`sim.world.arm_after_s`, then every 0.1 s until accepted).
"""

from __future__ import annotations

import dataclasses
import gc
import math
import tempfile
import time
from pathlib import Path

from medportd.errors import MedportError
from medportd.loop import TickLoop
from medportd.rt.clock import VirtualClock
from medportd.rt.recorder import Recorder, read_records
from medportd.sim.world import World

T0_NS = 1_000_000_000            # virtual CLOCK_MONOTONIC at the start of the run
CYCLE_NS = 4_000_000             # the controller's interpolation cycle
ARM_RETRY_S = 0.1


class SimulationError(MedportError):
    """The simulated station could not be set up (a simulator did not come up)."""


class LockstepClock(VirtualClock):
    """A virtual clock that steps the world in `on_advance` and wakes a device-paced loop at
    the controller's cycles (see the module docstring)."""

    def __init__(self, world: World, start_ns: int = T0_NS):
        super().__init__(start_ns, on_advance=self._world_to)
        self.world = world
        self.t0_ns = int(start_ns)

    def _world_to(self, t_ns: int) -> None:
        self.world.step_to((t_ns - self.t0_ns) / 1e9)

    def world_time_s(self) -> float:
        return (self.now_ns() - self.t0_ns) / 1e9

    def wait_readable(self, fds, deadline_ns: int, earliest_ns: int = 0) -> bool:
        if fds:
            after = max(self.now_ns() + 1, earliest_ns) - self.t0_ns
            event_ns = self.t0_ns + -(-after // CYCLE_NS) * CYCLE_NS
            if event_ns < deadline_ns and super().wait_readable(fds, event_ns):
                return True
        return super().wait_readable(fds, deadline_ns, earliest_ns)


@dataclasses.dataclass
class SimRun:
    """What one run leaves for the report: the world's log and verdict, the daemon's ticks."""
    world_log: dict                 # World.log_arrays()
    records: object                 # the recorder's records (numpy structured array)
    header: object                  # its RecorderHeader
    t0_ns: int                      # CLOCK_MONOTONIC (virtual or real) of world time 0
    outcome: str
    outcome_detail: str | None
    outcome_t_s: float | None
    abort_reason: str | None
    capture_t_s: float | None
    capture_delta: tuple | None
    capture_relative_speed_mps: float | None
    max_force_n: float
    max_force_axis_n: list
    force_limit_n: list
    phase_entered: dict
    occluded_frames: int
    simulated_s: float
    wall_s: float
    arm_refusals: list
    sync_offset_m: float


def daemon_config(config, world: World, workdir: Path, run_seconds: float):
    """The daemon's config for a simulated run: devices at the simulators, recorder, control
    socket and flight dumps in `workdir`, a ring long enough for the whole run."""
    overrides = world.daemon_overrides() + [
        f"recorder.path={workdir / 'recorder.bin'}",
        f"recorder.dump_dir={workdir / 'flights'}",
        f"recorder.seconds={min(3600.0, max(60.0, math.ceil(run_seconds + 5.0)))}",
        f"control.socket={workdir / 'control.sock'}",
    ]
    return with_overrides(config, overrides)


def with_overrides(config, overrides):
    """`config` with `--set`-style overrides applied (validated like the file)."""
    from medportd.config import apply_overrides
    return apply_overrides(config, list(overrides), origin="medportd sim:")


def config_yaml(config) -> str:
    """The config as YAML text (the daemon of a real-time run reads it as its --config)."""
    import yaml
    from medportd.config import config_as_dict
    return yaml.safe_dump(config_as_dict(config), sort_keys=False)


def sync_offset_m(config) -> float:
    """The vertical offset of p_c below the catch point in SYNC (catch.sync_offset_m)."""
    return float(getattr(config.catch, "sync_offset_m", 0.0))


def _station_class():
    from medportd.station import Station
    return Station


def _last_cmd_seq(gripper) -> int | None:
    """The sequence number of the gripper client's last command (None: no client open)."""
    seq = getattr(gripper, "last_cmd_seq", None)
    if seq is None:
        seq = getattr(getattr(gripper, "client", None), "last_cmd_seq", None)
    return seq


def phase_name(station) -> str | None:
    phase = getattr(station, "phase", None)
    return None if phase is None else getattr(phase, "name", str(phase))


def abort_reason(station) -> str | None:
    catch = getattr(station, "catch", None)
    reason = getattr(catch, "abort_reason", None)
    if reason is None:
        fault = getattr(catch, "last_fault", None)
        reason = fault[1] if fault else None
    return reason


def run_lockstep(config, *, seed: int, method: str = "predictive",
                 seconds: float | None = None, station_class=None) -> SimRun:
    """One run in lockstep. `seconds` None: until the outcome plus settle_s (at most
    max_seconds). `station_class`: the tick handler (default medportd.station.Station)."""
    wall_start = time.monotonic()
    w = config.sim.world
    run_seconds = float(seconds) if seconds is not None else w.max_seconds
    station_class = station_class or _station_class()
    world = World(config, seed=seed, realtime=False).start()
    station = None
    loop = None
    recorder = None
    gc_was_enabled = gc.isenabled()
    with tempfile.TemporaryDirectory(prefix="medportd-sim-") as tmp:
        workdir = Path(tmp)
        try:
            dconfig = daemon_config(config, world, workdir, run_seconds)
            clock = LockstepClock(world)
            capacity = int(math.ceil((run_seconds + 2.0) * dconfig.loop.rate_hz))
            recorder = Recorder(dconfig.recorder.path, capacity, dconfig.period_ns)
            station = station_class(dconfig, clock, recorder, None, devices_enabled=True,
                                    realtime=False, method=method)
            station.open_devices()
            if not world.wait_streaming():
                raise SimulationError("the QTM simulator never received the daemon's stream "
                                      "request (devices.qtm)")
            gripper = getattr(station, "devices", {}).get("gripper")
            if gripper is not None:
                world.follow_gripper_commands(lambda: _last_cmd_seq(gripper))
            loop = TickLoop(clock, dconfig.period_ns, station, recorder)
            station.loop = loop
            gc.collect()
            gc.freeze()
            gc.disable()
            loop.start()
            armed = False
            next_arm_s = w.arm_after_s
            refusals: list = []
            while not loop.stop_requested:
                loop.step()
                t_s = clock.world_time_s()
                world.observe_station(t_s, phase_name(station), abort_reason(station))
                if not armed and world.outcome is None and t_s >= next_arm_s - 1e-9:
                    reason = station.arm()
                    if reason is None:
                        armed = True
                    else:
                        if not refusals or refusals[-1][1] != reason:
                            refusals.append((round(t_s, 3), reason))
                        next_arm_s += ARM_RETRY_S
                if t_s >= run_seconds - 1e-9:
                    break
                if seconds is None and world.outcome is not None and \
                        t_s >= world.outcome_t_s + w.settle_s - 1e-9:
                    break
            loop.finish()
            if not armed:
                world.refuse_arm(clock.world_time_s(),
                                 refusals[-1][1] if refusals else "never asked")
            header, records = read_records(dconfig.recorder.path)
            simulated_s = clock.world_time_s()
        finally:
            if gc_was_enabled:
                gc.enable()
            gc.unfreeze()
            if loop is not None:
                loop.finish()
            # The link's close() ramps to rest on the controller's own states: give it its clock.
            if world.robot.task is not None and world.robot.task.in_loop:
                world.robot.start_realtime()
            if station is not None:
                station.close_devices()
            if recorder is not None:
                recorder.close()
            world.close()
    return _collect(world, records, header, clock.t0_ns, simulated_s,
                    time.monotonic() - wall_start, refusals, config)


def _collect(world: World, records, header, t0_ns: int, simulated_s: float, wall_s: float,
             refusals: list, config) -> SimRun:
    outcome = world.outcome or "timeout"
    return SimRun(
        world_log=world.log_arrays(), records=records, header=header, t0_ns=t0_ns,
        outcome=outcome, outcome_detail=world.outcome_detail, outcome_t_s=world.outcome_t_s,
        abort_reason=world.abort_reason if outcome == "aborted" else None,
        capture_t_s=world.capture_t_s, capture_delta=world.capture_delta,
        capture_relative_speed_mps=getattr(world, "capture_relative_speed_mps", None),
        max_force_n=world.max_force_n, max_force_axis_n=world.max_force_axis_n.tolist(),
        force_limit_n=world.force_limit.tolist(), phase_entered=dict(world.phase_entered),
        occluded_frames=world.occluded_frames, simulated_s=simulated_s, wall_s=wall_s,
        arm_refusals=refusals, sync_offset_m=sync_offset_m(config))
