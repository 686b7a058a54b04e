"""Simulation scenarios (medportd.sim.scenarios) and the QTM gap-length range they use."""

from __future__ import annotations

import numpy as np
import pytest

from medportd.config import Config, apply_overrides, config_as_dict
from medportd.errors import ConfigError
from medportd.sim.qtm_server import QtmFaults, QtmServer
from medportd.sim.scenarios import DEFAULT_SCENARIO, SCENARIOS, scenario_config

REQUIRED = ("calm", "paper", "rated", "tracking-gaps", "imu-loss", "robot-stall")


def test_the_scenarios_of_issue_11_exist_and_paper_is_the_default():
    assert set(REQUIRED) <= set(SCENARIOS)
    assert DEFAULT_SCENARIO == "paper"


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_applies_cleanly_and_touches_only_sim_keys(name, repo_config):
    description, overrides = SCENARIOS[name]
    assert description and overrides
    assert all(o.split("=", 1)[0].startswith("sim.") for o in overrides)
    config = scenario_config(repo_config, name)
    changed = _changed_keys(repo_config, config)
    assert all(key.startswith("sim.") for key in changed)


def test_the_wind_of_the_weather_scenarios(repo_config):
    wind = {name: scenario_config(repo_config, name).sim.aircraft.wind_mps
            for name in ("calm", "paper", "rated")}
    assert wind["calm"] < 5.8 == wind["paper"] < wind["rated"] == 10.0
    # the default configuration is the paper scenario
    assert scenario_config(repo_config, "paper") == repo_config


def test_fault_scenarios_turn_on_their_faults(repo_config):
    gaps = scenario_config(repo_config, "tracking-gaps").sim.qtm
    assert gaps.gap_probability > 0 and gaps.gap_s_range == (0.05, 0.4)
    imu = scenario_config(repo_config, "imu-loss").sim.imu
    assert imu.dropout_probability > 0 and imu.dropout_s > repo_config.filter.imu_stale_s
    robot = scenario_config(repo_config, "robot-stall").sim.robot
    assert robot.drop_state_probability > 0 and robot.delay_state_probability > 0
    assert robot.silent_for_s > repo_config.devices.yrc.link_timeout_s


def test_the_users_overrides_win_over_the_scenario(repo_config):
    config = scenario_config(repo_config, "rated", ["sim.aircraft.wind_mps=3.5"])
    assert config.sim.aircraft.wind_mps == 3.5


def test_an_unknown_scenario_lists_the_known_ones(repo_config):
    with pytest.raises(ConfigError) as caught:
        scenario_config(repo_config, "windy")
    message = str(caught.value)
    assert "--scenario windy: unknown scenario" in message
    assert all(name in message for name in REQUIRED)


def test_a_bad_user_override_names_the_override_and_key(repo_config):
    with pytest.raises(ConfigError, match=r"^--set sim\.aircraft\.wind_mps=40: "
                                          r"sim\.aircraft\.wind_mps: must be 0\.\.15"):
        scenario_config(repo_config, "calm", ["sim.aircraft.wind_mps=40"])
    with pytest.raises(ConfigError, match=r"sim\.qtm\.nope: unknown key"):
        scenario_config(repo_config, "calm", ["sim.qtm.nope=1"])


def test_apply_overrides_changes_only_the_named_key_and_names_its_origin():
    base = Config()
    changed = apply_overrides(base, ["sim.seed=9"])
    assert changed.sim.seed == 9 and _changed_keys(base, changed) == ["sim.seed"]
    assert apply_overrides(base, []) is base
    with pytest.raises(ConfigError, match=r"^scenario x: sim\.seed=-1: sim\.seed: must be"):
        apply_overrides(base, ["sim.seed=-1"], origin="scenario x:")


def test_gap_s_range_must_be_ordered():
    with pytest.raises(ConfigError, match="sim.qtm.gap_s_range: must be \\(min, max\\)"):
        apply_overrides(Config(), ["sim.qtm.gap_s_range=[0.4, 0.05]"])


def _gap_lengths_s(faults: QtmFaults, seconds: float, seed: int = 3) -> np.ndarray:
    """Lengths of the runs of untracked frames a lockstep QTM server captures."""
    frequency_hz = 250.0
    server = QtmServer(port=0, faults=faults, seed=seed, realtime=False,
                       frequency_hz=frequency_hz, history=int(seconds * frequency_hz) + 10)
    server.step_to(seconds)
    untracked = np.array([frame.bodies[0] is None for frame in server.history])
    edges = np.flatnonzero(np.diff(np.concatenate(([0], untracked.astype(int), [0]))))
    return (edges[1::2] - edges[::2]) / frequency_hz


def test_qtm_gaps_with_a_range_have_lengths_spread_over_it():
    lengths = _gap_lengths_s(QtmFaults(gap_probability=0.001, gap_s_range=(0.05, 0.4)), 100.0)
    assert lengths.size >= 15
    assert lengths.min() >= 0.05 - 0.004 and lengths.max() <= 0.4 + 0.004
    assert lengths.min() < 0.15 and lengths.max() > 0.3      # spread, not one length


def test_qtm_gaps_without_a_range_keep_their_fixed_length():
    lengths = _gap_lengths_s(QtmFaults(gap_probability=0.001, gap_s=0.1), 40.0)
    assert lengths.size >= 5 and np.allclose(lengths, 0.1, atol=0.0045)


def _changed_keys(a, b, prefix=""):
    da, db = config_as_dict(a), config_as_dict(b)

    def walk(x, y, path):
        if isinstance(x, dict):
            return [k for key in x for k in walk(x[key], y[key], f"{path}.{key}" if path else key)]
        return [] if x == y else [path]
    return walk(da, db, prefix)
