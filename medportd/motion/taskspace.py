"""Task-space analysis (the paper's Fig. 5b): reachability and conditioning over a grid of T.

For every grid point of the box T (station frame) the TCP is solved in the configuration type
for the catch orientation (gripper level, yaw `yaw_rad`). Points are visited slice by slice
(constant y, the paper's vertical slices) in a serpentine order, each warm-started from its
neighbour's solution and, if that fails, from a few fixed seeds inside the configuration type,
with a generous iteration budget (this is an offline analysis, not a tick).

A point is *reachable* when the IK converges inside the configuration-type joint ranges; it is
*well conditioned* when, in addition, the Jacobian condition number is at most
`robot.ik.max_condition` (IK status OK).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from medportd.config import Config
from medportd.motion.ik import IkSolver, IkStatus
from medportd.motion.model import Hc10dtpModel


@dataclasses.dataclass
class TaskSpaceResult:
    """Grid results. Arrays are indexed [iy, ix, iz]; condition is inf where unreachable."""
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray
    status: np.ndarray          # IkStatus per point (int)
    condition: np.ndarray       # Jacobian condition number per point
    q_rad: np.ndarray           # (ny, nx, nz, 6) solutions
    max_condition: float

    @property
    def reachable(self) -> np.ndarray:
        return (self.status == IkStatus.OK) | (self.status == IkStatus.NEAR_SINGULAR)

    @property
    def well_conditioned(self) -> np.ndarray:
        return self.status == IkStatus.OK

    def slice_summary(self) -> list[dict]:
        """Per vertical slice (constant y): reachable fraction and condition statistics."""
        rows = []
        for iy, y in enumerate(self.y_m):
            reach = self.reachable[iy]
            cond = self.condition[iy][reach]
            rows.append({
                "y_m": float(y),
                "reachable_fraction": float(reach.mean()),
                "well_conditioned_fraction": float(self.well_conditioned[iy].mean()),
                "condition_median": float(np.median(cond)) if cond.size else None,
                "condition_max": float(cond.max()) if cond.size else None,
            })
        return rows


def grid_count(lo_hi: tuple[float, float], step_m: float) -> int:
    """How many points `grid` makes (without making them)."""
    lo, hi = lo_hi
    return max(2, int(math.ceil((hi - lo) / step_m - 1e-9)) + 1)


def grid(lo_hi: tuple[float, float], step_m: float) -> np.ndarray:
    """Points from lo to hi inclusive, spaced at most step_m."""
    return np.linspace(lo_hi[0], lo_hi[1], grid_count(lo_hi, step_m))


def seeds(config: Config) -> list[np.ndarray]:
    """Fixed IK seeds spread inside the configuration type."""
    lower = np.array(config.robot.config_lower_rad)
    upper = np.array(config.robot.config_upper_rad)
    mid = 0.5 * (lower + upper)
    out = [mid]
    for fraction in ((0.25, 0.3, 0.7), (0.75, 0.7, 0.3), (0.5, 0.2, 0.5), (0.5, 0.8, 0.5)):
        q = mid.copy()
        q[1] = lower[1] + fraction[1] * (upper[1] - lower[1])
        q[2] = lower[2] + fraction[2] * (upper[2] - lower[2])
        out.append(q)
    return out


def analyse(config: Config, step_m: float = 0.1, yaw_rad: float = 0.0,
            box: tuple | None = None, max_iterations: int = 60,
            progress=None) -> TaskSpaceResult:
    """Solve IK over the grid of T (or `box` = (x_m, y_m, z_m) ranges) at spacing `step_m`,
    with `max_iterations` Gauss-Newton steps per seed. `progress(done, total, y_m)` is called
    after each vertical slice (points done, points in all)."""
    task_space = config.catch.task_space
    x_range, y_range, z_range = box if box is not None else (
        task_space.x_m, task_space.y_m, task_space.z_m)
    xs, ys, zs = grid(x_range, step_m), grid(y_range, step_m), grid(z_range, step_m)
    model = Hc10dtpModel(config.robot, config.frames.station_from_base)
    ik_config = dataclasses.replace(config.robot.ik, max_iterations=max_iterations)
    solver = IkSolver(model, config.robot, ik_config)
    fixed_seeds = seeds(config)
    shape = (len(ys), len(xs), len(zs))
    status = np.full(shape, int(IkStatus.NOT_CONVERGED))
    condition = np.full(shape, math.inf)
    q_out = np.zeros(shape + (6,))
    target = np.zeros(3)
    last_good: np.ndarray | None = None
    for iy, y in enumerate(ys):
        for ix in range(len(xs)):
            z_order = range(len(zs)) if ix % 2 == 0 else range(len(zs) - 1, -1, -1)
            for iz in z_order:
                target[:] = (xs[ix], y, zs[iz])
                candidates = ([last_good] if last_good is not None else []) + fixed_seeds
                best = None
                for seed in candidates:
                    result = solver.solve_yaw(target, yaw_rad, seed)
                    if result.status in (IkStatus.OK, IkStatus.NEAR_SINGULAR):
                        best = (int(result.status), result.condition, result.q_rad.copy())
                        if result.status == IkStatus.OK:
                            break
                    elif best is None:
                        best = (int(result.status), math.inf, result.q_rad.copy())
                status[iy, ix, iz], condition[iy, ix, iz], q_out[iy, ix, iz] = best
                if best[0] in (IkStatus.OK, IkStatus.NEAR_SINGULAR):
                    last_good = best[2]
        if progress is not None:
            progress((iy + 1) * len(xs) * len(zs), status.size, float(y))
    return TaskSpaceResult(xs, ys, zs, status, condition, q_out, config.robot.ik.max_condition)
