"""S3 greedy nearest-frontier (Yamauchi 1997; Haumann's ``MinDist``), ``docs/controllers.md`` S3.

Every step each robot targets the Euclidean-nearest frontier cell (centre) of its own Voronoi cell,
or the globally nearest one when its cell has none, and moves straight towards it at full speed
with a continuous heading. Ties go to the first cell in row-major order. With no frontier left the
robot stays put.

Where the robot can shorten a step (``speed_control`` or holonomic kinematics) its last step ends on
the target. At constant speed it cannot, and a robot that must overshoot a target closer than one
step ends with the target behind it, where a forward-facing sector sensor never sees it (it then
oscillates about the cell for ever); so at constant speed frontier cells closer than ``speed`` are
passed over while farther ones remain. With the disk sensor frontier cells are at least ~R > speed
away, so this never changes a disk run.
"""

from __future__ import annotations

import math

import numpy as np

from baselines._common import ScriptedPolicy, frontier_cells


def nearest_frontier(
    world,
    P: np.ndarray,
    cells: np.ndarray,
    labels: np.ndarray | None = None,
    min_distance: float = 0.0,
) -> np.ndarray:
    """(N, 2) target point per robot (NaN where there is no frontier at all).

    Cells closer than ``min_distance`` are passed over while any other cell is left in the pool.
    """
    n = len(P)
    if len(cells) == 0:
        return np.full((n, 2), np.nan)
    if labels is None:
        labels = world.voronoi_labels_of(cells)
    q = cells + 0.5
    d2 = ((q[None, :, :] - P[:, None, :]) ** 2).sum(axis=-1)  # (N, K)
    if min_distance > 0:
        near = d2 <= min_distance**2
        far_left = ~near.all(axis=1, keepdims=True)
        d2 = np.where(near & far_left, np.inf, d2)
    own = (labels[None, :] == np.arange(n)[:, None]) & np.isfinite(d2)
    d_own = np.where(own, d2, np.inf)
    k = np.where(own.any(axis=1), np.argmin(d_own, axis=1), np.argmin(d2, axis=1))
    return q[k]


class NearestFrontier(ScriptedPolicy):
    """Greedy nearest-frontier explorer (no parameters)."""

    name = "nearest-frontier"

    def __init__(self):
        pass

    def act(self, observations, world):
        P, th = world.positions, world.headings
        cells, _ = frontier_cells(world)
        v = self.scenario.speed
        stops = self.codec.can_stop
        targets = nearest_frontier(world, P, cells, min_distance=0.0 if stops else v)
        out = {}
        for agent in self.live_agents(observations):
            i = self.index[agent]
            t = targets[i]
            if not np.isfinite(t).all():
                out[agent] = self.codec.encode_stay(float(th[i]))
            else:
                dx, dy = t[0] - P[i, 0], t[1] - P[i, 1]
                out[agent] = self.codec.encode_heading(
                    math.atan2(dy, dx), float(th[i]), min(1.0, math.hypot(dx, dy) / v)
                )
        return out
