"""Where the nearest frontier is, as numbers: the learned policy's ``frontier`` observation key,
computed from the robot's own observation (its crop, its whole-map image and its pose).

Why: DisCoverage weighs each frontier cell by ``exp(-d^2 / 2 rho^2)`` (rho = 10 m), so a robot
whose crop shows no frontier of its own Voronoi cell heads, in effect, for the nearest one on the
map (in its cell, or anywhere when idle). On the 4x-pooled crop the imitated policy followed its
teacher within 3-5 degrees (median) where the crop showed such a frontier, but was 58 degrees off
(median) on the states where it did not -- 38-47 % of the states the learner visits -- because
finding the nearest lit pixel of the 18 x 18 map and its bearing from the robot's own pixel is a
search a small CNN fit on some 60k correlated labels does not learn (BENCHMARKS.md §5.2). This
module does that search and hands the network its result.

For each of two targets -- the nearest frontier cell of the robot's own Voronoi cell, and the
nearest frontier cell at all -- four values: the unit vector towards it (x, y), its distance over
the map's diagonal (clipped to 1), and 1 if there is one (all four 0 if not). The search runs on the
1 m crop first and, only where the crop has no such cell, on the whole-map image (its blocks'
centres). Everything read is in the observation; the map's size (to turn ``state``'s x / width into
metres) and the whole-map block side are the scenario's (:func:`geometry`).

The ``mine_frontier`` key (:func:`mine_features`) is the same kind of search for a teacher that
weighs found mines: the nearest frontier cell of the own cell beside a find.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from numba import njit

from mrcov_env.core.world import block_side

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

FRONTIER_KEY = "frontier"
FRONTIER_SPACE = spaces.Box(-1.0, 1.0, (8,), np.float32)
MINE_KEY = "mine_frontier"
MINE_SPACE = spaces.Box(-1.0, 1.0, (5,), np.float32)
MINE_REACH = 20.0  # m: a frontier cell this close to a found mine is "beside a find"
_FRONTIER, _MINES_FOUND, _OWN_CELL = 1, 4, 6  # mrcov_env.observations.CHANNELS


def geometry(scenario) -> tuple[float, float, float]:
    """``(width, height, block side)`` in metres: what :func:`frontier_features` needs beyond the
    observation (the block side as ``mrcov_env.core.World`` sizes the whole-map image)."""
    side = block_side(scenario.width, scenario.height, scenario.obs_global_size)
    return float(scenario.width), float(scenario.height), float(side)


@njit(cache=True, nogil=True, inline="always")
def _nearest(image, x0, y0, side, px, py, best):
    """One pass over ``image``: ``best[t] = (squared distance, dx, dy)`` from (px, py) to the
    centre of the nearest frontier cell on the own cell (t = 0) and of any (t = 1), where this
    image beats what ``best`` holds; cell (a, b) is centred at ``(x0 + (a + 0.5) * side,
    y0 + (b + 0.5) * side)``."""
    for a in range(image.shape[1]):
        for b in range(image.shape[2]):
            if image[_FRONTIER, a, b] == 0:
                continue
            dx = x0 + (a + 0.5) * side - px
            dy = y0 + (b + 0.5) * side - py
            d = dx * dx + dy * dy
            for t in range(2):
                if d < best[t, 0] and (t == 1 or image[_OWN_CELL, a, b] != 0):
                    best[t, 0], best[t, 1], best[t, 2] = d, dx, dy


@njit(cache=True, nogil=True, inline="always")
def _pose_and_corner(state_k, width, height, size):
    """The robot's position (metres) from ``state``'s x / width and y / height, and its crop's
    corner cell (the crop is centred on the robot's cell, clipped to the map)."""
    px, py = float(state_k[0]) * width, float(state_k[1]) * height
    x0 = min(max(math.floor(px), 0.0), width - 1.0) - size // 2
    y0 = min(max(math.floor(py), 0.0), height - 1.0) - size // 2
    return px, py, x0, y0


@njit(cache=True, nogil=True)
def _features(local, glob, state, width, height, block, out):
    size = local.shape[2]
    diag = math.hypot(width, height)
    in_crop = np.empty((2, 3))
    on_map = np.empty((2, 3))
    for k in range(local.shape[0]):
        px, py, x0, y0 = _pose_and_corner(state[k], width, height, size)
        in_crop[:, 0] = np.inf
        on_map[:, 0] = np.inf
        _nearest(local[k], x0, y0, 1.0, px, py, in_crop)
        if in_crop[0, 0] == np.inf:  # the own cell's frontier (so any) may be off the crop
            _nearest(glob[k], 0.0, 0.0, block, px, py, on_map)
        for t in range(2):
            src = in_crop if in_crop[t, 0] < np.inf else on_map  # the crop first
            o = 4 * t
            if in_crop[t, 0] == np.inf and on_map[t, 0] == np.inf:
                out[k, o : o + 4] = 0.0
                continue
            d = math.sqrt(src[t, 0])
            out[k, o] = src[t, 1] / d if d > 0 else 0.0
            out[k, o + 1] = src[t, 2] / d if d > 0 else 0.0
            out[k, o + 2] = min(d / diag, 1.0)
            out[k, o + 3] = 1.0


def frontier_features(
    local: np.ndarray, glob: np.ndarray, state: np.ndarray, geom: tuple[float, float, float]
) -> np.ndarray:
    """(K, 8) float32 for a batch of the env's (unpooled) ``local``, ``global`` and ``state``."""
    out = np.empty((len(state), FRONTIER_SPACE.shape[0]), np.float32)
    _features(np.ascontiguousarray(local), np.ascontiguousarray(glob), state, *map(float, geom),
              out)  # fmt: skip
    return out


@njit(cache=True, nogil=True)
def _mine_features(local, state, width, height, reach, out):
    size = local.shape[2]
    diag = math.hypot(width, height)
    r2 = reach * reach
    mx = np.empty(size * size)
    my = np.empty(size * size)
    for k in range(local.shape[0]):
        px, py, x0, y0 = _pose_and_corner(state[k], width, height, size)
        n = 0
        for a in range(size):
            for b in range(size):
                if local[k, _MINES_FOUND, a, b] != 0:
                    mx[n], my[n] = x0 + a + 0.5, y0 + b + 0.5
                    n += 1
        best, bx, by, bcount = np.inf, 0.0, 0.0, 0
        if n:
            for a in range(size):
                for b in range(size):
                    if local[k, _FRONTIER, a, b] == 0 or local[k, _OWN_CELL, a, b] == 0:
                        continue
                    qx, qy = x0 + a + 0.5, y0 + b + 0.5
                    d = (qx - px) ** 2 + (qy - py) ** 2
                    if d >= best:
                        continue
                    count = 0
                    for j in range(n):
                        if (qx - mx[j]) ** 2 + (qy - my[j]) ** 2 <= r2:
                            count += 1
                    if count:
                        best, bx, by, bcount = d, qx - px, qy - py, count
        if best == np.inf:
            out[k, :] = 0.0
            continue
        d = math.sqrt(best)
        out[k, 0] = bx / d if d > 0 else 0.0
        out[k, 1] = by / d if d > 0 else 0.0
        out[k, 2] = min(d / diag, 1.0)
        out[k, 3] = 1.0
        out[k, 4] = min(bcount / 10.0, 1.0)


def mine_features(local: np.ndarray, state: np.ndarray, geom: tuple[float, float, float]):
    """(K, 5) float32, the ``mine_frontier`` key: towards the nearest frontier cell of the robot's
    own Voronoi cell within ``MINE_REACH`` of a found mine, both on its 1 m crop -- the unit
    vector (x, y), the distance over the map's diagonal, 1 if there is one, and how many found
    mines are that close to it (over 10, clipped to 1); all 0 if there is none.

    Why: with clustered mines the finds say where the others are, and a teacher that weighs the
    frontier beside them (DisCoverage's ``mine_gain``) heads there. Without this key the imitated
    policy found 8 mines fewer in 100 steps than that teacher on clustered-5, with it 4 more
    (BENCHMARKS.md §5.2). Only the crop is searched: the whole-map image does not hold the finds
    at 1 m.
    """
    out = np.empty((len(state), MINE_SPACE.shape[0]), np.float32)
    width, height, _ = map(float, geom)
    _mine_features(np.ascontiguousarray(local), state, width, height, MINE_REACH, out)
    return out
