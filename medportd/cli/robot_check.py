"""`medportd robot-check`: commission the YRC1000 real-time link.

Starts RT mode, holds the current position for --seconds while checking the link (optionally
moves joint T by --probe-rad and back to prove that the encoder follows: the DEMO_MODE check
when the status port is not served), ramps to rest, stops, and prints what it saw. The loop is
the daemon's: it answers the state the start-up returns at once (in IDLE the controller waits
for that answer before it sends its next state), then waits on the state socket with a timeout
to an absolute deadline one and a half periods after the last state's arrival, and answers
every state at once. It runs as the daemon does (SCHED_FIFO rt.priority, mlockall, CPUs
rt.cpus) when allowed, else at normal priority (said in the report), or so with --no-rt.

The link is judged by what the controller says and when its states arrived, not by when this
program woke (issue 9 §3: on a shared machine the checker's and the simulator's wake-ups are
late now and then): the controller's sequence numbers (gaps: lost states), its state
(RUN_STALL / RUN_OUT: it ran a cycle without our command), the kernel's arrival time of each
state against its sequence number (late states: `robot_check_timing`), the axes' sync state,
the link's faults and DEMO_MODE. How late this host took each state off the socket, and its
deadlines that passed without a state, are reported as figures.

Exit status: 0 when the link is clean (no lost, stalled or late states, all axes IN_SYNC, no
fault, no DEMO_MODE), 1 otherwise (the report names every check that failed; Ctrl-C ends the
run early, still ramps to rest and prints what was seen, and counts as a failure:
"interrupted"), 2 when RT mode could not be started (the error says why).
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import select
import sys
import time

from medportd.cli.args import finite_float, non_negative_float, port, port_or_zero

PROBE_S = 1.0
MISSED_LISTED = 20            # missed deadlines listed by time in the report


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
    parser.add_argument("--no-rt", action="store_true",
                        help="stay at normal priority (default: SCHED_FIFO rt.priority, "
                             "mlockall, CPUs rt.cpus, as far as allowed)")


def probe_offset_rad(t_s: float, probe_rad: float, probe_s: float = PROBE_S) -> float:
    """The probe's joint-T offset t_s into the probe: out and back, a raised cosine
    (zero speed and offset at both ends; peak speed pi * probe_rad / probe_s)."""
    if not probe_rad or not 0.0 <= t_s <= probe_s:
        return 0.0
    return probe_rad * 0.5 * (1 - math.cos(2 * math.pi * t_s / probe_s))


def failed_checks(report: dict) -> list[str]:
    """Every check of the report that failed, in words (empty: the link is clean). The link is
    judged by what the controller reports and when its states arrived (kernel time), not by
    when this program woke: `missed` and `host_late_us` are figures of the host."""
    failed = []
    if report["interrupted"]:
        failed.append("interrupted (Ctrl-C): the run is incomplete")
    if report["lost_states"]:
        failed.append(f"lost states: {report['lost_states']} (gaps in the controller's "
                      f"sequence numbers)")
    link_stalls = report["stall_cycles"] - report["host_stall_cycles"]
    if link_stalls:
        failed.append(f"stalled cycles: {link_stalls} RUN_STALL/RUN_OUT states after a "
                      f"command sent in time ({report['run_out_cycles']} RUN_OUT in all): "
                      f"the controller ran without it (lost, or the controller late)")
    if report["late_states"] > report["late_allowed"]:
        failed.append(f"late states: {report['late_states']} of {report['states']} arrived "
                      f"more than half a cycle after their sequence number was due (latest "
                      f"{report['late_max_us']:.0f} us late; {report['late_allowed']} "
                      f"tolerated)")
    if report["sync_state_available"] and not report["in_sync"]:
        failed.append(f"not in sync: {report['out_of_sync_cycles']} out-of-sync cycles")
    if report["fault"] is not None:
        failed.append(f"fault: {report['fault']}")
    if report["demo_mode"]:
        failed.append("DEMO_MODE: the robot does not move")
    return failed


def _realtime(args, config):
    """SCHED_FIFO (rt.priority), mlockall (rt.lock_memory) and the CPUs (rt.cpus), as the
    daemon, but only when allowed (a refusal is reported, not fatal); none with --no-rt.
    Returns (description, refusals, restore): restore() puts the calling process back as it
    was (robot-check also runs inside other programs: the tests)."""
    import os

    from medportd.rt.scheduling import apply_realtime_when_allowed
    if args.no_rt:
        return "normal priority (--no-rt)", [], lambda: None
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    cpus = os.sched_getaffinity(0)
    report, refused = apply_realtime_when_allowed(config.rt.priority, tuple(config.rt.cpus),
                                                  config.rt.lock_memory)

    def restore():
        try:
            os.sched_setscheduler(0, policy, param)
            os.sched_setaffinity(0, cpus)
        except OSError:
            pass
        if report.memory_locked:
            import ctypes
            import ctypes.util
            ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").munlockall()
    return report.describe_scheduling(), refused, restore


def run(args, config) -> int:

    from medportd.devices.yrc import YrcClient

    changes = {k: v for k, v in {"host": args.host, "motion_port": args.motion_port,
                                 "status_port": args.status_port,
                                 "udp_port": args.udp_port}.items() if v is not None}
    yrc = dataclasses.replace(config.devices.yrc, **changes)
    if not (args.seconds >= 0 and math.isfinite(args.seconds)):
        print("medportd robot-check: --seconds must be >= 0", file=sys.stderr)
        return 2
    if not math.isfinite(args.probe_rad):
        print("medportd robot-check: --probe-rad must be a finite number", file=sys.stderr)
        return 2
    realtime, refused, restore = _realtime(args, config)
    for line in refused:
        print(f"medportd robot-check: not applied: {line}", file=sys.stderr, flush=True)
    try:
        return _run(args, yrc, YrcClient(yrc, config.robot), realtime, refused)
    finally:
        restore()


def _run(args, yrc, client, realtime: str, refused: list[str]) -> int:
    from medportd.cli.robot_check_timing import ArrivalMonitor, KernelRxStamp, StallAttribution
    from medportd.devices.yrc import CommandStatus
    from medportd.hc10 import CYCLE_S
    from medportd.rt.scheduling import freeze_gc

    freeze_gc()          # as the daemon does: no collection pauses from here to the report
    try:
        client.start(waiting=lambda text: print(f"medportd robot-check: {text}",
                                                file=sys.stderr, flush=True))
    except BaseException:
        gc.enable()
        raise
    fd = client.fileno()
    stamps = KernelRxStamp(fd)
    stamps.enable()
    seed = client.latest
    period_ns = int(CYCLE_S * 1e9)
    hold = seed.pos_set_rad.copy()
    target = hold.copy()
    client.command(hold)               # answer the start-up's state at once
    answered_seed_ns = time.monotonic_ns()
    print(f"medportd robot-check: RT mode started (first sequence {client.first_state.seq}); "
          f"holding for {args.seconds:g} s" + (f", then probing joint T by {args.probe_rad:g} rad"
                                              if args.probe_rad else "") + "; Ctrl-C ends early; "
          f"{realtime}", file=sys.stderr, flush=True)
    missed = 0
    missed_at_s: list[float] = []
    last_sync_all = None
    sync_available = False
    interrupted = False
    status = None
    probe_s = PROBE_S if args.probe_rad else 0.0
    t_start = seed.rx_ns
    t_end = t_start + int((args.seconds + probe_s) * 1e9)
    deadline = seed.rx_ns + period_ns + period_ns // 2
    stalls = StallAttribution(period_ns)
    stalls.answered(seed.rx_ns, answered_seed_ns)
    arrivals = ArrivalMonitor(period_ns, t_start)
    arrivals.reference(seed.seq, seed.rx_ns)
    arrivals.answered(answered_seed_ns)
    c = client.counters

    def rejected() -> int:
        return c.bad_source + c.bad_length + c.malformed + c.duplicate + c.stale + c.resyncs

    try:
        try:
            while True:
                now = time.monotonic_ns()
                last_look = now >= t_end            # one more look, then judge the silence
                if not last_look:
                    select.select([fd], [], [], max(0.0, (deadline - now) / 1e9))
                before, states_before = rejected(), c.states
                stalls_before = c.stall_states + c.run_out_states
                sample = client.poll()
                if sample is None:
                    if last_look:
                        break
                    if time.monotonic_ns() >= deadline:
                        missed += 1
                        if len(missed_at_s) < MISSED_LISTED:
                            missed_at_s.append(round((deadline - t_start) / 1e9, 4))
                        deadline += period_ns            # the local clock ticks on
                    continue
                drained = c.states - states_before
                stalls.read(c.stall_states + c.run_out_states - stalls_before, drained)
                arrived = stamps.read() if rejected() == before else None
                if arrived is None or not stamps.available:
                    if stamps.available:
                        arrivals.unstamped(sample.seq)
                    else:
                        arrivals.arrival(sample.seq, sample.rx_ns, sample.rx_ns, drained)
                    arrived = sample.rx_ns
                else:
                    arrived = min(arrived, sample.rx_ns)
                    arrivals.arrival(sample.seq, arrived, sample.rx_ns, drained)
                deadline = sample.rx_ns + period_ns + period_ns // 2
                t = (sample.rx_ns - t_start) / 1e9 - args.seconds
                target[:] = hold
                target[5] = hold[5] + probe_offset_rad(t, args.probe_rad, probe_s)
                if client.command(target) == CommandStatus.SENT:
                    answered = time.monotonic_ns()
                    arrivals.answered(answered)
                    stalls.answered(arrived, answered)
                else:
                    stalls.unanswered()
                last_sync_all = sample.all_in_sync
                sync_available = sync_available or any(sample.sync_bytes)
                if last_look:
                    break
            arrivals.finish(t_end)
        except KeyboardInterrupt:
            interrupted = True
        # ramp to rest, in the loop (a second Ctrl-C leaves it to close(), which ramps too)
        try:
            stop_deadline = time.monotonic() + yrc.stop_timeout_s
            while not client.ramp_command() and time.monotonic() < stop_deadline:
                select.select([fd], [], [], 0.02)
                client.poll()
            status = client.poll_status()
        except KeyboardInterrupt:
            interrupted = True
    finally:
        gc.enable()
        client.close()
    report = build_report(client, yrc, args, hold, missed, last_sync_all, sync_available,
                          interrupted, status, arrivals, stalls, stamps.available, realtime,
                          refused)
    report["missed_at_s"] = missed_at_s
    print_report(report, args.json)
    return 0 if not report["failed_checks"] else 1


def build_report(client, yrc, args, hold, missed, last_sync_all, sync_available, interrupted,
                 status, arrivals, stalls, kernel_stamps: bool, realtime: str,
                 refused: list[str]) -> dict:
    from medportd.cli.robot_check_timing import _percentiles_us
    from medportd.devices.yrc import YrcHealth
    c = client.counters
    fault = client.fault
    checked_by = [name for name, on in (("robot_status", client.status_available),
                                        ("probe", bool(args.probe_rad))) if on]
    demo_by_status = status is not None and status.motion_possible == 0
    # seen at any time, even when another fault (a link loss on a busy machine) came first
    demo_by_follow = YrcHealth.FEEDBACK_NOT_FOLLOWING in client.faults_seen
    if demo_by_status or demo_by_follow:
        demo_mode = True
    else:
        demo_mode = False if checked_by else None      # None: nothing could have seen it
    # without the speed-feedback feature dbg_axs_sync_state is all zero: not a failure
    in_sync = c.out_of_sync_states == 0 and bool(last_sync_all)
    report = {
        "host": yrc.host,
        "seconds": args.seconds,
        "probe_rad": args.probe_rad,
        "interrupted": interrupted,
        "states": c.states,
        "commands": c.commands,
        "lost_states": c.lost_states,
        "stall_cycles": c.stall_states + c.run_out_states,
        "host_stall_cycles": stalls.host_stalls,
        "run_out_cycles": c.run_out_states,
        "late_states": arrivals.late_states,
        "late_allowed": arrivals.late_allowed(c.states),
        "late_max_us": round(arrivals.max_late_ns / 1e3, 1),
        "late_at": arrivals.late_at,
        "arrival_timestamps": "kernel" if kernel_stamps else "host",
        "unstamped_states": arrivals.unstamped_states,
        "state_interval_us": arrivals.interval_us(),
        "host_late_us": arrivals.host_late_us(),
        "missed": missed,
        "superseded": c.superseded,
        "out_of_sync_cycles": c.out_of_sync_states,
        "respond_us": _percentiles_us(client.respond_samples_ns()),
        "realtime": realtime,
        "realtime_refused": refused,
        "in_sync": in_sync,
        "sync_state_available": sync_available,
        "demo_mode": demo_mode,
        "demo_mode_checked_by": checked_by,
        "fault": fault.name if fault is not None else None,
        "faults_seen": sorted(f.name for f in client.faults_seen),
        "first_sequence": client.first_state.seq if client.first_state is not None else None,
        "start_position_rad": [round(float(v), 6) for v in hold],
        "busy_restarts": client.busy_restarts,
        "stop_result": client.stop_result.name if client.stop_result is not None else None,
        "robot_status": dataclasses.asdict(status) if status is not None else None,
        "counters": c.as_dict(),
    }
    report["failed_checks"] = failed_checks(report)
    report["ok"] = not report["failed_checks"]
    return report


def print_report(report: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(report), flush=True)
        return
    r = report["respond_us"]
    h = report["host_late_us"]
    iv = report["state_interval_us"]
    failed = report["failed_checks"]
    verdict = "OK" if not failed else "FAILED: " + "; ".join(failed)
    print(f"robot-check {report['host']}: {verdict}")
    print(f"  controller: states {report['states']}  lost {report['lost_states']}  "
          f"stall/run-out cycles {report['stall_cycles']}  late {report['late_states']} "
          f"(tolerated {report['late_allowed']}) "
          f"(arrival by {report['arrival_timestamps']} time; interval per cycle us p50 "
          f"{iv['p50']}  p99 {iv['p99']}  max {iv['max']})")
    print(f"  this host ({report['realtime']}): commands {report['commands']}  state arrival "
          f"-> read us p50 {h['p50']}  p99 {h['p99']}  max {h['max']};  read -> command sent "
          f"us p50 {r['p50']}  p99 {r['p99']}  max {r['max']};  deadlines without a state "
          f"{report['missed']}, superseded {report['superseded']}, stalled cycles after its "
          f"late answers {report['host_stall_cycles']} (figures, not checks)")
    if report["host_stall_cycles"]:
        print(f"  WARNING: this host answered late and the controller ran "
              f"{report['host_stall_cycles']} cycles without a command (not counted against "
              f"the link; the daemon on such a host would lose them too: SCHED_FIFO, an "
              f"isolated CPU)")
    if report["sync_state_available"]:
        print(f"  in sync: {'yes' if report['in_sync'] else 'NO'} (out-of-sync cycles "
              f"{report['out_of_sync_cycles']})")
    else:
        print("  in sync: not reported by the controller (no speed-feedback feature)")
    if report["demo_mode"] is None:
        print("  DEMO_MODE: NOT CHECKED (no ROBOT_STATUS read and no probe: use --probe-rad, "
              "or a status port)")
    else:
        print(f"  DEMO_MODE: {'YES: the robot does not move' if report['demo_mode'] else 'no'}"
              f" (checked by: {', '.join(report['demo_mode_checked_by'])})")
    print(f"  fault: {report['fault'] or 'none'}   stop: {report['stop_result']}   first "
          f"sequence: {report['first_sequence']}")
    sys.stdout.flush()
