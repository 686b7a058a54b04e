"""The lag figure of `medportd sim` (sim/report.py): a least-squares delay with its standard
error, reported only when the aircraft's motion determines it."""

import math

import numpy as np

from medportd.sim.report import LAG_MAX_SIGMA_S, lag_fit, lag_s

DT = 0.004


def smooth_noise(rng, n, sigma_m, corner_s=0.1):
    """Low-passed (first-order, `corner_s`) white noise, x and y, scaled to `sigma_m` RMS: a
    following error that no delay explains."""
    alpha = 1.0 - math.exp(-DT / corner_s)
    out = np.zeros((n, 2))
    state = np.zeros(2)
    for i in range(n):
        state += alpha * (rng.standard_normal(2) - state)
        out[i] = state
    out -= out.mean(axis=0)
    return out * sigma_m / out.std()


def hover(t):
    """A hover-like motion (x, y) [m]: sums of sinusoids, |v| up to ~0.3 m/s."""
    return np.stack([0.05 * np.sin(2.0 * t) + 0.03 * np.sin(5.3 * t + 1.0),
                     0.08 * np.sin(1.7 * t + 0.5) + 0.02 * np.sin(6.1 * t)], axis=1)


def delayed(f, t, delay_s):
    return f(t - delay_s)


def test_a_known_delay_is_recovered_and_reported():
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 2.0, DT)
    for delay in (0.0, 0.012, 0.02, 0.05):
        tcp = delayed(hover, t, delay) + smooth_noise(rng, len(t), 0.0003)
        lag, sigma = lag_fit(t, hover(t), tcp)
        assert sigma <= LAG_MAX_SIGMA_S
        assert abs(lag - delay) <= 3 * sigma, (delay, lag, sigma)
        assert lag_s(t, hover(t), tcp) == lag


def test_the_standard_error_covers_the_scatter_of_the_estimate():
    """Over seeded synthetic stretches (1 and 2 s, smooth following errors of 1 mm with 50-200
    ms correlation time) the estimate lies within 2 sigma of the true delay in >= 90 % of the
    trials, and the errors in sigmas have an RMS near 1 (LAG_SIGMA_CALIBRATION)."""
    z = []
    for corner_s in (0.05, 0.1, 0.2):
        for length_s in (1.0, 2.0):
            t = np.arange(0.0, length_s, DT)
            for seed in range(15):
                rng = np.random.default_rng(seed)
                tcp = delayed(hover, t, 0.02) + smooth_noise(rng, len(t), 0.001, corner_s)
                lag, sigma = lag_fit(t, hover(t), tcp)
                z.append((lag - 0.02) / sigma)
    z = np.abs(np.array(z))
    assert np.mean(z <= 2.0) >= 0.9
    assert 0.7 <= math.sqrt(np.mean(z * z)) <= 1.3


def test_constant_velocity_leaves_the_delay_undetermined():
    """0.5 s at ~0.25 m/s with a little curvature, the TCP 20 ms behind plus 3 mm of smooth
    following error: the old normalised cross-correlation picked a delay far from 20 ms; the
    fit says it cannot tell (standard error above the bound) and no lag is reported."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 0.6, DT)

    def ramp(tt):
        return np.stack([0.25 * tt + 0.1 * tt ** 2, -0.1 * tt + 0.02 * tt ** 2], axis=1)

    misses = 0
    for _ in range(5):
        tcp = delayed(ramp, t, 0.02) + smooth_noise(rng, len(t), 0.003)
        lag, sigma = lag_fit(t, ramp(t), tcp)
        assert lag is None or sigma > LAG_MAX_SIGMA_S
        assert lag_s(t, ramp(t), tcp) is None
        misses += lag is None or abs(lag - 0.02) > 0.01
    assert misses >= 3           # the point estimate alone would have been misleading


def test_the_standard_error_grows_with_the_unexplained_error():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 1.0, DT)
    sigmas = []
    for noise in (0.0005, 0.002, 0.008):
        tcp = delayed(hover, t, 0.01) + smooth_noise(rng, len(t), noise)
        sigmas.append(lag_fit(t, hover(t), tcp)[1])
    assert sigmas[0] < sigmas[1] < sigmas[2]


def test_no_lag_for_a_short_stretch_or_a_delay_outside_the_range():
    t = np.arange(0.0, 0.4, DT)
    assert lag_fit(t, hover(t), hover(t)) == (None, None)
    t = np.arange(0.0, 2.0, DT)
    assert lag_s(t, hover(t), delayed(hover, t, 0.4)) is None    # beyond +300 ms
