"""`medportd export-log`: the flight recorder as a sensor log that `medportd replay` reads.

Every tick record that holds a fresh QTM pose or IMU sample becomes a row of the replay input
CSV (`t_s,source,x_m,...,az_mps2`; see README, "Replay"). `t_s` is the sample's host receive
time (the tick's wake time minus the input's age) relative to the loop start, in seconds. A
QTM frame that arrived untracked becomes a `qtm` row with empty pose fields.
"""

from __future__ import annotations

import csv
import math
import sys

COLUMNS = ("t_s", "source", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad",
           "p_radps", "q_radps", "r_radps", "ax_mps2", "ay_mps2", "az_mps2")


def add_arguments(parser) -> None:
    parser.add_argument("--recorder", metavar="PATH", default=None,
                        help="recorder ring or flight dump (default: recorder.path)")
    parser.add_argument("--output", metavar="LOG.csv", required=True,
                        help="the sensor log to write ('-' for standard output)")
    parser.add_argument("--last", metavar="SECONDS", type=float, default=None,
                        help="only the newest SECONDS of ticks")


def _fmt(value: float) -> str:
    return "" if not math.isfinite(value) else repr(float(value))


def sensor_rows(header, records):
    """Yield replay rows (tuples in COLUMNS order), sorted by time."""
    start_ns = header.start_ns if header.start_ns else (
        int(records["wake_ns"][0]) if len(records) else 0)
    rows = []
    for rec in records:
        wake = int(rec["wake_ns"])
        fresh = int(rec["qtm_fresh"])
        if fresh in (1, 2):
            age = int(rec["qtm_age_ns"])
            t = (wake - max(age, 0) - start_ns) / 1e9
            if fresh == 1:
                pose = [_fmt(v) for v in (*rec["qtm_position_m"], *rec["qtm_euler_rad"])]
            else:
                pose = [""] * 6
            rows.append((t, "qtm", *pose, *[""] * 6))
        if int(rec["imu_fresh"]) == 1:
            age = int(rec["imu_age_ns"])
            t = (wake - max(age, 0) - start_ns) / 1e9
            rows.append((t, "imu", *[""] * 6,
                         *[_fmt(v) for v in (*rec["imu_gyro_radps"], *rec["imu_accel_mps2"])]))
    rows.sort(key=lambda row: row[0])
    for row in rows:
        yield (f"{row[0]:.9f}", *row[1:])


def run(args, config) -> int:
    from medportd.rt.recorder import RecorderFormatError, read_records

    path = args.recorder or config.recorder.path
    try:
        header, records = read_records(path)
    except FileNotFoundError:
        print(f"medportd: no recorder file at {path}", file=sys.stderr)
        return 2
    except (RecorderFormatError, ValueError) as exc:
        print(f"medportd: {path}: {exc}", file=sys.stderr)
        return 2
    if args.last is not None:
        records = records[-max(1, int(round(args.last * 1e9 / header.period_ns))):]
    out = sys.stdout if args.output == "-" else open(args.output, "w", newline="")
    try:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(COLUMNS)
        count = 0
        for row in sensor_rows(header, records):
            writer.writerow(row)
            count += 1
    finally:
        if out is not sys.stdout:
            out.close()
    print(f"medportd: exported {count} sensor rows from {len(records)} ticks of {path}",
          file=sys.stderr)
    return 0
