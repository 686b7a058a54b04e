"""`medportd export-log`: the flight recorder as a sensor log that `medportd replay` reads.

Every tick record that holds a fresh QTM pose or IMU sample becomes a row of the replay input
CSV (the format of `medportd.estimation.sensor_log`, which writes each row). `t_s` is the
sample's host receive time (the tick's wake time minus the input's age) relative to the loop
start, in seconds. A QTM frame that arrived untracked becomes a `qtm` row with empty pose fields.
"""

from __future__ import annotations

import sys

from medportd.cli.args import add_recorder_arguments, output_file, write_error


def add_arguments(parser) -> None:
    add_recorder_arguments(parser)
    parser.add_argument("--output", metavar="LOG.csv", required=True, type=output_file,
                        help="the sensor log to write ('-' for standard output)")


def sensor_samples(header, records):
    """(t_s, source, pose | None, imu | None) for every fresh sample, sorted by time."""
    start_ns = header.start_ns if header.start_ns else (
        int(records["wake_ns"][0]) if len(records) else 0)
    samples = []
    for rec in records:
        wake = int(rec["wake_ns"])
        fresh = int(rec["qtm_fresh"])
        if fresh in (1, 2):
            t_s = (wake - max(int(rec["qtm_age_ns"]), 0) - start_ns) / 1e9
            pose = (*rec["qtm_position_m"], *rec["qtm_euler_rad"]) if fresh == 1 else None
            samples.append((t_s, "qtm", pose, None))
        if int(rec["imu_fresh"]) == 1:
            t_s = (wake - max(int(rec["imu_age_ns"]), 0) - start_ns) / 1e9
            samples.append((t_s, "imu", None, (*rec["imu_gyro_radps"], *rec["imu_accel_mps2"])))
    samples.sort(key=lambda sample: sample[0])
    return samples


def run(args, config) -> int:
    from medportd.estimation.sensor_log import SENSOR_LOG_COLUMNS, format_sensor_row
    from medportd.rt.recorder import load_records

    path = args.recorder or config.recorder.path
    header, records = load_records(path, args.last)     # RecorderUnreadable: a MedportError
    samples = sensor_samples(header, records)
    try:
        out = sys.stdout if args.output == "-" else open(args.output, "w", newline="")
        try:
            out.write(",".join(SENSOR_LOG_COLUMNS) + "\n")
            for t_s, source, pose, imu in samples:
                out.write(format_sensor_row(t_s, source, pose=pose, imu=imu) + "\n")
        finally:
            if out is not sys.stdout:
                out.close()
    except OSError as exc:
        raise write_error("--output", args.output, exc) from None
    print(f"medportd: exported {len(samples)} sensor rows from {len(records)} ticks of {path}",
          file=sys.stderr)
    return 0
