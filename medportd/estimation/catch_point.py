"""The aircraft's catch point in the station frame, predicted consistently (DESIGN.md §6, §7a).

`CatchPointPredictor.update(filt, horizon_s, jerk_on)` runs once per tick after the filter's
tick. It takes the filter's estimate (world = QTM frame), transforms it into the station frame
(`frames.station_from_world`), moves it from the body origin to the catch point
(`catch_point_body_m`, body frame, e.g. the fuselage underside) and predicts it `horizon_s`
ahead (the robot's latency):

- position, velocity, acceleration of the body origin: the filter's model (constant
  acceleration), plus a constant-jerk term: the jerk is the rate of change of the filter's
  acceleration estimate, low-passed with time constant `jerk_time_constant_s`. The prediction is
  then consistent (a = v', v = p' over the horizon): the motion benchmark showed that a stale,
  constant acceleration fed to Ruckig triples the tracking error (README, motion).
- catch point: p_c = p + R r_b, v_c = v + w x (R r_b), a_c = a + w x (w x (R r_b)) with R the
  predicted attitude R_station<-body, w its angular velocity (angular acceleration neglected).
- attitude: Z-Y-X Euler angles of R_station<-body at the horizon, the yaw rate from the body
  rates (psi' = (q sin(phi) + r cos(phi)) / cos(theta)); attitude sigmas from the filter.

`horizon_s = 0` gives the current estimate without prediction (the paper's direct method; the
jerk term is off then too). Outputs are preallocated arrays, overwritten in place; nothing is
allocated per tick beyond Python floats. Station frame, SI units.
"""

from __future__ import annotations

import math

import numpy as np

from medportd.estimation.filter import Prediction
from medportd.frames import rotation_from_euler


class CatchPointPredictor:
    """`station_from_world`: a config Pose; `catch_point_body_m`: (3,) in the body frame;
    `period_s`: the tick period (for the jerk estimate)."""

    def __init__(self, station_from_world, catch_point_body_m, period_s: float,
                 jerk_time_constant_s: float):
        self.rotation_sw = rotation_from_euler(*station_from_world.rpy_rad)
        self.translation_sw = np.array(station_from_world.xyz_m, dtype=float)
        self._rsw = self.rotation_sw.tolist()
        self._tsw = self.translation_sw.tolist()
        self.catch_point_body_m = np.array(catch_point_body_m, dtype=float)
        self._rb = self.catch_point_body_m.tolist()
        self.period_s = float(period_s)
        self._alpha = (1.0 - math.exp(-self.period_s / jerk_time_constant_s)
                       if jerk_time_constant_s > 0 else 1.0)
        # outputs (station frame)
        self.valid = False
        self.position_m = np.full(3, math.nan)          # catch point, predicted
        self.velocity_mps = np.full(3, math.nan)
        self.acceleration_mps2 = np.full(3, math.nan)
        self.position_cov = np.zeros((3, 3))
        self.current_position_m = np.full(3, math.nan)  # catch point at the tick time
        self.body_position_m = np.full(3, math.nan)     # body origin at the tick time
        self.body_velocity_mps = np.full(3, math.nan)
        self.euler_rad = np.full(3, math.nan)            # roll, pitch, yaw, station frame
        self.yaw_rate_radps = math.nan
        self.attitude_sigma_rad = np.full(3, math.nan)
        self.position_sigma_m = np.full(3, math.nan)      # the estimate's 1 sigma per axis
        self.jerk_mps3 = np.zeros(3)                     # world frame, low-passed
        # scratch
        self._now = Prediction()
        self._ahead = Prediction()
        self._last_acc = [0.0, 0.0, 0.0]
        self._have_acc = False
        self._last_t = math.nan

    def reset(self) -> None:
        """Forget the jerk history (after a filter restart)."""
        self._have_acc = False
        self.jerk_mps3[:] = 0.0

    def update(self, filt, horizon_s: float, jerk_on: bool = True) -> bool:
        """Refresh every output from `filt` (a TwoStageFilter, after its tick). False (and
        `valid` False) while the filter is not initialised."""
        now = filt.predict(0.0, self._now)
        if not now.valid:
            self.valid = False
            self._have_acc = False
            return False
        # ---- jerk estimate from the change of the filtered acceleration (world frame)
        acc = now.acceleration_mps2
        jerk = self.jerk_mps3
        t = now.t_s
        last = self._last_acc
        if self._have_acc and t > self._last_t:
            inv_dt = 1.0 / (t - self._last_t)
            alpha = self._alpha
            for i in range(3):
                a = float(acc[i])
                jerk[i] += alpha * ((a - last[i]) * inv_dt - jerk[i])
                last[i] = a
        elif not self._have_acc or t < self._last_t:     # first, or the filter restarted
            for i in range(3):
                last[i] = float(acc[i])
            jerk[:] = 0.0
            self._have_acc = True
        # (the same tick again: the jerk estimate stands)
        self._last_t = t

        h = horizon_s if horizon_s > 0.0 else 0.0
        src = filt.predict(h, self._ahead) if h > 0.0 else now
        jh = h if jerk_on else 0.0
        c2, c3 = jh * jh / 2.0, jh * jh * jh / 6.0
        rsw, tsw, rb = self._rsw, self._tsw, self._rb
        sw0, sw1, sw2 = rsw

        # ---- attitude at the horizon, station frame (plain floats: a 3x3 in numpy costs more)
        e = src.euler_rad
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = _rotation(float(e[0]), float(e[1]),
                                                                float(e[2]))
        # R_sb = R_sw R_wb
        s00 = sw0[0] * a00 + sw0[1] * a10 + sw0[2] * a20
        s01 = sw0[0] * a01 + sw0[1] * a11 + sw0[2] * a21
        s02 = sw0[0] * a02 + sw0[1] * a12 + sw0[2] * a22
        s10 = sw1[0] * a00 + sw1[1] * a10 + sw1[2] * a20
        s11 = sw1[0] * a01 + sw1[1] * a11 + sw1[2] * a21
        s12 = sw1[0] * a02 + sw1[1] * a12 + sw1[2] * a22
        s20 = sw2[0] * a00 + sw2[1] * a10 + sw2[2] * a20
        s21 = sw2[0] * a01 + sw2[1] * a11 + sw2[2] * a21
        s22 = sw2[0] * a02 + sw2[1] * a12 + sw2[2] * a22
        sp_ = -s20
        pitch = math.asin(1.0 if sp_ > 1.0 else (-1.0 if sp_ < -1.0 else sp_))
        roll = math.atan2(s21, s22)
        eul = self.euler_rad
        eul[0] = roll
        eul[1] = pitch
        eul[2] = math.atan2(s10, s00)
        w = src.body_rates_radps
        wb0, wb1, wb2 = float(w[0]), float(w[1]), float(w[2])
        cp = math.cos(pitch)
        self.yaw_rate_radps = ((wb1 * math.sin(roll) + wb2 * math.cos(roll)) / cp
                               if abs(cp) > 1e-6 else 0.0)
        ec = src.euler_cov
        sig = self.attitude_sigma_rad
        for i in range(3):
            v = float(ec[i, i])
            sig[i] = math.sqrt(v) if v > 0.0 else 0.0
        # lever arm r = R_sb r_b and angular velocity w_s = R_sb w_b (station frame)
        b0, b1, b2 = rb
        r0 = s00 * b0 + s01 * b1 + s02 * b2
        r1 = s10 * b0 + s11 * b1 + s12 * b2
        r2 = s20 * b0 + s21 * b1 + s22 * b2
        w0 = s00 * wb0 + s01 * wb1 + s02 * wb2
        w1 = s10 * wb0 + s11 * wb1 + s12 * wb2
        w2 = s20 * wb0 + s21 * wb1 + s22 * wb2
        # w x r and w x (w x r)
        x0, x1, x2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0
        y0, y1, y2 = w1 * x2 - w2 * x1, w2 * x0 - w0 * x2, w0 * x1 - w1 * x0

        # ---- body origin at the horizon (world), with the jerk term, rotated to the station
        sp, sv, sa = src.position_m, src.velocity_mps, src.acceleration_mps2
        j0, j1, j2 = float(jerk[0]), float(jerk[1]), float(jerk[2])
        p0 = float(sp[0]) + j0 * c3
        p1 = float(sp[1]) + j1 * c3
        p2 = float(sp[2]) + j2 * c3
        v0 = float(sv[0]) + j0 * c2
        v1 = float(sv[1]) + j1 * c2
        v2 = float(sv[2]) + j2 * c2
        q0 = float(sa[0]) + j0 * jh
        q1 = float(sa[1]) + j1 * jh
        q2 = float(sa[2]) + j2 * jh
        pos, vel, acc_out = self.position_m, self.velocity_mps, self.acceleration_mps2
        pos[0] = sw0[0] * p0 + sw0[1] * p1 + sw0[2] * p2 + tsw[0] + r0
        pos[1] = sw1[0] * p0 + sw1[1] * p1 + sw1[2] * p2 + tsw[1] + r1
        pos[2] = sw2[0] * p0 + sw2[1] * p1 + sw2[2] * p2 + tsw[2] + r2
        vel[0] = sw0[0] * v0 + sw0[1] * v1 + sw0[2] * v2 + x0
        vel[1] = sw1[0] * v0 + sw1[1] * v1 + sw1[2] * v2 + x1
        vel[2] = sw2[0] * v0 + sw2[1] * v1 + sw2[2] * v2 + x2
        acc_out[0] = sw0[0] * q0 + sw0[1] * q1 + sw0[2] * q2 + y0
        acc_out[1] = sw1[0] * q0 + sw1[1] * q1 + sw1[2] * q2 + y1
        acc_out[2] = sw2[0] * q0 + sw2[1] * q1 + sw2[2] * q2 + y2
        # covariance: R P R^T (P diagonal in the world frame)
        pc = src.position_cov
        d0, d1, d2 = float(pc[0, 0]), float(pc[1, 1]), float(pc[2, 2])
        cov = self.position_cov
        for i in range(3):
            ri = rsw[i]
            for j in range(3):
                rj = rsw[j]
                cov[i, j] = ri[0] * rj[0] * d0 + ri[1] * rj[1] * d1 + ri[2] * rj[2] * d2

        # ---- the catch point and body origin at the tick time (recorder, tracking views);
        # the lever arm of the horizon's attitude (its rotation over the horizon is tens of
        # mrad: sub-mm at the catch point's lever)
        self.position_sigma_m[:] = now.position_sigma_m
        npw, nvw = now.position_m, now.velocity_mps
        cur, body, bvel = self.current_position_m, self.body_position_m, self.body_velocity_mps
        p0, p1, p2 = float(npw[0]), float(npw[1]), float(npw[2])
        v0, v1, v2 = float(nvw[0]), float(nvw[1]), float(nvw[2])
        lever = (r0, r1, r2)
        for i in range(3):
            row = rsw[i]
            b = row[0] * p0 + row[1] * p1 + row[2] * p2 + tsw[i]
            body[i] = b
            cur[i] = b + lever[i]
            bvel[i] = row[0] * v0 + row[1] * v1 + row[2] * v2
        self.valid = True
        return True


def _rotation(roll: float, pitch: float, yaw: float) -> tuple:
    """Rz(yaw) Ry(pitch) Rx(roll) (frames.py's convention) as nine floats, row-major."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr)
