"""`medportd`: the daemon and its subcommands.

`medportd [options]` runs the daemon. Subcommands are modules in this package, each with
`add_arguments(parser)` and `run(args, config) -> int`; heavy imports belong inside `run` so
that `--help` stays fast. Every subcommand takes `--config PATH` and repeatable
`--set dotted.key=VALUE`, before or after its name.

Without `--config` and without /etc/medport/medport.yaml the packaged default is used. The
daemon says so once at start-up; a subcommand says so only in its error message, where the
default's device addresses and paths may be why it failed.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from medportd.cli.args import (ArgumentParser, add_config_arguments, closed_stdout,
                               config_overrides)
from medportd.config import load_config, resolve_config_path
from medportd.errors import MedportError

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("medportd.cli.sim", "run the daemon against the simulated station"),
    "campaign": ("medportd.cli.campaign", "run many simulated catches (Monte Carlo)"),
    "qtm-dump": ("medportd.cli.qtm_dump", "connect to QTM like the daemon and print poses"),
    "imu-dump": ("medportd.cli.imu_dump", "read the IMU modem and print samples"),
    "robot-check": ("medportd.cli.robot_check", "commission the YRC1000 real-time link"),
    "replay": ("medportd.cli.replay", "run the filter offline over a recorded sensor log"),
    "export-log": ("medportd.cli.export_log", "export the flight recorder as a replay sensor log"),
    "taskspace": ("medportd.cli.taskspace", "task-space analysis (reachability, conditioning)"),
    "kinematics": ("medportd.cli.kinematics", "forward and inverse kinematics helpers"),
    "systemd-dropin": ("medportd.cli.systemd_dropin",
                       "write the unit's IPAddressAllow=/DeviceAllow= drop-in from the config"),
}


def build_parser() -> argparse.ArgumentParser:
    from medportd.daemon import add_arguments as add_daemon_arguments

    parser = ArgumentParser(prog="medportd", description=__doc__.splitlines()[0])
    add_config_arguments(parser)
    add_daemon_arguments(parser)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:   # not built yet: the subcommand is absent
                continue
            raise
        sub = subparsers.add_parser(name, help=help_text, description=help_text)
        add_config_arguments(sub, level=1)
        module.add_arguments(sub)
        sub.set_defaults(_module=module)
    return parser


def load_effective_config(args):
    """The Config from --config (or the default path) and every level's --set."""
    path, _ = resolve_config_path(args.config)
    return load_config(path, config_overrides(args))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    note = None
    try:
        _, note = resolve_config_path(args.config)
        config = load_effective_config(args)
        module = getattr(args, "_module", None)
        if module is None:
            from medportd import daemon
            if note:
                print(f"medportd: {note}", file=sys.stderr)
            return daemon.run(args, config)
        return module.run(args, config)
    except MedportError as exc:
        where = f" ({note})" if note and getattr(args, "_module", None) is not None else ""
        print(f"{parser.prog}: error: {exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return closed_stdout()


if __name__ == "__main__":
    sys.exit(main())
