"""Lockstep harness: the real client against the simulated controller, over the real loopback
sockets, driven by a virtual clock (DESIGN.md §5) faster than real time.

    with YrcLockstep(config) as link:
        first = link.start()                 # real START/hello/IDLE handshake
        for k in range(n):
            sample = link.tick(q_setpoint)   # client answers the newest state; controller cycle

Each `tick(q)` is one 4 ms controller cycle: the client polls (the state the controller sent in
the previous cycle is already in its socket: loopback UDP delivers inside sendto), commands
`q` (None: no command this tick, as if the loop missed it), then the controller runs one cycle
and the virtual clock (`medportd.rt.clock.VirtualClock`, the loop's) advances by 4 ms.
`tick_ramp()` is the same with the stop ramp. `link.clock.now_ns()` is the client's time.
"""

from __future__ import annotations

import dataclasses

from medportd.config import Config
from medportd.devices.yrc import YrcClient
from medportd.hc10 import CYCLE_S
from medportd.rt.clock import VirtualClock
from medportd.sim.yrc_controller import YrcControllerSim

CYCLE_NS = int(round(CYCLE_S * 1e9))
START_NS = 1_000_000_000


class YrcLockstep:
    def __init__(self, config: Config | None = None, record: bool = False, seed: int = 1,
                 yrc_overrides: dict | None = None, sim_overrides: dict | None = None):
        config = config or Config()
        sim_cfg = dataclasses.replace(config.sim.robot,
                                      **{"startup_delay_s": 0.0, **(sim_overrides or {})})
        self.sim = YrcControllerSim(sim_cfg, seed=seed, record=record).start()
        yrc = dataclasses.replace(
            config.devices.yrc, **{"host": "127.0.0.1", "motion_port": self.sim.motion_port,
                                   "status_port": self.sim.status_port,
                                   "udp_port": self.sim.udp_port, "hello_delay_s": 0.005,
                                   **(yrc_overrides or {})})
        self.clock = VirtualClock(START_NS)
        self.config = config
        self.client = YrcClient(yrc, config.robot, clock=self.clock)
        self.sample = None

    def start(self):
        first = self.client.start()
        self.sample = first
        return first

    def new_client(self) -> YrcClient:
        """A fresh client on the same settings and clock (after close(), for a restart)."""
        self.client = YrcClient(self.client.yrc, self.config.robot, clock=self.clock)
        return self.client

    def tick(self, q_setpoint_rad=None):
        """One cycle; returns the state the client polled this tick (or None)."""
        sample = self.client.poll()
        if q_setpoint_rad is not None:
            self.client.command(q_setpoint_rad)
        self.sim.step()
        self.clock.advance_by(CYCLE_NS)
        if sample is not None:
            self.sample = sample
        return sample

    def tick_ramp(self) -> bool:
        self.client.poll()
        done = self.client.ramp_command()
        self.sim.step()
        self.clock.advance_by(CYCLE_NS)
        return done

    def close(self, max_ramp_cycles: int = 2000) -> None:
        """Ramp to rest in lockstep (bounded), then STOP_RT_MODE and close both ends."""
        if self.client.streaming and self.sim.in_loop:
            for _ in range(max_ramp_cycles):
                if self.tick_ramp():
                    break
        self.client.close()
        self.sim.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
