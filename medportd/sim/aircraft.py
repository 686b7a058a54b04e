"""A seeded, stochastic model of the tilt-wing aircraft holding a hover setpoint in gusty wind.

It is a truth source (`medportd.sim.truth`): `truth(t_s) -> AircraftTruth` gives the pose,
velocity, acceleration, body rates and specific force at any instant, so every simulator (QTM at
its frame rate, the IMU at 250 Hz) samples one consistent flight. `sample(t_s_array)` is the
vectorised form for long statistics runs.

How it is built, and why:
- Each deviation from the setpoint (x, y, z, roll, pitch, yaw) is a stationary Gaussian process,
  synthesised as a sum of sinusoids with seeded random frequencies and phases (spectral
  synthesis). The spectrum is that of a position-holding controller (a damped second-order
  response, natural frequency `omega_n`, damping `zeta`) driven by low-passed gusts (corner
  `omega_gust`). A sum of sinusoids can be evaluated at any time and differentiated exactly, so
  velocity and acceleration are the true derivatives of the position and the body rates are the
  true Euler-angle rates mapped into the body frame; the IMU then sees exactly the motion QTM sees.
- The attitude deviations are modelled independently of the translational ones (the paper gives
  their spreads, not their coupling); the specific force is nevertheless exact for the motion,
  so the IMU and QTM always agree.
- Gustiness is not constant in real wind: a slow log-normal envelope (time scale of a minute)
  modulates all deviations. Calm spells give the paper's presence events of several seconds
  within 0.1 m of the setpoint; gusty spells give its peaks in speed and acceleration.
- The paper's statistics (DESIGN.md §3, at the paper's mean wind 5.8 m/s) are the defaults:
  per-axis sigma 0.2 m horizontal and 0.1 m vertical (with the gust envelope's heavier tails this
  gives the paper's P(d <= 0.5 m) ~ 0.93; a plain Gaussian would need 0.21 m), 3-sigma attitude
  roll 0.07, pitch 0.03, yaw 0.31 rad. The spectra are tuned so that the maximum speed over a
  50-minute flight is ~1-1.5 m/s and the maximum acceleration ~3-4 m/s^2 (paper: ~1 and ~3.5).
- The wind parameter scales every deviation by `0.3 + 0.7 * wind / 5.8`: 0.3 in still air
  (the controller's own wander), 1 at the paper's wind, ~1.5 at the rated 10 m/s, where the
  manufacturer quotes speeds up to 1.5 m/s.
- An optional approach segment flies a minimum-jerk (quintic) path from `setpoint + approach_from`
  (outside the task space) to the setpoint during [0, approach_duration_s]; the hover deviations
  are present throughout. Before t = 0 the aircraft waits at the approach start.

Frames (DESIGN.md §6): world z up; body x forward, y left, z up; R_world<-body = Rz Ry Rx;
specific force = R^T (acceleration + g z_world), +g on body z when level and at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from medportd.frames import rotation_from_euler
from medportd.sim.truth import GRAVITY_MPS2, AircraftTruth

REFERENCE_WIND_MPS = 5.8      # the mean wind of the paper's hover data


def wind_scale(wind_mps: float) -> float:
    """Deviation scale factor for a mean wind [m/s] (1.0 at the paper's 5.8 m/s)."""
    return 0.3 + 0.7 * max(wind_mps, 0.0) / REFERENCE_WIND_MPS


@dataclass(frozen=True)
class ChannelSpectrum:
    """Shape of one deviation channel's spectrum (rad/s) and its standard deviation."""
    sigma: float
    omega_n: float
    zeta: float
    omega_gust: float
    omega_lo: float = 0.02
    omega_hi: float = 25.0


# Spectral shapes per channel: x, y, z, roll, pitch, yaw. Tuned so that, at sigma 0.21 m, the
# speed peaks near 1 m/s and the acceleration near 3.5 m/s^2 over a long flight (see the
# aircraft statistics test), and attitude wanders faster in roll/pitch than in yaw (weathervaning).
_POSITION_SHAPE = dict(omega_n=0.9, zeta=0.7, omega_gust=5.0)
_ROLL_PITCH_SHAPE = dict(omega_n=2.0, zeta=0.6, omega_gust=4.0)
_YAW_SHAPE = dict(omega_n=0.6, zeta=0.7, omega_gust=2.0)

_ENVELOPE_SIGMA = 0.3         # std dev of the log gust envelope
_ENVELOPE_OMEGA = 0.1         # its corner frequency [rad/s] (spells of about a minute)
_COMPONENTS = 64              # sinusoids per channel


def _spectrum(omega: np.ndarray, shape: ChannelSpectrum) -> np.ndarray:
    wn, z = shape.omega_n, shape.zeta
    plant = 1.0 / ((wn * wn - omega * omega) ** 2 + (2.0 * z * wn * omega) ** 2)
    return plant / (1.0 + (omega / shape.omega_gust) ** 2)


def _synthesise(rng: np.random.Generator, shape: ChannelSpectrum, n: int):
    """Amplitudes, angular frequencies and phases of n sinusoids with the given spectrum,
    scaled so that the sum has exactly the requested standard deviation."""
    edges = np.geomspace(shape.omega_lo, shape.omega_hi, n + 1)
    omega = edges[:-1] + rng.random(n) * np.diff(edges)
    amplitude = np.sqrt(2.0 * _spectrum(omega, shape) * np.diff(edges))
    amplitude *= shape.sigma / math.sqrt(0.5 * float(np.sum(amplitude ** 2)))
    phase = rng.uniform(0.0, 2.0 * math.pi, n)
    return amplitude, omega, phase


class HoverAircraft:
    """The hover-flight model, a truth source. Deterministic for a given seed.

    Parameters (SI): `setpoint_m` (3,) world hover setpoint; `heading_rad` yaw setpoint;
    `wind_mps` mean wind (0..10); `horizontal_sigma_m`, `vertical_sigma_m` per-axis deviation at
    the reference wind; `roll_3sigma_rad`, `pitch_3sigma_rad`, `yaw_3sigma_rad`;
    `approach_from_m` (3,) start of the approach relative to the setpoint;
    `approach_duration_s` (0: no approach, the flight is a hover from the start); `seed`.
    """

    def __init__(self, *, seed: int = 1, setpoint_m=(0.6, 0.0, 1.6), heading_rad: float = 0.0,
                 wind_mps: float = REFERENCE_WIND_MPS, horizontal_sigma_m: float = 0.2,
                 vertical_sigma_m: float = 0.1, roll_3sigma_rad: float = 0.07,
                 pitch_3sigma_rad: float = 0.03, yaw_3sigma_rad: float = 0.31,
                 approach_from_m=(3.0, 0.0, 1.0), approach_duration_s: float = 0.0):
        self.setpoint_m = np.array(setpoint_m, dtype=float)
        self.heading_rad = float(heading_rad)
        self.wind_mps = float(wind_mps)
        self.approach_from_m = np.array(approach_from_m, dtype=float)
        self.approach_duration_s = float(approach_duration_s)
        scale = wind_scale(wind_mps)
        sigmas = (horizontal_sigma_m, horizontal_sigma_m, vertical_sigma_m,
                  roll_3sigma_rad / 3.0, pitch_3sigma_rad / 3.0, yaw_3sigma_rad / 3.0)
        shapes = (_POSITION_SHAPE,) * 3 + (_ROLL_PITCH_SHAPE,) * 2 + (_YAW_SHAPE,)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xA1C7]))
        # The envelope e(t) = exp(eta(t) - sigma_eta^2) has E[e^2] = 1, so the channels keep their
        # sigma on average over calm and gusty spells.
        self._env = _synthesise(rng, ChannelSpectrum(
            _ENVELOPE_SIGMA, omega_n=_ENVELOPE_OMEGA, zeta=1.0, omega_gust=_ENVELOPE_OMEGA * 4,
            omega_lo=0.002, omega_hi=1.0), _COMPONENTS)
        amp, om, ph = [], [], []
        for sigma, shape in zip(sigmas, shapes):
            a, o, p = _synthesise(rng, ChannelSpectrum(sigma * scale, **shape), _COMPONENTS)
            amp.append(a)
            om.append(o)
            ph.append(p)
        self._amp = np.array(amp)          # (6, n)
        self._omega = np.array(om)
        self._phase = np.array(ph)
        # truth(t) at one instant (the simulators' path): the channels and the envelope as one
        # (7, n) set of sinusoids, with the products of _deviations precomputed in its order,
        # so that it gives bit for bit what sample() gives
        ea, ew, ep = self._env
        self._omega7 = np.vstack([self._omega, ew])
        self._phase7 = np.vstack([self._phase, ep])
        self._amp7 = np.vstack([self._amp, ea])
        self._amp_w7 = self._amp7 * self._omega7
        self._amp_ww7 = self._amp_w7 * self._omega7

    @classmethod
    def from_config(cls, config) -> "HoverAircraft":
        """Build from a medportd Config: `sim.seed` and the `sim.aircraft` section."""
        ac = config.sim.aircraft
        return cls(seed=config.sim.seed, setpoint_m=ac.setpoint_m, heading_rad=ac.heading_rad,
                   wind_mps=ac.wind_mps, horizontal_sigma_m=ac.horizontal_sigma_m,
                   vertical_sigma_m=ac.vertical_sigma_m, roll_3sigma_rad=ac.roll_3sigma_rad,
                   pitch_3sigma_rad=ac.pitch_3sigma_rad, yaw_3sigma_rad=ac.yaw_3sigma_rad,
                   approach_from_m=ac.approach_from_m,
                   approach_duration_s=ac.approach_duration_s)

    # -- core -------------------------------------------------------------------------------

    def _deviations(self, t: np.ndarray):
        """Deviation channels and their first two time derivatives at times t (m,): (6, m) each."""
        arg = self._omega[:, :, None] * t[None, None, :] + self._phase[:, :, None]
        c, s = np.cos(arg), np.sin(arg)
        a, w = self._amp[:, :, None], self._omega[:, :, None]
        xi = np.sum(a * c, axis=1)
        dxi = -np.sum(a * w * s, axis=1)
        ddxi = -np.sum(a * w * w * c, axis=1)
        ea, ew, ep = self._env
        arg = ew[:, None] * t[None, :] + ep[:, None]
        ce, se = np.cos(arg), np.sin(arg)
        eta = np.sum(ea[:, None] * ce, axis=0) - _ENVELOPE_SIGMA ** 2
        deta = -np.sum((ea * ew)[:, None] * se, axis=0)
        ddeta = -np.sum((ea * ew * ew)[:, None] * ce, axis=0)
        env = np.exp(eta)
        denv = env * deta
        ddenv = env * (ddeta + deta * deta)
        value = env * xi
        rate = denv * xi + env * dxi
        accel = ddenv * xi + 2.0 * denv * dxi + env * ddxi
        return value, rate, accel

    def _approach(self, t: np.ndarray):
        """Offset of the approach path from the setpoint and its derivatives: (3, m) each."""
        m = t.shape[0]
        if self.approach_duration_s <= 0.0:
            zero = np.zeros((3, m))
            return zero, zero, zero
        T = self.approach_duration_s
        tau = np.clip(t / T, 0.0, 1.0)
        inside = ((t > 0.0) & (t < T)).astype(float)
        # remaining fraction r(tau) = 1 - (10 tau^3 - 15 tau^4 + 6 tau^5)
        r = 1.0 - (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5)
        dr = -(30 * tau ** 2 - 60 * tau ** 3 + 30 * tau ** 4) / T * inside
        ddr = -(60 * tau - 180 * tau ** 2 + 120 * tau ** 3) / (T * T) * inside
        d = self.approach_from_m[:, None]
        return d * r[None, :], d * dr[None, :], d * ddr[None, :]

    def sample(self, t_s) -> dict[str, np.ndarray]:
        """Vectorised truth at times t_s (m,) [s]: a dict of arrays, first axis time:
        position_m, velocity_mps, acceleration_mps2 (m, 3) world; euler_rad, euler_rate_radps,
        body_rates_radps, specific_force_mps2 (m, 3); rotation (m, 3, 3) R_world<-body."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        value, rate, accel = self._deviations(t)
        ap, av, aa = self._approach(t)
        position = (self.setpoint_m[:, None] + value[:3] + ap).T
        velocity = (rate[:3] + av).T
        acceleration = (accel[:3] + aa).T
        roll, pitch = value[3], value[4]
        yaw = np.mod(value[5] + self.heading_rad + math.pi, 2 * math.pi) - math.pi
        droll, dpitch, dyaw = rate[3], rate[4], rate[5]
        sr, cr = np.sin(roll), np.cos(roll)
        sp, cp = np.sin(pitch), np.cos(pitch)
        sy, cy = np.sin(yaw), np.cos(yaw)
        # Euler-angle rates -> body rates (Z-Y-X).
        p = droll - sp * dyaw
        q = cr * dpitch + sr * cp * dyaw
        r = -sr * dpitch + cr * cp * dyaw
        rotation = np.empty((t.shape[0], 3, 3))
        rotation[:, 0, 0] = cy * cp
        rotation[:, 0, 1] = cy * sp * sr - sy * cr
        rotation[:, 0, 2] = cy * sp * cr + sy * sr
        rotation[:, 1, 0] = sy * cp
        rotation[:, 1, 1] = sy * sp * sr + cy * cr
        rotation[:, 1, 2] = sy * sp * cr - cy * sr
        rotation[:, 2, 0] = -sp
        rotation[:, 2, 1] = cp * sr
        rotation[:, 2, 2] = cp * cr
        gravity_up = acceleration + np.array([0.0, 0.0, GRAVITY_MPS2])
        specific_force = np.einsum("mji,mj->mi", rotation, gravity_up)
        return {
            "t_s": t, "position_m": position, "velocity_mps": velocity,
            "acceleration_mps2": acceleration, "rotation": rotation,
            "euler_rad": np.stack([roll, pitch, yaw], axis=1),
            "euler_rate_radps": np.stack([droll, dpitch, dyaw], axis=1),
            "body_rates_radps": np.stack([p, q, r], axis=1),
            "specific_force_mps2": specific_force,
        }

    def truth(self, t_s: float) -> AircraftTruth:
        """The aircraft state at time t_s [s] (any rate, any order): `sample` at one instant,
        the same figures bit for bit (tests/test_sim_aircraft_truth.py), without the
        vectorised form's per-call overhead: one numpy pass over the sinusoids, the rest on
        floats."""
        t = float(t_s)
        arg = self._omega7 * t + self._phase7
        c, s = np.cos(arg), np.sin(arg)
        x = np.sum(self._amp7 * c, axis=1)
        dx = -np.sum(self._amp_w7 * s, axis=1)
        ddx = -np.sum(self._amp_ww7 * c, axis=1)
        xi, dxi, ddxi = x[:6], dx[:6], ddx[:6]
        eta = float(x[6]) - _ENVELOPE_SIGMA ** 2
        deta, ddeta = float(dx[6]), float(ddx[6])
        env = float(np.exp(eta))
        denv = env * deta
        ddenv = env * (ddeta + deta * deta)
        value = env * xi
        rate = denv * xi + env * dxi
        accel = ddenv * xi + 2.0 * denv * dxi + env * ddxi
        position = self.setpoint_m + value[:3]
        velocity = rate[:3]
        acceleration = accel[:3]
        if self.approach_duration_s > 0.0:
            ap, av, aa = self._approach_at(t)
            position = position + ap
            velocity = velocity + av
            acceleration = acceleration + aa
        roll, pitch = float(value[3]), float(value[4])
        yaw = float(np.mod(value[5] + self.heading_rad + math.pi, 2 * math.pi) - math.pi)
        droll, dpitch, dyaw = float(rate[3]), float(rate[4]), float(rate[5])
        sr, cr = math.sin(roll), math.cos(roll)
        sp, cp = math.sin(pitch), math.cos(pitch)
        sy, cy = math.sin(yaw), math.cos(yaw)
        rotation = np.array([
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]])
        specific_force = np.einsum("ji,j->i", rotation, acceleration + _GRAVITY_UP)
        return AircraftTruth(
            t_s=t, position_m=position, velocity_mps=velocity,
            acceleration_mps2=acceleration, rotation=rotation,
            euler_rad=np.array([roll, pitch, yaw]),
            body_rates_radps=np.array([droll - sp * dyaw, cr * dpitch + sr * cp * dyaw,
                                       -sr * dpitch + cr * cp * dyaw]),
            specific_force_mps2=specific_force, tracked=True)

    def _approach_at(self, t: float):
        """`_approach` at one instant: offsets (3,) of position, velocity, acceleration (the
        same operations on floats; the powers above 2 by numpy's power, as there)."""
        T = self.approach_duration_s
        tau = min(max(t / T, 0.0), 1.0)
        inside = 1.0 if 0.0 < t < T else 0.0
        tau2 = tau * tau
        tau3, tau4, tau5 = np.power(tau, _POWERS_345).tolist()
        r = 1.0 - (10 * tau3 - 15 * tau4 + 6 * tau5)
        dr = -(30 * tau2 - 60 * tau3 + 30 * tau4) / T * inside
        ddr = -(60 * tau - 180 * tau2 + 120 * tau3) / (T * T) * inside
        d = self.approach_from_m
        return d * r, d * dr, d * ddr


_GRAVITY_UP = np.array([0.0, 0.0, GRAVITY_MPS2])
_POWERS_345 = np.array([3.0, 4.0, 5.0])


def ideal_sensor_log(aircraft, t_s, rng: np.random.Generator, *, qtm_position_sigma_m=5e-3,
                     qtm_attitude_sigma_rad=5e-5, gyro_sigma_radps=3e-3, accel_sigma_mps2=3e-2,
                     gyro_bias_radps=(0.0, 0.0, 0.0), accel_bias_mps2=(0.0, 0.0, 0.0),
                     qtm_tilt_rad: float = 0.0) -> dict[str, np.ndarray]:
    """Noisy QTM and IMU samples of a truth source at times t_s (m,), straight in numpy (no
    device bytes): for evaluating the estimator. Defaults are the source paper's sensor noise.

    `qtm_tilt_rad` tilts QTM's frame about its y axis against gravity: QTM then reports
    positions and attitudes in that tilted frame, while the IMU's specific force stays physical.
    `gyro_bias_radps`, `accel_bias_mps2` are constant body-frame IMU biases.
    Returns t_s, qtm_position_m (m, 3), qtm_euler_rad (m, 3), qtm_rotation (m, 3, 3), gyro_radps
    (m, 3), accel_mps2 (m, 3), and the truth expressed in QTM's frame: position_m, velocity_mps,
    acceleration_mps2, euler_rad (m, 3), rotation (m, 3, 3).
    """
    s = aircraft.sample(t_s)
    m = s["t_s"].shape[0]
    tilt = rotation_from_euler(0.0, qtm_tilt_rad, 0.0)       # R_gravity<-qtm
    to_qtm = tilt.T
    rotation_q = np.einsum("ij,mjk->mik", to_qtm, s["rotation"])
    euler_q = np.empty((m, 3))
    euler_q[:, 0] = np.arctan2(rotation_q[:, 2, 1], rotation_q[:, 2, 2])
    euler_q[:, 1] = -np.arcsin(np.clip(rotation_q[:, 2, 0], -1.0, 1.0))
    euler_q[:, 2] = np.arctan2(rotation_q[:, 1, 0], rotation_q[:, 0, 0])
    truth = {
        "position_m": s["position_m"] @ to_qtm.T, "velocity_mps": s["velocity_mps"] @ to_qtm.T,
        "acceleration_mps2": s["acceleration_mps2"] @ to_qtm.T, "euler_rad": euler_q,
        "rotation": rotation_q,
    }
    qtm_position = truth["position_m"] + rng.normal(0.0, qtm_position_sigma_m, (m, 3))
    qtm_euler = euler_q + rng.normal(0.0, qtm_attitude_sigma_rad, (m, 3))
    qtm_euler[:, 2] = np.mod(qtm_euler[:, 2] + math.pi, 2 * math.pi) - math.pi
    qtm_rotation = np.empty((m, 3, 3))
    for i in range(m):
        qtm_rotation[i] = rotation_from_euler(*qtm_euler[i])
    gyro = s["body_rates_radps"] + np.asarray(gyro_bias_radps) + rng.normal(
        0.0, gyro_sigma_radps, (m, 3))
    accel = s["specific_force_mps2"] + np.asarray(accel_bias_mps2) + rng.normal(
        0.0, accel_sigma_mps2, (m, 3))
    return {"t_s": s["t_s"], "qtm_position_m": qtm_position, "qtm_euler_rad": qtm_euler,
            "qtm_rotation": qtm_rotation, "gyro_radps": gyro, "accel_mps2": accel,
            "truth": truth}


__all__ = ["HoverAircraft", "ideal_sensor_log", "wind_scale", "REFERENCE_WIND_MPS"]
