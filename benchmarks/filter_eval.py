"""Evaluate the two-stage filter on seeded hover flights with the paper's sensor noise.

    python benchmarks/filter_eval.py [--seed N] [--quick] [--plot DIR]

Prints one table with:
- smoothing without delay: the lag between estimate and truth, as the shift of the truth (in
  ticks) that minimises the RMS difference and as the sub-tick cross-correlation peak (linearised:
  tau = sum((truth - est) v) / sum(v^2)), per axis; and the position noise against raw QTM (ratio
  of RMS errors);
- gap tolerance, the paper's Fig. 7 experiment: mean |y error| against gap duration for (a) a QTM
  gap with the IMU still streaming and (b) both sources gone; the time until the mean first
  exceeds 20 mm (paper: ~308 ms with no data; aims: (b) >= 308 ms, (a) >= 1.0 s);
- outliers: 1 % of QTM frames replaced by 5-50 cm outliers: position error p99 against the clean
  run (aim: within 1.2x), outliers injected and rejected;
- IMU bias (0.05 m/s^2, 0.002 rad/s on every axis) and QTM's z tilted 1 degree against gravity:
  the offsets' convergence (the whole offset of the rotated specific force: gravity in QTM's
  frame plus the body bias rotated with the attitude), the body bias the filter fitted, and the
  gap experiment (a) again.

Samples come from `medportd.sim.aircraft.HoverAircraft` through `ideal_sensor_log` (noise
drawn in numpy, no device bytes), 250 Hz for both sources.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_common import Aim, figure_text, verdict_word  # noqa: E402

from medportd.config import FilterConfig  # noqa: E402
from medportd.estimation.filter import TwoStageFilter  # noqa: E402
from medportd.sim.aircraft import HoverAircraft, ideal_sensor_log  # noqa: E402

PERIOD_S = 0.004
WARMUP_S = 5.0


class Row:
    """One line of the table: `figures` are the numbers `text` shows against `aim` (None: the
    row reports a figure without an aim, and its verdict is '-', never 'yes')."""

    def __init__(self, name: str, text: str, aim: Aim | None = None, figures: tuple = ()):
        self.name, self.text, self.aim, self.figures = name, text, aim, tuple(figures)

    @property
    def met(self) -> bool | None:
        return None if self.aim is None else self.aim.met(*self.figures)


def format_table(rows: list[Row]) -> list[str]:
    """The table's lines; every verdict is computed from the row's figures and aim."""
    width = max(len(r.name) for r in rows)
    lines = [f"{'quantity'.ljust(width)}  {'measured':>34}  {'aim':>16}  ok"]
    for r in rows:
        aim = "" if r.aim is None else str(r.aim)
        lines.append(f"{r.name.ljust(width)}  {r.text:>34}  {aim:>16}  {verdict_word(r.met)}")
    return lines


def plot_x_trace(fig, t_s, qtm_x_m, estimate_x_m, truth_x_m) -> tuple:
    """Two panels on `fig`. Top: QTM dots, the truth as a broad light band and the estimate drawn
    on top of it as a thin dark line, so it stays visible where it lies on the truth (it mostly
    does, within a millimetre). Bottom: the errors against the truth [mm], where the estimate's
    smoothing shows. Returns the two axes."""
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    top.plot(t_s, qtm_x_m, ".", ms=2, color="tab:grey", label="QTM", zorder=1)
    top.plot(t_s, truth_x_m, "-", lw=4.0, color="tab:orange", alpha=0.5, label="truth",
             zorder=2)
    top.plot(t_s, estimate_x_m, "-", lw=1.0, color="navy", label="estimate", zorder=3)
    top.set_ylabel("x [m]")
    top.legend()
    bottom.plot(t_s, (qtm_x_m - truth_x_m) * 1e3, ".", ms=2, color="tab:grey", label="QTM",
                zorder=1)
    bottom.plot(t_s, (estimate_x_m - truth_x_m) * 1e3, "-", lw=1.0, color="navy",
                label="estimate", zorder=3)
    bottom.axhline(0.0, color="tab:orange", lw=1.0, zorder=2)
    bottom.set_ylabel("error [mm]")
    bottom.set_xlabel("t [s]")
    return top, bottom


def flight_log(seed: int, duration_s: float, **noise):
    aircraft = HoverAircraft(seed=seed)
    t = np.arange(0.0, duration_s, PERIOD_S)
    return ideal_sensor_log(aircraft, t, np.random.default_rng(seed + 1000), **noise)


def run_filter(log, config=None, qtm_mask=None, imu_mask=None, qtm_position=None):
    """Run the filter over a log; masks say which ticks have a sample. Returns estimates."""
    config = config or FilterConfig()
    filt = TwoStageFilter(config, PERIOD_S)
    n = log["t_s"].shape[0]
    est = np.empty((n, 3))
    offset = np.empty((n, 3))
    qpos = log["qtm_position_m"] if qtm_position is None else qtm_position
    qrot, gyro, accel = log["qtm_rotation"], log["gyro_radps"], log["accel_mps2"]
    t = log["t_s"]
    for i in range(n):
        qtm = (qpos[i], qrot[i]) if qtm_mask is None or qtm_mask[i] else None
        imu = (gyro[i], accel[i]) if imu_mask is None or imu_mask[i] else None
        filt.tick(float(t[i]), qtm, imu)
        e = filt.estimate
        est[i] = e.position_m
        offset[i] = e.accel_offset_mps2
    return est, offset, filt


def lag_ticks(est, truth, max_lag=10):
    """Shift k (ticks) minimising RMS(est[t] - truth[t - k]); positive = estimate lags."""
    best, best_k = math.inf, 0
    n = est.shape[0]
    for k in range(-max_lag, max_lag + 1):
        if k >= 0:
            d = est[k:] - truth[:n - k]
        else:
            d = est[:n + k] - truth[-k:]
        rms = float(np.sqrt(np.mean(d * d)))
        if rms < best:
            best, best_k = rms, k
    return best_k


def gap_experiment(log, config=None, both=False, gap_s=1.5, every_s=5.0):
    """Mean |y error| against time since the gap started, over gaps every `every_s`."""
    n = log["t_s"].shape[0]
    gap_ticks = int(round(gap_s / PERIOD_S))
    every = int(round(every_s / PERIOD_S))
    starts = list(range(int(WARMUP_S / PERIOD_S) + every, n - gap_ticks, every))
    qtm_mask = np.ones(n, dtype=bool)
    for s in starts:
        qtm_mask[s:s + gap_ticks] = False
    imu_mask = qtm_mask.copy() if both else None
    est, _, _ = run_filter(log, config, qtm_mask=qtm_mask, imu_mask=imu_mask)
    err = np.abs(est[:, 1] - log["truth"]["position_m"][:, 1])
    curve = np.mean([err[s:s + gap_ticks] for s in starts], axis=0)
    return curve, len(starts)


def time_to(curve, limit_m=0.02):
    above = np.nonzero(curve > limit_m)[0]
    return (above[0] if above.size else curve.shape[0]) * PERIOD_S, bool(above.size)


def evaluate(seed: int, duration: float) -> tuple[list[Row], dict]:
    """Run every experiment; returns the table's rows and the traces the plots draw."""
    rows = []

    # ---- smoothing and lag
    log = flight_log(seed, duration)
    truth = log["truth"]["position_m"]
    est, offset, filt = run_filter(log)
    sl = slice(int(WARMUP_S / PERIOD_S), None)
    err = est[sl] - truth[sl]
    raw = log["qtm_position_m"][sl] - truth[sl]
    rms_est = np.sqrt(np.mean(err ** 2, axis=0))
    rms_raw = np.sqrt(np.mean(raw ** 2, axis=0))
    lags = [lag_ticks(est[sl, a], truth[sl, a]) for a in range(3)]
    rows.append(Row("lag estimate vs truth: best shift [ticks] x/y/z", "/".join(map(str, lags)),
                    Aim("<=", 1, "tick", absolute=True), tuple(lags)))
    # sub-tick lag: the peak of the cross-correlation, linearised: est(t) ~ truth(t - tau)
    vel = log["truth"]["velocity_mps"][sl]
    tau = [float(np.sum((truth[sl, a] - est[sl, a]) * vel[:, a]) / np.sum(vel[:, a] ** 2))
           for a in range(3)]
    lag_aim = Aim("<=", PERIOD_S * 1e3, "ms", absolute=True)
    rows.append(Row("lag estimate vs truth: fitted [ms] x/y/z",
                    "/".join(figure_text(v * 1e3, 2, lag_aim) for v in tau), lag_aim,
                    tuple(v * 1e3 for v in tau)))
    rows.append(Row("position RMS error [mm] x/y/z",
                    "/".join(f"{v * 1e3:.2f}" for v in rms_est)))
    rows.append(Row("raw QTM RMS error [mm] x/y/z",
                    "/".join(f"{v * 1e3:.2f}" for v in rms_raw)))
    ratio = float(np.mean(rms_raw / rms_est))
    noise_aim = Aim(">", 1, "x")
    rows.append(Row("noise reduction raw/estimate", f"{figure_text(ratio, 1, noise_aim)}x",
                    noise_aim, (ratio,)))
    err_norm_clean = np.linalg.norm(err, axis=1)

    # ---- gaps
    curve_a, n_a = gap_experiment(log, both=False)
    curve_b, n_b = gap_experiment(log, both=True)
    t_a, hit_a = time_to(curve_a)
    t_b, hit_b = time_to(curve_b)
    rows.append(Row(f"(a) QTM gap, IMU on: time to 20 mm mean |y err| ({n_a} gaps)",
                    f"{t_a * 1e3:.0f} ms" + ("" if hit_a else "+ (never)"),
                    Aim(">=", 1000, "ms"), (t_a * 1e3,)))
    rows.append(Row(f"(b) both gone: time to 20 mm mean |y err| ({n_b} gaps)",
                    f"{t_b * 1e3:.0f} ms" + ("" if hit_b else "+ (never)"),
                    Aim(">=", 308, "ms"), (t_b * 1e3,)))
    for ms in (100, 308, 500, 1000):
        k = min(int(ms / 1e3 / PERIOD_S), curve_a.shape[0] - 1)
        rows.append(Row(f"  mean |y err| after {ms} ms: (a) / (b) [mm]",
                        f"{curve_a[k] * 1e3:.1f} / {curve_b[k] * 1e3:.1f}"))

    # ---- outliers
    rng = np.random.default_rng(seed + 7)
    n = log["t_s"].shape[0]
    outlier = rng.random(n) < 0.01
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    magnitude = rng.uniform(0.05, 0.5, n)
    qpos = log["qtm_position_m"].copy()
    qpos[outlier] += direction[outlier] * magnitude[outlier, None]
    est_o, _, filt_o = run_filter(log, qtm_position=qpos)
    err_o = np.linalg.norm(est_o[sl] - truth[sl], axis=1)
    p99_clean = float(np.quantile(err_norm_clean, 0.99))
    p99_out = float(np.quantile(err_o, 0.99))
    gate = filt_o.gates["qtm_position"]
    rows.append(Row("outliers: position error p99 clean / with 1 % outliers [mm]",
                    f"{p99_clean * 1e3:.2f} / {p99_out * 1e3:.2f} "
                    f"({figure_text(p99_out / p99_clean, 2, Aim('<=', 1.2))}x)",
                    Aim("<=", 1.2, "x"), (p99_out / p99_clean,)))
    rows.append(Row("outliers injected / rejected by the QTM position gate / resets",
                    f"{int(outlier.sum())} / {gate.rejected} / {gate.resets}"))

    # ---- bias and tilt
    tilt = math.radians(1.0)
    log_b = flight_log(seed, duration, accel_bias_mps2=(0.05, 0.05, 0.05),
                       gyro_bias_radps=(0.002, 0.002, 0.002), qtm_tilt_rad=tilt)
    est_b, offset_b, filt_b = run_filter(log_b)
    # expected offset: gravity seen in the tilted QTM frame plus the body bias rotated into it
    g_qtm = np.array([-math.sin(tilt), 0.0, math.cos(tilt)]) * 9.80665
    bias_world = np.einsum("mij,j->mi", log_b["truth"]["rotation"], np.full(3, 0.05))
    expected = g_qtm + bias_world
    off_err = np.linalg.norm(offset_b - expected, axis=1)
    below = np.nonzero(off_err < 0.01)[0]
    converged_s = below[0] * PERIOD_S if below.size else math.inf
    after20 = off_err[int(20 / PERIOD_S):]
    final = offset_b[-1]
    rows.append(Row("bias+tilt: offset at end [m/s^2] (expected)",
                    "(" + ", ".join(f"{v:.3f}" for v in final) + ") ("
                    + ", ".join(f"{v:.3f}" for v in expected[-1]) + ")"))
    rows.append(Row("bias+tilt: offset error first below 0.01 m/s^2 after",
                    f"{converged_s:.1f} s" if math.isfinite(converged_s) else "never"))
    median20, p95_20 = float(np.median(after20)), float(np.quantile(after20, 0.95))
    offset_aim = Aim("<=", 0.01, "m/s^2")
    rows.append(Row("bias+tilt: offset error after 20 s, median / p95 [m/s^2]",
                    f"{figure_text(median20, 4, offset_aim)} / "
                    f"{figure_text(p95_20, 4, offset_aim)}",
                    offset_aim, (median20, p95_20)))
    bias_fit = filt_b.accel_bias.bias_body_mps2
    rows.append(Row("bias+tilt: body bias fitted at end x/y [m/s^2] (true 0.05)",
                    f"{bias_fit[0]:.3f} / {bias_fit[1]:.3f}"))
    curve_c, n_c = gap_experiment(log_b, both=False)
    t_c, hit_c = time_to(curve_c)
    rows.append(Row(f"bias+tilt (a) QTM gap, IMU on: time to 20 mm ({n_c} gaps)",
                    f"{t_c * 1e3:.0f} ms" + ("" if hit_c else "+ (never)"),
                    Aim(">=", 1000, "ms"), (t_c * 1e3,)))
    return rows, {"log": log, "est": est, "truth": truth, "curves": (curve_a, curve_b, curve_c)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="shorter flights (CI smoke run)")
    parser.add_argument("--plot", metavar="DIR", help="write figures (PNG) into DIR")
    args = parser.parse_args(argv)
    duration = 60.0 if args.quick else 200.0
    rows, traces = evaluate(args.seed, duration)
    print(f"filter evaluation: seed {args.seed}, {duration:.0f} s flights at 250 Hz, "
          f"paper sensor noise")
    print("\n".join(format_table(rows)))
    log, est, truth = traces["log"], traces["est"], traces["truth"]
    curve_a, curve_b, curve_c = traces["curves"]

    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        tg = np.arange(curve_a.shape[0]) * PERIOD_S * 1e3
        fig, ax = plt.subplots()
        ax.plot(tg, curve_a * 1e3, label="(a) QTM gap, IMU on")
        ax.plot(tg, curve_b * 1e3, label="(b) both gone")
        ax.plot(tg, curve_c * 1e3, label="(a) with IMU bias and 1 deg tilt")
        ax.axhline(20, ls="--", c="k", lw=0.8)
        ax.axvline(308, ls=":", c="k", lw=0.8)
        ax.set_xlabel("gap duration [ms]")
        ax.set_ylabel("mean |y error| [mm]")
        ax.legend()
        fig.savefig(out / "filter_gaps.png", dpi=120)
        fig = plt.figure(figsize=(6.4, 5.6))
        k = slice(int(10 / PERIOD_S), int(14 / PERIOD_S))
        plot_x_trace(fig, log["t_s"][k], log["qtm_position_m"][k, 0], est[k, 0], truth[k, 0])
        fig.savefig(out / "filter_x.png", dpi=120)
        print(f"figures written to {out}")
    return 0 if all(r.met is not False for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
