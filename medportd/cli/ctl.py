"""`medportctl`: talk to a running daemon (status, arm, abort) and read its latency report.

`status`, `arm` and `abort` send one JSON line over the control socket and print the reply;
`latency` reads the recorder file directly (no socket needed; works while the daemon runs and
after it stopped, and on flight-recorder dumps). Exit status: 0 ok, 1 the daemon refused
(e.g. arm refused), 2 no daemon / bad input.
"""

from __future__ import annotations

import argparse
import json
import sys

from medportd.config import load_config, resolve_config_path
from medportd.errors import MedportError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="medportctl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, text in (("status", "print the daemon's state and counters"),
                       ("arm", "arm the catch (refused with a reason until every input is ready)"),
                       ("abort", "abort: jerk-limited stop, then retreat; always accepted"),
                       ("latency", "print the latency report from the recorder file")):
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.add_argument("--config", metavar="PATH", default=None,
                       help="config file naming the socket and recorder paths")
        p.add_argument("--socket", metavar="PATH", default=None,
                       help="control socket (default: control.socket from the config)")
        if name == "latency":
            p.add_argument("--recorder", metavar="PATH", default=None,
                           help="recorder file or flight dump (default: recorder.path)")
            p.add_argument("--last", metavar="SECONDS", type=float, default=None,
                           help="only the newest SECONDS of ticks")
            p.add_argument("--plot", metavar="FILE.png", default=None,
                           help="draw histogram and time series (needs the plot extra)")
        p.add_argument("--timeout", metavar="S", type=float, default=2.0,
                       help="how long to wait for the daemon's reply [s]")
    return parser


def _config(args):
    path, note = resolve_config_path(args.config)
    if note:
        print(f"medportctl: {note}", file=sys.stderr)
    return load_config(path)


def _latency(args) -> int:
    from medportd.report.latency import format_report, latency_report, plot_report
    from medportd.rt.recorder import load_records

    path = args.recorder or _config(args).recorder.path
    header, records = load_records(path, args.last)     # RecorderUnreadable: a MedportError
    report = latency_report(header, records, source=str(path))
    if args.plot:
        plot_report(records, header, args.plot)
        report["plot"] = args.plot
    print(json.dumps(report) if args.json else format_report(report))
    return 0


def _format_status(reply: dict) -> str:
    skip = {"ok", "cmd"}
    return "\n".join(f"{k:>15}: {v}" for k, v in reply.items() if k not in skip)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "latency":
            return _latency(args)
        from medportd.devices.control import request
        socket_path = args.socket or _config(args).control.socket
        try:
            reply = request(socket_path, args.command, timeout_s=args.timeout)
        except (OSError, ValueError) as exc:
            print(f"medportctl: no answer from the daemon at {socket_path}: {exc}",
                  file=sys.stderr)
            return 2
    except MedportError as exc:
        print(f"medportctl: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(reply))
    elif reply.get("ok"):
        print(_format_status(reply) if args.command == "status"
              else f"{args.command}: ok (phase {reply.get('phase', reply.get('state'))})")
    else:
        print(f"{args.command}: {reply.get('error')}")
    return 0 if reply.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
