"""`medportd imu-dump`: open the IMU modem port like the daemon does and print decoded samples.

Output (`--json`): one object per sample returned by poll(), then `{"summary": {...}}` (README,
section Sensors). Exit status: 0 after --frames samples, 1 if no sample came for --timeout
seconds or the port vanished, 2 on a set-up error (the port cannot be opened).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys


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


def run(args, config) -> int:
    import select
    import time

    from medportd.devices.imu import ImuReader

    overrides = {key: value for key, value in (("port", args.port), ("baudrate", args.baudrate))
                 if value is not None}
    imu_config = dataclasses.replace(config.devices.imu, **overrides)
    reader = ImuReader(imu_config)
    reader.open()
    printed = 0
    status = 0
    out = sys.stdout
    try:
        last_sample_ns = time.monotonic_ns()
        while args.frames <= 0 or printed < args.frames:
            fd = reader.fileno()
            if fd >= 0:
                select.select([fd], [], [], 0.05)
            sample = reader.poll()
            now = time.monotonic_ns()
            if reader.lost:
                status = 1
                break
            if sample is None:
                if now - last_sample_ns > args.timeout * 1e9:
                    status = 1
                    break
                continue
            last_sample_ns = now
            printed += 1
            consumed = reader.counters.samples_since_last_poll
            if args.json:
                out.write(json.dumps(sample_record(sample, consumed)) + "\n")
            else:
                g, a = sample.gyro_radps, sample.accel_mps2
                out.write(f"seq {sample.seq} t {sample.timestamp_us} us  gyro {g[0]:+.5f} "
                          f"{g[1]:+.5f} {g[2]:+.5f} rad/s  accel {a[0]:+.4f} {a[1]:+.4f} "
                          f"{a[2]:+.4f} m/s^2  status 0x{sample.status:02x}\n")
            out.flush()
    except KeyboardInterrupt:
        pass
    finally:
        summary = dataclasses.asdict(reader.counters)
        summary.update(printed=printed, port=imu_config.port, lost=reader.lost,
                       error=reader.last_error, timed_out=status == 1 and not reader.lost)
        reader.close()
        if args.json:
            out.write(json.dumps({"summary": summary}) + "\n")
        else:
            out.write("summary: " + ", ".join(f"{k} {v}" for k, v in summary.items()) + "\n")
        out.flush()
    return status
