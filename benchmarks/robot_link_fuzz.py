"""Fuzz every robot-link decoder with 100,000 random/mutated inputs each, and the client's
poll() with 100,000 mutated datagrams over loopback; print what was accepted, rejected and
raised (the figure that must be zero: exceptions; and every input must be counted).

    python benchmarks/robot_link_fuzz.py [--inputs 100000] [--seed 1]
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from medportd.sim.yrc_fuzz import fuzz_client_poll, fuzz_decoders  # noqa: E402
from medportd.sim.yrc_lockstep import YrcLockstep  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    ok = True
    t0 = time.monotonic()
    counts = fuzz_decoders(args.inputs, seed=args.seed)
    print(f"decoders, {args.inputs} inputs each ({time.monotonic() - t0:.1f} s):")
    for name, c in counts.items():
        counted = c["accepted"] + c["rejected"] == c["inputs"]
        ok &= counted and c["exceptions"] == 0
        print(f"  {name:28s} inputs={c['inputs']} accepted={c['accepted']} "
              f"rejected={c['rejected']} exceptions={c['exceptions']} "
              f"{'all counted' if counted else 'NOT ALL COUNTED'}")
    t0 = time.monotonic()
    with YrcLockstep(yrc_overrides={"stop_timeout_s": 0.05}) as link:
        link.start()
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        r = fuzz_client_poll(link.client, link.sim.udp, link.client.local_address, intruder,
                             args.inputs, seed=args.seed)
        intruder.close()
    counted = (r["counted_from_controller"] == r["sent_from_controller"]
               and r["bad_source"] == r["sent_from_intruder"])
    ok &= counted and r["exceptions"] == 0
    print(f"client poll(), {args.inputs} datagrams ({time.monotonic() - t0:.1f} s): "
          + " ".join(f"{k}={v}" for k, v in r.items())
          + f" {'all counted' if counted else 'NOT ALL COUNTED'}")
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
