"""What control-socket abuse costs the real-time loop: a quiet and an abused run, back to back.

Issue 9 §9: four 20 s runs under abuse gave 58, 6, 0 and 31 overruns, three quiet runs 1 each.
Here one daemon (`medportd --no-devices`, SCHED_FIFO on its configured CPU, as root) runs
--seconds quiet, then --seconds under abuse, in one invocation; the abuser is another process
pinned away from the daemon's CPU (so its own load is not what is measured) that keeps up, for
the whole abused window: --connections idle connections (far more than control.max_clients:
every accept evicts one), clients sending random bytes, 1 MB lines, lines of 10,000 JSON
tokens and 3,000-deep nesting, bursts of status requests from clients that never read their
replies, and one well-behaved client asking for status every 100 ms (whose replies must keep
coming).

From the daemon's recorder (the ticks of each window) it prints, per run: overruns, compute
p99.9 (read + update + write), read-phase p99.9 (where the control socket is served), the
control counters, and the abuser's tally; the verdict compares the two runs (aim: the abused run
has no more overruns than the quiet one, and the well-behaved client got its replies).

    python benchmarks/control_abuse.py [--seconds 20] [--connections 200]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from medportd.devices.control import request  # noqa: E402
from medportd.rt.recorder import load_records  # noqa: E402


def _connect(path):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.setblocking(False)
    try:
        sock.connect(path)
    except (BlockingIOError, InterruptedError):
        pass
    except OSError:
        sock.close()
        return None
    return sock


def _send_some(sock, data) -> bool:
    try:
        sock.send(data)
        return True
    except (BlockingIOError, InterruptedError):
        return True
    except OSError:
        return False


def abuser(path: str, seconds: float, connections: int, cpu: int, tally) -> None:
    """The abuse, for `seconds`, from a process pinned to `cpu`."""
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError:
        pass
    rng = random.Random(9)
    big_line = b"{" * (1 << 20) + b"\n"
    tokens = b"[" + b"0," * 9999 + b"0]\n"
    deep = b"[" * 3000 + b"\n"
    status = b'{"cmd":"status"}\n'
    idle = []
    counts = {"connects": 0, "refused": 0, "bytes": 0, "polite_replies": 0, "polite_sent": 0}
    polite_next = 0.0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        # idle connections, renewed as the daemon evicts them
        while len(idle) < connections:
            sock = _connect(path)
            if sock is None:
                counts["refused"] += 1
                break
            idle.append(sock)
            counts["connects"] += 1
        for _ in range(8):
            sock = idle.pop(rng.randrange(len(idle))) if idle else None
            if sock is None:
                break
            kind = rng.randrange(5)
            payload = (rng.randbytes(rng.randrange(1, 4096)), big_line[:rng.randrange(1 << 16, 1 << 20)],
                       tokens, deep * 4, status * 64)[kind]
            if _send_some(sock, payload):
                counts["bytes"] += len(payload)
            if kind == 4:                     # a deaf client: never reads, stays connected
                idle.insert(0, sock)
            else:
                sock.close()
        now = time.monotonic()
        if now >= polite_next:
            polite_next = now + 0.1
            counts["polite_sent"] += 1
            try:
                if request(path, "status", timeout_s=1.0).get("ok"):
                    counts["polite_replies"] += 1
            except (OSError, ValueError):
                pass
        time.sleep(0.001)
    for sock in idle:
        sock.close()
    tally.update(counts)


def window_figures(records, start_ns: int, end_ns: int) -> dict:
    sel = records[(records["scheduled_ns"] >= start_ns) & (records["scheduled_ns"] < end_ns)]
    if len(sel) < 2:
        return {"ticks": int(len(sel))}
    compute = (sel["read_ns"] + sel["update_ns"] + sel["write_ns"]) / 1e3
    timed = sel[sel["woken_by"] == 0]
    wake = (timed["wake_ns"] - timed["scheduled_ns"]) / 1e3
    return {"ticks": int(len(sel)),
            "wake_p999_us": round(float(np.percentile(wake, 99.9)), 1),
            "wake_max_us": round(float(wake.max()), 1),
            "overruns": int(sel["overruns"][-1] - sel["overruns"][0]),
            "compute_p999_us": round(float(np.percentile(compute, 99.9)), 1),
            "compute_max_us": round(float(compute.max()), 1),
            "read_p999_us": round(float(np.percentile(sel["read_ns"] / 1e3, 99.9)), 1),
            "read_max_us": round(float((sel["read_ns"] / 1e3).max()), 1)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each run")
    parser.add_argument("--connections", type=int, default=200, help="idle connections held")
    parser.add_argument("--set", action="append", default=[], dest="overrides",
                        help="config override for the daemon (repeatable)")
    args = parser.parse_args(argv)
    if os.geteuid() != 0:
        print("control_abuse: not root: the daemon runs without SCHED_FIFO (--no-rt); the "
              "figures are not the real-time ones", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="medport-abuse-"))
    sock_path = str(tmp / "control.sock")
    recorder_path = str(tmp / "recorder.bin")
    settle_s = 2.0
    total_s = settle_s + 2 * args.seconds + 1.0
    command = [sys.executable, "-m", "medportd", "--no-devices", "--seconds", f"{total_s:g}",
               "--set", f"control.socket={sock_path}", "--set", f"recorder.path={recorder_path}",
               "--set", f"recorder.dump_dir={tmp / 'flights'}",
               "--set", f"recorder.seconds={max(60.0, total_s + 5):g}"]
    for override in args.overrides:
        command += ["--set", override]
    if os.geteuid() != 0:
        command.append("--no-rt")
    daemon = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    try:
        for _ in range(200):
            if os.path.exists(sock_path):
                break
            time.sleep(0.02)
        time.sleep(settle_s)
        status = request(sock_path, "status")
        daemon_cpus = sorted(os.sched_getaffinity(status["pid"]))
        abuser_cpu = next((c for c in sorted(os.sched_getaffinity(0)) if c not in daemon_cpus),
                          0)
        print(f"control_abuse: daemon pid {status['pid']} realtime={status['realtime']} on CPU "
              f"{daemon_cpus}; abuser on CPU {abuser_cpu}; {args.seconds:g} s quiet, then "
              f"{args.seconds:g} s abused; load average {os.getloadavg()[0]:.2f}", flush=True)
        quiet = (time.monotonic_ns(), None)
        time.sleep(args.seconds)
        quiet = (quiet[0], time.monotonic_ns())
        before = request(sock_path, "status")["control"]
        with multiprocessing.Manager() as manager:
            tally = manager.dict()
            proc = multiprocessing.Process(target=abuser, args=(
                sock_path, args.seconds, args.connections, abuser_cpu, tally))
            abused_start = time.monotonic_ns()
            proc.start()
            proc.join(args.seconds + 30)
            abused = (abused_start, time.monotonic_ns())
            tally = dict(tally)
        time.sleep(0.2)
        after = request(sock_path, "status")["control"]
    finally:
        out, _ = daemon.communicate(timeout=total_s + 30)
    _, records = load_records(recorder_path)
    figures = {"quiet": window_figures(records, *quiet),
               "abused": window_figures(records, *abused)}
    control = {k: after[k] - before.get(k, 0) for k in after}
    for name in ("quiet", "abused"):
        f = figures[name]
        print(f"{name:6s}: ticks {f['ticks']}  overruns {f.get('overruns')}  compute p99.9 "
              f"{f.get('compute_p999_us')} us (max {f.get('compute_max_us')})  read p99.9 "
              f"{f.get('read_p999_us')} us (max {f.get('read_max_us')})  wake p99.9 "
              f"{f.get('wake_p999_us')} us (max {f.get('wake_max_us')})")
    print(f"abuser: {json.dumps(tally)}")
    print(f"control counters during the abuse: {json.dumps(control)}")
    q, a = figures["quiet"].get("overruns"), figures["abused"].get("overruns")
    polite_ok = tally.get("polite_sent", 0) > 0 and \
        tally.get("polite_replies", 0) >= 0.9 * tally.get("polite_sent", 0)
    ok = q is not None and a is not None and a <= q and polite_ok
    print(f"control_abuse: overruns quiet {q}, abused {a}; well-behaved client "
          f"{tally.get('polite_replies')}/{tally.get('polite_sent')} replies: "
          f"{'meets' if ok else 'MISSES'} the aim (abused overruns <= quiet, >= 90 % replies)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
