"""`medportd robot-check`: commission the YRC1000 real-time link.

Starts RT mode, holds the current position for --seconds while checking the link (optionally
moves joint T by --probe-rad and back to prove that the encoder follows: the DEMO_MODE check
when the status port is not served), ramps to rest, stops, and prints what it saw. The loop is
the daemon's: it waits on the state socket with a timeout to an absolute deadline one and a half
periods after the last state's arrival; a deadline without a state is a missed cycle.

Exit status: 0 when the link is clean (no missed or stalled cycles, all axes IN_SYNC, no fault,
no DEMO_MODE), 1 otherwise, 2 when RT mode could not be started (the error says why).
"""

from __future__ import annotations

import dataclasses
import json
import math
import select
import sys
import time

from medportd.cli.args import finite_float, non_negative_float, port, port_or_zero


def add_arguments(parser) -> None:
    parser.add_argument("--host", help="controller address (default devices.yrc.host)")
    parser.add_argument("--seconds", type=non_negative_float, default=5.0,
                        help="how long to hold the position while checking (default 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--motion-port", type=port, help="default devices.yrc.motion_port")
    parser.add_argument("--status-port", type=port_or_zero,
                        help="default devices.yrc.status_port (0: do not read ROBOT_STATUS)")
    parser.add_argument("--udp-port", type=port, help="default devices.yrc.udp_port")
    parser.add_argument("--probe-rad", type=finite_float, default=0.0,
                        help="after the hold, move joint T (6) by this much and back over 1 s "
                             "to check that pos_fb follows (default 0: the robot does not move)")


def _percentiles_us(samples_ns) -> dict:
    import numpy as np
    if len(samples_ns) == 0:
        return {"p50": None, "p99": None, "p999": None, "max": None}
    us = np.asarray(samples_ns, dtype=np.float64) / 1000.0
    return {"p50": round(float(np.percentile(us, 50)), 1),
            "p99": round(float(np.percentile(us, 99)), 1),
            "p999": round(float(np.percentile(us, 99.9)), 1),
            "max": round(float(us.max()), 1)}


def run(args, config) -> int:

    from medportd.devices.yrc import FAULTS, YrcClient, YrcHealth
    from medportd.hc10 import CYCLE_S

    changes = {k: v for k, v in {"host": args.host, "motion_port": args.motion_port,
                                 "status_port": args.status_port,
                                 "udp_port": args.udp_port}.items() if v is not None}
    yrc = dataclasses.replace(config.devices.yrc, **changes)
    if not (args.seconds >= 0 and math.isfinite(args.seconds)):
        print("medportd robot-check: --seconds must be >= 0", file=sys.stderr)
        return 2
    client = YrcClient(yrc, config.robot)
    first = client.start()
    period_ns = int(CYCLE_S * 1e9)
    hold = first.pos_set_rad.copy()
    target = hold.copy()
    missed = 0
    last_sync_all = None
    sync_available = False
    probe_s = 1.0 if args.probe_rad else 0.0
    t_start = time.monotonic_ns()
    t_end = t_start + int((args.seconds + probe_s) * 1e9)
    deadline = t_start + period_ns + period_ns // 2
    fd = client.fileno()
    try:
        while True:
            now = time.monotonic_ns()
            if now >= t_end:
                break
            timeout = max(0.0, (deadline - now) / 1e9)
            ready, _, _ = select.select([fd], [], [], timeout)
            sample = client.poll()
            if sample is None:
                if time.monotonic_ns() >= deadline:
                    missed += 1
                    deadline += period_ns            # the local clock ticks on
                continue
            deadline = sample.rx_ns + period_ns + period_ns // 2
            t = (sample.rx_ns - t_start) / 1e9 - args.seconds
            target[:] = hold
            if probe_s and 0.0 <= t <= probe_s:
                target[5] = hold[5] + args.probe_rad * 0.5 * (1 - math.cos(2 * math.pi * t / probe_s))
            client.command(target)
            last_sync_all = sample.all_in_sync
            sync_available = sync_available or any(sample.sync_bytes)
        # ramp to rest, in the loop
        stop_deadline = time.monotonic() + yrc.stop_timeout_s
        while not client.ramp_command() and time.monotonic() < stop_deadline:
            select.select([fd], [], [], 0.02)
            client.poll()
        status = client.poll_status()
    finally:
        client.close()
    c = client.counters
    fault = client.fault
    demo_by_status = status is not None and status.motion_possible == 0
    demo_by_follow = fault == YrcHealth.FEEDBACK_NOT_FOLLOWING
    checked_by = [name for name, on in (("robot_status", client.status_available),
                                        ("probe", bool(args.probe_rad))) if on]
    in_sync = c.out_of_sync_states == 0 and bool(last_sync_all)
    # without the speed-feedback feature dbg_axs_sync_state is all zero: not a failure
    report = {
        "host": yrc.host,
        "seconds": args.seconds,
        "states": c.states,
        "commands": c.commands,
        "missed": missed,
        "lost_states": c.lost_states,
        "stall_cycles": c.stall_states + c.run_out_states,
        "run_out_cycles": c.run_out_states,
        "out_of_sync_cycles": c.out_of_sync_states,
        "respond_us": _percentiles_us(client.respond_samples_ns()),
        "in_sync": in_sync,
        "sync_state_available": sync_available,
        "demo_mode": bool(demo_by_status or demo_by_follow),
        "demo_mode_checked_by": checked_by,
        "fault": fault.name if fault is not None else None,
        "first_sequence": first.seq,
        "start_position_rad": [round(float(v), 6) for v in hold],
        "busy_restarts": getattr(client, "busy_restarts", 0),
        "stop_result": client.stop_result.name if client.stop_result is not None else None,
        "robot_status": dataclasses.asdict(status) if status is not None else None,
        "counters": c.as_dict(),
    }
    ok = (missed == 0 and report["stall_cycles"] == 0 and (in_sync or not sync_available)
          and fault not in FAULTS and fault is None and not report["demo_mode"])
    if args.json:
        print(json.dumps(report))
    else:
        r = report["respond_us"]
        print(f"robot-check {yrc.host}: {'OK' if ok else 'PROBLEMS'}")
        print(f"  states {c.states}  commands {c.commands}  missed {missed}  lost "
              f"{c.lost_states}  stall/run-out cycles {report['stall_cycles']}")
        print(f"  respond (state arrival -> command sent) us: p50 {r['p50']}  p99 {r['p99']}  "
              f"p99.9 {r['p999']}  max {r['max']}")
        print(f"  in sync: {'yes' if in_sync else 'NO'} (out-of-sync cycles "
              f"{c.out_of_sync_states})")
        print(f"  DEMO_MODE: {'YES: the robot does not move' if report['demo_mode'] else 'no'}"
              f" (checked by: {', '.join(checked_by) or 'nothing; use --probe-rad'})")
        print(f"  fault: {report['fault'] or 'none'}   stop: {report['stop_result']}")
    return 0 if ok else 1
