"""Signed axis permutations from config (DESIGN.md §6: a device set up with other axes is mapped
in config, not in code)."""

from __future__ import annotations

import numpy as np

_UNIT = {"x": 0, "y": 1, "z": 2}


def axes_matrix(axes: tuple[str, str, str]) -> np.ndarray:
    """M such that ours = M @ theirs, where `axes[i]` names the signed axis of the device that
    points along our axis i (e.g. ("+x", "-y", "-z") for a forward-right-down device)."""
    matrix = np.zeros((3, 3))
    for row, axis in enumerate(axes):
        matrix[row, _UNIT[axis[1]]] = -1.0 if axis[0] == "-" else 1.0
    return matrix


def is_identity(axes: tuple[str, str, str]) -> bool:
    return tuple(axes) == ("+x", "+y", "+z")
