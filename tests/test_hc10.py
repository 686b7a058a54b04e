"""HC10 controller constants reproduce the derived-limits table of
docs/hc10dtp-kinematics.md §4."""

import numpy as np
import pytest

from medportd.hc10 import increment_limits, pulses_to_rad, rad_to_pulses, round_half_away


@pytest.mark.parametrize("inc,acc,inc_max,acc_max,vel,accel", [
    (0.5, 0.05, [694, 694, 845, 582, 809, 809], [138, 138, 169, 116, 161, 161],
     [1.134, 1.134, 1.571, 1.568, 2.180, 2.180], [56.4, 56.4, 78.5, 78.2, 108.5, 108.5]),
    (0.1, 0.01, [138, 138, 169, 116, 161, 161], [27, 27, 33, 23, 32, 32],
     [0.225, 0.225, 0.314, 0.313, 0.434, 0.434], [11.0, 11.0, 15.3, 15.5, 21.6, 21.6]),
    (1.0, 1.0, [1389, 1389, 1690, 1165, 1619, 1619], [2778, 2778, 3380, 2330, 3238, 3238],
     [2.269, 2.269, 3.141, 3.139, 4.363, 4.363], [1134, 1134, 1571, 1570, 2181, 2181]),
])
def test_increment_limits_match_the_reference_table(inc, acc, inc_max, acc_max, vel, accel):
    limits = increment_limits(inc, acc)
    assert limits.inc_max_pulses.tolist() == inc_max
    assert limits.acc_max_pulses.tolist() == acc_max
    np.testing.assert_allclose(limits.velocity_radps, vel, atol=1e-3)
    np.testing.assert_allclose(limits.acceleration_radps2, accel, rtol=1e-3, atol=0.05)


def test_factors_outside_unit_interval_are_refused():
    for bad in [(0.0, 0.5), (0.5, 1.5), (-0.1, 0.1)]:
        with pytest.raises(ValueError):
            increment_limits(*bad)


def test_rounding_is_half_away_from_zero():
    assert round_half_away(2.5) == 3 and round_half_away(-2.5) == -3 and round_half_away(0.49) == 0
    q = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    np.testing.assert_allclose(pulses_to_rad(rad_to_pulses(q)), q, atol=1e-5)
