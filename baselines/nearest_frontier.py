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

``collision_avoidance=True`` (either variant; docs/controllers.md §4b): B3 applied to the wanted
motion, every candidate step kept in free space.
"""

from __future__ import annotations

import math

import numpy as np

from baselines import geodesic as geo
from baselines._common import ScriptedPolicy, check_bool, check_positive, frontier_cells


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
    """Greedy nearest-frontier explorer; ``geodesic``: by path length, following the path.

    Parameters (keyword only):
        geodesic: docs/controllers.md §4a (False: straight at the Euclidean-nearest cell).
        collision_avoidance: B3 applied to the wanted motion (``geodesic.avoid_collisions``,
            docs/controllers.md §4b): when the step towards the target would come within
            ``collision_radius`` of another robot's predicted position, the robot takes the
            candidate heading (of ``n_headings``) whose step stays in free space with the
            smallest violation, closest to the wanted heading.
        collision_radius: R_c; None = ``scenario.collision_distance``.
        n_headings: K candidate headings of the avoidance (72, as DisCoverage's).
    """

    name = "nearest-frontier"

    def __init__(
        self,
        *,
        geodesic: bool = False,
        collision_avoidance: bool = False,
        collision_radius: float | None = None,
        n_headings: int = 72,
    ):
        check_bool("geodesic", geodesic)
        check_bool("collision_avoidance", collision_avoidance)
        if collision_radius is not None:
            check_positive("collision_radius", collision_radius)
        check_positive("n_headings", n_headings, integer=True)
        self.geodesic = bool(geodesic)
        self.collision_avoidance = bool(collision_avoidance)
        self.collision_radius = collision_radius
        self.n_headings = int(n_headings)

    per_robot_state = ("stopped",)

    def reset(self, env, seed):
        super().reset(env, seed)
        s = self.scenario
        base = getattr(env, "unwrapped", env)
        self.stopped = np.zeros(s.n_robots, bool)
        self.rc = float(s.collision_distance if self.collision_radius is None
                        else self.collision_radius)  # fmt: skip
        self.thetas = -math.pi + 2.0 * math.pi * np.arange(self.n_headings) / self.n_headings
        if self.geodesic or self.collision_avoidance:  # the map may change: read it every reset
            free = base.world.free
            if not geo.same_map(getattr(self, "field", None), free, s.obstacles):
                self.field = geo.GeodesicField(free, s.obstacles)

    def act(self, observations, world):
        """Every live robot's action; each robot's own view under limited communication."""
        return self.act_each(observations, world, self._act)

    def _act(self, observations, world):
        P, th = world.positions, world.headings
        cells, _ = frontier_cells(world)
        v = self.scenario.speed
        stops = self.codec.can_stop
        if self.geodesic:
            wanted = self._geodesic_wanted(observations, P, cells, 0.0 if stops else v)
        else:
            targets = nearest_frontier(world, P, cells, min_distance=0.0 if stops else v)
            wanted = {}
            for agent in self.live_agents(observations):
                i = self.index[agent]
                t = targets[i]
                if not np.isfinite(t).all():
                    wanted[i] = None
                else:
                    dx, dy = t[0] - P[i, 0], t[1] - P[i, 1]
                    wanted[i] = (math.atan2(dy, dx), min(1.0, math.hypot(dx, dy) / v))
        if self.collision_avoidance:
            wanted = geo.avoid_collisions(wanted, P, th, self.stopped, self.field.free,
                                          self.field.obstacles, self.thetas, v, self.codec,
                                          self.rc)  # fmt: skip
        out = {}
        for i, m in wanted.items():
            self.stopped[i] = m is None
            out[self.agents[i]] = geo.encode(self.codec, m, th[i])
        return out

    def _geodesic_wanted(self, observations, P, cells, min_distance):
        field = self.field
        out, idle = {}, []
        field.compute(P, targets=cells)
        owner = field.owner(cells)
        for agent in self.live_agents(observations):
            i = self.index[agent]
            if (owner == i).any():
                out[i] = self._towards(i, owner == i, cells, P, min_distance)
            else:
                idle.append(agent)
        for agent in idle:  # the nearest cell anywhere: the robot's own field
            i = self.index[agent]
            if len(cells):
                field.compute(P, sources=np.arange(len(P)) == i, targets=cells)
            reach = field.owner(cells) == i
            out[i] = self._towards(i, reach, cells, P, min_distance) if reach.any() else None
        return out

    def _towards(self, i, sel, cells, P, min_distance):
        """The wanted motion along the path to the nearest of ``cells[sel]`` (those within
        ``min_distance`` passed over while others are left; ties to the first in row-major
        order)."""
        d = np.where(sel, self.field.distance(cells), np.inf)
        near = d <= min_distance
        if min_distance > 0 and (sel & ~near).any():
            d = np.where(near, np.inf, d)
        return geo.motion(self.field, i, cells[np.argmin(d)], P, self.scenario.speed)
