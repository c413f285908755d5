"""What the world makes of a Scenario: start poses drawn from an rng and the obstacle mask.

The mask is the map file's blocked cells (if any) plus the cells the circular obstacles cover; no
start is placed in either.

The scenario is a schema; this module turns it into arrays. Random draws happen in a fixed order
("random" starts, then jitter), so a given rng state always gives the same starts.
"""

from __future__ import annotations

import functools

import numpy as np

from mrcov_env.maps import load_map
from mrcov_env.scenario import (
    MAX_MAP_SIDE,
    Scenario,
    blocked_cells,
    in_walls,
    inside_obstacles,
    layout_positions,
)

__all__ = ["free_cell_count", "map_walls", "obstacle_mask", "start_poses"]

_RANDOM_START_ROUNDS = 10_000  # rejection-sampling rounds before "random" starts give up


def start_poses(
    scenario: Scenario, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Start positions ``(N, 2)`` and headings ``(N,)``, both fresh float64 arrays.

    Deterministic for a given ``rng`` state. ``rng`` is drawn from only for the "random"
    layout and for ``start_jitter > 0`` (it may be None otherwise). Jitter moves each start
    uniformly within ±start_jitter per axis, clamped to the map; a jittered start that lands
    strictly inside an obstacle or in a map wall keeps its unjittered position.
    """
    s = scenario
    n, w, h = s.n_robots, s.width, s.height
    sp = s.start_positions
    needs_rng = sp == "random" or s.start_jitter > 0
    if needs_rng and not isinstance(rng, np.random.Generator):
        raise TypeError(
            "start_poses needs a numpy.random.Generator when start_positions is "
            f"'random' or start_jitter > 0; got {type(rng).__name__}"
        )
    if sp == "random":
        pos = _random_positions(s, rng)
    elif isinstance(sp, str):
        pos = layout_positions(sp, n, w, h)
    else:
        pos = np.array(sp, dtype=np.float64).reshape(n, 2)

    if s.start_jitter > 0:
        j = s.start_jitter
        moved = pos + rng.uniform(-j, j, size=(n, 2))
        np.clip(moved[:, 0], 0.0, float(w), out=moved[:, 0])
        np.clip(moved[:, 1], 0.0, float(h), out=moved[:, 1])
        blocked = _not_free(moved, s)
        moved[blocked] = pos[blocked]
        pos = moved

    if isinstance(s.start_headings, tuple):
        headings = np.array(s.start_headings, dtype=np.float64)
    else:
        headings = np.full(n, s.start_headings, dtype=np.float64)
    return pos, headings


def _random_positions(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    high = np.array([scenario.width, scenario.height], dtype=np.float64)
    found: list[np.ndarray] = []
    missing = scenario.n_robots
    for _ in range(_RANDOM_START_ROUNDS):
        cand = rng.uniform(0.0, 1.0, size=(missing, 2)) * high
        ok = cand[~_not_free(cand, scenario)]
        found.append(ok)
        missing -= len(ok)
        if missing == 0:
            return np.concatenate(found)
    raise RuntimeError(
        f"Scenario.start_positions = 'random': no free start found for {missing} robot(s) "
        f"after {_RANDOM_START_ROUNDS} rounds; the obstacles leave almost no free space"
    )


def _not_free(pos: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Points strictly inside a circular obstacle or in a cell the map file blocks."""
    blocked = inside_obstacles(pos, scenario.obstacles)
    walls = map_walls(scenario)
    return blocked if walls is None else blocked | in_walls(pos, walls)


def map_walls(scenario: Scenario) -> np.ndarray | None:
    """The map file's blocked cells, read-only bool ``(width, height)``, or None without one."""
    return None if scenario.map_file is None else load_map(scenario.map_file, MAX_MAP_SIDE)


def obstacle_mask(scenario: Scenario) -> np.ndarray:
    """Read-only bool ``(width, height)`` array ``[ix, iy]``: True where a cell is blocked.

    Shared between worlds, hence read-only: cached per (width, height, obstacles), or the map
    file's own cached grid when there are no circular obstacles (a fresh array with both).
    """
    walls = map_walls(scenario)
    if walls is None:
        return _obstacle_mask(scenario.width, scenario.height, scenario.obstacles)
    if not scenario.obstacles:
        return walls
    mask = blocked_cells(scenario.width, scenario.height, scenario.obstacles, walls)
    mask.flags.writeable = False
    return mask


def free_cell_count(scenario: Scenario) -> int:
    """Number of cells not blocked by obstacles or walls: the coverage denominator."""
    if not scenario.obstacles and scenario.map_file is None:
        return scenario.width * scenario.height
    return scenario.width * scenario.height - int(np.count_nonzero(obstacle_mask(scenario)))


@functools.lru_cache(maxsize=16)
def _obstacle_mask(
    width: int, height: int, obstacles: tuple[tuple[float, float, float], ...]
) -> np.ndarray:
    mask = blocked_cells(width, height, obstacles)
    mask.flags.writeable = False
    return mask
