"""Lockstep harness: the real client against the simulated controller, over the real loopback
sockets, driven by a virtual clock (DESIGN.md §5) faster than real time.

    with YrcLockstep(config) as link:
        first = link.start()                 # real START/hello/IDLE handshake
        for k in range(n):
            sample = link.tick(q_setpoint)   # client answers the newest state; controller cycle

Each `tick(q)` is one 4 ms controller cycle: the client polls (the state the controller sent in
the previous cycle is already in its socket: loopback UDP delivers inside sendto), commands
`q` (None: no command this tick, as if the loop missed it), then the controller runs one cycle
and the virtual clock advances by 4 ms. `tick_ramp()` is the same with the stop ramp.
"""

from __future__ import annotations

import dataclasses

from medportd.config import Config
from medportd.devices.yrc import YrcClient
from medportd.hc10 import CYCLE_S
from medportd.sim.yrc_controller import YrcControllerSim

CYCLE_NS = int(round(CYCLE_S * 1e9))


class VirtualClock:
    def __init__(self, start_ns: int = 1_000_000_000):
        self.now_ns = start_ns

    def __call__(self) -> int:
        return self.now_ns

    def advance(self, dt_ns: int = CYCLE_NS) -> None:
        self.now_ns += dt_ns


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
        self.clock = VirtualClock()
        self.config = config
        self.client = YrcClient(yrc, config.robot, clock_ns=self.clock)
        self.sample = None

    def start(self):
        first = self.client.start()
        self.sample = first
        return first

    def tick(self, q_setpoint_rad=None):
        """One cycle; returns the state the client polled this tick (or None)."""
        sample = self.client.poll()
        if q_setpoint_rad is not None:
            self.client.command(q_setpoint_rad)
        self.sim.step()
        self.clock.advance()
        if sample is not None:
            self.sample = sample
        return sample

    def tick_ramp(self) -> bool:
        self.client.poll()
        done = self.client.ramp_command()
        self.sim.step()
        self.clock.advance()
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
