"""The two-stage decentralized Kalman filter (source paper §3; DESIGN.md §7).

One call per tick:

    filt.tick(now_s, qtm=(position_m, rotation) or None, imu=(gyro_radps, accel_mps2) or None)

Stage 1 (attitude, `AttitudeStage`) then stage 2 (position, `PositionStage`); in each stage one
correction per source that delivered a fresh sample, then one prediction by the tick period.
`qtm=None` (no frame, or an untracked one) and `imu=None` (no sample this tick) are normal: either
source may drop out alone and the cycle goes on. Inputs are plain arrays: QTM position [m] in the
world (QTM) frame and R_world<-body (3, 3); IMU body rates p q r [rad/s] and body specific force
[m/s^2] (+g on z when level at rest).

Sample age (beyond the paper): a sample reaches the tick some milliseconds after it was captured
(QTM ~6 ms to the datagram, the IMU modem < 4 ms, plus the wait for the tick). Pass its age at the
tick, `tick(now_s, qtm=..., qtm_age_s=..., imu=..., imu_age_s=...)` (from
`medportd.estimation.sample_age.SampleAge`), and the correction lands on the present: the
position stage measures x - tau v + tau^2/2 a of the current state (`PositionStage.
correct_position`), the QTM attitude is carried forward by tau along the current body rates
(one Euler-derivative step). The IMU's rates and specific force are random walks in the model
(no angular acceleration or jerk state), so their expected value tau ago is the current one:
their age only dates the health ages. An age of 0 (the default) is the paper's filter. Ages are
clamped to [0, MAX_SAMPLE_AGE_S]; health ages count from the capture.

The estimate at the tick time (after the corrections, before the prediction) is `filt.estimate`;
`filt.predict(horizon_s, out)` extrapolates it `horizon_s` ahead with covariance: position,
velocity and acceleration with the position stage's model (constant acceleration plus white
jerk), attitude with the current body rates (one Euler-derivative step, fine for horizons of a
few tens of ms). `filt.health` holds the time since each source was last fused, the covariance
size, the gate counters and a flag word.

Beyond the paper: innovation gating per measurement (`Gate`, chi-square bound, reset after
consecutive rejections), the prediction with covariance, health, and the IMU's body-frame
specific-force bias (`BodyAccelBias`, `filt.accel_bias`: fitted from the offsets and the attitude
and subtracted before the rotation; `accel_offset_mps2` stays the whole offset of the rotated
specific force, world-frame part plus the bias rotated into the world).

Time: `now_s` is the tick time in seconds (any epoch, monotonic). The prediction advances the
state to `now_s + period_s`; a tick that arrives off that grid by more than a quarter period first
propagates the state to `now_s` (counted in `health.resyncs`), and a tick earlier than the state's
time propagates nothing (counted in `health.clock_steps_back`). A gap between ticks longer than
MAX_TICK_GAP_S (the loop itself stalled) is not extrapolated: the filter starts over and the next
QTM pose initialises it again (counted in `health.restarts`).

Real-time discipline: the state and all scratch (lists of floats in the stages, the arrays of the
Prediction objects) are allocated in `__init__`; a tick and a prediction update them in place
(tests/test_estimation_realtime.py checks with tracemalloc that steady-state ticks allocate
nothing). Nothing in a tick raises on bad numbers: non-finite samples are dropped and counted.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from medportd.estimation.accel_bias import BodyAccelBias
from medportd.estimation.attitude import AttitudeStage
from medportd.frames import euler_from_rotation
from medportd.estimation.gate import Gate, GateVerdict
from medportd.estimation.position import PositionStage


class HealthFlag(enum.IntFlag):
    """Bits of `FilterHealth.flags`."""
    OK = 0
    NOT_INITIALIZED = 1       # no QTM pose fused yet: the estimate is meaningless
    QTM_STALE = 2             # no QTM position fused for longer than filter.qtm_stale_s
    IMU_STALE = 4             # no IMU specific force fused for longer than filter.imu_stale_s
    POSITION_UNCERTAIN = 8    # position 1-sigma (largest axis) above filter.position_sigma_limit_m
    QTM_REJECTED = 16         # this tick's QTM sample was rejected by a gate
    IMU_REJECTED = 32         # this tick's IMU sample was rejected by a gate


MAX_TICK_GAP_S = 1.0
MAX_SAMPLE_AGE_S = 0.2     # older samples are compensated as if this old
# The body-bias fit takes the stage's offsets only once they have settled after (re)initialisation
# (from 0.5 m/s^2 1 sigma to ~0.005 in about 3 s; 0.01 is reached after ~1 s).
BIAS_FIT_OFFSET_SIGMA_MPS2 = 0.01

# Plain ints for the tick (no enum objects built per tick).
_NOT_INITIALIZED = int(HealthFlag.NOT_INITIALIZED)
_QTM_STALE = int(HealthFlag.QTM_STALE)
_IMU_STALE = int(HealthFlag.IMU_STALE)
_POSITION_UNCERTAIN = int(HealthFlag.POSITION_UNCERTAIN)
_QTM_REJECTED = int(HealthFlag.QTM_REJECTED)
_IMU_REJECTED = int(HealthFlag.IMU_REJECTED)


class Prediction:
    """An estimate `horizon_s` ahead of the tick time `t_s - horizon_s`. Preallocated; filled in
    place by `TwoStageFilter.predict`. World (QTM) frame, SI units; covariances are 3x3 (the
    position stage's axes are independent, so those are diagonal)."""

    __slots__ = ("t_s", "horizon_s", "valid", "position_m", "velocity_mps", "acceleration_mps2",
                 "accel_offset_mps2", "euler_rad", "body_rates_radps", "position_cov",
                 "velocity_cov", "acceleration_cov", "euler_cov", "position_sigma_m")

    def __init__(self):
        self.t_s = math.nan
        self.horizon_s = 0.0
        self.valid = False
        self.position_m = np.full(3, math.nan)
        self.velocity_mps = np.full(3, math.nan)
        self.acceleration_mps2 = np.full(3, math.nan)
        self.accel_offset_mps2 = np.full(3, math.nan)
        self.euler_rad = np.full(3, math.nan)
        self.body_rates_radps = np.full(3, math.nan)
        self.position_cov = np.zeros((3, 3))
        self.velocity_cov = np.zeros((3, 3))
        self.acceleration_cov = np.zeros((3, 3))
        self.euler_cov = np.zeros((3, 3))
        self.position_sigma_m = np.full(3, math.nan)


class FilterHealth:
    """Health of the filter, updated every tick. Ages are seconds since the source was last
    fused (inf: never); sigmas are 1-sigma of the largest axis; `flags` is a HealthFlag word
    (an int; `flag_set` gives the enum). `gates` maps gate name -> Gate (counters)."""

    __slots__ = ("flags", "qtm_position_age_s", "qtm_attitude_age_s", "imu_accel_age_s",
                 "imu_gyro_age_s", "position_sigma_m", "attitude_sigma_rad", "ticks", "resyncs",
                 "clock_steps_back", "restarts", "imu_before_init",
                 "gates")

    def __init__(self, gates: dict[str, Gate]):
        self.flags = int(HealthFlag.NOT_INITIALIZED)
        self.qtm_position_age_s = math.inf
        self.qtm_attitude_age_s = math.inf
        self.imu_accel_age_s = math.inf
        self.imu_gyro_age_s = math.inf
        self.position_sigma_m = math.inf
        self.attitude_sigma_rad = math.inf
        self.ticks = 0
        self.resyncs = 0
        self.clock_steps_back = 0
        self.restarts = 0
        self.imu_before_init = 0
        self.gates = gates

    @property
    def flag_set(self) -> HealthFlag:
        return HealthFlag(self.flags)

    def as_dict(self) -> dict:
        """Plain data (for status and reports; allocates). An age or sigma not known yet (inf)
        is None, so the JSON of `medportctl status` and `replay` stays strict JSON."""
        return {
            "flags": [f.name for f in HealthFlag if f and f in self.flag_set],
            "qtm_position_age_s": _known(self.qtm_position_age_s),
            "qtm_attitude_age_s": _known(self.qtm_attitude_age_s),
            "imu_accel_age_s": _known(self.imu_accel_age_s),
            "imu_gyro_age_s": _known(self.imu_gyro_age_s),
            "position_sigma_m": _known(self.position_sigma_m),
            "attitude_sigma_rad": _known(self.attitude_sigma_rad),
            "ticks": self.ticks, "resyncs": self.resyncs,
            "clock_steps_back": self.clock_steps_back, "restarts": self.restarts,
            "imu_before_init": self.imu_before_init,
            "gates": {name: {"accepted": g.accepted, "rejected": g.rejected,
                             "nonfinite": g.nonfinite, "resets": g.resets}
                      for name, g in self.gates.items()},
        }


class TwoStageFilter:
    """The two-stage filter. `config` is a `FilterConfig`; `period_s` the tick period [s].

    Raises nothing at run time; `ValueError` at construction for a non-positive period.
    """

    def __init__(self, config, period_s: float):
        if not period_s > 0.0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.config = config
        self.period_s = float(period_s)
        reset_after = config.gate_reset_after
        self.gates = {
            "qtm_position": Gate("qtm_position", config.qtm_gate_chi2, reset_after),
            "qtm_attitude": Gate("qtm_attitude", config.qtm_gate_chi2, reset_after),
            "imu_accel": Gate("imu_accel", config.imu_gate_chi2, reset_after),
            "imu_gyro": Gate("imu_gyro", config.imu_gate_chi2, reset_after),
        }
        self.attitude = AttitudeStage(
            gyro_sigma_radps=config.gyro_sigma_radps,
            attitude_sigma_rad=config.qtm_attitude_sigma_rad,
            angular_accel_psd=config.angular_accel_psd,
            initial_rate_sigma_radps=config.initial_rate_sigma_radps,
            gyro_gate=self.gates["imu_gyro"], attitude_gate=self.gates["qtm_attitude"])
        self.position = PositionStage(
            position_sigma_m=config.qtm_position_sigma_m,
            accel_sigma_mps2=config.accel_sigma_mps2, jerk_psd=config.jerk_psd,
            offset_psd=config.offset_psd, gravity_mps2=config.gravity_mps2,
            initial_velocity_sigma_mps=config.initial_velocity_sigma_mps,
            initial_accel_sigma_mps2=config.initial_accel_sigma_mps2,
            initial_offset_sigma_mps2=config.initial_offset_sigma_mps2,
            position_gate=self.gates["qtm_position"], accel_gate=self.gates["imu_accel"])
        self.accel_bias = BodyAccelBias(
            window_s=config.accel_bias_window_s, period_s=self.period_s,
            min_excursion_rad=config.accel_bias_min_excursion_rad)
        self._bias_fit_var = BIAS_FIT_OFFSET_SIGMA_MPS2 ** 2
        self._bias_shift = [0.0, 0.0, 0.0]
        self.health = FilterHealth(self.gates)
        self._t_state = math.nan         # time the internal (predicted) state refers to
        self._t_post = math.nan          # time of the posterior (the last tick)
        self._last_qtm_pos = -math.inf
        self._last_qtm_att = -math.inf
        self._last_imu_acc = -math.inf
        self._last_imu_gyro = -math.inf
        # posterior copies (for predictions from the tick time), and prediction scratch
        self._x1 = [0.0] * 6
        self._P1 = [[0.0] * 6 for _ in range(6)]
        self._x2 = [[0.0] * 4 for _ in range(3)]
        self._P2 = [[0.0] * 10 for _ in range(3)]
        self._x1h = [0.0] * 6
        self._P1h = [[0.0] * 6 for _ in range(6)]
        self._x2h = [[0.0] * 4 for _ in range(3)]
        self._P2h = [[0.0] * 10 for _ in range(3)]
        self._euler = [0.0, 0.0, 0.0]
        self._acc_world = [0.0, 0.0, 0.0]
        self._estimate = Prediction()
        self._prediction = Prediction()

    @classmethod
    def from_config(cls, config) -> "TwoStageFilter":
        """Build from a full medportd Config (filter section, loop rate)."""
        return cls(config.filter, 1.0 / config.loop.rate_hz)

    @property
    def initialized(self) -> bool:
        return self.attitude.initialized and self.position.initialized

    # -- the tick -------------------------------------------------------------------------------

    def tick(self, now_s: float, qtm=None, imu=None, qtm_age_s: float = 0.0,
             imu_age_s: float = 0.0) -> None:
        """One filter cycle at tick time `now_s` [s]. `qtm`: (position_m (3,), rotation (3, 3))
        or None; `imu`: (gyro_radps (3,), accel_mps2 (3,)) or None; `qtm_age_s`, `imu_age_s`:
        how long before `now_s` each sample was captured [s] (module docstring). Never raises
        on bad samples (non-finite ones are dropped and counted)."""
        qtm_age_s = _clamp_age(qtm_age_s)
        imu_age_s = _clamp_age(imu_age_s)
        health = self.health
        health.ticks += 1
        flags = 0
        att, pos = self.attitude, self.position
        if qtm is not None:
            qtm_position, qtm_rotation = qtm
        if imu is not None:
            gyro, accel = imu
        # Non-finite samples need no check here: their Mahalanobis distance is not finite and
        # every gate rejects it (counted in the gate's `nonfinite`); initialisation checks them.

        if att.initialized and pos.initialized:
            gap = now_s - self._t_state
            if gap > 0.25 * self.period_s:
                if gap > MAX_TICK_GAP_S:
                    att.initialized = pos.initialized = False
                    health.restarts += 1
                else:
                    att.predict(gap)
                    pos.predict(gap)
                    health.resyncs += 1
            elif gap < -0.25 * self.period_s:
                health.clock_steps_back += 1

        # ---- stage 1: attitude
        if qtm is not None:
            euler_from_rotation(qtm_rotation, self._euler)
            if qtm_age_s > 0.0 and att.initialized:
                _advance_euler(att.x, qtm_age_s, self._euler)
        if att.initialized:
            if imu is not None:
                verdict = att.correct_gyro(gyro)
                if verdict == GateVerdict.REJECT:
                    flags |= _IMU_REJECTED
                else:
                    self._last_imu_gyro = now_s - imu_age_s
            if qtm is not None:
                verdict = att.correct_attitude(self._euler)
                if verdict == GateVerdict.REJECT:
                    flags |= _QTM_REJECTED
                else:
                    self._last_qtm_att = now_s - qtm_age_s
        elif qtm is not None and _finite(self._euler) and _finite(qtm_position):
            att.initialize(self._euler, gyro if imu is not None and _finite(gyro) else None)
            self._last_qtm_att = now_s - qtm_age_s
            if imu is not None:
                self._last_imu_gyro = now_s - imu_age_s

        # ---- stage 2: position
        position_fused = False
        if pos.initialized:
            if qtm is not None:
                verdict = pos.correct_position(qtm_position, qtm_age_s)
                if verdict == GateVerdict.REJECT:
                    flags |= _QTM_REJECTED
                else:
                    self._last_qtm_pos = now_s - qtm_age_s
                    position_fused = verdict == GateVerdict.ACCEPT
        elif qtm is not None and att.initialized and _finite(qtm_position):
            pos.initialize(qtm_position)
            self._last_qtm_pos = now_s - qtm_age_s
        if imu is not None:
            if pos.initialized and att.initialized:
                ax1 = att.x
                self.accel_bias.to_world(ax1[3], ax1[4], ax1[5], accel, self._acc_world)
                verdict = pos.correct_accel(self._acc_world)
                if verdict == GateVerdict.REJECT:
                    flags |= _IMU_REJECTED
                else:
                    self._last_imu_acc = now_s - imu_age_s
                    # the offsets are separable from the acceleration only with a position
                    if position_fused and verdict == GateVerdict.ACCEPT:
                        x2, p2, lim = pos.x, pos.P, self._bias_fit_var
                        if p2[0][9] < lim and p2[1][9] < lim and p2[2][9] < lim:
                            shift = self._bias_shift
                            if self.accel_bias.update(x2[0][3], x2[1][3], x2[2][3], shift):
                                x2[0][3] -= shift[0]
                                x2[1][3] -= shift[1]
                                x2[2][3] -= shift[2]
            else:
                health.imu_before_init += 1

        # ---- the estimate at now_s, then one prediction per stage
        initialized = att.initialized and pos.initialized
        if initialized:
            # Keep the posterior by swapping buffers with the stages (no copy), then predict
            # from it into the stages' (swapped-in) state.
            self._x1, att.x = att.x, self._x1
            self._P1, att.P = att.P, self._P1
            self._x2, pos.x = pos.x, self._x2
            self._P2, pos.P = pos.P, self._P2
            self._t_post = now_s
            att.propagate(self._x1, self._P1, self.period_s, att.x, att.P)
            pos.propagate(self._x2, self._P2, self.period_s, pos.x, pos.P)
            self._t_state = now_s + self.period_s
        else:
            flags |= _NOT_INITIALIZED

        # ---- health
        cfg = self.config
        health.qtm_position_age_s = now_s - self._last_qtm_pos
        health.qtm_attitude_age_s = now_s - self._last_qtm_att
        health.imu_accel_age_s = now_s - self._last_imu_acc
        health.imu_gyro_age_s = now_s - self._last_imu_gyro
        if health.qtm_position_age_s > cfg.qtm_stale_s:
            flags |= _QTM_STALE
        if health.imu_accel_age_s > cfg.imu_stale_s:
            flags |= _IMU_STALE
        if initialized:
            p2 = self._P2
            health.position_sigma_m = math.sqrt(max(p2[0][7], p2[1][7], p2[2][7]))
            p1 = self._P1
            health.attitude_sigma_rad = math.sqrt(max(p1[3][3], p1[4][4], p1[5][5]))
            if health.position_sigma_m > cfg.position_sigma_limit_m:
                flags |= _POSITION_UNCERTAIN
        health.flags = flags

    # -- prediction -----------------------------------------------------------------------------

    @property
    def estimate(self) -> Prediction:
        """The estimate at the last tick time (after its corrections): `predict(0.0)` into a
        Prediction of its own (refilled on each access; allocates nothing)."""
        return self.predict(0.0, self._estimate)

    def predict(self, horizon_s: float, out: Prediction | None = None) -> Prediction:
        """The estimate `horizon_s` [s] after the last tick time, with covariance, written into
        `out` (or an internal Prediction reused on every call). `out.valid` is False until the
        filter is initialised. A horizon that is not positive gives the estimate itself.
        Allocates nothing."""
        if out is None:
            out = self._prediction
        if not self.initialized:
            out.valid = False
            return out
        h = float(horizon_s)
        if not h > 0.0:                  # 0, negative or NaN: the estimate itself
            h = 0.0
        if h == 0.0:
            self._fill(out, self._t_post, 0.0, self._x1, self._P1, self._x2, self._P2)
        else:
            self.attitude.propagate(self._x1, self._P1, h, self._x1h, self._P1h)
            self.position.propagate(self._x2, self._P2, h, self._x2h, self._P2h)
            self._fill(out, self._t_post + h, h, self._x1h, self._P1h, self._x2h, self._P2h)
        # the offset of the rotated specific force: the stage's part plus the body bias fed back
        self.accel_bias.add_world_bias(out.accel_offset_mps2)
        return out

    @staticmethod
    def _fill(out: Prediction, t_s: float, horizon_s: float, x1, P1, x2, P2) -> None:
        out.t_s = t_s
        out.horizon_s = horizon_s
        out.valid = True
        pos, vel, acc, off = out.position_m, out.velocity_mps, out.acceleration_mps2, \
            out.accel_offset_mps2
        pcov, vcov, acov, sig = out.position_cov, out.velocity_cov, out.acceleration_cov, \
            out.position_sigma_m
        for axis in range(3):
            xa, Pa = x2[axis], P2[axis]
            acc[axis] = xa[0]
            vel[axis] = xa[1]
            pos[axis] = xa[2]
            off[axis] = xa[3]
            acov[axis, axis] = Pa[0]
            vcov[axis, axis] = Pa[4]
            pcov[axis, axis] = Pa[7]
            sig[axis] = math.sqrt(Pa[7]) if Pa[7] > 0.0 else 0.0
            out.body_rates_radps[axis] = x1[axis]
            out.euler_rad[axis] = x1[3 + axis]
            row = P1[3 + axis]
            ecov = out.euler_cov
            ecov[axis, 0] = row[3]
            ecov[axis, 1] = row[4]
            ecov[axis, 2] = row[5]


def _clamp_age(age_s) -> float:
    """A sample age [s] in [0, MAX_SAMPLE_AGE_S]; NaN and negative ages count as 0."""
    age = float(age_s)
    if not age > 0.0:
        return 0.0
    return age if age < MAX_SAMPLE_AGE_S else MAX_SAMPLE_AGE_S


def _advance_euler(x1: list, dt: float, euler: list) -> None:
    """Carry Z-Y-X angles (3 floats, in place) forward by dt [s] along the body rates x1[0:3],
    with the Euler-derivative relation at the stage-1 angles x1[3:6] (one Euler step; dt is a
    few ms)."""
    p, q, r = x1[0], x1[1], x1[2]
    sr, cr = math.sin(x1[3]), math.cos(x1[3])
    cp = math.cos(x1[4])
    if cp < 1e-6:
        return                       # gimbal lock: leave the measurement as it is
    tp = math.sin(x1[4]) / cp
    euler[0] += dt * (p + sr * tp * q + cr * tp * r)
    euler[1] += dt * (cr * q - sr * r)
    euler[2] += dt * (sr * q + cr * r) / cp


def _finite(v) -> bool:
    return math.isfinite(float(v[0]) + float(v[1]) + float(v[2]))


def _known(value: float) -> float | None:
    """A figure for JSON: None (null) while it is not known yet (an age or sigma of inf)."""
    return value if math.isfinite(value) else None
