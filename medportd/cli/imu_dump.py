"""`medportd imu-dump`: open the IMU modem port like the daemon does and print decoded samples.

Output (`--json`): one object per sample returned by poll(), then `{"summary": {...}}` (README,
section Sensors). Exit status: 0 after --frames samples, 1 if no sample came for --timeout
seconds or the port vanished, 2 on a set-up error (the port cannot be opened).
"""

from __future__ import annotations

import argparse
import dataclasses
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", metavar="URL", help="pyserial URL: /dev/ttyUSB0, a pty path "
                        "or socket://host:port (default devices.imu.port)")
    parser.add_argument("--baudrate", type=int, help="line rate (default devices.imu.baudrate)")
    parser.add_argument("--frames", type=int, default=10, metavar="N",
                        help="stop after N samples (0: run until interrupted; default 10)")
    parser.add_argument("--timeout", type=float, default=5.0, metavar="S",
                        help="give up when no sample arrives for S seconds (default 5)")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")


def sample_record(sample, samples_in_poll: int) -> dict:
    """The --json object of one sample (the README documents every field)."""
    return {
        "seq": sample.seq,
        "timestamp_us": sample.timestamp_us,
        "rx_ns": sample.rx_ns,
        "gyro_radps": [float(v) for v in sample.gyro_radps],
        "accel_mps2": [float(v) for v in sample.accel_mps2],
        "status": sample.status,
        "samples_in_poll": samples_in_poll,
    }


def _print_sample(sample) -> None:
    g, a = sample.gyro_radps, sample.accel_mps2
    print(f"seq {sample.seq} t {sample.timestamp_us} us  gyro {g[0]:+.5f} {g[1]:+.5f} "
          f"{g[2]:+.5f} rad/s  accel {a[0]:+.4f} {a[1]:+.4f} {a[2]:+.4f} m/s^2  "
          f"status 0x{sample.status:02x}")


def run(args, config) -> int:
    from medportd.cli.dump import print_summary, stream
    from medportd.devices.imu import ImuReader

    overrides = {key: value for key, value in (("port", args.port), ("baudrate", args.baudrate))
                 if value is not None}
    imu_config = dataclasses.replace(config.devices.imu, **overrides)
    reader = ImuReader(imu_config)
    reader.open(strict=True)

    def emit(sample) -> None:
        if args.json:
            consumed = reader.counters.samples_since_last_poll
            print(json.dumps(sample_record(sample, consumed)))
        else:
            _print_sample(sample)

    printed, status = 0, 1
    try:
        printed, status = stream(reader, args.frames, args.timeout, emit,
                                 lost=lambda: reader.lost)
    finally:
        summary = dataclasses.asdict(reader.counters)
        summary.update(printed=printed, port=imu_config.port, lost=reader.lost,
                       error=reader.last_error, timed_out=status == 1 and not reader.lost)
        reader.close()
        print_summary(summary, args.json)
    return status
