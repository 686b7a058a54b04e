"""The IMU's specific-force bias in the body frame (beyond the paper).

The position stage models the rotated specific force as `a + a_off` with a world-frame offset
that is a slow random walk (source paper §3: gravity and the tilt of QTM's z axis against gravity
are constant in the world frame). An accelerometer bias b is constant in the *body* frame: in the
world frame it is R(t) b and turns with the attitude. A hover's yaw wanders by ~0.1 rad 1 sigma
(paper: 3 sigma 0.31 rad), so a 0.07 m/s^2 horizontal bias moves by ~0.007 m/s^2 within
seconds; a random walk slow enough to be quiet cannot follow that and one fast enough to follow
it is noisy
(benchmarks/filter_eval.py, bias+tilt rows: offset error p95 0.014 m/s^2 with the walk alone).

So the total offset is split into its physical parts, o_total(t) = g_world + R(t) b, fitted by
least squares over an exponential window (time constant `window_s`) of the stage's own offset
estimate z_k = o_k + R_k b_hat: the stage still separates the offset from the acceleration with
QTM's positions; the fit adds the known R(t). The bias is fed back: the body specific force
enters the stage as R (f - b_hat), so the stage's offset only has to follow
g_world + R (b - b_hat), a constant once the fit has converged. When b_hat moves by d, the
caller moves the stage's offsets by -R d (`update`'s `shift_out`), so the total offset does not
jump; without that transfer the fit would read its own correction back from z and run away.
The price of this simple loop: b_hat converges only as fast as the stage's offset follows the
rotating residual R (b - b_hat) (time constant ~2 s at the default offset_psd), not at once;
a large bias takes minutes (README, Estimation).

Only the body x and y components are fitted. A body z bias appears in the world as
b_z (theta, -phi, 1) and would be told from the world offset by roll and pitch alone, but in
hover a tilt is what accelerates the aircraft horizontally (a ~ g tilt), so any acceleration
leaking into the stage's offset would be fitted as b_z (it was: -0.1 for a true +0.05). Left to
the world offset, b_z costs |b_z| tilt (0.05 * 0.03 = 0.0015 m/s^2). Body x and y turn mostly
with yaw, which does not accelerate the aircraft.

With weights beta^age (beta = exp(-period/window)), N = sum w, S = sum w R_k[:, 0:2],
Z = sum w z_k, W = sum w R_k[:, 0:2]^T z_k, the normal equations of z_k = g + R_k[:, 0:2] b
reduce (R's columns are unit vectors and orthogonal) to the 2x2 system

    ((1 + lambda) N I - S^T S / N) b = W - S^T Z / N

N I - S^T S / N is N times the spread of those two body axes over the window: a direction the
attitude has not turned through is not separable from the world offset, and lambda =
`min_excursion_rad`^2 leaves it there (b -> 0) instead of fitting noise. Plain Python floats,
~70 operations per update, no allocation.
"""

from __future__ import annotations

import math


class BodyAccelBias:
    """Body-frame specific-force bias [m/s^2], fitted from the position stage's offsets.

    `window_s`: time constant of the exponential window [s] (0 disables the fit: b stays 0
    and the filter is the paper's). `period_s`: the tick period [s]. `min_excursion_rad`:
    RMS attitude excursion below which a bias direction is not fitted (regularisation).
    """

    def __init__(self, *, window_s: float, period_s: float, min_excursion_rad: float):
        self.enabled = window_s > 0.0
        self._beta = math.exp(-period_s / window_s) if self.enabled else 0.0
        self._lambda = min_excursion_rad * min_excursion_rad
        self.bias_body_mps2 = [0.0, 0.0, 0.0]
        self.updates = 0
        # R_world<-body of the last `to_world`, row-major
        self._r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        self._n = 0.0
        self._s = [0.0] * 6   # sum w R[:, 0:2], row-major
        self._z = [0.0] * 3
        self._w = [0.0] * 2

    def to_world(self, roll: float, pitch: float, yaw: float, body_mps2, out: list) -> None:
        """out = R(roll, pitch, yaw) (body - b) [m/s^2]: the bias-corrected body specific force
        (3,) rotated into the world frame with Z-Y-X angles [rad] (R is kept for `update` and
        `add_world_bias`)."""
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        cy, sy = math.cos(yaw), math.sin(yaw)
        r = self._r
        r[0] = cy * cp
        r[1] = cy * sp * sr - sy * cr
        r[2] = cy * sp * cr + sy * sr
        r[3] = sy * cp
        r[4] = sy * sp * sr + cy * cr
        r[5] = sy * sp * cr - cy * sr
        r[6] = -sp
        r[7] = cp * sr
        r[8] = cp * cr
        b = self.bias_body_mps2
        bx = float(body_mps2[0]) - b[0]
        by = float(body_mps2[1]) - b[1]
        bz = float(body_mps2[2]) - b[2]
        out[0] = r[0] * bx + r[1] * by + r[2] * bz
        out[1] = r[3] * bx + r[4] * by + r[5] * bz
        out[2] = r[6] * bx + r[7] * by + r[8] * bz

    def add_world_bias(self, out) -> None:
        """out (3,) += R b [m/s^2], with the rotation of the last `to_world`."""
        r, b = self._r, self.bias_body_mps2
        b0, b1, b2 = b
        out[0] += r[0] * b0 + r[1] * b1 + r[2] * b2
        out[1] += r[3] * b0 + r[4] * b1 + r[5] * b2
        out[2] += r[6] * b0 + r[7] * b1 + r[8] * b2

    def update(self, ox: float, oy: float, oz: float, shift_out: list) -> bool:
        """One sample of the stage's world-frame offset (after this tick's corrections, with the
        rotation of this tick's `to_world`); refits b. Returns True when b moved; then
        `shift_out` (3 floats) is R (b_new - b_old) [m/s^2], which the caller subtracts from
        the stage's offsets so that the total offset does not jump."""
        if not self.enabled:
            return False
        b = self.bias_body_mps2
        b0, b1, b2 = b
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = self._r
        # the total offset of this tick: the stage's part plus the bias fed back
        zx = ox + r0 * b0 + r1 * b1 + r2 * b2
        zy = oy + r3 * b0 + r4 * b1 + r5 * b2
        zz = oz + r6 * b0 + r7 * b1 + r8 * b2
        if not math.isfinite(zx + zy + zz):
            return False
        beta = self._beta
        n = self._n = beta * self._n + 1.0
        s, z, w = self._s, self._z, self._w
        # the first two columns of R only: the body z bias is not fitted (module docstring)
        s[:] = (beta * s[0] + r0, beta * s[1] + r1, beta * s[2] + r3, beta * s[3] + r4,
                beta * s[4] + r6, beta * s[5] + r7)
        z[0] = beta * z[0] + zx
        z[1] = beta * z[1] + zy
        z[2] = beta * z[2] + zz
        w[0] = beta * w[0] + r0 * zx + r3 * zy + r6 * zz
        w[1] = beta * w[1] + r1 * zx + r4 * zy + r7 * zz
        self.updates += 1
        # M = (1 + lambda) N I - S^T S / N, rhs = W - S^T Z / N (S: R's first two columns)
        s00, s01, s10, s11, s20, s21 = s
        inv_n = 1.0 / n
        d = (1.0 + self._lambda) * n
        m00 = d - (s00 * s00 + s10 * s10 + s20 * s20) * inv_n
        m01 = -(s00 * s01 + s10 * s11 + s20 * s21) * inv_n
        m11 = d - (s01 * s01 + s11 * s11 + s21 * s21) * inv_n
        z0, z1, z2 = z
        h0 = w[0] - (s00 * z0 + s10 * z1 + s20 * z2) * inv_n
        h1 = w[1] - (s01 * z0 + s11 * z1 + s21 * z2) * inv_n
        det = m00 * m11 - m01 * m01
        if not det > 0.0:
            return False
        inv = 1.0 / det
        d0 = (m11 * h0 - m01 * h1) * inv - b[0]
        d1 = (m00 * h1 - m01 * h0) * inv - b[1]
        b[0] += d0
        b[1] += d1
        # what moved into the body bias leaves the world offsets: the total is unchanged now
        shift_out[0] = r0 * d0 + r1 * d1
        shift_out[1] = r3 * d0 + r4 * d1
        shift_out[2] = r6 * d0 + r7 * d1
        return True
