"""The config loader: defaults, overrides, and errors that name file, line and key."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from medportd.config import (Config, config_as_dict, iter_settings, load_config,
                             packaged_config_path, parse_config, resolve_config_path)
from medportd.errors import ConfigError

from conftest import CONFIG_PATH, REPO


def test_shipped_config_loads_and_equals_the_defaults():
    assert load_config(CONFIG_PATH) == Config()


def test_packaged_copy_is_the_shipped_config():
    assert packaged_config_path().read_text() == CONFIG_PATH.read_text()


def test_every_setting_is_documented_in_the_shipped_file():
    text = CONFIG_PATH.read_text()
    for dotted, f in iter_settings():
        assert f.metadata.get("doc"), f"{dotted} has no doc in config.py"
        assert f"{dotted.split('.')[-1]}:" in text, f"{dotted} missing from etc/medport.yaml"


def test_config_is_frozen():
    config = Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.rt.priority = 5


def test_out_of_range_names_file_line_and_key(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("rt:\n  cpus: []\n  priority: 120\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(err.value) == f"{path}:3: rt.priority: must be 1..98, got 120"


def test_unknown_key_is_rejected_with_its_line():
    with pytest.raises(ConfigError, match=r"^m.yaml:2: loop.rate: unknown key"):
        parse_config("loop:\n  rate: 250\n", "m.yaml")


def test_unknown_section_is_rejected():
    with pytest.raises(ConfigError, match=r"^m.yaml:1: robto: unknown key"):
        parse_config("robto: {}\n", "m.yaml")


@pytest.mark.parametrize("text,message", [
    ("rt:\n  priority: 5.5\n", "m.yaml:2: rt.priority: must be an integer, got 5.5"),
    ("rt:\n  priority: true\n", "m.yaml:2: rt.priority: must be an integer, got True"),
    ("rt:\n  lock_memory: 1\n", "m.yaml:2: rt.lock_memory: must be true or false, got 1"),
    ("loop:\n  rate_hz: fast\n", "m.yaml:2: loop.rate_hz: must be a number, got 'fast'"),
    ("loop:\n  rate_hz: .nan\n", "m.yaml:2: loop.rate_hz: must be a finite number, got nan"),
    ("rt: [1]\n", "m.yaml:1: rt: must be a mapping, got a list"),
    ("rt:\n  cpus: 1\n", "m.yaml:2: rt.cpus: must be a list, got 1"),
    ("robot:\n  joint_lower_rad: [0, 0]\n",
     "m.yaml:2: robot.joint_lower_rad: must have 6 elements, got 2"),
    ("frames:\n  station_from_base:\n    xyz_m: [0, 0, x]\n",
     "m.yaml:3: frames.station_from_base.xyz_m[2]: must be a number, got 'x'"),
    ("rt:\n  priority: 1\n  priority: 2\n", "m.yaml:3: rt.priority: duplicate key"),
    ("rt:\n  priority: !foo 3\n", "m.yaml:2: rt.priority: the YAML tag !foo is not allowed here"),
    ("rt: !!python/object/apply:os.system [ls]\n",
     "m.yaml:1: rt: the YAML tag tag:yaml.org,2002:python/object/apply:os.system is not allowed here"),
    ("rt:\n  priority: " + "9" * 5000 + "\n", None),
    ("recorder:\n  seconds: 5\n  dump_seconds: 10\n",
     "m.yaml:3: recorder.dump_seconds: must not exceed recorder.seconds (5)"),
])
def test_wrong_values_are_named(text, message):
    with pytest.raises(ConfigError) as err:
        parse_config(text, "m.yaml")
    if message is None:       # only the place is fixed; the wording is YAML's or Python's
        assert str(err.value).startswith("m.yaml:2: rt.priority: ")
    else:
        assert str(err.value) == message


def test_yaml_syntax_error_names_the_line():
    with pytest.raises(ConfigError, match=r"^m.yaml:3: not valid YAML"):
        parse_config("rt:\n  priority: 1\n   cpus: 2\n", "m.yaml")


def test_cross_field_check_names_the_key():
    with pytest.raises(ConfigError, match=r"^m.yaml:2: robot.joint_upper_rad: must exceed"):
        parse_config("robot:\n  joint_upper_rad: [-4, -4, -4, -4, -4, -4]\n", "m.yaml")


@pytest.mark.parametrize("text, message", [
    ("catch:\n  wait_backoff_m: 0.5\n", "catch.wait_backoff_m: must be at least fuselage_reach_m"),
    ("catch:\n  capture_z_slack_m: 0.03\n", "catch.capture_z_slack_m: must be below half the Δz"),
    ("catch:\n  jaw_gap_m: 0.3\n", "catch.jaw_gap_m: must be below fuselage_clearance_m"),
])
def test_the_approach_keys_cross_checks_name_the_key(text, message):
    with pytest.raises(ConfigError, match=r"^m.yaml:2: " + message):
        parse_config(text, "m.yaml")


def test_overrides_are_parsed_as_yaml_and_validated():
    config = parse_config("", "m.yaml", ["rt.priority=42", "rt.cpus=[0, 1]", "loop.rate_hz=100"])
    assert config.rt.priority == 42 and config.rt.cpus == (0, 1)
    assert config.period_ns == 10_000_000
    with pytest.raises(ConfigError) as err:
        parse_config("", "m.yaml", ["rt.priority=120"])
    assert str(err.value) == "--set rt.priority=120: rt.priority: must be 1..98, got 120"
    with pytest.raises(ConfigError, match="unknown key"):
        parse_config("", "m.yaml", ["rt.nope=1"])
    with pytest.raises(ConfigError, match="expected dotted.key=VALUE"):
        parse_config("", "m.yaml", ["rt.priority"])


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the config file"):
        load_config(tmp_path / "absent.yaml")


def test_default_path_falls_back_to_the_packaged_copy_and_says_so():
    path, note = resolve_config_path(None)
    if note is None:
        pytest.skip("/etc/medport/medport.yaml exists on this machine")
    assert path == packaged_config_path() and "packaged" in note


def test_effective_config_round_trips_as_plain_data():
    plain = config_as_dict(Config())
    assert plain["rt"]["priority"] == 80
    assert plain["robot"]["joint_names"][0] == "joint_1_s"


def test_cli_takes_config_and_set_before_and_after_the_subcommand(tmp_path):
    from medportd.cli.main import build_parser, load_effective_config
    args = build_parser().parse_args(["--set", "rt.priority=50", "export-log", "--output", "x",
                                      "--set", "sim.seed=3", "--config", str(CONFIG_PATH)])
    config = load_effective_config(args)
    assert config.rt.priority == 50 and config.sim.seed == 3


def test_cli_reports_config_errors_with_exit_status_2(capsys):
    from medportd.cli.main import main
    assert main(["--set", "rt.priority=120", "export-log", "--output", "-"]) == 2
    assert "rt.priority: must be 1..98, got 120" in capsys.readouterr().err


@pytest.mark.parametrize("text, value", [("1e-5", 1e-5), ("5e-3", 5e-3), ("1E+3", 1000.0),
                                         (".5", 0.5), ("-2.5e-1", -0.25), ("+.25", 0.25),
                                         ("3", 3.0), ("1.0e-5", 1e-5)])
def test_every_float_notation_is_a_number_in_the_file_and_in_set(text, value):
    from_file = parse_config(f"frames:\n  station_from_world:\n    xyz_m: [0, {text}, 0]\n",
                             "m.yaml", [f"filter.jerk_psd={text.lstrip('+-')}"])
    from_set = parse_config("", "m.yaml", [f"frames.station_from_world.xyz_m=[0, {text}, 0]"])
    assert from_file.frames.station_from_world.xyz_m[1] == value
    assert from_set.frames.station_from_world.xyz_m[1] == value
    assert from_file.filter.jerk_psd == abs(value)


def test_a_float_in_exponent_notation_keeps_file_line_and_key_errors():
    with pytest.raises(ConfigError) as err:
        parse_config("rt:\n  priority: 80\nfilter:\n  offset_psd: 1e+9\n", "m.yaml")
    assert str(err.value).startswith("m.yaml:4: filter.offset_psd: must be ")
    with pytest.raises(ConfigError, match="rt.priority: must be an integer, got 1000.0"):
        parse_config("rt:\n  priority: 1e3\n", "m.yaml")


@pytest.mark.parametrize("text", ["", "\n\n", "# medportd\n   # nothing else\n"])
def test_an_empty_or_comments_only_file_is_refused(tmp_path, text):
    path = tmp_path / "medport.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(err.value).startswith(f"{path}: the configuration is empty")


def test_relative_paths_in_a_file_are_relative_to_the_file(tmp_path, monkeypatch):
    (tmp_path / "etc").mkdir()
    path = tmp_path / "etc" / "dev.yaml"
    path.write_text("recorder:\n  path: ../run/recorder.bin\n  dump_dir: flights\n"
                    "control:\n  socket: /abs/control.sock\n")
    monkeypatch.chdir("/")
    config = load_config(path, ["control.socket=rel.sock"])
    assert config.recorder.path == str(tmp_path / "run" / "recorder.bin")
    assert config.recorder.dump_dir == str(tmp_path / "etc" / "flights")
    assert config.control.socket == "rel.sock"           # --set: relative to where you are
    assert load_config(path).control.socket == "/abs/control.sock"


def test_development_config_puts_every_runtime_file_in_the_checkout():
    dev = load_config(REPO / "etc" / "medport-dev.yaml")
    dev_dir = (REPO / ".dev").resolve()
    for value in (dev.recorder.path, dev.recorder.dump_dir, dev.control.socket):
        assert Path(value).resolve().is_relative_to(dev_dir), value


def test_replace_checked_validates_flags_like_the_file():
    from medportd.config import replace_checked
    cfg = replace_checked(Config().sim.qtm, "sim.qtm", {"frequency_hz": (100, "--frequency 100")})
    assert cfg.frequency_hz == 100.0
    with pytest.raises(ConfigError) as err:
        replace_checked(Config().sim.qtm, "sim.qtm", {"drop_probability": (2.0, "--drop 2")})
    assert str(err.value) == "--drop 2: sim.qtm.drop_probability: must be 0..1, got 2.0"
