"""The task-space figure (the paper's Fig. 5b): vertical slices of T, condition number in colour.

One x-z panel per slice (constant y), unreachable points grey. The colour scale runs from 1 to the
99th percentile of the condition numbers, so that the well-conditioned bulk keeps its contrast;
when the largest value lies above that, the scale says so: the colour bar gets a pointed end
(`extend="max"`), values above it are drawn in a colour of their own, and the bar's label gives
the clip and the true maximum. The title names the catch yaw the analysis was made for.
"""

from __future__ import annotations

import numpy as np

OVER_COLOUR = "magenta"
UNREACHABLE_COLOUR = "lightgrey"


def colour_scale(condition: np.ndarray) -> tuple[float, float]:
    """(top of the colour scale, largest finite condition number); the top is the 99th
    percentile, or 2.0 when no point is reachable."""
    finite = condition[np.isfinite(condition)]
    if not finite.size:
        return 2.0, float("nan")
    return float(np.percentile(finite, 99)), float(finite.max())


def slice_figure(result, slices: int = 3, yaw_rad: float = 0.0):
    """The matplotlib Figure for a `TaskSpaceResult` (the caller saves or closes it)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    count = max(1, min(slices, len(result.y_m)))
    picks = np.unique(np.linspace(0, (len(result.y_m) - 1) // 2, count).round().astype(int))
    vmax, largest = colour_scale(result.condition)
    clipped = bool(np.isfinite(largest) and largest > vmax)
    cmap = matplotlib.colormaps["viridis"].with_extremes(over=OVER_COLOUR,
                                                         bad=UNREACHABLE_COLOUR)
    fig, axes = plt.subplots(1, len(picks), figsize=(4.2 * len(picks) + 1.0, 4.4), squeeze=False,
                             sharey=True)
    step_x = result.x_m[1] - result.x_m[0] if len(result.x_m) > 1 else 0.1
    step_z = result.z_m[1] - result.z_m[0] if len(result.z_m) > 1 else 0.1
    extent = (result.x_m[0] - step_x / 2, result.x_m[-1] + step_x / 2,
              result.z_m[0] - step_z / 2, result.z_m[-1] + step_z / 2)
    image = None
    for ax, iy in zip(axes[0], picks):
        cond = np.where(np.isfinite(result.condition[iy]), result.condition[iy], np.nan)
        ax.set_facecolor(UNREACHABLE_COLOUR)
        image = ax.imshow(cond.T, origin="lower", extent=extent, aspect="auto", cmap=cmap,
                          vmin=1.0, vmax=vmax)
        ax.set_title(f"y = {result.y_m[iy]:+.2f} m")
        ax.set_xlabel("x [m]")
    axes[0][0].set_ylabel("z [m]")
    fig.subplots_adjust(top=0.82, bottom=0.12, left=0.06)
    fig.suptitle("condition number of the TCP Jacobian over vertical slices of T, catch yaw "
                 f"{yaw_rad:+.2f} rad\n(grey: unreachable in the configuration type)",
                 fontsize=10)
    if image is not None:
        if clipped:
            label = (f"condition number\n(clipped at {vmax:.1f} = p99: {OVER_COLOUR} above; "
                     f"max {largest:.1f})")
        elif np.isfinite(largest):
            label = f"condition number\n(max {largest:.1f})"
        else:
            label = "condition number (no point reachable)"
        fig.colorbar(image, ax=axes[0].tolist(), shrink=0.9, label=label,
                     extend="max" if clipped else "neither")
    return fig


def write_plot(result, path: str, slices: int = 3, yaw_rad: float = 0.0) -> None:
    """Draw `slice_figure` to `path` (format from its extension)."""
    import matplotlib.pyplot as plt

    fig = slice_figure(result, slices, yaw_rad)
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
