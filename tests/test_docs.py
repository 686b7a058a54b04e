"""The project's own documents: what the README cites exists, and the facts written in docs/
are the numbers the code uses (issue 9 §8)."""

from __future__ import annotations

import json
import re

import numpy as np

from conftest import REPO

README = (REPO / "README.md").read_text()
DOCS = REPO / "docs"


def test_every_document_the_readme_cites_is_in_the_repository():
    cited = set(re.findall(r"[\w./-]+\.md\b", README))
    assert cited, "the README cites no documents"
    missing = sorted(name for name in cited
                     if not name.endswith("README.md") and not name.startswith("/")
                     and not (REPO / name).is_file())
    assert not missing, missing
    assert "reference/" not in README
    for page in ("yrc1000-rt-link.md", "qtm-rt.md", "hc10dtp-kinematics.md"):
        assert f"docs/{page}" in README, page


def test_the_code_cites_only_documents_of_the_repository():
    """Docstrings and comments of the package, the benchmarks and the tests point at docs/, not
    at specification files that are not in the repository."""
    files = [p for top in ("medportd", "benchmarks", "tests") for p in (REPO / top).rglob("*.py")
             if p.name != "test_docs.py"]
    assert files
    for path in files:
        text = path.read_text()
        assert "reference/" not in text, path.relative_to(REPO)
        for name in re.findall(r"docs/[\w.-]+\.md", text):
            assert (REPO / name).is_file(), (path.relative_to(REPO), name)


def test_the_docs_cite_only_documents_of_the_repository():
    for page in DOCS.glob("*.md"):
        for name in re.findall(r"`((?:docs/)?[\w.-]+\.md)`", page.read_text()):
            assert (REPO / name).is_file() or (DOCS / name).is_file(), (page.name, name)


def numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", text)]


def table_row(text: str, first_cell: str) -> list[str]:
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no table row {first_cell!r}")


def test_kinematics_doc_pulses_and_increments_are_the_controller_constants():
    from medportd.hc10 import MAX_INCREMENT_PULSES, PULSES_PER_RAD, increment_limits
    text = (DOCS / "hc10dtp-kinematics.md").read_text()
    for axis, ppr, inc in zip("SLURBT", PULSES_PER_RAD, MAX_INCREMENT_PULSES):
        row = table_row(text, axis)
        assert float(row[1]) == ppr and int(row[3]) == inc, row
    limits = increment_limits(1.0, 0.05)
    row = table_row(text, "1.0 / 0.05 (medportd's defaults)")
    assert numbers(row[1])[0::2] == [float(v) for v in limits.inc_max_pulses[[0, 2, 3, 4]]]
    assert numbers(row[2])[0::2] == [float(v) for v in limits.acc_max_pulses[[0, 2, 3, 4]]]


def test_kinematics_doc_joint_ranges_and_speeds_are_the_configured_ones(repo_config):
    text = (DOCS / "hc10dtp-kinematics.md").read_text()
    robot = repo_config.robot
    for name, upper, speed in zip(robot.joint_names, robot.joint_upper_rad,
                                  robot.max_velocity_radps):
        row = table_row(text, f"`{name}`")
        assert np.isclose(numbers(row[5])[0], upper, atol=1e-5), row
        assert np.isclose(float(row[7]), speed, atol=1e-5), row


def test_rt_link_doc_ports_and_sizes_are_the_codecs(repo_config):
    from medportd.devices import yrc_codec
    text = (DOCS / "yrc1000-rt-link.md").read_text()
    yrc = repo_config.devices.yrc
    for port in (yrc.motion_port, yrc.udp_port, yrc.status_port):
        assert f"| {port} |" in text, port
    sizes = {value for name, value in vars(yrc_codec).items()
             if name.endswith("_SIZE") and isinstance(value, int)}
    for size in (44, 68, 76, 272, 27):
        assert size in sizes and f"{size} bytes" in text, size


def test_qtm_doc_port_is_the_configured_default(repo_config):
    text = (DOCS / "qtm-rt.md").read_text()
    assert f"default {repo_config.devices.qtm.port}" in text
    assert "column-major" in text and "millimetres" in text


# ---- the command line's contract: every flag and every --json field in its README section ----

def test_every_flag_of_every_program_is_in_its_readme_section():
    from readme_contract import (CONFIG_SECTION, SECTIONS, commands, names_flag, parsers,
                                 section)
    configuration = section(CONFIG_SECTION)
    missing, unmapped = [], []
    for program, parser in parsers():
        for command, flags in commands(parser, program):
            if command not in SECTIONS:
                unmapped.append(command)
                continue
            text = section(SECTIONS[command])
            for options in flags:
                shared = command.startswith("medportd ") and options[0] in ("--config", "--set")
                where = configuration if shared else text
                if not any(names_flag(where, option) for option in options):
                    missing.append(f"{command} {'/'.join(options)}")
    assert not unmapped, f"commands without a README section in readme_contract.SECTIONS: " \
                         f"{unmapped}"
    assert not missing, f"flags not in their README section: {missing}"


def test_every_medportd_subcommand_is_in_the_commands_at_a_glance():
    from medportd.cli.main import SUBCOMMANDS
    from readme_contract import section
    glance = section("Commands at a glance")
    assert [name for name in SUBCOMMANDS if f"`medportd {name}" not in glance] == []


def test_the_flag_check_names_a_flag_only_as_a_whole():
    from readme_contract import names_flag, undocumented_fields
    assert names_flag("`--delay-s S`", "--delay-s") and not names_flag("`--delay-s S`", "--delay")
    assert names_flag("`--drop P`, `--delay P`", "--delay")
    assert undocumented_fields({"seed": 1, "seeds": [], "tick": {"overruns": 0, "new": 1}},
                               "`seeds`, `tick` (`overruns`)", ("tick",)) == ["seed", "tick.new"]


def _json(capsys, *argv):
    from medportd.cli.main import main
    assert main(["--config", str(REPO / "etc" / "medport.yaml"), *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_kinematics_json_fields_are_in_the_readme(capsys):
    from readme_contract import assert_documented
    assert_documented("medportd kinematics fk",
                      _json(capsys, "kinematics", "fk", "0", "0", "0", "0", "1", "0"))
    assert_documented("medportd kinematics ik",
                      _json(capsys, "kinematics", "ik", "0.6", "0", "1.5", "0"))


def test_taskspace_json_fields_are_in_the_readme(capsys):
    from readme_contract import assert_documented
    report = _json(capsys, "taskspace", "--step", "0.2")
    assert_documented("medportd taskspace", report,
                      ("task_space", "station_from_base", "slices"))
