"""Mine layouts: uniform over free cells, or Gaussian clusters (docs/controllers.md §2 and 9.10)."""

import functools

import numpy as np
from numba import njit

from mrcov_env.core.generation import obstacle_mask
from mrcov_env.scenario import Scenario

_CLUSTER_ROUNDS = 50  # rounds of 2 * n_mines cluster draws before the rest are placed uniformly
_CLUSTER_DRAWS = 2**24  # ... and at most this many draws in all (but always one round): a few s


def place_mines(
    scenario: Scenario, rng: np.random.Generator, free: np.ndarray | None = None
) -> np.ndarray:
    """Distinct free cells (``generation.obstacle_mask``'s, or ``free``'s: the free cells of a
    generated map) holding a mine, int64 (n_mines, 2) as (ix, iy).

    Clustered mines are drawn around ``mine_clusters`` centres with standard deviation
    ``mine_cluster_sigma``; draws outside the map, on obstacles or on a taken cell are redrawn, and if
    the clusters are too crowded to hold every mine the rest are placed uniformly.
    """
    n = scenario.n_mines
    if n == 0:
        return np.zeros((0, 2), np.int64)
    if scenario.mine_layout == "uniform":
        cells = _free_cells(scenario) if free is None else np.flatnonzero(free.ravel())
        chosen = rng.choice(cells, size=n, replace=False)
    else:
        free = ~obstacle_mask(scenario) if free is None else free
        chosen = _clustered(scenario, free, rng)
        if len(chosen) < n:
            rest = free.ravel().copy()
            rest[chosen] = False
            rest = np.flatnonzero(rest)
            chosen = np.concatenate([chosen, rng.choice(rest, size=n - len(chosen), replace=False)])
    h = scenario.height
    return np.stack([chosen // h, chosen % h], axis=1).astype(np.int64)


@functools.lru_cache(maxsize=16)
def _free_cells(scenario: Scenario) -> np.ndarray:
    """Flat indices of the free cells, cached: a world resets every episode, and scanning the map
    took a third of a reset."""
    cells = np.flatnonzero(~obstacle_mask(scenario).ravel())
    cells.flags.writeable = False
    return cells


def _clustered(scenario: Scenario, free: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Cells in the order the draws first hit them, up to n_mines.

    Each round draws 2 n cluster indices, then 2 n Gaussian offsets, and keeps the valid cells not
    taken yet, in draw order; a round is drawn whole even when it fills the last mine, so the rng
    state after it does not depend on where in the round that happened. The round count is
    bounded by ``_CLUSTER_ROUNDS`` and, for huge n_mines, by the ``_CLUSTER_DRAWS`` budget.
    """
    width, height, n = scenario.width, scenario.height, scenario.n_mines
    centres = rng.uniform((0.0, 0.0), (width, height), size=(scenario.mine_clusters, 2))
    taken = np.zeros(width * height, bool)
    found: list[np.ndarray] = []
    count = 0
    for _ in range(min(_CLUSTER_ROUNDS, max(1, _CLUSTER_DRAWS // (2 * n)))):
        k = rng.integers(0, scenario.mine_clusters, size=2 * n)
        pts = np.floor(centres[k] + rng.normal(0.0, scenario.mine_cluster_sigma, size=(2 * n, 2)))
        ok = (pts[:, 0] >= 0) & (pts[:, 0] < width) & (pts[:, 1] >= 0) & (pts[:, 1] < height)
        pts = pts[ok].astype(np.int64)
        pts = pts[free[pts[:, 0], pts[:, 1]]]
        new = _take_new(pts[:, 0] * height + pts[:, 1], taken, n - count)
        found.append(new)
        count += len(new)
        if count == n:
            break
    return np.concatenate(found)


@njit(cache=True)
def _take_new(flat, taken, limit):
    """The first ``limit`` cells of ``flat`` not ``taken`` yet, in order, each once; marks them."""
    out = np.empty(min(len(flat), limit), np.int64)
    count = 0
    for f in flat:
        if not taken[f]:
            taken[f] = True
            out[count] = f
            count += 1
            if count == limit:
                break
    return out[:count]
