"""`medportd imu-dump`: open the IMU modem port like the daemon does and print decoded samples.

Output (`--json`): one object per sample returned by poll(), then `{"summary": {...}}` (README,
section Sensors). Exit status: 0 after --frames samples, 1 if no sample came for --timeout
seconds, 2 on a set-up error (the port cannot be opened). What the port held before the dump
started (a pty or serial port buffers whatever the modem sent while nobody read) is dropped, so
the first sample is a current one. A port that vanishes while it runs is said on stderr
(`imu-dump: link lost: ...`) and reopened every devices.imu.reopen_interval_s
(`imu-dump: link back`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

from medportd.cli.args import non_negative_int, positive_float, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", metavar="URL", help="pyserial URL: /dev/ttyUSB0, a pty path "
                        "or socket://host:port (default devices.imu.port)")
    parser.add_argument("--baudrate", type=positive_int,
                        help="line rate (default devices.imu.baudrate)")
    parser.add_argument("--frames", type=non_negative_int, default=10, metavar="N",
                        help="stop after N samples (0: run until interrupted; default 10)")
    parser.add_argument("--timeout", type=positive_float, default=5.0, metavar="S",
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


def skip_backlog(reader, limit_s: float = 10.0) -> int:
    """Drop what was queued before the dump started; return how many samples that was.

    A tty's input queue is flushed first. What the modem itself held back while nobody read
    then arrives in bursts whose sample time runs far ahead of the wall clock; polls are
    discarded until two consecutive samples are no further apart in sample time than in
    arrival time (+ 20 ms), i.e. until samples come as they are taken (at most `limit_s`)."""
    import select
    import time
    fd = reader.fileno()
    if fd >= 0 and os.isatty(fd):
        import termios
        termios.tcflush(fd, termios.TCIFLUSH)
    before = reader.counters.samples
    previous = None
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline and not reader.lost:
        select.select([reader.fileno()], [], [], 0.05)
        sample = reader.poll()
        if sample is None:
            continue
        current = (sample.rx_ns, sample.timestamp_us)
        if previous is not None:
            sample_dt_s = ((current[1] - previous[1]) % (1 << 32)) / 1e6
            arrival_dt_s = (current[0] - previous[0]) / 1e9
            if sample_dt_s <= arrival_dt_s + 0.02:
                break
        previous = current
    return reader.counters.samples - before


def run(args, config) -> int:
    from medportd.cli.dump import LinkWatch, print_summary, stream
    from medportd.devices.imu import ImuReader

    overrides = {key: value for key, value in (("port", args.port), ("baudrate", args.baudrate))
                 if value is not None}
    imu_config = dataclasses.replace(config.devices.imu, **overrides)
    reader = ImuReader(imu_config)
    reader.open(strict=True)
    skipped = skip_backlog(reader)

    def emit(sample) -> None:
        if args.json:
            consumed = reader.counters.samples_since_last_poll
            print(json.dumps(sample_record(sample, consumed)))
        else:
            _print_sample(sample)

    printed, status = 0, 1
    try:
        link = LinkWatch("imu-dump", up=lambda: not reader.lost, why=lambda: reader.last_error,
                         maintain=reader.maintain)
        printed, status = stream(reader, args.frames, args.timeout, emit, link)
    finally:
        summary = dataclasses.asdict(reader.counters)
        summary.update(printed=printed, skipped_at_start=skipped, port=imu_config.port,
                       lost=reader.lost,
                       error=reader.last_error, timed_out=status == 1 and not reader.lost)
        reader.close()
        print_summary(summary, args.json)
    return status
