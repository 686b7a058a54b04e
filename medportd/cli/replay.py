"""`medportd replay`: run the two-stage filter offline over a recorded sensor log.

The filter ticks at `loop.rate_hz` from the first timestamp; each tick consumes the rows with
t_s <= the tick time, like the daemon would: the newest QTM row and the newest IMU row of those
are that tick's samples (older ones in the same tick are counted as superseded; an untracked
newest QTM row means no QTM measurement). A gap of more than MAX_TICK_GAP_S between rows
restarts the tick grid and the filter at the next row. Formats: medportd.estimation.sensor_log.
Exit status: 0, or 2 when the input cannot be read or is not a sensor log (bad rows are counted,
not fatal).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

# A gap in the log longer than this is not ticked through: the tick grid and the filter restart
# at the next row (counted as a discontinuity).
MAX_TICK_GAP_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from medportd.cli.args import finite_float, output_file

    parser.add_argument("--input", required=True, metavar="LOG.csv",
                        help="sensor log (CSV; '-' reads stdin)")
    parser.add_argument("--output", required=True, metavar="EST.csv", type=output_file,
                        help="estimate per tick (CSV; '-' writes stdout)")
    parser.add_argument("--predict", type=finite_float, default=None, metavar="S",
                        help="add columns px_m,py_m,pz_m: the position predicted S seconds "
                             "ahead at each tick")
    parser.add_argument("--json", action="store_true",
                        help="print a summary as one JSON object on stdout (else a line on "
                             "stderr)")


def _open_in(path):
    return sys.stdin if path == "-" else open(path, newline="", encoding="utf-8")


def _open_out(path):
    return sys.stdout if path == "-" else open(path, "w", newline="", encoding="utf-8")


def replay(lines, out, config, predict_s=None) -> dict:
    """Run the filter over sensor-log lines, write estimate CSV lines to `out`; return the
    summary. Raises SensorLogFormatError for a file that is not a sensor log."""
    import numpy as np

    from medportd.frames import rotation_from_euler_into
    from medportd.estimation.filter import TwoStageFilter
    from medportd.estimation.sensor_log import (ESTIMATE_COLUMNS, PREDICTION_COLUMNS,
                                                SensorLogCounters, read_sensor_log)

    period = 1.0 / config.loop.rate_hz
    filt = TwoStageFilter(config.filter, period)
    counters = SensorLogCounters()
    records = read_sensor_log(lines, counters)
    columns = ESTIMATE_COLUMNS + (PREDICTION_COLUMNS if predict_s is not None else ())
    out.write(",".join(columns) + "\n")
    nan_row = ",".join(["nan"] * (len(columns) - 1))
    superseded = 0
    ticks = 0
    pending = next(records, None)
    if pending is None:
        summary = _summary(counters, 0, 0, filt, None, None)
        summary["discontinuities"] = 0
        return summary
    t0 = pending.t_s
    first_t = t0
    last_tick_t = t0
    position = np.zeros(3)
    rotation = np.eye(3)
    gyro = np.zeros(3)
    accel = np.zeros(3)
    k = 0
    discontinuities = 0
    while pending is not None:
        tick_t = t0 + k * period
        k += 1
        if pending.t_s - tick_t > MAX_TICK_GAP_S:
            # Nothing to tick through: restart the grid (and the filter) at the next row.
            discontinuities += 1
            t0, k = pending.t_s, 1
            tick_t = t0
            filt = TwoStageFilter(config.filter, period)
        qtm_rec = imu_rec = None
        qtm_seen = imu_seen = 0
        # rows up to the tick time (a little slack for decimal timestamps on the grid)
        while pending is not None and pending.t_s <= tick_t + 1e-9:
            if pending.source == "qtm":
                qtm_rec = pending
                qtm_seen += 1
            else:
                imu_rec = pending
                imu_seen += 1
            pending = next(records, None)
        superseded += max(qtm_seen - 1, 0) + max(imu_seen - 1, 0)
        qtm = imu = None
        if qtm_rec is not None and qtm_rec.values is not None:
            v = qtm_rec.values
            position[:] = v[0:3]
            rotation_from_euler_into(v[3], v[4], v[5], rotation)
            qtm = (position, rotation)
        if imu_rec is not None:
            gyro[:] = imu_rec.values[0:3]
            accel[:] = imu_rec.values[3:6]
            imu = (gyro, accel)
        filt.tick(tick_t, qtm, imu)
        ticks += 1
        last_tick_t = tick_t
        e = filt.estimate
        if not e.valid:
            out.write(f"{tick_t:.6f},{nan_row}\n")
            continue
        values = [*e.position_m, *e.velocity_mps, *e.euler_rad, *e.position_sigma_m]
        if predict_s is not None:
            values.extend(filt.predict(predict_s).position_m)
        out.write(f"{tick_t:.6f}," + ",".join(f"{float(v):.9g}" for v in values) + "\n")
    summary = _summary(counters, ticks, superseded, filt, first_t, last_tick_t)
    summary["discontinuities"] = discontinuities
    return summary


def _summary(counters, ticks, superseded, filt, first_t, last_t) -> dict:
    summary = {"input": counters.as_dict(), "superseded": superseded, "ticks": ticks,
               "first_tick_s": first_t, "last_tick_s": last_t,
               "initialized": filt.initialized, "filter": filt.health.as_dict()}
    if counters.malformed_lines:
        summary["malformed_lines"] = list(counters.malformed_lines)
    return summary


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def run(args, config) -> int:
    from medportd.estimation.sensor_log import SensorLogFormatError

    if args.predict is not None and not (math.isfinite(args.predict) and args.predict >= 0.0):
        print(f"medportd replay: error: --predict must be a finite number >= 0, got "
              f"{args.predict}", file=sys.stderr)
        return 2
    try:
        source = _open_in(args.input)
    except OSError as exc:
        print(f"medportd replay: error: cannot read {args.input}: {exc.strerror}",
              file=sys.stderr)
        return 2
    try:
        sink = _open_out(args.output)
    except OSError as exc:
        print(f"medportd replay: error: cannot write {args.output}: {exc.strerror}",
              file=sys.stderr)
        if source is not sys.stdin:
            source.close()
        return 2
    try:
        summary = replay(source, sink, config, args.predict)
    except SensorLogFormatError as exc:
        print(f"medportd replay: error: {args.input}: {exc}", file=sys.stderr)
        return 2
    except UnicodeDecodeError:
        print(f"medportd replay: error: {args.input} is not UTF-8 text", file=sys.stderr)
        return 2
    finally:
        if source is not sys.stdin:
            source.close()
        if sink is not sys.stdout:
            sink.close()
    if args.json:
        # With the estimate on stdout, the summary goes to stderr.
        print(json.dumps(_json_safe(summary), sort_keys=True),
              file=sys.stderr if args.output == "-" else sys.stdout)
    else:
        i = summary["input"]
        print(f"medportd replay: {summary['ticks']} ticks from {i['rows']} rows "
              f"({i['qtm']} qtm, {i['qtm_untracked']} untracked, {i['imu']} imu, "
              f"{i['malformed']} malformed, {i['out_of_order']} out of order, "
              f"{summary['superseded']} superseded)", file=sys.stderr)
    return 0
