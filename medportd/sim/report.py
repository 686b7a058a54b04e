"""What `medportd sim` reports: the `--json` object, the `--log` CSV, the `--plot` figure and the
readable report, all from one table of ticks.

The table joins, for every daemon tick (a recorder record), the world's truth at that tick (the
newest world step at or before the tick's wake time) with what the daemon recorded: phase,
joint setpoint, estimate and F_t. `--log` is that table; `--json` is computed from it by the
formulas below, so the log reproduces the JSON (README: "Recomputing the figures from the log"):

- tracking error, in SYNC ticks: d = ac − tcp (station frame; ac = the true catch point, tcp
  the true TCP), rotated into the gripper frame by the TCP's yaw ψ (the gripper is held level):
  ex = cos ψ dx + sin ψ dy, ey = −sin ψ dx + cos ψ dy, ez = dz − sync_offset_m (in SYNC the TCP
  follows p_c = catch point − `catch.sync_offset_m` z); p50, p99 and max of |e| in mm
  (numpy.percentile, linear interpolation). The sign is that of Δ (catch point minus gripper);
- yaw error, in SYNC ticks: |wrap(ac_yaw − tcp_yaw)| in degrees;
- lag: the delay τ of the model tcp(t) = ac(t − τ) + c + r(t) (c a constant offset per axis,
  r what no delay explains) fitted by least squares in x and y over the longest stretch of SYNC
  and CAPTURE ticks, where the TCP follows the aircraft (at least 0.5 s; z is left out: CAPTURE
  closes the vertical gap on purpose): τ in whole ticks from −50 to +300 ms but at most a third
  of the stretch (the TCP's window fixed), minimising Σ |tcp − mean − (ac(t − τ) − mean)|²,
  refined by a parabola through the minimum; positive: the TCP follows behind the aircraft.
  The delay is only determined by the part of the aircraft's motion that is not a constant
  velocity: a stretch flown at constant velocity looks the same after any shift once the means
  are removed, and a residual r of a few mm then moves the estimate by tens of ms. So the fit
  comes with its standard error σ_τ (`lag_sigma_ms`), linearised (∂ac(t − τ)/∂τ = −v_ac, v_ac
  the aircraft's velocity less its mean): σ_τ = C √(s² T / Σ |v_ac|²), s² the residual's
  variance and T its integrated autocorrelation time in ticks (1 + 2 Σ of its sample
  autocorrelations up to the first negative one: r is smooth, its samples far from
  independent), C = LAG_SIGMA_CALIBRATION = 2: on synthetic stretches of 0.6-2 s
  (tests/test_sim_report_lag.py: hover-like motion, smooth following errors of 20-200 ms
  correlation time) the formula alone came out up to 2 times smaller than the actual scatter of
  the estimate (a short window understates the error's slow part); with C the estimate lies
  within 2 σ_τ of the true delay in 93-100 % of the trials (the test checks >= 90 %).
  `lag_estimate_ms` is the fit whatever its error, for pooling runs (`medportd campaign`);
  `lag_ms` is reported only when σ_τ <= LAG_MAX_SIGMA_S (2 ms, a quarter of
  issue 11's 8 ms aim); else null, as when the stretch is shorter than 0.5 s or the minimum lies
  at an end of the range. (Before: the delay maximising the normalised cross-correlation over the
  same stretch, without a standard error; on a 0.5-1 s stretch of near-constant velocity it
  ranged from −44 to +81 ms across runs whose TCP trailed the aircraft by a few mm.)
"""

from __future__ import annotations

import csv
import math

import numpy as np

from medportd.frames import rotation_from_euler
from medportd.report.latency import latency_report

LOG_COLUMNS = (
    "t_s", "phase", "ac_x_m", "ac_y_m", "ac_z_m", "ac_roll_rad", "ac_pitch_rad", "ac_yaw_rad",
    "q1_rad", "q2_rad", "q3_rad", "q4_rad", "q5_rad", "q6_rad",
    "tcp_x_m", "tcp_y_m", "tcp_z_m", "tcp_yaw_rad",
    "q1_cmd_rad", "q2_cmd_rad", "q3_cmd_rad", "q4_cmd_rad", "q5_cmd_rad", "q6_cmd_rad",
    "jaw_position", "f_t", "est_x_m", "est_y_m", "est_z_m")
_WORLD_COLUMNS = ("ac_x_m", "ac_y_m", "ac_z_m", "ac_roll_rad", "ac_pitch_rad", "ac_yaw_rad",
                  "q1_rad", "q2_rad", "q3_rad", "q4_rad", "q5_rad", "q6_rad",
                  "tcp_x_m", "tcp_y_m", "tcp_z_m", "tcp_yaw_rad", "jaw_position")
LAG_MIN_S = 0.5
LAG_PHASES = ("SYNC", "CAPTURE")
LAG_RANGE_S = (-0.05, 0.3)
LAG_MAX_SIGMA_S = 0.002
LAG_SIGMA_CALIBRATION = 2.0


def phase_names() -> dict[int, str]:
    """Phase value (the recorder's `phase` field) -> name."""
    from medportd.catching.phases import Phase
    return {int(p): p.name for p in Phase}


def tick_table(run, config) -> dict[str, np.ndarray]:
    """One row per daemon tick: the columns of LOG_COLUMNS (phase as its name)."""
    records = run.records
    log = run.world_log
    t_s = (records["wake_ns"].astype(np.int64) - run.t0_ns) / 1e9
    index = np.searchsorted(log["t_s"], t_s + 1e-9, side="right") - 1
    index = np.clip(index, 0, max(len(log["t_s"]) - 1, 0))
    table: dict[str, np.ndarray] = {"t_s": t_s}
    names = phase_names()
    table["phase"] = np.array([names.get(int(p), "" if p < 0 else str(int(p)))
                               for p in records["phase"]], dtype=object)
    for key in _WORLD_COLUMNS:
        table[key] = log[key][index] if len(log["t_s"]) else np.full(len(t_s), math.nan)
    for j in range(6):
        table[f"q{j + 1}_cmd_rad"] = records["q_setpoint_rad"][:, j]
    dtype_names = records.dtype.names
    table["f_t"] = records["f_t"].astype(float) if "f_t" in dtype_names else \
        np.full(len(t_s), math.nan)
    sw = config.frames.station_from_world
    estimate = records["est_position_m"] @ rotation_from_euler(*sw.rpy_rad).T + \
        np.array(sw.xyz_m)
    for axis, name in enumerate(("est_x_m", "est_y_m", "est_z_m")):
        table[name] = estimate[:, axis]
    return table


def gripper_errors(table, sync_offset_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(tracking error e (n, 3) [m] in the gripper frame, yaw error (n,) [rad]) for every row
    (module docstring)."""
    dx = table["ac_x_m"] - table["tcp_x_m"]
    dy = table["ac_y_m"] - table["tcp_y_m"]
    dz = table["ac_z_m"] - table["tcp_z_m"]
    c, s = np.cos(table["tcp_yaw_rad"]), np.sin(table["tcp_yaw_rad"])
    delta = np.stack([c * dx + s * dy, -s * dx + c * dy, dz - sync_offset_m], axis=1)
    yaw = np.mod(table["ac_yaw_rad"] - table["tcp_yaw_rad"] + math.pi, 2 * math.pi) - math.pi
    return delta, yaw


def spread(values) -> dict | None:
    """{p50, p99, max} of |values| (None when there are none)."""
    values = np.abs(np.asarray(values, dtype=float))
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return None
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": round(float(p50), 4), "p99": round(float(p99), 4),
            "max": round(float(values.max()), 4)}


def longest_run(mask: np.ndarray) -> slice:
    """The longest stretch of True in a boolean array."""
    best, start, best_slice = 0, None, slice(0, 0)
    for i, value in enumerate(list(mask) + [False]):
        if value and start is None:
            start = i
        elif not value and start is not None:
            if i - start > best:
                best, best_slice = i - start, slice(start, i)
            start = None
    return best_slice


def lag_fit(t_s, aircraft, tcp) -> tuple[float | None, float | None]:
    """(τ [s], σ_τ [s]): the TCP-behind-aircraft delay fitted by least squares and its
    standard error (module docstring); (None, None) if the stretch is shorter than LAG_MIN_S or
    the minimum lies at an end of the range. `aircraft`, `tcp`: (n, axes) positions [m]."""
    n = len(t_s)
    if n < 3 or t_s[-1] - t_s[0] < LAG_MIN_S:
        return None, None
    dt = float(np.median(np.diff(t_s)))
    k_lo, k_hi = int(round(LAG_RANGE_S[0] / dt)), int(round(LAG_RANGE_S[1] / dt))
    k_hi = min(k_hi, n // 3)
    lo, hi = max(k_hi, 0), n + min(k_lo, 0)        # the TCP window, the same for every shift
    b = tcp[lo:hi] - tcp[lo:hi].mean(axis=0)
    lags = range(k_lo, k_hi + 1)
    sse = []
    for k in lags:                                 # aircraft k ticks earlier than the TCP
        a = aircraft[lo - k:hi - k]
        d = b - (a - a.mean(axis=0))
        sse.append(float(np.sum(d * d)))
    sse = np.array(sse)
    i = int(np.argmin(sse))
    if not 0 < i < len(sse) - 1:
        return None, None             # no minimum inside the range: no delay to speak of
    y0, y1, y2 = sse[i - 1], sse[i], sse[i + 1]
    curvature = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / curvature if curvature > 0 else 0.0
    k = lags[0] + i
    # the aircraft at the refined delay (linear between the neighbouring whole-tick shifts)
    a = aircraft[lo - k:hi - k]
    step = 1 if shift >= 0.0 else -1
    a = a + abs(shift) * (aircraft[lo - k - step:hi - k - step] - a)
    residual = b - (a - a.mean(axis=0))
    velocity = np.gradient(a, dt, axis=0)
    velocity = velocity - velocity.mean(axis=0)
    information = float(np.sum(velocity * velocity))
    if not information > 0.0:
        return (k + shift) * dt, math.inf
    # The residual's samples are far from independent (it is smooth): the white-noise variance
    # s2 / sum |v|^2 times its integrated autocorrelation time (1 + 2 sum of the sample
    # autocorrelations up to the first negative one).
    centred = residual - residual.mean(axis=0)
    r0 = float(np.sum(centred * centred))
    if not r0 > 0.0:
        return (k + shift) * dt, 0.0
    correlation_time = 1.0
    for j in range(1, len(centred) // 2):
        rho = float(np.sum(centred[j:] * centred[:-j])) / r0
        if rho < 0.0:
            break
        correlation_time += 2.0 * rho
    s2 = r0 / centred.size
    sigma = LAG_SIGMA_CALIBRATION * math.sqrt(s2 * correlation_time / information)
    return (k + shift) * dt, sigma


def lag_s(t_s, aircraft, tcp) -> float | None:
    """The lag [s] when it is determined (σ_τ <= LAG_MAX_SIGMA_S), else None (module
    docstring)."""
    lag, sigma = lag_fit(t_s, aircraft, tcp)
    return lag if sigma is not None and sigma <= LAG_MAX_SIGMA_S else None


def build_report(run, config, *, seed: int, method: str, scenario: str | None,
                 fast: bool) -> dict:
    """The `medportd sim --json` object (README, "medportd sim")."""
    table = tick_table(run, config)
    delta, yaw = gripper_errors(table, run.sync_offset_m)
    sync = table["phase"] == "SYNC"
    tracking = {axis: spread(delta[sync, i] * 1e3) for i, axis in enumerate("xyz")}
    stretch = longest_run(np.isin(table["phase"], LAG_PHASES))
    ac = np.stack([table[k] for k in ("ac_x_m", "ac_y_m")], axis=1)[stretch]
    tcp = np.stack([table[k] for k in ("tcp_x_m", "tcp_y_m")], axis=1)[stretch]
    lag_estimate, lag_sigma = lag_fit(table["t_s"][stretch], ac, tcp)
    lag = lag_estimate if lag_sigma is not None and lag_sigma <= LAG_MAX_SIGMA_S else None
    latency = latency_report(run.header, run.records, "medportd sim")
    records = run.records
    capture = None
    if run.capture_delta is not None:
        dp, dr = run.capture_delta
        capture = {"x_mm": round(float(dp[0]) * 1e3, 3), "y_mm": round(float(dp[1]) * 1e3, 3),
                   "z_mm": round(float(dp[2]) * 1e3, 3),
                   "roll_deg": round(math.degrees(dr[0]), 3),
                   "pitch_deg": round(math.degrees(dr[1]), 3),
                   "yaw_deg": round(math.degrees(dr[2]), 3)}
    return {
        "outcome": run.outcome,
        "abort_reason": run.abort_reason,
        "catch_time_s": None if run.capture_t_s is None else round(run.capture_t_s, 4),
        "max_force_n": round(float(run.max_force_n), 3),
        "tracking_error_mm": tracking,
        "yaw_error_deg": spread(np.degrees(yaw[sync])),
        "lag_ms": None if lag is None else round(lag * 1e3, 2),
        "tick": {"compute_us": latency["compute_us"], "wake_us": latency["wake_us"],
                 "overruns": latency["overruns"]},
        "gc_collections": int(records["gc_collections"][-1]) if len(records) else 0,
        # beyond issue 11's list:
        "seed": int(seed),
        "method": method,
        "scenario": scenario,
        "mode": "fast" if fast else "realtime",
        "simulated_s": round(run.simulated_s, 4),
        "ticks": int(len(records)),
        "outcome_detail": run.outcome_detail,
        "lag_estimate_ms": None if lag_estimate is None else round(lag_estimate * 1e3, 2),
        "lag_sigma_ms": None if lag_sigma is None or not math.isfinite(lag_sigma) else
        round(lag_sigma * 1e3, 2),
        "outcome_time_s": None if run.outcome_t_s is None else round(run.outcome_t_s, 4),
        "capture_delta": capture,
        "capture_relative_speed_mps": None if run.capture_relative_speed_mps is None else
        round(run.capture_relative_speed_mps, 4),
        "force_n": {axis: round(float(v), 3) for axis, v in zip("xyz", run.max_force_axis_n)},
        "force_limit_n": {axis: float(v) for axis, v in zip("xyz", run.force_limit_n)},
        "sync_s": round(float(np.sum(sync)) * config.period_ns / 1e9, 3),
        "sync_offset_m": run.sync_offset_m,
        "phases_entered_s": {k: round(v, 4) for k, v in run.phase_entered.items()},
        "qtm_occluded_frames": int(run.occluded_frames),
        "arm_refusals": [{"t_s": t, "reason": r} for t, r in run.arm_refusals],
        "faults": latency["faults"],
    }


def write_log(run, config, path) -> None:
    """The `--log` CSV: LOG_COLUMNS, one row per tick, floats in full precision."""
    table = tick_table(run, config)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(LOG_COLUMNS)
        columns = [table[c] for c in LOG_COLUMNS]
        for i in range(len(table["t_s"])):
            writer.writerow([repr(float(columns[0][i])), columns[1][i]]
                            + [repr(float(col[i])) for col in columns[2:]])


_PHASE_COLOURS = {"ARMED": "#dddddd", "SYNC": "#cfe8ff", "CAPTURE": "#ffe3b3",
                  "DECELERATE": "#e2f0cb", "HOLD": "#c8f0c8", "ABORT": "#ffcccc",
                  "FAULT": "#ff9999"}


def write_plot(run, config, path) -> None:
    """The paper's Fig. 11/12: aircraft catch point vs TCP per axis, and Δy with its ±20 mm
    band, phases shaded."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = tick_table(run, config)
    t = table["t_s"]
    delta, _ = gripper_errors(table, run.sync_offset_m)
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for ax, axis in zip(axes[:3], "xyz"):
        ax.plot(t, table[f"ac_{axis}_m"], label="aircraft catch point (true)", lw=1.2)
        ax.plot(t, table[f"tcp_{axis}_m"], label="TCP (true, FK of the encoders)", lw=1.0)
        ax.plot(t, table[f"est_{axis}_m"], label="estimate (body origin)", lw=0.6, alpha=0.6)
        ax.set_ylabel(f"{axis} [m]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[3].plot(t, delta[:, 1] * 1e3, color="C3", lw=1.0,
                 label="Δy = catch point − TCP (gripper frame)")
    for bound in (-20.0, 20.0):
        axes[3].axhline(bound, color="k", ls="--", lw=0.8)
    axes[3].set_ylim(-80, 80)
    axes[3].set_ylabel("Δy [mm]")
    axes[3].set_xlabel("time [s]")
    axes[3].legend(loc="upper right", fontsize=8)
    phases = table["phase"]
    seen = set()
    start = 0
    for i in range(1, len(phases) + 1):
        if i == len(phases) or phases[i] != phases[start]:
            name = phases[start]
            colour = _PHASE_COLOURS.get(name)
            if colour is not None:
                for ax in axes:
                    ax.axvspan(t[start], t[i - 1], color=colour, alpha=0.6, lw=0,
                               label=name if (ax is axes[3] and name not in seen) else None)
                seen.add(name)
            start = i
    axes[3].legend(loc="upper right", fontsize=8, ncol=4)
    title = f"medportd sim: {run.outcome}"
    if run.outcome != "caught" and run.outcome_detail:
        title += f" ({run.outcome_detail[:70]})"
    if run.capture_t_s is not None:
        title += f"; the jaws closed on it at {run.capture_t_s:.2f} s"
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def format_report(report: dict, wall_s: float | None = None) -> str:
    """The readable report: what a newcomer sees first."""
    r = report
    lines = [f"medportd sim: seed {r['seed']}, scenario {r['scenario'] or 'default'}, method "
             f"{r['method']}, {'fast (virtual time, lockstep)' if r['mode'] == 'fast' else 'real time'}"]
    outcome = r["outcome"].upper()
    if r["outcome"] == "caught":
        lines.append(f"  outcome      CAUGHT: the jaws closed on the aircraft at "
                     f"{r['catch_time_s']:.2f} s and the arm brought it to rest (HOLD)")
    elif r["outcome"] == "aborted":
        lines.append(f"  outcome      ABORTED at {r['outcome_time_s']:.2f} s: {r['abort_reason']}")
    elif r["outcome"] == "missed":
        lines.append(f"  outcome      MISSED at {r['outcome_time_s']:.2f} s: {r['outcome_detail']}")
    else:
        lines.append(f"  outcome      {outcome}: no catch within {r['simulated_s']:.1f} s")
    c = r["capture_delta"]
    if c is not None:
        lines.append(f"  at the catch dx {c['x_mm']:+.1f} mm, dy {c['y_mm']:+.1f} mm, dz "
                     f"{c['z_mm']:+.1f} mm, roll {c['roll_deg']:+.1f}, pitch "
                     f"{c['pitch_deg']:+.1f}, yaw {c['yaw_deg']:+.1f} deg (catch point - jaws, "
                     f"gripper frame; tolerance +-60, +-20, -45..0 mm, +-20, +-5, +-10 deg)")
        lines.append(f"  force        max {r['max_force_n']:.1f} N on the fuselage (x "
                     f"{r['force_n']['x']:.1f}, y {r['force_n']['y']:.1f}, z "
                     f"{r['force_n']['z']:.1f} N; limits {r['force_limit_n']['x']:.0f}, "
                     f"{r['force_limit_n']['y']:.0f}, {r['force_limit_n']['z']:.0f} N)")
    phases = ", ".join(f"{k} {v:.2f} s" for k, v in r["phases_entered_s"].items())
    lines.append(f"  phases       {phases or '-'}")
    te = r["tracking_error_mm"]
    if te["x"] is None:
        lines.append("  tracking     no SYNC phase: nothing to score")
    else:
        lines.append(f"  tracking in SYNC ({r['sync_s']:.2f} s), true catch point vs true TCP, "
                     f"gripper frame:")
        lines.append(f"               {'p50':>8} {'p99':>8} {'max':>8}")
        for axis, tol in (("x", "+-60"), ("y", "+-20"), ("z", "")):
            st = te[axis]
            lines.append(f"    {axis} [mm]     {st['p50']:8.1f} {st['p99']:8.1f} {st['max']:8.1f}"
                         f"   {('tolerance ' + tol) if tol else ''}")
        ye = r["yaw_error_deg"]
        lines.append(f"    yaw [deg]  {ye['p50']:8.2f} {ye['p99']:8.2f} {ye['max']:8.2f}"
                     f"   tolerance +-10")
        lag, sigma, estimate = r["lag_ms"], r.get("lag_sigma_ms"), r.get("lag_estimate_ms")
        if lag is not None:
            lag_text = f"{lag:.1f} +- {sigma:.1f} ms"
        elif sigma is not None and estimate is not None:
            lag_text = (f"not determined: {estimate:.1f} +- {sigma:.1f} ms, an error above "
                        f"{LAG_MAX_SIGMA_S * 1e3:g} ms")
        else:
            lag_text = "-"
        lines.append(f"  lag          {lag_text} (TCP behind the aircraft, least-squares delay; "
                     f"the paper's direct method: ~116 ms)")
    tick = r["tick"]
    cu, wu = tick["compute_us"], tick["wake_us"]
    if cu["p50"] is not None:
        what = "virtual time: 0 by construction" if r["mode"] == "fast" else "real time"
        wake = "-" if wu["p99"] is None else f"{wu['p99']:.0f}"
        lines.append(f"  tick         {r['ticks']} ticks, compute p50 {cu['p50']:.0f} / p99 "
                     f"{cu['p99']:.0f} / p99.9 {cu['p999']:.0f} us, wake p99 {wake} us "
                     f"({what}), overruns {tick['overruns']}, gc {r['gc_collections']}")
    if wall_s is not None and r["mode"] == "fast" and wall_s > 0:
        lines.append(f"  speed        {r['simulated_s']:.1f} s simulated in {wall_s:.1f} s "
                     f"({r['simulated_s'] / wall_s:.1f}x real time)")
    return "\n".join(lines)
