"""The aircraft once the jaws hold it: it moves with the jaws, and the jaws push on it.

Held kinematics: rigid, at the pose the aircraft had relative to the TCP when the jaws met it
(the foam takes up the rest). `sample(cycle, tcp_p, tcp_r)` records one held pose per servo
cycle, stamped with the servo's own time (`cycle` * 4 ms): the encoder moves once per cycle,
and a real-time truth thread does not tick in step with the controller, so differences over
the world's own steps would be noise.

Force on the fuselage (station frame, then gripper frame for the per-axis limits):

    F = m (a_held − a_free) + m (v_tcp − v_aircraft)|catch / impact_s   (the impact, for impact_s)

`a_held` is the acceleration of the held aircraft: second differences of the held positions
over 3 servo cycles (12 ms; the foam does not pass on what is faster). `a_free` is what the
aircraft would do on its own, its thrust falling from hover to `thrust_after_capture` over
`thrust_cut_s`: a_free = s (a_model + g) − g, with s the thrust fraction (1: the hover model's
own acceleration, 0: free fall). Held at rest with the thrust cut, F = m g: the gripper carries
the weight. The impact term spreads the relative velocity at the catch over the foam's
`impact_s`.

Frames: station unless said; (`r_sw`, `p_sw`) is `frames.station_from_world`, for the truth
handed to the sensors (world = QTM frame). SI units.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from medportd.frames import euler_from_rotation
from medportd.hc10 import CYCLE_S
from medportd.sim.truth import GRAVITY_MPS2, AircraftTruth

FORCE_BASE_CYCLES = 3            # second differences over 3 cycles (12 ms)
_Z = np.array([0.0, 0.0, 1.0])


class HeldAircraft:
    """The held aircraft's pose, truth and force. `catch(...)` once, then `sample(...)` and
    `force(...)` every world step."""

    def __init__(self, world_config, r_sw, p_sw):
        w = world_config
        self.mass_kg = w.aircraft_mass_kg
        self.thrust_after = w.thrust_after_capture
        self.thrust_cut_s = w.thrust_cut_s
        self.impact_s = w.impact_s
        self._r_ws = np.asarray(r_sw, dtype=float).T
        self._p_sw = np.asarray(p_sw, dtype=float)
        self.t_catch_s: float | None = None
        self._hold_p = np.zeros(3)                   # aircraft origin in the TCP frame
        self._hold_r = np.eye(3)
        self._impact_n = np.zeros(3)
        self._history: deque = deque(maxlen=2 * FORCE_BASE_CYCLES + 1)
        self._cycle = -1
        self.truth: AircraftTruth | None = None      # newest, world frame
        self.relative_speed_mps: float | None = None

    def catch(self, t_s: float, cycle: int, tcp_p, tcp_r, p_s, r_s, v_tcp, v_aircraft) -> None:
        """The jaws met the fuselage at t_s: freeze the relative pose, note the impact."""
        self.t_catch_s = t_s
        self._hold_r = tcp_r.T @ r_s
        self._hold_p = tcp_r.T @ (p_s - tcp_p)
        relative = np.asarray(v_tcp) - np.asarray(v_aircraft)
        self._impact_n = self.mass_kg * relative / self.impact_s
        self.relative_speed_mps = float(np.linalg.norm(relative))
        self._history.clear()
        self._cycle = -1
        self.sample(t_s, cycle, tcp_p, tcp_r)

    def pose(self, tcp_p, tcp_r):
        """The held aircraft's origin and attitude (station frame) for this TCP pose."""
        return tcp_p + tcp_r @ self._hold_p, tcp_r @ self._hold_r

    def sample(self, t_s: float, cycle: int, tcp_p, tcp_r) -> None:
        """Record the held pose of servo cycle `cycle` (once per cycle) and refresh `truth`."""
        history = self._history
        if cycle == self._cycle and history:
            return
        self._cycle = cycle
        p_s, r_s = self.pose(tcp_p, tcp_r)
        history.append((cycle * CYCLE_S, p_s, r_s))
        self.truth = self._truth(t_s)

    def acceleration(self) -> np.ndarray | None:
        """a_held (station frame) once 12 ms of held motion exist, else None."""
        history = self._history
        if len(history) < history.maxlen:
            return None
        n = FORCE_BASE_CYCLES
        (ta, pa, _), (tb, pb, _), (tc, pc, _) = history[0], history[n], history[2 * n]
        h1, h2 = tb - ta, tc - tb
        return 2.0 * ((pc - pb) / h2 - (pb - pa) / h1) / (h1 + h2)

    def force(self, t_s: float, a_model_s, tcp_r) -> np.ndarray:
        """F on the fuselage in the gripper frame [N] at t_s (`a_model_s`: the hover model's
        acceleration at t_s, station frame; until 12 ms of held motion exist a_held = 0)."""
        since = t_s - self.t_catch_s
        if self.thrust_cut_s > 0:
            s = 1.0 + (self.thrust_after - 1.0) * min(1.0, since / self.thrust_cut_s)
        else:
            s = self.thrust_after
        a_free = s * (np.asarray(a_model_s) + GRAVITY_MPS2 * _Z) - GRAVITY_MPS2 * _Z
        a_held = self.acceleration()
        force_s = self.mass_kg * ((np.zeros(3) if a_held is None else a_held) - a_free)
        if since < self.impact_s:
            force_s = force_s + self._impact_n
        return tcp_r.T @ force_s

    def _truth(self, t_s: float) -> AircraftTruth:
        """The held aircraft as a truth (world frame): velocity and acceleration by differences
        of the held positions, body rates from the last rotation step."""
        history = self._history
        to_world = self._r_ws
        p_w = to_world @ (history[-1][1] - self._p_sw)
        r_w = to_world @ history[-1][2]
        velocity = np.zeros(3)
        rates = np.zeros(3)
        if len(history) >= 2:
            (t0, p0, r0), (t1, p1, r1) = history[-2], history[-1]
            dt = max(t1 - t0, 1e-9)
            velocity = to_world @ (p1 - p0) / dt
            dr = r0.T @ r1                       # body-frame rotation over the step
            rates = np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0],
                              dr[1, 0] - dr[0, 1]]) / (2.0 * dt)
        a_held = self.acceleration()
        acceleration = np.zeros(3) if a_held is None else to_world @ a_held
        specific_force = r_w.T @ (acceleration + GRAVITY_MPS2 * _Z)
        return AircraftTruth(t_s=t_s, position_m=p_w, velocity_mps=velocity,
                             acceleration_mps2=acceleration, rotation=r_w,
                             euler_rad=euler_from_rotation(r_w), body_rates_radps=rates,
                             specific_force_mps2=specific_force, tracked=True)
