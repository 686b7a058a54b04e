"""The README as the command line's contract: which section documents which command, every
argparse flag of every program, and the check that a `--json` object's fields are written in
its section.

A flag or field counts as documented when its section names it: a flag as `--name` (not as the
prefix of a longer flag), a JSON field as `` `name` ``. `tests/test_docs.py` checks every flag,
and the JSON of the commands that run in a moment; the tests that already run a command with
`--json` (sim, campaign, qtm-dump, imu-dump, robot-check, replay, medportctl) check their
objects with `undocumented_fields`, so no command runs twice for it.
"""

from __future__ import annotations

import argparse
import importlib
import re

from conftest import REPO

README = (REPO / "README.md").read_text()

# command (as typed) -> the start of the title of the README heading that documents it
SECTIONS = {
    "medportd": "The daemon",
    "medportd sim": "The simulated station: `medportd sim`",
    "medportd campaign": "Monte Carlo campaigns: `medportd campaign`",
    "medportd qtm-dump": "`medportd qtm-dump`",
    "medportd imu-dump": "`medportd imu-dump`",
    "medportd robot-check": "`medportd robot-check`",
    "medportd replay": "`medportd replay`",
    "medportd export-log": "Exporting a flight for replay",
    "medportd taskspace": "`medportd taskspace",
    "medportd kinematics": "`medportd kinematics fk",
    "medportd kinematics fk": "`medportd kinematics fk",
    "medportd kinematics ik": "`medportd kinematics ik",
    "medportd systemd-dropin": "`medportd systemd-dropin",
    "medportctl": "medportctl",
    "medportctl status": "medportctl",
    "medportctl arm": "medportctl",
    "medportctl abort": "medportctl",
    "medportctl latency": "medportctl",
    "python -m medportd.sim.qtm_server": "Simulators",
    "python -m medportd.sim.imu_modem": "Simulators",
    "python -m medportd.sim.yrc_controller": "The controller simulator",
    "python -m medportd.sim.gripper": "Gripper",
}
# `--config` and `--set` of every medportd subcommand: documented once, in this section
CONFIG_SECTION = "Configuration"
SIMULATOR_PROGRAMS = ("qtm_server", "imu_modem", "yrc_controller", "gripper")


def _headings() -> list[tuple[int, int, str]]:
    """(line index, level, title) of every Markdown heading outside fenced code."""
    found, fenced = [], False
    for index, line in enumerate(README.splitlines()):
        if line.startswith("```"):
            fenced = not fenced
            continue
        match = re.match(r"(#+) (.*)", line)
        if match and not fenced:
            found.append((index, len(match.group(1)), match.group(2)))
    return found


def section(title: str) -> str:
    """The README text under the first heading whose title starts with `title`, up to the next
    heading of the same or a higher level."""
    lines = README.splitlines()
    headings = _headings()
    for position, (index, level, text) in enumerate(headings):
        if text.startswith(title):
            end = next((i for i, lv, _ in headings[position + 1:] if lv <= level), len(lines))
            return "\n".join(lines[index:end])
    raise AssertionError(f"the README has no heading starting {title!r}")


def parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    """Every program's parser: medportd (with its subcommands), medportctl, the simulators."""
    from medportd.cli.ctl import build_parser as medportctl
    from medportd.cli.main import build_parser as medportd
    found = [("medportd", medportd()), ("medportctl", medportctl())]
    for name in SIMULATOR_PROGRAMS:
        module = importlib.import_module(f"medportd.sim.{name}")
        found.append((f"python -m medportd.sim.{name}", module.build_parser()))
    return found


def commands(parser: argparse.ArgumentParser, command: str):
    """(command, [option strings of each flag]) for the parser and each subcommand, depth
    first."""
    flags, subcommands = [], []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            subcommands += action.choices.items()
        elif action.option_strings and not isinstance(action, argparse._HelpAction):
            flags.append(action.option_strings)
    yield command, flags
    for name, subparser in subcommands:
        yield from commands(subparser, f"{command} {name}")


def names_flag(text: str, flag: str) -> bool:
    return re.search(re.escape(flag) + r"(?![\w-])", text) is not None


def undocumented_fields(obj: dict, text: str, nested=()) -> list[str]:
    """The keys of `obj`, and of the mappings at the dotted paths `nested` (`devices.*`: every
    value of `devices`; a list: its first item), that `text` does not name in backticks."""
    missing = [key for key in obj if f"`{key}`" not in text]
    for path in nested:
        for value in _resolve(obj, path.split(".")):
            missing += [f"{path}.{key}" for key in value if f"`{key}`" not in text]
    return missing


def _resolve(value, parts: list[str]) -> list[dict]:
    """The mappings at a dotted path (`*`: every value; a list stands for its first item)."""
    if isinstance(value, list):
        return _resolve(value[0], parts) if value else []
    if not isinstance(value, dict):
        return []
    if not parts:
        return [value]
    head, rest = parts[0], parts[1:]
    children = list(value.values()) if head == "*" else [value[head]] if head in value else []
    return [found for child in children for found in _resolve(child, rest)]


def assert_documented(command: str, obj: dict, nested=()) -> None:
    """Fail naming every field of `obj` (and of `nested`) that the command's README section
    does not name."""
    for path in nested:
        assert _resolve(obj, path.split(".")), f"{command} --json has no mapping at {path!r}"
    missing = undocumented_fields(obj, section(SECTIONS[command]), nested)
    assert not missing, f"{command} --json: not in the README section " \
                        f"{SECTIONS[command]!r}: {missing}"
