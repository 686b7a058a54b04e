"""The station's four device simulators in lockstep with a virtual clock, over the real
loopback sockets and ptys: the bench for tests and benchmarks of the wired tick.

    with StationRig(config, truth) as rig:          # starts the simulators
        station = rig.station()                     # a Station on rig.config / rig.clock
        station.open_devices()
        rig.loop.run(max_ticks=250)

`rig.clock` is a `VirtualClock` whose `on_advance` steps every simulator to the new instant
(QTM captures and datagrams, IMU frames, gripper feedback, one controller cycle per 4 ms), so
the tick reads what the world produced by then. With `settle_pty` (the benchmark) the IMU
modem's bytes are waited for, bounded, until they reached the reader's side of the pty: the tty
layer hands them over asynchronously, and a read racing that hand-over times the kernel, not
the station (without it a frame may be read one tick later). The loop runs with no device slack:
each state packet is answered at the next deadline, one per period, deterministic in time
(the gripper's pty is the one asynchronous hand-over; see `sim/gripper.py`).

`rig.config` is the given config with `devices.*` pointed at the simulators. This is no world:
there is no contact, no catch judged and the robot is the controller simulator alone
(engineer "world" builds that, `medportd/sim/world.py`); the rig is what the station's own
tests and `benchmarks/station_tick.py` need.
"""

from __future__ import annotations

import array
import dataclasses
import fcntl
import os
import tempfile
import termios
import time

from medportd.config import parse_config
from medportd.loop import TickLoop
from medportd.rt.clock import VirtualClock
from medportd.rt.recorder import Recorder
from medportd.sim.gripper import GripperSim
from medportd.sim.imu_modem import ImuModem
from medportd.sim.qtm_server import QtmServer
from medportd.sim.yrc_controller import YrcControllerSim

START_NS = 1_000_000_000          # a virtual clock at 0 would read as "no sample yet"


class StationRig:
    def __init__(self, config, truth, *, seed: int = 1, workdir: str | None = None,
                 settle_pty: bool = False):
        self.base_config = config
        self.truth = truth
        self.seed = seed
        self.workdir = workdir or tempfile.mkdtemp(prefix="medport-rig-")
        self.clock = VirtualClock(START_NS, on_advance=self._step_to)
        self.qtm = self.imu = self.robot = self.gripper = None
        self.config = None
        self.loop = None
        self.recorder = None
        self.station_handler = None
        self.settle_pty = settle_pty
        self._waiting = array.array("i", [0])

    # ---- lifecycle --------------------------------------------------------------------------

    def start(self) -> "StationRig":
        cfg = self.base_config
        sim = cfg.sim
        self.qtm = QtmServer.from_config(dataclasses.replace(sim.qtm, port=0), self.truth,
                                         seed=self.seed, realtime=False).start()
        self.imu = ImuModem.from_config(sim.imu, self.truth, seed=self.seed, realtime=False,
                                        link_path=None).start()
        robot_cfg = dataclasses.replace(sim.robot, startup_delay_s=0.0)
        self.robot = YrcControllerSim(robot_cfg, seed=self.seed, motion_port=0, status_port=0,
                                      udp_port=0).start()
        self.gripper = GripperSim(sim.gripper, seed=self.seed).start()
        d = self.workdir
        overrides = [
            "devices.qtm.host=127.0.0.1", f"devices.qtm.port={self.qtm.port}",
            f"devices.imu.port={self.imu.url}",
            "devices.yrc.host=127.0.0.1", f"devices.yrc.motion_port={self.robot.motion_port}",
            f"devices.yrc.status_port={self.robot.status_port}",
            f"devices.yrc.udp_port={self.robot.udp_port}", "devices.yrc.hello_delay_s=0.005",
            f"devices.gripper.port={self.gripper.port}",
            f"control.socket={os.path.join(d, 'control.sock')}",
            f"recorder.path={os.path.join(d, 'recorder.bin')}",
            f"recorder.dump_dir={os.path.join(d, 'flights')}",
        ]
        self.config = _with_overrides(cfg, overrides)
        return self

    def station(self, **kwargs):
        """A Station on the rig (not opened), its recorder and a lockstep TickLoop."""
        from medportd.station import Station
        config = self.config
        capacity = max(1, round(config.recorder.seconds * config.loop.rate_hz))
        self.recorder = Recorder(config.recorder.path, capacity, config.period_ns)
        station = Station(config, self.clock, self.recorder, **kwargs)
        self.station_handler = station
        self.loop = TickLoop(self.clock, config.period_ns, station, self.recorder,
                             device_slack_ns=0)
        station.loop = self.loop
        return station

    def kill_robot(self) -> None:
        """The controller vanishes (its sockets close, no more states)."""
        self.robot.close()

    def restart_robot(self) -> None:
        """A new controller on the same ports, its clock at the rig's time."""
        ports = self.robot.motion_port, self.robot.status_port, self.robot.udp_port
        robot_cfg = dataclasses.replace(self.base_config.sim.robot, startup_delay_s=0.0)
        robot = YrcControllerSim(robot_cfg, seed=self.seed, motion_port=ports[0],
                                 status_port=ports[1], udp_port=ports[2])
        robot.sim_time_s = (self.clock.now_ns() - START_NS) * 1e-9
        self.robot = robot.start()

    def close(self) -> None:
        for simulator in (self.qtm, self.imu, self.robot, self.gripper):
            if simulator is not None:
                try:
                    simulator.close()
                except Exception:
                    pass
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    # ---- time -------------------------------------------------------------------------------

    def _step_to(self, t_ns: int) -> None:
        t_s = (t_ns - START_NS) * 1e-9
        self.qtm.step_to(t_s)
        written = self.imu.counters.bytes_written
        self.imu.step_to(t_s)
        if self.settle_pty:
            self._wait_imu_pty(self.imu.counters.bytes_written - written)
        self.gripper.step_to(t_s)
        self.robot.step_to(t_s)


    def _wait_imu_pty(self, outstanding: int) -> None:
        """Until the `outstanding` bytes just written are readable on the reader's side."""
        station = self.station_handler
        reader = station.devices.get("imu") if station is not None else None
        if reader is None:
            return
        fd = reader.fileno()
        for _ in range(100):                  # at most ~20 ms
            if fd < 0 or outstanding <= 0:
                return
            try:
                fcntl.ioctl(fd, termios.FIONREAD, self._waiting, True)
            except OSError:
                return
            if self._waiting[0] >= outstanding:
                return
            time.sleep(0.0002)


def _with_overrides(config, overrides):
    """`config` with dotted overrides applied (validated like --set)."""
    import yaml

    from medportd.config import config_as_dict
    text = yaml.safe_dump(config_as_dict(config))
    return parse_config(text, "rig", overrides)
