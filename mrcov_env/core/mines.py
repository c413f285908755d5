"""Mine layouts: uniform over free cells, or Gaussian clusters (docs/controllers.md §2 and 9.10)."""

import numpy as np

from mrcov_env.scenario import Scenario


def place_mines(scenario: Scenario, free: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Distinct free cells holding a mine, int64 (n_mines, 2) as (ix, iy).

    Clustered mines are drawn around ``mine_clusters`` centres with standard deviation
    ``mine_cluster_sigma``; draws outside the map, on obstacles or on a taken cell are redrawn, and if
    the clusters are too crowded to hold every mine the rest are placed uniformly.
    """
    n = scenario.n_mines
    free_flat = np.flatnonzero(free.ravel())
    if n == 0:
        return np.zeros((0, 2), np.int64)
    if scenario.mine_layout == "uniform":
        chosen = rng.choice(free_flat, size=n, replace=False)
    else:
        chosen = _clustered(scenario, free, rng)
        if len(chosen) < n:
            rest = np.setdiff1d(free_flat, chosen, assume_unique=True)
            chosen = np.concatenate([chosen, rng.choice(rest, size=n - len(chosen), replace=False)])
    h = scenario.height
    return np.stack([chosen // h, chosen % h], axis=1).astype(np.int64)


def _clustered(scenario: Scenario, free: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    width, height, n = scenario.width, scenario.height, scenario.n_mines
    centres = rng.uniform((0.0, 0.0), (width, height), size=(scenario.mine_clusters, 2))
    taken: dict[int, None] = {}  # insertion-ordered set: keeps the draw order deterministic
    for _ in range(50):
        k = rng.integers(0, scenario.mine_clusters, size=2 * n)
        pts = np.floor(centres[k] + rng.normal(0.0, scenario.mine_cluster_sigma, size=(2 * n, 2)))
        pts = pts.astype(np.int64)
        ok = (pts[:, 0] >= 0) & (pts[:, 0] < width) & (pts[:, 1] >= 0) & (pts[:, 1] < height)
        pts = pts[ok]
        pts = pts[free[pts[:, 0], pts[:, 1]]]
        for flat in pts[:, 0] * height + pts[:, 1]:
            taken.setdefault(int(flat))
            if len(taken) == n:
                return np.fromiter(taken, np.int64)
    return np.fromiter(taken, np.int64)
