"""Where the nearest frontier is, as numbers: the learned policy's ``frontier`` and
``mine_frontier`` observation keys. They are part of the env's observation contract now
(``mrcov_env.observations``: ``Scenario.obs_frontier`` / ``obs_mine_frontier`` make the env
compute them from the world, at any ``obs_local_cell``); this module keeps their names and the
functions that compute them from a batch of 1 m observations, for code written against it.

Why they exist: DisCoverage weighs each frontier cell by ``exp(-d^2 / 2 rho^2)`` (rho = 10 m), so
a robot whose crop shows no frontier of its own Voronoi cell heads, in effect, for the nearest one
on the map (in its cell, or anywhere when idle). On the 4x-pooled crop the imitated policy
followed its teacher within 3-5 degrees (median) where the crop showed such a frontier, but was
58 degrees off (median) on the states where it did not -- 38-47 % of the states the learner visits
-- because finding the nearest lit pixel of the 18 x 18 map and its bearing from the robot's own
pixel is a search a small CNN fit on some 60k correlated labels does not learn (BENCHMARKS.md
§5.2). The env does that search and hands the network its result
(``mrcov_env.observations.frontier_features``, ``mine_features``, whose docstrings give the
values).
"""

from __future__ import annotations

from mrcov_env.observations import (
    FRONTIER_KEY,
    FRONTIER_SPACE,
    MINE_KEY,
    MINE_REACH,
    MINE_SPACE,
    frontier_features,
    mine_features,
)
from mrcov_env.observations import frontier_geometry as geometry

__all__ = [
    "FRONTIER_KEY",
    "FRONTIER_SPACE",
    "MINE_KEY",
    "MINE_REACH",
    "MINE_SPACE",
    "frontier_features",
    "geometry",
    "mine_features",
]
