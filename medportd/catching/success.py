"""F_t: the probability that a capture started now succeeds (source paper §2.2, phase 2).

How it is computed (`SuccessModel.evaluate`; the state machine supplies the inputs):

1. The contact time. A capture started now closes the vertical gap (`catch.capture_rise_s`),
   the TCP arrives `catch.robot_latency_s` after the command, then the jaws travel to the
   fuselage (`catch.gripper_latency_s` + (1 - `gripper_contact_position`) x
   `gripper_closing_time_s`). The sum is the contact horizon h; during CAPTURE it is what is
   left of it.
2. The aircraft's catch point at contact: the filter's prediction (given at now + latency L)
   extrapolated over dt = h - L with its velocity and acceleration; covariance
   Sigma = catch_position_cov + dt^2 catch_velocity_cov (the position-velocity cross term is not
   an input; with dt ~ 0.3 s it is small against the QTM noise the filter has already averaged).
3. The error at contact in the gripper frame, Δ = R_z(psi_g)^T (p_catch - p_jaws) with p_jaws =
   TCP + `grip_offset_m` z (README "The catch" for the signs). The TCP aims at the middle of the
   Δz tolerance, and is assumed to keep its current tracking error e (TCP feedback minus the
   target commanded one latency ago): mean Δ = R^T (z_mid e_z - e). Covariance
   Sigma_g = R^T Sigma R + `tracking_sigma_m`^2 I. psi_g is the gripper's yaw at contact.
4. P_position = P(Δ in the tolerance box) for Δ ~ N(mean, Sigma_g), by `box_probability`:
   - correlations below 1e-3 count as zero; if all are, the product of the three interval
     probabilities Phi((hi - m)/s) - Phi((lo - m)/s);
   - otherwise, exactly for every covariance in which two axes are independent given the
     third (e.g. any yaw rotation of an x/y covariance with z independent): condition on the
     axis i that leaves the other two least correlated, then
     P = integral over x_i in its interval of phi(x_i) P(x_j in I_j | x_i) P(x_k in I_k | x_i),
     by composite 8-point Gauss-Legendre over the part of the interval that carries mass
     (+-6 sigma; panels at most 6 sigma wide and at most 3 conditional sigmas of the steepest
     factor, at most 3 panels: quadrature error < 1e-5 against a converged reference). A factor
     independent of x_i is a constant outside the integral.
   The computed value is exact for the Gaussian Q with those correlations (the floored ones
   zero, the partial correlation of j and k given i zero). Its error against the true Gaussian
   P is bounded by the total variation distance, and by Pinsker's inequality
   |error| <= sqrt(KL(P || Q) / 2), KL from the two correlation matrices (same means and
   variances); `error_bound` holds it (0 when Q = P). tests/test_catching_success.py checks
   both against Monte Carlo.
5. P_attitude: roll, pitch and yaw at contact are taken independent of each other and of the
   position (the filter's attitude stage is separate from its position stage), each Gaussian
   with `attitude_sigma_rad`: the product of three interval probabilities. Δroll and Δpitch are
   the aircraft's (the gripper is level), Δyaw = aircraft yaw predicted at contact minus the
   gripper yaw at contact (minus the current yaw tracking error).
6. Room (in phases.py, `_update_f_t`): 1 if the capture fits in T, else 0. Before CAPTURE:
   the capture target's whole path from now to the contact inside T by
   `catch.capture_clearance_m` + `catch.capture_room_accel_mps2` t^2 / 2 at t ahead
   (`TaskSpace.path_inside`: the prediction's acceleration is not exact), and the
   force-limited stop from the state at contact ending inside T (`room_to_decelerate`).
   During CAPTURE: the grip target at the end of the rise and the TCP at contact inside T
   (`capture_z_slack_m` at floor and ceiling) and the stop ending inside, no clearance.

7. (in phases.py) Contact speed: 1 if the TCP's velocity error (feedback minus the target
   velocity commanded one latency ago), in the gripper frame, is within
   `catch.max_contact_speed_mps` on every axis (the jaws meet the fuselage at that speed),
   else 0; it enters through `room_ok`.

F_t = P_position x P_attitude x room x contact speed. It is 0 without a valid estimate, while
QTM is not measuring, or when tracking is older than `catch.max_tracking_gap_s` (no statement
possible, source paper §3).

Cost (benchmarks/catch_step.py, README): the product case ~1.5 us, the conditioned case
~10 us.
Plain floats, preallocated; nothing allocates.
"""

from __future__ import annotations

import math

import numpy as np

_SQRT_HALF = math.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_TAIL = 6.0             # standard deviations beyond which the mass (1e-9) is ignored
_CORRELATION_FLOOR = 1e-3
_GL_ORDER = 8
_GL_NODES, _GL_WEIGHTS = ([float(v) for v in a]
                          for a in np.polynomial.legendre.leggauss(_GL_ORDER))
_MAX_PANELS = 3
_PANEL_WIDTH = 6.0      # standardised units; narrower where a conditional factor is steep
_STEEP_WIDTHS = 3.0     # ... at most this many conditional standard deviations per panel


def interval_probability(mean: float, sigma: float, lo: float, hi: float) -> float:
    """P(lo <= X <= hi) for X ~ N(mean, sigma^2); sigma 0: the indicator."""
    if sigma <= 0.0:
        return 1.0 if lo <= mean <= hi else 0.0
    k = _SQRT_HALF / sigma
    return 0.5 * (math.erf((hi - mean) * k) - math.erf((lo - mean) * k))


class SuccessModel:
    """F_t and its parts. After `evaluate`: `f_t`, `p_position`, `p_attitude`, `room_ok`,
    `error_bound`, `mean_g` (Δ mean, gripper frame, list) and `cov_g` (3x3 nested lists)."""

    def __init__(self, catch_config):
        c = catch_config
        self.lower = [c.tolerance_x_m[0], c.tolerance_y_m[0], c.tolerance_z_m[0]]
        self.upper = [c.tolerance_x_m[1], c.tolerance_y_m[1], c.tolerance_z_m[1]]
        self.attitude_lower = [c.tolerance_roll_rad[0], c.tolerance_pitch_rad[0],
                               c.tolerance_yaw_rad[0]]
        self.attitude_upper = [c.tolerance_roll_rad[1], c.tolerance_pitch_rad[1],
                               c.tolerance_yaw_rad[1]]
        self.z_aim = 0.5 * (c.tolerance_z_m[0] + c.tolerance_z_m[1])
        self.tracking_variance = c.tracking_sigma_m ** 2
        self.mean_g = [0.0, 0.0, 0.0]
        self.cov_g = [[0.0] * 3 for _ in range(3)]
        self.f_t = 0.0
        self.p_position = 0.0
        self.p_attitude = 0.0
        self.room_ok = False
        self.error_bound = 0.0
        self.outer_axis = -1        # -1: product of marginals; else the conditioning axis

    # ---- the position box ------------------------------------------------------------------

    def box_probability(self, m0: float, m1: float, m2: float, s00: float, s01: float,
                        s02: float, s11: float, s12: float, s22: float) -> float:
        """P(lower <= X <= upper) for X ~ N((m0, m1, m2), S) in the gripper frame (module
        docstring, step 4). Sets `error_bound` and `outer_axis`."""
        lo, hi = self.lower, self.upper
        tiny = 1e-24
        s00 = s00 if s00 > tiny else tiny
        s11 = s11 if s11 > tiny else tiny
        s22 = s22 if s22 > tiny else tiny
        sd0, sd1, sd2 = math.sqrt(s00), math.sqrt(s11), math.sqrt(s22)
        r01 = _clamp_correlation(s01 / (sd0 * sd1))
        r02 = _clamp_correlation(s02 / (sd0 * sd2))
        r12 = _clamp_correlation(s12 / (sd1 * sd2))
        # The approximating Gaussian Q: correlations below the floor set to zero, and the two
        # axes other than the conditioning one independent given it.
        q01 = r01 if abs(r01) >= _CORRELATION_FLOOR else 0.0
        q02 = r02 if abs(r02) >= _CORRELATION_FLOOR else 0.0
        q12 = r12 if abs(r12) >= _CORRELATION_FLOOR else 0.0
        if q01 == 0.0 and q02 == 0.0 and q12 == 0.0:
            self.outer_axis = -1
            value = (interval_probability(m0, sd0, lo[0], hi[0])
                     * interval_probability(m1, sd1, lo[1], hi[1])
                     * interval_probability(m2, sd2, lo[2], hi[2]))
        else:
            # Condition on the axis that leaves the other two least correlated.
            p0 = abs(_partial(q12, q01, q02))       # of 1, 2 given 0
            p1 = abs(_partial(q02, q01, q12))       # of 0, 2 given 1
            p2 = abs(_partial(q01, q02, q12))       # of 0, 1 given 2
            if p0 <= p1 and p0 <= p2:
                self.outer_axis = 0
                q12 = q01 * q02
                value = _conditioned(m0, sd0, lo[0], hi[0], m1, sd1, lo[1], hi[1], q01,
                                     m2, sd2, lo[2], hi[2], q02)
            elif p1 <= p2:
                self.outer_axis = 1
                q02 = q01 * q12
                value = _conditioned(m1, sd1, lo[1], hi[1], m0, sd0, lo[0], hi[0], q01,
                                     m2, sd2, lo[2], hi[2], q12)
            else:
                self.outer_axis = 2
                q01 = q02 * q12
                value = _conditioned(m2, sd2, lo[2], hi[2], m0, sd0, lo[0], hi[0], q02,
                                     m1, sd1, lo[1], hi[1], q12)
        self.error_bound = _pinsker_bound(r01, r02, r12, q01, q02, q12)
        return value

    # ---- F_t ----------------------------------------------------------------------------

    def evaluate(self, ex: float, ey: float, ez: float, cov, dt_s: float, velocity_cov,
                 gripper_yaw_rad: float, roll_rad: float, pitch_rad: float,
                 yaw_error_rad: float, attitude_sigma, room_ok: bool) -> float:
        """F_t from the current tracking error e (station frame: TCP minus its target), the
        catch point covariance `cov` (3x3, station frame) grown over `dt_s` by `velocity_cov`
        (3x3 or None), the gripper yaw at contact, the aircraft roll/pitch, the yaw error at
        contact (aircraft minus gripper) and `attitude_sigma` (roll, pitch, yaw)."""
        self.room_ok = room_ok
        c, s = math.cos(gripper_yaw_rad), math.sin(gripper_yaw_rad)
        # Mean Δ in the station frame: the aim (z_mid) less the tracking error; then rotate.
        dx, dy, dz = -ex, -ey, self.z_aim - ez
        m = self.mean_g
        m[0] = c * dx + s * dy
        m[1] = -s * dx + c * dy
        m[2] = dz
        dt2 = dt_s * dt_s
        if velocity_cov is not None:
            sxx = cov.item(0) + dt2 * velocity_cov.item(0)
            sxy = cov.item(1) + dt2 * velocity_cov.item(1)
            sxz = cov.item(2) + dt2 * velocity_cov.item(2)
            syy = cov.item(4) + dt2 * velocity_cov.item(4)
            syz = cov.item(5) + dt2 * velocity_cov.item(5)
            szz = cov.item(8) + dt2 * velocity_cov.item(8)
        else:
            sxx, sxy, sxz = cov.item(0), cov.item(1), cov.item(2)
            syy, syz, szz = cov.item(4), cov.item(5), cov.item(8)
        # Sigma_g = R^T Sigma R with R = Rz(yaw); plus the TCP's own following noise.
        t = self.tracking_variance
        g = self.cov_g
        g00 = c * c * sxx + 2.0 * c * s * sxy + s * s * syy + t
        g11 = s * s * sxx - 2.0 * c * s * sxy + c * c * syy + t
        g01 = (c * c - s * s) * sxy + c * s * (syy - sxx)
        g02 = c * sxz + s * syz
        g12 = -s * sxz + c * syz
        g22 = szz + t
        g[0][0], g[0][1], g[0][2] = g00, g01, g02
        g[1][0], g[1][1], g[1][2] = g01, g11, g12
        g[2][0], g[2][1], g[2][2] = g02, g12, g22
        if room_ok:
            p_pos = self.box_probability(m[0], m[1], m[2], g00, g01, g02, g11, g12, g22)
        else:
            p_pos = 0.0
        alo, ahi = self.attitude_lower, self.attitude_upper
        p_att = (interval_probability(roll_rad, float(attitude_sigma[0]), alo[0], ahi[0])
                 * interval_probability(pitch_rad, float(attitude_sigma[1]), alo[1], ahi[1])
                 * interval_probability(yaw_error_rad, float(attitude_sigma[2]), alo[2],
                                        ahi[2]))
        self.p_position = p_pos
        self.p_attitude = p_att
        f = p_pos * p_att
        if not f >= 0.0:             # NaN anywhere in the inputs: no statement, F_t 0
            f = 0.0
        self.f_t = f if f <= 1.0 else 1.0
        return self.f_t

    def reset(self) -> None:
        """No statement possible (no estimate, no tracking): F_t 0."""
        self.f_t = self.p_position = self.p_attitude = 0.0
        self.room_ok = False


def _clamp_correlation(r: float) -> float:
    if not r == r:
        return 0.0
    return 0.999999 if r > 0.999999 else (-0.999999 if r < -0.999999 else r)


def _pinsker_bound(r01: float, r02: float, r12: float, q01: float, q02: float,
                   q12: float) -> float:
    """sqrt(KL(P || Q) / 2) >= the total variation distance of two zero-mean Gaussians with
    equal variances and correlation matrices P (r) and Q (q): a bound of the error of any
    probability computed under Q instead of P."""
    if r01 == q01 and r02 == q02 and r12 == q12:
        return 0.0
    det_p = 1.0 - r01 * r01 - r02 * r02 - r12 * r12 + 2.0 * r01 * r02 * r12
    det_q = 1.0 - q01 * q01 - q02 * q02 - q12 * q12 + 2.0 * q01 * q02 * q12
    if not (det_p > 0.0 and det_q > 0.0):
        return 1.0
    # tr(Q^-1 P) by the adjugate of Q.
    trace = (3.0 - q01 * q01 - q02 * q02 - q12 * q12
             + 2.0 * ((q02 * q12 - q01) * r01 + (q01 * q12 - q02) * r02
                      + (q01 * q02 - q12) * r12)) / det_q
    kl = 0.5 * (trace - 3.0 - math.log(det_p / det_q))
    return math.sqrt(0.5 * kl) if kl > 0.0 else 0.0


def _partial(r_jk: float, r_ij: float, r_ik: float) -> float:
    """The partial correlation of j and k given i."""
    return (r_jk - r_ij * r_ik) / math.sqrt((1.0 - r_ij * r_ij) * (1.0 - r_ik * r_ik))


def _conditioned(mi: float, si: float, loi: float, hii: float,
                 mj: float, sj: float, loj: float, hij: float, rij: float,
                 mk: float, sk: float, lok: float, hik: float, rik: float) -> float:
    """Integral over x_i in [loi, hii] of phi(x_i) P(x_j in I_j | x_i) P(x_k in I_k | x_i),
    in the standardised variable t = (x_i - mi) / si, by composite Gauss-Legendre."""
    ta = (loi - mi) / si
    tb = (hii - mi) / si
    if ta < -_TAIL:
        ta = -_TAIL
    if tb > _TAIL:
        tb = _TAIL
    # Standardised bounds of j and k and their conditional spread given t.
    aj, bj = (loj - mj) / sj, (hij - mj) / sj
    ak, bk = (lok - mk) / sk, (hik - mk) / sk
    cj = math.sqrt(1.0 - rij * rij)
    ck = math.sqrt(1.0 - rik * rik)
    width = _PANEL_WIDTH
    # Only where each conditional factor carries mass: aj - 7 cj <= rij t <= bj + 7 cj.
    if abs(rij) > 1e-12:
        t1, t2 = (aj - _TAIL * cj) / rij, (bj + _TAIL * cj) / rij
        if t1 > t2:
            t1, t2 = t2, t1
        ta = t1 if t1 > ta else ta
        tb = t2 if t2 < tb else tb
        w = _STEEP_WIDTHS * cj / abs(rij)
        width = w if w < width else width
    if abs(rik) > 1e-12:
        t1, t2 = (ak - _TAIL * ck) / rik, (bk + _TAIL * ck) / rik
        if t1 > t2:
            t1, t2 = t2, t1
        ta = t1 if t1 > ta else ta
        tb = t2 if t2 < tb else tb
        w = _STEEP_WIDTHS * ck / abs(rik)
        width = w if w < width else width
    if not tb > ta:
        return 0.0
    span = tb - ta
    panels = math.ceil(span / width)
    panels = 1 if panels < 1 else (_MAX_PANELS if panels > _MAX_PANELS else panels)
    half = 0.5 * span / panels
    kj = _SQRT_HALF / cj
    kk = _SQRT_HALF / ck
    total = 0.0
    erf, exp = math.erf, math.exp
    if abs(rik) <= 1e-12:
        # k independent of i (e.g. z beside a rotated x/y pair): its factor is a constant.
        for p in range(panels):
            centre = ta + half * (2 * p + 1)
            for n in range(_GL_ORDER):
                t = centre + half * _GL_NODES[n]
                total += _GL_WEIGHTS[n] * exp(-0.5 * t * t) * (
                    erf((bj - rij * t) * kj) - erf((aj - rij * t) * kj))
        return 0.25 * total * half * _INV_SQRT_2PI * (erf(bk * kk) - erf(ak * kk))
    for p in range(panels):
        centre = ta + half * (2 * p + 1)
        for n in range(_GL_ORDER):
            t = centre + half * _GL_NODES[n]
            fj = erf((bj - rij * t) * kj) - erf((aj - rij * t) * kj)
            fk = erf((bk - rik * t) * kk) - erf((ak - rik * t) * kk)
            total += _GL_WEIGHTS[n] * exp(-0.5 * t * t) * fj * fk
    return 0.25 * total * half * _INV_SQRT_2PI
