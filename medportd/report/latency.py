"""The latency report, cyclictest-style, from recorder records (live ring or flight dump).

Wake latency is actual minus scheduled wake time (ticks woken early by a pacing device count
from their own arrival, so they are reported apart as `woken_by_device`); compute time is
read + update + write; `respond_us` is the robot state's arrival to the command sent (ticks
that sent one); `sensor_age_us` the age of each device's newest sample when the tick read it.
Figures are in microseconds.
"""

from __future__ import annotations

import numpy as np

STAT_KEYS = ("min", "mean", "p50", "p99", "p999", "max")


def stats_us(values_ns: np.ndarray) -> dict:
    """{min, mean, p50, p99, p999, max} in µs; all None when there are no values."""
    if len(values_ns) == 0:
        return {k: None for k in STAT_KEYS}
    us = np.asarray(values_ns, dtype=np.float64) / 1000.0
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    return {"min": float(us.min()), "mean": float(us.mean()), "p50": float(p50),
            "p99": float(p99), "p999": float(p999), "max": float(us.max())}


def latency_report(header, records: np.ndarray, source: str = "") -> dict:
    """The `medportctl latency --json` object."""
    timed = records[records["woken_by"] == 0]
    wake = timed["wake_ns"] - timed["scheduled_ns"]
    compute = records["read_ns"] + records["update_ns"] + records["write_ns"]
    overruns = 0
    if len(records):
        # Counted within the window; from the loop start when the window begins there (the
        # first record's own overruns are otherwise indistinguishable from earlier ones).
        baseline = 0 if records["tick"][0] == 0 else records["overruns"][0]
        overruns = int(records["overruns"][-1] - baseline)
    return {
        "source": source,
        "ticks": int(len(records)),
        "first_tick": int(records["tick"][0]) if len(records) else None,
        "last_tick": int(records["tick"][-1]) if len(records) else None,
        "overruns": overruns,
        "faults": int(records["faults"][-1]) if len(records) else 0,
        "gc_collections": int(records["gc_collections"][-1]) if len(records) else 0,
        "woken_by_device": int((records["woken_by"] == 1).sum()),
        "period_us": header.period_ns / 1000.0,
        "wake_us": stats_us(wake),
        "compute_us": stats_us(compute),
        "phases_us": {phase: stats_us(records[f"{phase}_ns"])
                      for phase in ("read", "update", "write")},
        "wake_histogram_us": histogram(wake),
        "sensor_age_us": sensor_ages(records),
        "respond_us": stats_us(_known(records, "respond_ns")),
    }


SENSOR_AGES = (("qtm", "qtm_age_ns"), ("imu", "imu_age_ns"), ("robot", "robot_age_ns"),
               ("gripper", "gripper_age_ns"))


def _known(records: np.ndarray, name: str) -> np.ndarray:
    """The values of a field where known (>= 0); empty for records without the field."""
    if records.dtype.names is None or name not in records.dtype.names:
        return np.zeros(0, dtype=np.int64)
    values = records[name]
    return values[values >= 0]


def sensor_ages(records: np.ndarray) -> dict:
    """Age of each input's newest sample at read time, per device: {name: stats_us}."""
    return {device: stats_us(_known(records, field)) for device, field in SENSOR_AGES}


def histogram(values_ns: np.ndarray, bins: int = 12) -> list[dict]:
    """Log-spaced bins of µs: [{"lo": .., "hi": .., "count": ..}]."""
    if len(values_ns) == 0:
        return []
    us = np.maximum(np.asarray(values_ns, dtype=np.float64) / 1000.0, 0.0)
    top = max(float(us.max()), 1.0)
    edges = np.unique(np.concatenate([[0.0], np.geomspace(1.0, top * 1.0001, bins)]))
    counts, _ = np.histogram(us, bins=edges)
    return [{"lo": float(lo), "hi": float(hi), "count": int(c)}
            for lo, hi, c in zip(edges[:-1], edges[1:], counts)]


def format_report(report: dict) -> str:
    lines = [f"medportd latency report: {report['source']}",
             f"  ticks {report['ticks']}   period {report['period_us']:.0f} us   "
             f"overruns {report['overruns']}   faults {report['faults']}   "
             f"gc {report['gc_collections']}   woken by device {report['woken_by_device']}",
             "",
             f"  {'[us]':<10}" + "".join(f"{k:>10}" for k in STAT_KEYS)]

    def row(name, st):
        cells = "".join(f"{'-':>10}" if st[k] is None else f"{st[k]:>10.1f}" for k in STAT_KEYS)
        lines.append(f"  {name:<10}{cells}")

    row("wake", report["wake_us"])
    row("compute", report["compute_us"])
    for phase, st in report["phases_us"].items():
        row(" " + phase, st)
    if report.get("respond_us", {}).get("p50") is not None:
        row("respond", report["respond_us"])
    ages = {name: st for name, st in report.get("sensor_age_us", {}).items()
            if st["p50"] is not None}
    if ages:
        lines += ["", "  sensor age at read time"]
        for name, st in ages.items():
            row(" " + name, st)
    hist = report["wake_histogram_us"]
    if hist:
        lines += ["", "  wake latency histogram [us]"]
        peak = max(b["count"] for b in hist) or 1
        for b in hist:
            bar = "#" * int(round(40 * b["count"] / peak))
            lines.append(f"  {b['lo']:>9.1f} .. {b['hi']:>9.1f} {b['count']:>8} {bar}")
    return "\n".join(lines)


def plot_report(records: np.ndarray, header, path: str) -> None:
    """Histogram and time series of wake latency and compute time (needs the `plot` extra)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    wake_us = (records["wake_ns"] - records["scheduled_ns"]) / 1000.0
    compute_us = (records["read_ns"] + records["update_ns"] + records["write_ns"]) / 1000.0
    t_s = (records["scheduled_ns"] - records["scheduled_ns"][0]) / 1e9 if len(records) else []
    fig, axes = plt.subplots(2, 2, figsize=(11, 6))
    for col, (name, values) in enumerate((("wake latency", wake_us),
                                          ("compute time", compute_us))):
        axes[0, col].hist(values, bins=100, log=True)
        axes[0, col].set_xlabel(f"{name} [us]")
        axes[0, col].set_ylabel("ticks")
        axes[1, col].plot(t_s, values, ".", markersize=1)
        axes[1, col].set_xlabel("time [s]")
        axes[1, col].set_ylabel(f"{name} [us]")
    fig.suptitle(f"medportd: {len(records)} ticks at {1e9 / header.period_ns:g} Hz")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
