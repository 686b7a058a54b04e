"""Command-line plumbing shared by `medportd`, `medportctl`, `robot-check` and the simulators'
`python -m` programs: one parser class and the argument types.

- `ArgumentParser`: a bad argument is ONE line, `PROG: error: argument --port: must be a port
  number 1..65535, got '99999'`, and exit status 2 (no usage block, never a traceback). Negative
  numbers in exponent notation (`-1e-09`, which `ik --json` prints) are read as numbers, not as
  options: argparse only recognises `-1` and `-1.5` as negative numbers, so such tokens are
  rewritten to plain decimal notation (the same value exactly) before parsing.
- Argument types (`port`, `positive_float`, `probability`, `plot_file`, ...): each says in words
  what it wants, e.g. `must be a number > 0, got 'abc'`, instead of argparse's
  `invalid <function name> value`.
- `fail(prog, message)`: the same one-line error from code that runs after parsing.
"""

from __future__ import annotations

import argparse
import decimal
import math
import os
import re
import sys
from pathlib import Path

from medportd.errors import MedportError

_EXPONENT_NEGATIVE = re.compile(r"^-(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


class UsageError(MedportError):
    """A command-line value that passed parsing but cannot be used (exit status 2)."""


def plain_negative_numbers(argv):
    """`-1e-09` -> `-0.000000001` (the same decimal value, so the same float); others as given."""
    out = []
    for token in argv:
        if _EXPONENT_NEGATIVE.match(token):
            token = format(decimal.Decimal(token), "f")
        out.append(token)
    return out


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors and exponent-notation negative numbers (module docstring).
    Subparsers made by `add_subparsers` are of this class too."""

    def parse_known_args(self, args=None, namespace=None):
        if args is None:
            args = sys.argv[1:]
        return super().parse_known_args(plain_negative_numbers(list(args)), namespace)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def closed_stdout() -> int:
    """After BrokenPipeError (`medportd taskspace | head`): no traceback, no second error at
    interpreter exit; exit status 1 as Python's own documentation suggests."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 1


def fail(prog: str, message: str) -> int:
    """Print the one-line error and return exit status 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


# ---- argument types -------------------------------------------------------------------------

def _checked(name: str, convert, what: str, accept=lambda value: True):
    """An argparse type: `convert(text)` (float: finite only) that `accept`s the value, else
    ArgumentTypeError `must be WHAT, got 'TEXT'`."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            value = None
        if value is None or (convert is float and not math.isfinite(value)) or not accept(value):
            raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
        return value
    parse.__name__ = name          # what argparse would call it
    return parse


finite_float = _checked("finite_float", float, "a finite number")
positive_float = _checked("positive_float", float, "a number > 0", lambda v: v > 0)
non_negative_float = _checked("non_negative_float", float, "a number >= 0", lambda v: v >= 0)
probability = _checked("probability", float, "a probability 0..1", lambda v: 0 <= v <= 1)
integer = _checked("integer", int, "a whole number")
positive_int = _checked("positive_int", int, "a whole number >= 1", lambda v: v >= 1)
non_negative_int = _checked("non_negative_int", int, "a whole number >= 0", lambda v: v >= 0)
# a TCP/UDP port to connect to
port = _checked("port", int, "a port number 1..65535", lambda v: 1 <= v <= 65535)
# a port to bind (0: the OS picks) or one that may be switched off (0, as each flag says)
port_or_zero = _checked("port_or_zero", int, "a port number 0..65535", lambda v: 0 <= v <= 65535)


def output_file(text: str) -> str:
    """A file this program will write: its directory must exist and be writable. '-' passes
    (standard output, where a command supports it)."""
    if text == "-":
        return text
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, not a file name")
    directory = path.parent
    if not directory.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {text}: the directory {directory} "
                                         f"does not exist")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write {text}: the directory {directory} "
                                         f"is not writable")
    return text


PLOT_EXTRA_HINT = "pip install 'medportd[plot]'"


def plot_file(text: str) -> str:
    """A plot to write: a writable place, an image format matplotlib writes (from the file
    name's extension), and matplotlib importable."""
    output_file(text)
    try:
        from matplotlib.backend_bases import FigureCanvasBase
    except ImportError as exc:
        raise argparse.ArgumentTypeError(
            f"drawing {text} needs matplotlib, which cannot be imported ({exc}); "
            f"{PLOT_EXTRA_HINT}") from None
    formats = sorted(FigureCanvasBase.get_supported_filetypes())
    extension = Path(text).suffix.lower().lstrip(".")
    if extension not in formats:
        raise argparse.ArgumentTypeError(
            f"cannot draw {text!r}: the file name must end in one of "
            f"{', '.join('.' + f for f in formats)}")
    return text


def write_error(flag: str, path: str, exc: OSError) -> UsageError:
    """An output file that passed `output_file` but could not be written after all."""
    return UsageError(f"{flag} {path}: cannot write it: {exc.strerror or exc}")


# ---- --config and --set, at every level of a command line ----------------------------------

OVERRIDE_DESTS = ("overrides", "sub_overrides", "subsub_overrides")


def add_config_arguments(parser: argparse.ArgumentParser, level: int = 0) -> None:
    """--config PATH and repeatable --set KEY=VALUE. Level 0 is the program, 1 a subcommand,
    2 a subcommand's subcommand (`kinematics ik`): a deeper --config wins, and the --set
    overrides of every level apply, outer levels first (`config_overrides(args)`)."""
    parser.add_argument("--config", metavar="PATH",
                        default=None if level == 0 else argparse.SUPPRESS,
                        help="config file (default /etc/medport/medport.yaml, else the packaged "
                             "default)")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        dest=OVERRIDE_DESTS[level],
                        help="override a config key (dotted path; VALUE is YAML); repeatable")


def add_recorder_arguments(parser: argparse.ArgumentParser) -> None:
    """--recorder PATH and --last SECONDS: which ticks a reader of the flight recorder takes
    (`medportctl latency`, `medportd export-log`; `rt.recorder.load_records(path, last)`)."""
    parser.add_argument("--recorder", metavar="PATH", default=None,
                        help="recorder ring or flight dump (default: recorder.path)")
    parser.add_argument("--last", metavar="SECONDS", type=positive_float, default=None,
                        help="only the newest SECONDS of ticks")


def config_overrides(args) -> list[str]:
    """Every level's --set overrides, outer levels first."""
    return [item for dest in OVERRIDE_DESTS for item in getattr(args, dest, [])]


# ---- the simulators' programs ---------------------------------------------------------------

def config_from_args(args):
    """A simulator's Config: --config (else the defaults) with its --set overrides applied.
    Raises ConfigError."""
    from medportd.config import load_config, parse_config
    overrides = config_overrides(args)
    if args.config is not None:
        return load_config(args.config, overrides)
    return parse_config("", "defaults", overrides)


def flag_changes(args, flags: dict[str, str], rename: dict[str, str] | None = None):
    """{config field: (value, "--flag VALUE")} for every flag given on the command line, for
    `medportd.config.replace_checked`. `flags` maps argparse dest -> flag name (without --);
    `rename` maps a dest to its config field where the two differ."""
    rename = rename or {}
    changes = {}
    for dest, flag in flags.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        if isinstance(value, (list, tuple)):
            value = tuple(value)
            shown = " ".join(map(str, value))
        else:
            shown = str(value)
        changes[rename.get(dest, dest)] = (value, f"--{flag} {shown}")
    return changes


def simulator_config(args, section: str, flags: dict[str, str], rename=None):
    """(config, config.sim.<section> with the given flags applied and validated like the file)
    for a simulator's program. Raises ConfigError naming the flag and the key."""
    from medportd.config import replace_checked
    config = config_from_args(args)
    changes = flag_changes(args, flags, rename)
    return config, replace_checked(getattr(config.sim, section), f"sim.{section}", changes)


def bind_failure(exc: OSError, host: str, ports) -> str:
    """The one-line message for a simulator that could not bind: names the flag whose port is
    taken (or out of reach). `ports`: (flag, port, "tcp" | "udp") in the order they are bound."""
    import socket
    reason = exc.strerror or str(exc)
    for flag, number, kind in ports:
        if not number:
            continue
        probe = socket.socket(socket.AF_INET,
                              socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM)
        try:
            probe.bind((host, number))
        except OSError as probe_exc:
            return (f"{flag} {number}: cannot listen on {host}:{number} ({kind}): "
                    f"{probe_exc.strerror or reason}")
        finally:
            probe.close()
    shown = ", ".join(f"{flag} {number}" for flag, number, _ in ports)
    return f"cannot listen on {host} ({shown}): {reason}"
