"""What the world makes of a Scenario: start poses drawn from an rng and the obstacle mask.

The scenario is a schema; this module turns it into arrays. Random draws happen in a fixed order
("random" starts, then jitter), so a given rng state always gives the same starts.
"""

from __future__ import annotations

import functools

import numpy as np

from mrcov_env.scenario import Scenario, blocked_cells, inside_obstacles, layout_positions

__all__ = ["free_cell_count", "obstacle_mask", "start_poses"]

_RANDOM_START_ROUNDS = 10_000  # rejection-sampling rounds before "random" starts give up


def start_poses(
    scenario: Scenario, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Start positions ``(N, 2)`` and headings ``(N,)``, both fresh float64 arrays.

    Deterministic for a given ``rng`` state. ``rng`` is drawn from only for the "random"
    layout and for ``start_jitter > 0`` (it may be None otherwise). Jitter moves each start
    uniformly within ±start_jitter per axis, clamped to the map; a jittered start that lands
    strictly inside an obstacle keeps its unjittered position.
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
        blocked = inside_obstacles(moved, s.obstacles)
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
        ok = cand[~inside_obstacles(cand, scenario.obstacles)]
        found.append(ok)
        missing -= len(ok)
        if missing == 0:
            return np.concatenate(found)
    raise RuntimeError(
        f"Scenario.start_positions = 'random': no free start found for {missing} robot(s) "
        f"after {_RANDOM_START_ROUNDS} rounds; the obstacles leave almost no free space"
    )


def obstacle_mask(scenario: Scenario) -> np.ndarray:
    """Read-only bool ``(width, height)`` array ``[ix, iy]``: True where a cell is blocked.

    Cached per (width, height, obstacles) and shared between worlds, hence read-only.
    """
    return _obstacle_mask(scenario.width, scenario.height, scenario.obstacles)


def free_cell_count(scenario: Scenario) -> int:
    """Number of cells not blocked by obstacles: the coverage denominator."""
    if not scenario.obstacles:
        return scenario.width * scenario.height
    return scenario.width * scenario.height - int(np.count_nonzero(obstacle_mask(scenario)))


@functools.lru_cache(maxsize=16)
def _obstacle_mask(
    width: int, height: int, obstacles: tuple[tuple[float, float, float], ...]
) -> np.ndarray:
    mask = blocked_cells(width, height, obstacles)
    mask.flags.writeable = False
    return mask
