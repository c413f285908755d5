"""What the world makes of a Scenario: start poses drawn from an rng, the obstacle mask, and a
generated map per episode.

The mask is the map file's blocked cells (if any) plus the cells the circular obstacles cover; no
start is placed in either. With ``map_generator`` the map is drawn at each episode's begin
(:func:`episode_map`) and its blocked cells take the map file's place: the world passes them to
:func:`start_poses` (``walls``) and its free cells to ``mines.place_mines``.

The scenario is a schema; this module turns it into arrays. Random draws happen in a fixed order
(the map's seed, "random" starts, then jitter), so a given rng state always gives the same map and
starts.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from mrcov_env.maps import load_map
from mrcov_env.maps.generate import generate
from mrcov_env.scenario import (
    MAX_MAP_SIDE,
    Scenario,
    blocked_cells,
    cell_of,
    in_walls,
    inside_obstacles,
    layout_positions,
)

__all__ = [
    "EpisodeMap",
    "MapGenerationError",
    "episode_map",
    "free_cell_count",
    "generator_params",
    "map_walls",
    "obstacle_mask",
    "start_poses",
]

_RANDOM_START_ROUNDS = 10_000  # rejection-sampling rounds before "random" starts give up


def start_poses(
    scenario: Scenario,
    rng: np.random.Generator | None = None,
    walls: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Start positions ``(N, 2)`` and headings ``(N,)``, both fresh float64 arrays.

    Deterministic for a given ``rng`` state. ``rng`` is drawn from only for the "random"
    layout and for ``start_jitter > 0`` (it may be None otherwise). Jitter moves each start
    uniformly within ±start_jitter per axis, clamped to the map; a jittered start that lands
    strictly inside an obstacle or in a map wall keeps its unjittered position. ``walls``: the
    blocked cells of this episode's generated map (None: the map file's, if any).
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
    if walls is None:
        walls = map_walls(s)
    if sp == "random":
        pos = _random_positions(s, rng, walls)
    elif isinstance(sp, str):
        pos = layout_positions(sp, n, w, h)
    else:
        pos = np.array(sp, dtype=np.float64).reshape(n, 2)

    if s.start_jitter > 0:
        j = s.start_jitter
        moved = pos + rng.uniform(-j, j, size=(n, 2))
        np.clip(moved[:, 0], 0.0, float(w), out=moved[:, 0])
        np.clip(moved[:, 1], 0.0, float(h), out=moved[:, 1])
        blocked = _not_free(moved, s, walls)
        moved[blocked] = pos[blocked]
        pos = moved

    if isinstance(s.start_headings, tuple):
        headings = np.array(s.start_headings, dtype=np.float64)
    else:
        headings = np.full(n, s.start_headings, dtype=np.float64)
    return pos, headings


def _random_positions(
    scenario: Scenario, rng: np.random.Generator, walls: np.ndarray | None
) -> np.ndarray:
    high = np.array([scenario.width, scenario.height], dtype=np.float64)
    found: list[np.ndarray] = []
    missing = scenario.n_robots
    for _ in range(_RANDOM_START_ROUNDS):
        cand = rng.uniform(0.0, 1.0, size=(missing, 2)) * high
        ok = cand[~_not_free(cand, scenario, walls)]
        found.append(ok)
        missing -= len(ok)
        if missing == 0:
            return np.concatenate(found)
    raise RuntimeError(
        f"Scenario.start_positions = 'random': no free start found for {missing} robot(s) "
        f"after {_RANDOM_START_ROUNDS} rounds; the obstacles leave almost no free space"
    )


def _not_free(pos: np.ndarray, scenario: Scenario, walls: np.ndarray | None) -> np.ndarray:
    """Points strictly inside a circular obstacle or in a cell ``walls`` blocks."""
    blocked = inside_obstacles(pos, scenario.obstacles)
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


# ---------------------------------------------------------------------- generated maps

_START_CLEARANCE = 2.0  # metres of free ground kept round each fixed start on a generated map
_CORRIDOR_HALF = 1  # a corridor carved to join a start to the map is 2 * this + 1 cells wide


class MapGenerationError(ValueError):
    """A generated map with no room for the robots or the mines: one line naming the seeds."""


class EpisodeMap(NamedTuple):
    """One episode's generated map (:func:`episode_map`)."""

    free: np.ndarray  # bool (width, height): the free cells, every one 4-connected to the starts
    walls: np.ndarray  # bool (width, height): the map's blocked cells (circular obstacles apart)
    seed: int  # map seed: generate(kind, width, height, generator_params(s), default_rng(seed))


def generator_params(scenario: Scenario) -> dict[str, float | None]:
    """The ``map_*`` fields as :func:`mrcov_env.maps.generate.generate`'s ``params`` (None: the
    kind's default)."""
    s = scenario
    return {
        "room_size": s.map_room_size,
        "corridor_width": s.map_corridor_width,
        "door_width": s.map_door_width,
        "density": s.map_density,
        "feature_size": s.map_feature_size,
    }


def episode_map(scenario: Scenario, rng: np.random.Generator) -> EpisodeMap:
    """The map of the episode that starts from ``rng``'s state (``Scenario.map_generator``).

    One draw from ``rng``, a 63-bit map seed, seeds the generator's own stream (so the amount of
    randomness a generator uses never shifts the starts and mines drawn after it). The raw map
    (:mod:`mrcov_env.maps.generate`) then gets, in order: free ground within
    ``_START_CLEARANCE`` = 2 m of each fixed start (every layout but "random", and explicit
    points) and its cell; for a start outside the largest free region, a 3-cell corridor straight
    to that region's nearest cell; then the region that holds the starts (with "random" starts:
    the largest) is kept and every other free cell is filled. Regions are 4-connected, the
    circular obstacles' cells blocked.

    Raises :class:`MapGenerationError` (a ``ValueError``, one line, naming the map seed and the
    seed of the env's generator) when the map has no free cell for "random" starts, when the
    circular obstacles cut the starts apart, or when it has fewer free cells than ``n_mines``.
    """
    from scipy import ndimage

    s = scenario
    w, h = s.width, s.height
    seed = int(rng.integers(0, 2**63))
    raw = generate(s.map_generator, w, h, generator_params(s), np.random.default_rng(seed))
    circles = _obstacle_mask(w, h, s.obstacles)
    fixed = _fixed_starts(s)
    if fixed is not None:
        cells = cell_of(fixed, (w, h))
        _clear_starts(raw, fixed, cells)
    labels, count = ndimage.label(raw & ~circles)
    sizes = np.bincount(labels.ravel(), minlength=count + 1)
    sizes[0] = 0
    if fixed is None:
        if count == 0:
            raise _no_room(s, seed, rng, "no free cell for the robots' random starts")
        keep = int(np.argmax(sizes))
    else:
        ids = labels[cells[:, 0], cells[:, 1]]
        main = int(np.argmax(sizes))
        if (ids != main).any():  # join each start outside the largest region to it
            nearest = ndimage.distance_transform_edt(
                labels != main, return_distances=False, return_indices=True
            )
            for i in np.flatnonzero(ids != main):
                ix, iy = cells[i]
                _carve(raw, (ix, iy), (int(nearest[0, ix, iy]), int(nearest[1, ix, iy])))
            labels, count = ndimage.label(raw & ~circles)
            ids = labels[cells[:, 0], cells[:, 1]]
        if (ids != ids[0]).any() or ids[0] == 0:
            raise _no_room(s, seed, rng, "the circular obstacles cut the robots' starts apart")
        keep = int(ids[0])
    free = labels == keep
    n_free = int(np.count_nonzero(free))
    if n_free < s.n_mines:
        raise _no_room(
            s, seed, rng, f"{n_free} free cells reachable from the starts, fewer than n_mines = "
            f"{s.n_mines}",
        )  # fmt: skip
    walls = ~free
    walls &= ~circles
    return EpisodeMap(free, walls, seed)


def _fixed_starts(s: Scenario) -> np.ndarray | None:
    """The starts before jitter, (N, 2), or None for the "random" layout."""
    sp = s.start_positions
    if sp == "random":
        return None
    if isinstance(sp, str):
        return layout_positions(sp, s.n_robots, s.width, s.height)
    return np.array(sp, dtype=np.float64).reshape(s.n_robots, 2)


def _clear_starts(raw: np.ndarray, starts: np.ndarray, cells: np.ndarray) -> None:
    """Free every cell whose centre is within ``_START_CLEARANCE`` of a start, and its own."""
    w, h = raw.shape
    r = _START_CLEARANCE
    for (x, y), (cx, cy) in zip(starts, cells, strict=True):
        ix0, ix1 = max(0, math.floor(x - r - 0.5)), min(w, math.ceil(x + r + 0.5))
        iy0, iy1 = max(0, math.floor(y - r - 0.5)), min(h, math.ceil(y + r + 0.5))
        dx = np.arange(ix0, ix1, dtype=np.float64)[:, None] + 0.5 - x
        dy = np.arange(iy0, iy1, dtype=np.float64)[None, :] + 0.5 - y
        raw[ix0:ix1, iy0:iy1] |= dx * dx + dy * dy <= r * r
        raw[cx, cy] = True


def _carve(raw: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> None:
    """Free a corridor ``2 _CORRIDOR_HALF + 1`` cells wide along the segment between the centres
    of cells ``a`` and ``b``."""
    w, h = raw.shape
    steps = 2 * max(abs(b[0] - a[0]), abs(b[1] - a[1])) + 1
    xs = np.floor(np.linspace(a[0], b[0], steps) + 0.5).astype(np.int64)
    ys = np.floor(np.linspace(a[1], b[1], steps) + 0.5).astype(np.int64)
    k = _CORRIDOR_HALF
    for x, y in zip(xs, ys, strict=True):
        raw[max(0, x - k) : min(w, x + k + 1), max(0, y - k) : min(h, y + k + 1)] = True


def _no_room(s: Scenario, seed: int, rng: np.random.Generator, what: str) -> MapGenerationError:
    seq = getattr(rng.bit_generator, "seed_seq", None)
    entropy = getattr(seq, "entropy", None)
    origin = (
        f", drawn at a reset of the env generator seeded with {entropy}"
        if isinstance(entropy, int) and not getattr(seq, "spawn_key", ())
        else ""
    )
    return MapGenerationError(
        f"Scenario.map_generator = {s.map_generator!r} drew a {s.width} x {s.height} map with "
        f"{what} (map seed {seed}{origin}): expected a lower map_density, a larger map, fewer "
        "n_mines or other starts"
    )
