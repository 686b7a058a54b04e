"""HoverAircraft.truth(t), the simulators' one-instant path, gives bit for bit what the
vectorised sample(t) gives (the lockstep's speed must not change what is simulated)."""

import numpy as np
import pytest

from medportd.sim.aircraft import HoverAircraft

FIELDS = ("position_m", "velocity_mps", "acceleration_mps2", "rotation", "euler_rad",
          "body_rates_radps", "specific_force_mps2")


@pytest.mark.parametrize("seed, approach_s, heading", [(1, 6.0, 0.0), (2, 0.0, 0.3),
                                                       (7, 4.0, -3.0)])
def test_truth_is_sample_bit_for_bit(seed, approach_s, heading):
    aircraft = HoverAircraft(seed=seed, approach_duration_s=approach_s, heading_rad=heading,
                             wind_mps=9.0)
    rng = np.random.default_rng(seed)
    # the lockstep's grid through the approach and the hover, and random instants (before the
    # start, inside the approach, far into the hover)
    times = np.concatenate([np.arange(0.0, 8.0, 0.012), rng.uniform(-2.0, 3000.0, 200)])
    for t in times:
        one = aircraft.truth(t)
        many = aircraft.sample(np.array([t]))
        assert one.t_s == t
        for name in FIELDS:
            assert np.array_equal(getattr(one, name), many[name][0]), (t, name)
