"""Stage 1 of the filter: attitude. An extended Kalman filter on x = (p q r phi theta psi).

State and measurement are the same vector (source paper §3, eq. 1): the gyro measures the body
rates p q r [rad/s] (about body x, y, z); QTM measures the Z-Y-X Euler angles phi theta psi [rad]
(from its rotation matrix R_world<-body). The rates propagate the angles through the
Euler-angle-derivative relation

    phi'   = p + sin(phi) tan(theta) q + cos(phi) tan(theta) r
    theta' =     cos(phi) q          - sin(phi) r
    psi'   =    (sin(phi) q          + cos(phi) r) / cos(theta)

and the rates themselves are a random walk driven by white angular acceleration of spectral
density `angular_accel_psd` [(rad/s^2)^2/Hz]. Angle innovations and the roll and yaw states wrap
to (-pi, pi] (yaw may cross +-pi in hover; pitch stays well inside +-pi/2).

Storage: `x` is a preallocated list of 6 floats and `P` a list of 6 row lists (kept symmetric),
updated in place; the arithmetic is written out in plain floats (the kernels at the end of the
file) because at 6x6 a numpy call costs more in overhead (~1 us each on the target) than the
arithmetic itself, and the tick budget is 100 us for both stages. Nothing here raises
on bad numbers: a non-finite innovation gives a non-finite distance, which the gate rejects.
"""

from __future__ import annotations

import math

import numpy as np

from medportd.estimation.gate import Gate, GateVerdict
from medportd.frames import wrap_pi

ACCEPT = GateVerdict.ACCEPT
RATES = 0        # first index of the body rates p q r
ANGLES = 3       # first index of the Euler angles phi theta psi


class AttitudeStage:
    """Stage 1 EKF. Units: rad, rad/s, s. Frames: rates in the body frame, angles Z-Y-X of
    R_world<-body.

    `gyro_sigma_radps`, `attitude_sigma_rad`: measurement noise (1 sigma per axis).
    `angular_accel_psd`: process noise of the rates [(rad/s^2)^2/Hz].
    `gyro_gate`, `attitude_gate`: `Gate` objects owned by the caller (counters live there).
    """

    def __init__(self, *, gyro_sigma_radps: float, attitude_sigma_rad: float,
                 angular_accel_psd: float, initial_rate_sigma_radps: float,
                 gyro_gate: Gate, attitude_gate: Gate):
        self.x = [0.0] * 6
        self.P = [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
        self.initialized = False
        self.gyro_gate = gyro_gate
        self.attitude_gate = attitude_gate
        self.r_gyro = gyro_sigma_radps ** 2
        self.r_attitude = attitude_sigma_rad ** 2
        self.angular_accel_psd = angular_accel_psd
        self._initial_rate_var = initial_rate_sigma_radps ** 2
        self._y = [0.0, 0.0, 0.0]

    # -- initialisation and reset -----------------------------------------------------------

    def initialize(self, euler_rad, rates_radps=None) -> None:
        """Start from a measured attitude (3,) [rad] (and the gyro's rates (3,) if given)."""
        for row in self.P:
            for j in range(6):
                row[j] = 0.0
        for i in range(3):
            self.x[ANGLES + i] = float(euler_rad[i])
            self.P[ANGLES + i][ANGLES + i] = self.r_attitude
            if rates_radps is not None:
                self.x[RATES + i] = float(rates_radps[i])
                self.P[RATES + i][RATES + i] = self.r_gyro
            else:
                self.x[RATES + i] = 0.0
                self.P[RATES + i][RATES + i] = self._initial_rate_var
        self.initialized = True

    def _reset_block(self, start: int, z, variance: float) -> None:
        P = self.P
        for k in range(start, start + 3):
            for j in range(6):
                P[k][j] = 0.0
                P[j][k] = 0.0
            P[k][k] = variance
            self.x[k] = float(z[k - start])

    # -- corrections --------------------------------------------------------------------------

    def _correct_block(self, b: int, z, variance: float, gate: Gate, wrap: bool) -> GateVerdict:
        x = self.x
        y0 = float(z[0]) - x[b]
        y1 = float(z[1]) - x[b + 1]
        y2 = float(z[2]) - x[b + 2]
        if wrap:
            y0, y1, y2 = wrap_pi(y0), wrap_pi(y1), wrap_pi(y2)
            verdict = _correct_block(x, self.P, 3, y0, y1, y2, variance, gate)
            if verdict == ACCEPT:
                x[3], x[5] = wrap_pi(x[3]), wrap_pi(x[5])
        else:
            verdict = _correct_block(x, self.P, 0, y0, y1, y2, variance, gate)
        if verdict == GateVerdict.RESET:
            y = self._y
            y[0], y[1], y[2] = x[b] + y0, x[b + 1] + y1, x[b + 2] + y2
            self._reset_block(b, y, variance)
        return verdict

    def correct_gyro(self, gyro_radps) -> GateVerdict:
        """Fuse one gyro sample (p, q, r) (3,) [rad/s], body frame."""
        return self._correct_block(RATES, gyro_radps, self.r_gyro, self.gyro_gate, False)

    def correct_attitude(self, euler_rad) -> GateVerdict:
        """Fuse one QTM attitude (roll, pitch, yaw) (3,) [rad], Z-Y-X of R_world<-body."""
        return self._correct_block(ANGLES, euler_rad, self.r_attitude, self.attitude_gate, True)

    # -- prediction -----------------------------------------------------------------------------

    def propagate(self, x, P, dt: float, x_out, P_out) -> None:
        """Propagate (x, P) by dt [s] into (x_out, P_out) (6 floats, 6 row lists); in place
        allowed. EKF: F = d(f)/d(x) at x, P_out = F P F^T + Q(dt)."""
        _propagate(x, P, dt, self.angular_accel_psd, x_out, P_out)

    def predict(self, dt: float) -> None:
        """Advance the state by dt [s] (the paper's single prediction per tick)."""
        self.propagate(self.x, self.P, dt, self.x, self.P)

    # -- views (tests and benchmarks; these allocate) ------------------------------------------

    def state(self) -> np.ndarray:
        return np.array(self.x)

    def covariance(self) -> np.ndarray:
        return np.array(self.P)


# ---- the unrolled kernels ---------------------------------------------------------------------
# Written out element by element from the matrix forms (block update K = P H^T S^-1,
# P -= K H P; propagation P = F P F^T + Q with F's sparsity); the tests compare them with the
# matrix forms (test_attitude_correction_equals_the_textbook_update) and with finite differences
# (test_attitude_propagation_jacobian_matches_finite_differences).

def _correct_block(x, P, b, y0, y1, y2, variance, gate):
    """Block update of the state indices b..b+2 (0: the rates, 3: the angles) with innovation
    y and isotropic measurement variance; returns the gate verdict (state untouched unless
    ACCEPT)."""
    R0, R1, R2 = P[b], P[b + 1], P[b + 2]
    a0, a1, a2, a3, a4, a5 = R0
    b0, b1, b2, b3, b4, b5 = R1
    c0, c1, c2, c3, c4, c5 = R2
    sa, sb, sc = R0[b] + variance, R0[b + 1], R0[b + 2]
    sd, se, sf = R1[b + 1] + variance, R1[b + 2], R2[b + 2] + variance
    c00 = sd * sf - se * se
    c01 = sc * se - sb * sf
    c02 = sb * se - sc * sd
    det = sa * c00 + sb * c01 + sc * c02
    if not det > 0.0:
        return gate.judge(math.nan)
    inv = 1.0 / det
    s00, s01, s02 = c00 * inv, c01 * inv, c02 * inv
    s11 = (sa * sf - sc * sc) * inv
    s12 = (sb * sc - sa * se) * inv
    s22 = (sa * sd - sb * sb) * inv
    w0 = s00 * y0 + s01 * y1 + s02 * y2
    w1 = s01 * y0 + s11 * y1 + s12 * y2
    w2 = s02 * y0 + s12 * y1 + s22 * y2
    verdict = gate.judge(y0 * w0 + y1 * w1 + y2 * w2)
    if verdict != ACCEPT:
        return verdict
    # K = P[:, b:b+3] S^-1 (P[i, b+k] = P[b+k, i]); x += K y
    k00 = a0 * s00 + b0 * s01 + c0 * s02
    k01 = a0 * s01 + b0 * s11 + c0 * s12
    k02 = a0 * s02 + b0 * s12 + c0 * s22
    k10 = a1 * s00 + b1 * s01 + c1 * s02
    k11 = a1 * s01 + b1 * s11 + c1 * s12
    k12 = a1 * s02 + b1 * s12 + c1 * s22
    k20 = a2 * s00 + b2 * s01 + c2 * s02
    k21 = a2 * s01 + b2 * s11 + c2 * s12
    k22 = a2 * s02 + b2 * s12 + c2 * s22
    k30 = a3 * s00 + b3 * s01 + c3 * s02
    k31 = a3 * s01 + b3 * s11 + c3 * s12
    k32 = a3 * s02 + b3 * s12 + c3 * s22
    k40 = a4 * s00 + b4 * s01 + c4 * s02
    k41 = a4 * s01 + b4 * s11 + c4 * s12
    k42 = a4 * s02 + b4 * s12 + c4 * s22
    k50 = a5 * s00 + b5 * s01 + c5 * s02
    k51 = a5 * s01 + b5 * s11 + c5 * s12
    k52 = a5 * s02 + b5 * s12 + c5 * s22
    x[0] += k00 * y0 + k01 * y1 + k02 * y2
    x[1] += k10 * y0 + k11 * y1 + k12 * y2
    x[2] += k20 * y0 + k21 * y1 + k22 * y2
    x[3] += k30 * y0 + k31 * y1 + k32 * y2
    x[4] += k40 * y0 + k41 * y1 + k42 * y2
    x[5] += k50 * y0 + k51 * y1 + k52 * y2
    # P -= K P[b:b+3, :]
    # (symmetric: the upper triangle is computed, both halves are written)
    p00, p01, p02, p03, p04, p05 = P[0]
    p10, p11, p12, p13, p14, p15 = P[1]
    p20, p21, p22, p23, p24, p25 = P[2]
    p30, p31, p32, p33, p34, p35 = P[3]
    p40, p41, p42, p43, p44, p45 = P[4]
    p50, p51, p52, p53, p54, p55 = P[5]
    u00 = p00 - (k00 * a0 + k01 * b0 + k02 * c0)
    u01 = p01 - (k00 * a1 + k01 * b1 + k02 * c1)
    u02 = p02 - (k00 * a2 + k01 * b2 + k02 * c2)
    u03 = p03 - (k00 * a3 + k01 * b3 + k02 * c3)
    u04 = p04 - (k00 * a4 + k01 * b4 + k02 * c4)
    u05 = p05 - (k00 * a5 + k01 * b5 + k02 * c5)
    u11 = p11 - (k10 * a1 + k11 * b1 + k12 * c1)
    u12 = p12 - (k10 * a2 + k11 * b2 + k12 * c2)
    u13 = p13 - (k10 * a3 + k11 * b3 + k12 * c3)
    u14 = p14 - (k10 * a4 + k11 * b4 + k12 * c4)
    u15 = p15 - (k10 * a5 + k11 * b5 + k12 * c5)
    u22 = p22 - (k20 * a2 + k21 * b2 + k22 * c2)
    u23 = p23 - (k20 * a3 + k21 * b3 + k22 * c3)
    u24 = p24 - (k20 * a4 + k21 * b4 + k22 * c4)
    u25 = p25 - (k20 * a5 + k21 * b5 + k22 * c5)
    u33 = p33 - (k30 * a3 + k31 * b3 + k32 * c3)
    u34 = p34 - (k30 * a4 + k31 * b4 + k32 * c4)
    u35 = p35 - (k30 * a5 + k31 * b5 + k32 * c5)
    u44 = p44 - (k40 * a4 + k41 * b4 + k42 * c4)
    u45 = p45 - (k40 * a5 + k41 * b5 + k42 * c5)
    u55 = p55 - (k50 * a5 + k51 * b5 + k52 * c5)
    P[0][:] = (u00, u01, u02, u03, u04, u05)
    P[1][:] = (u01, u11, u12, u13, u14, u15)
    P[2][:] = (u02, u12, u22, u23, u24, u25)
    P[3][:] = (u03, u13, u23, u33, u34, u35)
    P[4][:] = (u04, u14, u24, u34, u44, u45)
    P[5][:] = (u05, u15, u25, u35, u45, u55)
    return verdict


def _propagate(x, P, dt, q_alpha, x_out, P_out):
    """EKF propagation of (x, P) by dt into (x_out, P_out) (in place allowed):
    F = I + dt d(f)/d(x) with f the Euler-angle-derivative model, P_out = F P F^T + Q.
    F has the sparsity of the model: rows 0..2 (the rates) are the identity."""
    p, q, r, phi, theta, psi = x
    sphi, cphi = math.sin(phi), math.cos(phi)
    ctheta = math.cos(theta)
    if abs(ctheta) < 1e-6:               # gimbal lock: keep the propagation finite
        ctheta = math.copysign(1e-6, ctheta)
    ttheta = math.sin(theta) / ctheta
    sec = 1.0 / ctheta
    sq_cr = sphi * q + cphi * r
    cq_sr = cphi * q - sphi * r
    # F rows 3..5: f3 = (dt, f31, f32, f33, f34, 0), f4 = (0, f41, f42, f43, 1, 0),
    # f5 = (0, f51, f52, f53, f54, 1)
    f31, f32 = sphi * ttheta * dt, cphi * ttheta * dt
    f33, f34 = 1.0 + cq_sr * ttheta * dt, sq_cr * sec * sec * dt
    f41, f42, f43 = cphi * dt, -sphi * dt, -sq_cr * dt
    f51, f52 = sphi * sec * dt, cphi * sec * dt
    f53, f54 = cq_sr * sec * dt, sq_cr * sec * ttheta * dt
    p00, p01, p02, p03, p04, p05 = P[0]
    p10, p11, p12, p13, p14, p15 = P[1]
    p20, p21, p22, p23, p24, p25 = P[2]
    p30, p31, p32, p33, p34, p35 = P[3]
    p40, p41, p42, p43, p44, p45 = P[4]
    p50, p51, p52, p53, p54, p55 = P[5]
    # M = rows 3..5 of F P
    m30 = dt * p00 + f31 * p10 + f32 * p20 + f33 * p30 + f34 * p40
    m40 = f41 * p10 + f42 * p20 + f43 * p30 + p40
    m50 = f51 * p10 + f52 * p20 + f53 * p30 + f54 * p40 + p50
    m31 = dt * p01 + f31 * p11 + f32 * p21 + f33 * p31 + f34 * p41
    m41 = f41 * p11 + f42 * p21 + f43 * p31 + p41
    m51 = f51 * p11 + f52 * p21 + f53 * p31 + f54 * p41 + p51
    m32 = dt * p02 + f31 * p12 + f32 * p22 + f33 * p32 + f34 * p42
    m42 = f41 * p12 + f42 * p22 + f43 * p32 + p42
    m52 = f51 * p12 + f52 * p22 + f53 * p32 + f54 * p42 + p52
    m33 = dt * p03 + f31 * p13 + f32 * p23 + f33 * p33 + f34 * p43
    m43 = f41 * p13 + f42 * p23 + f43 * p33 + p43
    m53 = f51 * p13 + f52 * p23 + f53 * p33 + f54 * p43 + p53
    m34 = dt * p04 + f31 * p14 + f32 * p24 + f33 * p34 + f34 * p44
    m44 = f41 * p14 + f42 * p24 + f43 * p34 + p44
    m54 = f51 * p14 + f52 * p24 + f53 * p34 + f54 * p44 + p54
    m35 = dt * p05 + f31 * p15 + f32 * p25 + f33 * p35 + f34 * p45
    m45 = f41 * p15 + f42 * p25 + f43 * p35 + p45
    m55 = f51 * p15 + f52 * p25 + f53 * p35 + f54 * p45 + p55
    # (F P F^T)[3+a][3+b] = M[3+a] . f[3+b]
    n33 = dt * m30 + f31 * m31 + f32 * m32 + f33 * m33 + f34 * m34
    n34 = f41 * m31 + f42 * m32 + f43 * m33 + m34
    n35 = f51 * m31 + f52 * m32 + f53 * m33 + f54 * m34 + m35
    n44 = f41 * m41 + f42 * m42 + f43 * m43 + m44
    n45 = f51 * m41 + f52 * m42 + f53 * m43 + f54 * m44 + m45
    n55 = f51 * m51 + f52 * m52 + f53 * m53 + f54 * m54 + m55
    qr = q_alpha * dt
    qc = q_alpha * dt * dt * 0.5
    qa = q_alpha * dt * dt * dt / 3.0
    # rows 0..2 of F P F^T: (P F^T)[i] = (P[i][0..2], M[3..5][i]) by symmetry
    P_out[0][:] = (p00 + qr, p01, p02, m30 + qc, m40, m50)
    P_out[1][:] = (p10, p11 + qr, p12, m31, m41 + qc, m51)
    P_out[2][:] = (p20, p21, p22 + qr, m32, m42, m52 + qc)
    P_out[3][:] = (m30 + qc, m31, m32, n33 + qa, n34, n35)
    P_out[4][:] = (m40, m41 + qc, m42, n34, n44 + qa, n45)
    P_out[5][:] = (m50, m51, m52 + qc, n35, n45, n55 + qa)
    x_out[0], x_out[1], x_out[2] = p, q, r
    x_out[3] = wrap_pi(phi + (p + ttheta * sq_cr) * dt)
    x_out[4] = theta + cq_sr * dt
    x_out[5] = wrap_pi(psi + sq_cr * sec * dt)
