"""Named simulation scenarios: the weather and the faults a simulated catch runs in.

A scenario is a description and a list of `dotted.key=VALUE` overrides of `sim.*` keys, applied
with the config loader's own override machinery (so a bad value is reported like a bad `--set`,
naming the scenario and the key). `scenario_config(config, name, extra_overrides)` applies the
scenario, then the user's `--set` overrides on top: the user always has the last word.

Wind scales every deviation of the hover model (`sim.aircraft.wind_mps`, see
`medportd.sim.aircraft`): 5.8 m/s is the mean wind of the paper's flights, 10 m/s the aircraft's
rated limit. Fault rates are per frame at 250 Hz (a probability of 0.002 starts one event every
2 s on average).
"""

from __future__ import annotations

from typing import Sequence

from medportd.config import Config, apply_overrides
from medportd.errors import ConfigError

DEFAULT_SCENARIO = "paper"

# name -> (one-line description, overrides of sim.* keys)
SCENARIOS: dict[str, tuple[str, list[str]]] = {
    "calm": (
        "low wind (2 m/s mean): the hover deviations shrink to 54 % of the paper's",
        ["sim.aircraft.wind_mps=2.0"]),
    "paper": (
        "the paper's flights: 5.8 m/s mean wind, clean sensors (the default)",
        ["sim.aircraft.wind_mps=5.8"]),
    "rated": (
        "the aircraft's rated wind limit, 10 m/s: deviations 1.5 times the paper's",
        ["sim.aircraft.wind_mps=10.0"]),
    "tracking-gaps": (
        "paper wind; QTM detection gaps of 50-400 ms, one every 2 s on average (gaps over "
        "the tracking-loss limit must abort cleanly)",
        ["sim.aircraft.wind_mps=5.8",
         "sim.qtm.gap_probability=0.002",
         "sim.qtm.gap_s_range=[0.05, 0.4]"]),
    "imu-loss": (
        "paper wind; IMU modem dropouts of 0.5 s (one every 2 s on average) and stalls of "
        "50 ms: the filter runs on QTM alone for long stretches",
        ["sim.aircraft.wind_mps=5.8",
         "sim.imu.dropout_probability=0.002",
         "sim.imu.dropout_s=0.5",
         "sim.imu.stall_probability=0.002",
         "sim.imu.stall_s=0.05"]),
    "robot-stall": (
        "paper wind; the controller drops 1 % and delays 2 % of its state packets, and goes "
        "silent for 0.25 s after 7 s (past the link timeout: the link is lost mid-approach)",
        ["sim.aircraft.wind_mps=5.8",
         "sim.robot.drop_state_probability=0.01",
         "sim.robot.delay_state_probability=0.02",
         "sim.robot.delay_state_s=0.003",
         "sim.robot.silent_after_s=7.0",
         "sim.robot.silent_for_s=0.25"]),
}


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def scenario_config(config: Config, name: str, extra_overrides: Sequence[str] = ()) -> Config:
    """`config` with scenario `name` applied, then `extra_overrides` (the user's `--set`) on
    top. Raises ConfigError for an unknown scenario (listing the known ones) or a bad override
    (naming it and its key)."""
    if name not in SCENARIOS:
        raise ConfigError(f"--scenario {name}: unknown scenario (known: "
                          f"{', '.join(SCENARIOS)})")
    _, overrides = SCENARIOS[name]
    config = apply_overrides(config, overrides, origin=f"scenario {name}:")
    return apply_overrides(config, list(extra_overrides))
