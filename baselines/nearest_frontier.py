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

``geodesic=True`` (docs/controllers.md §4a): the nearest cell by geodesic distance in the robot's
geodesic Voronoi cell (or in its own field when the cell has none), reached by following the
path's waypoints instead of heading straight at it.
"""

from __future__ import annotations

import math

import numpy as np

from baselines import geodesic as geo
from baselines._common import ScriptedPolicy, check_bool, frontier_cells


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
    """Greedy nearest-frontier explorer; ``geodesic``: by path length, following the path."""

    name = "nearest-frontier"

    def __init__(self, *, geodesic: bool = False):
        check_bool("geodesic", geodesic)
        self.geodesic = bool(geodesic)

    def reset(self, env, seed):
        super().reset(env, seed)
        if self.geodesic:
            base = getattr(env, "unwrapped", env)
            self.field = geo.GeodesicField(base.world.free, self.scenario.obstacles)

    def act(self, observations, world):
        """Every live robot's action; each robot's own view under limited communication."""
        return self.act_each(observations, world, self._act)

    def _act(self, observations, world):
        P, th = world.positions, world.headings
        cells, _ = frontier_cells(world)
        v = self.scenario.speed
        stops = self.codec.can_stop
        if self.geodesic:
            return self._geodesic_actions(observations, P, th, cells, 0.0 if stops else v)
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

    def _geodesic_actions(self, observations, P, th, cells, min_distance):
        field = self.field
        out, idle = {}, []
        field.compute(P, targets=cells)
        owner = field.owner(cells)
        for agent in self.live_agents(observations):
            i = self.index[agent]
            if (owner == i).any():
                out[agent] = self._towards(i, owner == i, cells, P, th, min_distance)
            else:
                idle.append(agent)
        for agent in idle:  # the nearest cell anywhere: the robot's own field
            i = self.index[agent]
            if len(cells):
                field.compute(P, sources=np.arange(len(P)) == i, targets=cells)
            reach = field.owner(cells) == i
            out[agent] = (self._towards(i, reach, cells, P, th, min_distance) if reach.any()
                          else self.codec.encode_stay(float(th[i])))  # fmt: skip
        return out

    def _towards(self, i, sel, cells, P, th, min_distance):
        """Follow the path to the nearest of ``cells[sel]`` (those within ``min_distance`` passed
        over while others are left; ties to the first in row-major order)."""
        d = np.where(sel, self.field.distance(cells), np.inf)
        near = d <= min_distance
        if min_distance > 0 and (sel & ~near).any():
            d = np.where(near, np.inf, d)
        return geo.follow(self.field, i, cells[np.argmin(d)], P, th, self.codec,
                          self.scenario.speed)  # fmt: skip
