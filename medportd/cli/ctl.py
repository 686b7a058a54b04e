"""`medportctl`: talk to a running daemon (status, arm, abort) and read its latency report.

`status`, `arm` and `abort` send one JSON line over the control socket and print the reply;
`latency` reads the recorder file directly (no socket needed; works while the daemon runs and
after it stopped, and on flight-recorder dumps). Exit status: 0 ok, 1 the daemon refused
(e.g. arm refused), 2 no daemon / bad input.
"""

from __future__ import annotations

import json
import sys

from medportd.cli.args import (ArgumentParser, add_recorder_arguments, closed_stdout, fail,
                               plot_file, positive_float, write_error)
from medportd.config import load_config, resolve_config_path
from medportd.errors import MedportError

PROG = "medportctl"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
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
            add_recorder_arguments(p)
            p.add_argument("--plot", metavar="FILE.png", type=plot_file, default=None,
                           help="draw histogram and time series (needs the plot extra)")
        p.add_argument("--timeout", metavar="S", type=positive_float, default=2.0,
                       help="how long to wait for the daemon's reply [s]")
    return parser


def _config(args):
    """(config, note): the note says the packaged default was read (None otherwise); it is
    only shown when something was not found where that default points."""
    path, note = resolve_config_path(args.config)
    return load_config(path), note


def _latency(args) -> int:
    from medportd.report.latency import format_report, latency_report, plot_report
    from medportd.rt.recorder import load_records

    note = None
    if args.recorder:
        path = args.recorder
    else:
        config, note = _config(args)
        path = config.recorder.path
    try:
        header, records = load_records(path, args.last)
    except MedportError as exc:                      # RecorderUnreadable
        return fail(PROG, f"{exc}" + (f" ({note})" if note else ""))
    report = latency_report(header, records, source=str(path))
    if args.plot:
        try:
            plot_report(records, header, args.plot)
        except OSError as exc:
            raise write_error("--plot", args.plot, exc) from None
        report["plot"] = args.plot
    print(json.dumps(report) if args.json else format_report(report))
    return 0


def _words(value) -> str:
    """One status value for people: yes/no, '-', numbers without noise, k v pairs."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_words(v)}" for k, v in value.items()) or "-"
    if isinstance(value, (list, tuple)):
        return ", ".join(_words(v) for v in value) or "none"
    return str(value)


def format_status(reply: dict) -> str:
    """`medportctl status` for people: one `name  value` line per field; a field whose value
    is a mapping of mappings (per-device health) gets one indented line per entry, a list of
    paths one line per path."""
    width = max((len(k) for k in reply), default=0) + 2
    lines = []
    for key, value in reply.items():
        if key in ("ok", "cmd"):
            continue
        if isinstance(value, dict) and any(isinstance(v, dict) for v in value.values()):
            lines.append(key)
            inner = max(len(str(k)) for k in value) + 2
            lines += [f"  {str(k):<{inner}}{_words(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
            lines.append(f"{key:<{width}}{value[0]}")
            lines += [f"{'':<{width}}{v}" for v in value[1:]]
        else:
            lines.append(f"{key:<{width}}{_words(value)}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _main(args)
    except BrokenPipeError:
        return closed_stdout()


def _main(args) -> int:
    try:
        if args.command == "latency":
            return _latency(args)
        from medportd.devices.control import request
        note = None
        socket_path = args.socket
        if socket_path is None:
            config, note = _config(args)
            socket_path = config.control.socket
        try:
            reply = request(socket_path, args.command, timeout_s=args.timeout)
        except (OSError, ValueError) as exc:
            error = f"no answer from the daemon at {socket_path}: {exc}"
            if note:
                error += f" ({note})"
            if args.json:
                print(json.dumps({"ok": False, "cmd": args.command, "error": error,
                                  "socket": str(socket_path)}))
            return fail(PROG, error)
    except MedportError as exc:
        return fail(PROG, str(exc))
    if args.json:
        print(json.dumps(reply))
    elif reply.get("ok"):
        print(format_status(reply) if args.command == "status"
              else f"{args.command}: ok (state {reply.get('state')})")
    else:
        print(f"{args.command}: {reply.get('error')}")
    return 0 if reply.get("ok") else 1


if __name__ == "__main__":
    sys.exit(main())
