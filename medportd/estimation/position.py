"""Stage 2 of the filter: position. A linear Kalman filter on the paper's 12 states.

State (source paper §3, eq. 2), world (QTM) frame:
    (a_x a_y a_z  u v w  x y z  a_off,x a_off,y a_off,z)
acceleration [m/s^2], velocity [m/s], position [m], acceleration offset [m/s^2].
Measurement (eq. 3): (a_x a_y a_z x y z) -- the IMU's body specific force rotated into the world
frame with the stage-1 attitude, and QTM's position. The rotated specific force is modelled as
`a + a_off`: the offset absorbs gravity (+g on z) and the tilt of QTM's z axis against gravity
(and, slowly varying, an IMU bias), so it starts at (0, 0, g) and is a near-constant random walk.

Dynamics per axis: white jerk of spectral density `jerk_psd` [(m/s^3)^2/Hz] drives the
acceleration (a random walk), v' = a, x' = v (constant-acceleration prediction: the paper's
"quadratic prediction"); the offset is a random walk of density `offset_psd` [(m/s^2)^2/Hz].

Why it is stored per axis and in plain floats: F, Q, H and R are the same for every axis and do
not couple the axes (R is isotropic, and sigma^2 I rotated is sigma^2 I), so the 12x12
covariance stays block diagonal with three symmetric 4x4 blocks in the order (a, v, x, a_off):
10 numbers per axis, and every measurement is a scalar per axis, with no matrix inverse. At
these sizes a numpy call costs more in overhead (~1 us) than the arithmetic, so the update is
written out on preallocated Python lists of floats: `x[axis] = [a, v, x, off]`,
`P[axis] = [aa, av, ax, ao, vv, vx, vo, xx, xo, oo]`. This is exactly the paper's 12-state
filter; `paper_matrices`, `paper_state` and `paper_covariance` give it in the paper's ordering,
and benchmarks/filter_vs_filterpy.py checks it against filterpy's KalmanFilter to 1e-9.
"""

from __future__ import annotations

import numpy as np

from medportd.estimation.gate import Gate, GateVerdict

A, V, X, OFF = 0, 1, 2, 3        # per-axis state order
# index of (i, j) in the 10-element upper triangle of a 4x4 block
_TRI = ((0, 1, 2, 3), (1, 4, 5, 6), (2, 5, 7, 8), (3, 6, 8, 9))


def paper_index(axis: int, component: int) -> int:
    """Index in the paper's 12-vector of (axis 0..2, component A/V/X/OFF)."""
    return component * 3 + axis


def propagate_axis(x: list, P: list, dt: float, q: float, q_off: float, x_out: list,
                   P_out: list) -> None:
    """One axis: (x, P) propagated by dt [s] into (x_out, P_out) (may be the same lists)."""
    h2 = 0.5 * dt * dt
    a, v, p, o = x
    aa, av, ax, ao, vv, vx, vo, xx, xo, oo = P
    # u_v = F_v P, u_x = F_x P (rows of F P)
    uva, uvv, uvx, uvo = av + dt * aa, vv + dt * av, vx + dt * ax, vo + dt * ao
    uxa = ax + dt * av + h2 * aa
    uxv = vx + dt * vv + h2 * av
    uxx = xx + dt * vx + h2 * ax
    uxo = xo + dt * vo + h2 * ao
    dt2 = dt * dt
    qdt2 = q * dt2
    P_out[:] = (aa + q * dt, av + dt * aa + qdt2 * 0.5, ax + dt * av + h2 * aa + qdt2 * dt / 6.0,
                ao, uvv + dt * uva + qdt2 * dt / 3.0,
                uvx + dt * uvv + h2 * uva + qdt2 * dt2 / 8.0, uvo,
                uxx + dt * uxv + h2 * uxa + qdt2 * dt2 * dt / 20.0, uxo, oo + q_off * dt)
    x_out[:] = (a, v + a * dt, p + v * dt + a * h2, o)


def _update_axis(x: list, P: list, ph0: float, ph1: float, ph2: float, ph3: float, s: float,
                 y: float) -> None:
    """Scalar update of one axis: P H^T = (ph0..ph3), innovation variance s, innovation y."""
    g = y / s
    x0, x1, x2, x3 = x
    x[:] = (x0 + ph0 * g, x1 + ph1 * g, x2 + ph2 * g, x3 + ph3 * g)
    k0, k1, k2, k3 = ph0 / s, ph1 / s, ph2 / s, ph3 / s
    aa, av, ax, ao, vv, vx, vo, xx, xo, oo = P
    P[:] = (aa - k0 * ph0, av - k0 * ph1, ax - k0 * ph2, ao - k0 * ph3, vv - k1 * ph1,
            vx - k1 * ph2, vo - k1 * ph3, xx - k2 * ph2, xo - k2 * ph3, oo - k3 * ph3)


class PositionStage:
    """Stage 2 linear KF. Units m, m/s, m/s^2, s; world (QTM) frame.

    `position_sigma_m`, `accel_sigma_mps2`: measurement noise (1 sigma per axis).
    `jerk_psd`, `offset_psd`: process noise densities. `gravity_mps2`: initial z offset.
    `position_gate`, `accel_gate`: `Gate` objects owned by the caller (counters live there).
    """

    def __init__(self, *, position_sigma_m: float, accel_sigma_mps2: float, jerk_psd: float,
                 offset_psd: float, gravity_mps2: float, initial_velocity_sigma_mps: float,
                 initial_accel_sigma_mps2: float, initial_offset_sigma_mps2: float,
                 position_gate: Gate, accel_gate: Gate):
        self.x = [[0.0] * 4 for _ in range(3)]
        self.P = [[0.0] * 10 for _ in range(3)]
        self.initialized = False
        self.position_gate = position_gate
        self.accel_gate = accel_gate
        self.r_position = position_sigma_m ** 2
        self.r_accel = accel_sigma_mps2 ** 2
        self.jerk_psd = jerk_psd
        self.offset_psd = offset_psd
        self.gravity_mps2 = gravity_mps2
        self._initial_var = (initial_accel_sigma_mps2 ** 2, initial_velocity_sigma_mps ** 2,
                             0.0, initial_offset_sigma_mps2 ** 2)
        self._y = [0.0, 0.0, 0.0]
        self._s = [0.0, 0.0, 0.0]

    # -- initialisation and reset -------------------------------------------------------------

    def initialize(self, position_m) -> None:
        """Start at a measured position (3,) [m], at rest, with offsets (0, 0, g)."""
        for axis in range(3):
            x, P = self.x[axis], self.P[axis]
            x[A], x[V], x[X] = 0.0, 0.0, float(position_m[axis])
            x[OFF] = self.gravity_mps2 if axis == 2 else 0.0
            for k in range(10):
                P[k] = 0.0
            P[0] = self._initial_var[A]
            P[4] = self._initial_var[V]
            P[7] = self.r_position
            P[9] = self._initial_var[OFF]
        self.initialized = True

    def _reset_component(self, axis: int, component: int, value: float, variance: float):
        P = self.P[axis]
        for j in range(4):
            P[_TRI[component][j]] = 0.0
        P[_TRI[component][component]] = variance
        self.x[axis][component] = value

    # -- corrections ----------------------------------------------------------------------------

    def correct_position(self, position_m, age_s: float = 0.0) -> GateVerdict:
        """Fuse one QTM position (3,) [m], world frame, captured `age_s` [s] before the state's
        time. Gated as one 3-vector.

        A sample of age tau measures the position tau ago; under the stage's own
        constant-acceleration model that is x - tau v + tau^2/2 a of the current state, so the
        measurement row is H = (tau^2/2, -tau, 1, 0) in (a, v, x, off) and the correction
        lands on the present, not tau in the past (the retrodiction's process noise,
        q tau^5 / 20, is added to the measurement variance)."""
        y, s, r = self._y, self._s, self.r_position
        d2 = 0.0
        if age_s > 0.0:
            h_a = 0.5 * age_s * age_s
            h_v = -age_s
            r += self.jerk_psd * age_s ** 5 / 20.0
            for axis in range(3):
                xa, P = self.x[axis], self.P[axis]
                yi = float(position_m[axis]) - (xa[X] + h_v * xa[V] + h_a * xa[A])
                aa, av, ax, ao, vv, vx, vo, xx, xo, oo = P
                ph1 = av * h_a + vv * h_v + vx
                ph2 = ax * h_a + vx * h_v + xx
                si = h_a * (aa * h_a + av * h_v + ax) + h_v * ph1 + ph2 + r
                y[axis] = yi
                s[axis] = si
                d2 += yi * yi / si
        else:
            for axis in range(3):
                yi = float(position_m[axis]) - self.x[axis][X]
                si = self.P[axis][7] + r
                y[axis] = yi
                s[axis] = si
                d2 += yi * yi / si
        verdict = self.position_gate.judge(d2)
        if verdict == GateVerdict.ACCEPT:
            if age_s > 0.0:
                for axis in range(3):
                    P = self.P[axis]
                    aa, av, ax, ao, vv, vx, vo, xx, xo, oo = P
                    _update_axis(self.x[axis], P, aa * h_a + av * h_v + ax,
                                 av * h_a + vv * h_v + vx, ax * h_a + vx * h_v + xx,
                                 ao * h_a + vo * h_v + xo, s[axis], y[axis])
                return verdict
            for axis in range(3):
                P = self.P[axis]
                _update_axis(self.x[axis], P, P[2], P[5], P[7], P[8], s[axis], y[axis])
        elif verdict == GateVerdict.RESET:
            # A real jump: take the measured position; keep the velocity estimate but give it
            # its initial uncertainty, so the next corrections can move it freely.
            for axis in range(3):
                self._reset_component(axis, X, float(position_m[axis]), r)
                self._reset_component(axis, V, self.x[axis][V], self._initial_var[V])
        return verdict

    def correct_accel(self, accel_world_mps2) -> GateVerdict:
        """Fuse one specific force (3,) [m/s^2] already rotated into the world frame."""
        y, s, r = self._y, self._s, self.r_accel
        d2 = 0.0
        for axis in range(3):
            x, P = self.x[axis], self.P[axis]
            yi = float(accel_world_mps2[axis]) - x[A] - x[OFF]
            si = P[0] + 2.0 * P[3] + P[9] + r
            y[axis] = yi
            s[axis] = si
            d2 += yi * yi / si
        verdict = self.accel_gate.judge(d2)
        if verdict == GateVerdict.ACCEPT:
            for axis in range(3):
                P = self.P[axis]
                _update_axis(self.x[axis], P, P[0] + P[3], P[1] + P[6], P[2] + P[8],
                             P[3] + P[9], s[axis], y[axis])
        elif verdict == GateVerdict.RESET:
            for axis in range(3):
                self._reset_component(axis, A, float(accel_world_mps2[axis])
                                      - self.x[axis][OFF], r)
        return verdict

    # -- prediction -----------------------------------------------------------------------------

    def propagate(self, x, P, dt: float, x_out, P_out) -> None:
        """Propagate per-axis lists (x, P) by dt [s] into (x_out, P_out); in place allowed."""
        q, q_off = self.jerk_psd, self.offset_psd
        for axis in range(3):
            propagate_axis(x[axis], P[axis], dt, q, q_off, x_out[axis], P_out[axis])

    def predict(self, dt: float) -> None:
        """Advance the state by dt [s] (the paper's single prediction per tick)."""
        self.propagate(self.x, self.P, dt, self.x, self.P)

    # -- views (set-up, tests and benchmarks; these allocate) -----------------------------------

    def block(self, axis: int) -> np.ndarray:
        """One axis's 4x4 covariance block (a, v, x, off)."""
        P = self.P[axis]
        return np.array([[P[_TRI[i][j]] for j in range(4)] for i in range(4)])

    def paper_matrices(self, dt: float) -> dict[str, np.ndarray]:
        """F (12,12), Q (12,12), H_position (3,12), H_accel (3,12), R_position, R_accel (3,3)
        in the paper's state order, for dt [s] (the model this stage implements)."""
        q = self.jerk_psd
        F1 = np.eye(4)
        F1[V, A] = dt
        F1[X, A] = 0.5 * dt * dt
        F1[X, V] = dt
        Q1 = np.zeros((4, 4))
        Q1[A, A] = q * dt
        Q1[A, V] = Q1[V, A] = q * dt ** 2 / 2.0
        Q1[A, X] = Q1[X, A] = q * dt ** 3 / 6.0
        Q1[V, V] = q * dt ** 3 / 3.0
        Q1[V, X] = Q1[X, V] = q * dt ** 4 / 8.0
        Q1[X, X] = q * dt ** 5 / 20.0
        Q1[OFF, OFF] = self.offset_psd * dt
        F = np.zeros((12, 12))
        Q = np.zeros((12, 12))
        H_pos = np.zeros((3, 12))
        H_acc = np.zeros((3, 12))
        for axis in range(3):
            idx = [paper_index(axis, c) for c in range(4)]
            F[np.ix_(idx, idx)] = F1
            Q[np.ix_(idx, idx)] = Q1
            H_pos[axis, paper_index(axis, X)] = 1.0
            H_acc[axis, paper_index(axis, A)] = 1.0
            H_acc[axis, paper_index(axis, OFF)] = 1.0
        return {"F": F, "Q": Q, "H_position": H_pos, "H_accel": H_acc,
                "R_position": np.eye(3) * self.r_position, "R_accel": np.eye(3) * self.r_accel}

    def paper_state(self) -> np.ndarray:
        """The state as the paper's 12-vector."""
        out = np.zeros(12)
        for axis in range(3):
            for c in range(4):
                out[paper_index(axis, c)] = self.x[axis][c]
        return out

    def paper_covariance(self) -> np.ndarray:
        """The covariance as the paper's 12x12 matrix (block diagonal per axis)."""
        out = np.zeros((12, 12))
        for axis in range(3):
            idx = [paper_index(axis, c) for c in range(4)]
            out[np.ix_(idx, idx)] = self.block(axis)
        return out

    def set_paper_state(self, x12: np.ndarray, P12: np.ndarray) -> None:
        """Load a state and covariance given in the paper's ordering (tests, benchmarks)."""
        for axis in range(3):
            for c in range(4):
                self.x[axis][c] = float(x12[paper_index(axis, c)])
                for d in range(c, 4):
                    self.P[axis][_TRI[c][d]] = float(P12[paper_index(axis, c),
                                                         paper_index(axis, d)])
        self.initialized = True
