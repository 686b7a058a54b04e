"""Issue 9 §7: every verdict printed beside a figure is computed from that figure and its aim;
no share is rounded to 100 % or 0 % that is not; the plots show what they draw."""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest

from conftest import CONFIG_PATH, REPO

sys.path.insert(0, str(REPO / "benchmarks"))

from bench_common import Aim, figure_text, judged, verdict_word  # noqa: E402

from medportd.report.figures import percent_text  # noqa: E402


def load_benchmark(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---- the shared verdict

def test_an_aim_judges_every_figure_of_a_row():
    aim = Aim("<=", 0.01)
    assert aim.met(0.0048)
    assert not aim.met(0.0048, 0.0122)          # median met, p95 not: the row is not met
    assert aim.verdict(0.0048, 0.0122) == "NO"
    assert Aim("<=", 4, absolute=True).met(-3.9, 0.5) and not Aim("<=", 4, absolute=True).met(-4.1)
    assert not Aim(">=", 1.0).met(math.nan) and not Aim("<=", 1.0).met(math.nan)
    with pytest.raises(ValueError):
        Aim("<=", 1.0).met()


def test_a_figure_without_an_aim_says_neither_yes_nor_no():
    assert verdict_word(None) == "-"
    assert verdict_word(True) == "yes" and verdict_word(False) == "NO"


def test_a_printed_figure_never_seems_to_meet_an_aim_it_misses():
    aim = Aim("<=", 100, "us")
    assert figure_text(100.04, 1, aim) == "100.04"
    assert figure_text(54.13, 1, aim) == "54.1"
    assert judged(100.04, aim) == "100.04 (aim <= 100 us: NO)"
    assert judged(47.1, aim) == "47.1 (aim <= 100 us: yes)"


# ---- filter_eval

def test_filter_eval_judges_the_p95_it_prints():
    fe = load_benchmark("filter_eval")
    row = fe.Row("bias+tilt: offset error after 20 s, median / p95 [m/s^2]", "0.0048 / 0.0122",
                 Aim("<=", 0.01, "m/s^2"), (0.0048, 0.0122))
    line = fe.format_table([row])[1]
    assert line.rstrip().endswith("NO"), line


def test_filter_eval_verdicts_are_computed_from_the_figures_of_each_row():
    fe = load_benchmark("filter_eval")
    rows, _ = fe.evaluate(seed=2, duration=30.0)
    lines = fe.format_table(rows)[1:]
    judged_rows = [r for r in rows if r.aim is not None]
    assert len(judged_rows) >= 7
    for row, line in zip(rows, lines):
        word = line.rstrip().rsplit(" ", 1)[-1]
        if row.aim is None:
            assert word == "-", line                # reported, not judged: never "yes"
        else:
            assert row.figures, row.name
            assert word == verdict_word(row.aim.met(*row.figures)), line
    bias = next(r for r in rows if r.name.startswith("bias+tilt: offset error after 20 s"))
    assert len(bias.figures) == 2                   # the median and the p95 both judged
    lags = next(r for r in rows if "fitted [ms]" in r.name)
    assert len(lags.figures) == 3                   # x, y and z


def test_filter_plot_draws_the_estimate_on_top_of_the_truth():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fe = load_benchmark("filter_eval")
    t = np.linspace(0.0, 1.0, 50)
    truth = np.sin(t)
    fig = plt.figure()
    try:
        top, bottom = fe.plot_x_trace(fig, t, truth + 0.005, truth + 1e-4, truth)
        lines = {line.get_label(): line for line in top.get_lines()}
        estimate, truth_line = lines["estimate"], lines["truth"]
        assert estimate.get_zorder() > truth_line.get_zorder()
        assert estimate.get_linewidth() < truth_line.get_linewidth()   # the band shows around it
        assert estimate.get_color() != truth_line.get_color()
        # the error panel shows the estimate's error, which the top panel cannot resolve
        errors = {line.get_label(): line for line in bottom.get_lines()}
        assert np.allclose(errors["estimate"].get_ydata(), 0.1)
    finally:
        plt.close(fig)


# ---- percentages

@pytest.mark.parametrize("fraction, text", [
    (1.0, "100.0"), (0.0, "0.0"), (0.5, "50.0"), (2456 / 2457, "99.96"), (1 / 2457, "0.04"),
    (0.9994, "99.9"), (0.12345, "12.3"),
])
def test_a_share_is_never_rounded_to_all_or_none(fraction, text):
    assert percent_text(fraction) == text


def test_percent_text_far_beyond_the_decimals_says_which_side():
    assert percent_text(1 - 1e-13) == "< 100.0"
    assert percent_text(1e-13) == "> 0.0"


def test_taskspace_text_does_not_round_one_unreachable_point_away(capsys):
    from medportd.cli.main import main
    assert main(["--config", str(CONFIG_PATH), "taskspace", "--step", "0.05"]) == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if line.startswith("reachable "))
    assert line.startswith("reachable 99.96 % (2456 of 2457)"), line
    assert "100.0 %" not in line
    middle = next(line for line in out.splitlines() if line.split()[:1] == ["0.00"])
    assert middle.split()[1] == "99.1"               # 1 of 117 points of that slice


# ---- the task-space plot

def synthetic_result(condition):
    from medportd.motion.ik import IkStatus
    from medportd.motion.taskspace import TaskSpaceResult
    condition = np.asarray(condition, dtype=float)
    status = np.where(np.isfinite(condition), int(IkStatus.OK), int(IkStatus.NOT_CONVERGED))
    ny, nx, nz = condition.shape
    return TaskSpaceResult(np.linspace(0.3, 0.9, nx), np.linspace(-0.5, 0.5, ny),
                           np.linspace(1.3, 1.7, nz), status, condition,
                           np.zeros(condition.shape + (6,)), 60.0)


def colour_bar(fig):
    images = [image for ax in fig.axes for image in ax.images if image.colorbar is not None]
    assert len(images) == 1
    return images[0], images[0].colorbar


def test_taskspace_plot_shows_that_its_colour_scale_is_clipped():
    import matplotlib.colors
    import matplotlib.pyplot as plt
    from medportd.report.taskspace_plot import OVER_COLOUR, slice_figure
    rng = np.random.default_rng(3)
    condition = rng.uniform(5.0, 12.0, (5, 7, 9))
    condition[0, -1, -1] = 22.4                      # one far corner, as in the real analysis
    condition[2, 0, 0] = math.inf                    # one unreachable point
    fig = slice_figure(synthetic_result(condition), slices=3, yaw_rad=0.3)
    try:
        image, bar = colour_bar(fig)
        assert image.norm.vmax < 22.4
        assert bar.extend == "max"                   # the pointed end says: values above
        assert "max 22.4" in bar.ax.get_ylabel()
        over = image.cmap.get_over()
        assert matplotlib.colors.to_hex(over) == matplotlib.colors.to_hex(OVER_COLOUR)
        assert over.tolist() != list(image.cmap(1.0))
        assert "yaw +0.30 rad" in fig._suptitle.get_text()
    finally:
        plt.close(fig)


def test_taskspace_plot_without_values_above_the_scale_is_not_marked_clipped():
    import matplotlib.pyplot as plt
    from medportd.report.taskspace_plot import slice_figure
    condition = np.full((3, 4, 5), 7.0)
    fig = slice_figure(synthetic_result(condition), slices=2)
    try:
        image, bar = colour_bar(fig)
        assert bar.extend == "neither"
        assert image.norm.vmax >= condition.max()
        assert "yaw +0.00 rad" in fig._suptitle.get_text()
    finally:
        plt.close(fig)


def test_filter_eval_prints_enough_digits_to_show_a_narrow_miss():
    """A p95 of 0.01004 against <= 0.01 must not print as 0.0100 beside its NO."""
    fe = load_benchmark("filter_eval")
    aim = Aim("<=", 0.01, "m/s^2")
    assert fe.figure_text(0.01004, 4, aim) == "0.01004"
    assert fe.figure_text(0.0073, 4, aim) == "0.0073"
