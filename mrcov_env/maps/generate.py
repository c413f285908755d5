"""Floor plans drawn per episode (``Scenario.map_generator``): pure functions of a seed.

``generate(kind, width, height, params, rng)`` returns the free cells of one map, a fresh bool
array ``(width, height)`` indexed ``[ix, iy]`` (1 m cells, True = free), drawn from ``rng`` alone:
the same generator state gives the same map in every process. The world
(``mrcov_env.core.generation.episode_map``) then clears the robots' starts, joins them to the
largest free region and fills every free cell it cannot reach (4-connected: a robot, a point,
cannot pass between two blocked cells that share only a corner, ``core/walls.py``), so the map a
world uses has every free cell reachable from the starts.

The three kinds and their parameters (``params`` keys; the ``Scenario`` fields are
``map_<key>``; :data:`DEFAULTS` holds each kind's defaults, :data:`RANGES` the accepted values):

* ``"rooms"``, an office floor: a 1 m outer wall, a main corridor ``corridor_width`` wide along
  ``y = height / 2`` (the start line of the "line" layout) and vertical corridors about every
  ``3 room_size + corridor_width`` metres; each block between corridors is cut into rooms by
  binary space partitioning (a block side longer than ``1.4 room_size`` is split at 35-65 % of
  its length, rooms are at least ``room_size / 2`` across), 1 m walls, one door ``door_width``
  wide in every partition wall (so a block's rooms are connected), and doors to the corridors:
  each room on a corridor gets one with probability 1/2, every block at least one.
* ``"cave"``: a cellular automaton (the usual cave rule: a cell is rock when at least 5 of the
  9 cells of its 3 x 3 neighbourhood are, the map's outside counting as rock; 5 rounds) on cells
  of ``feature_size`` metres, each initially rock with probability ``density``; upsampled to
  1 m and smoothed by a majority vote over ``feature_size`` metres; plus a main gallery along
  ``y = height / 2``, from 8 % to 92 % of the width, whose centre (within ``height / 16`` of the
  middle) and half-width (``feature_size`` to ``2 feature_size``) each move by a metre with
  probability 0.3 per metre along it. ``density`` 0.48 leaves about half the map free, most of it
  in one region (the automaton's classic fill is 0.45: more open caves).
* ``"field"``: open ground with scattered obstacles, discs, axis-aligned rectangles and
  ellipses of radius (half-side) ``feature_size x U(0.5, 1.5)`` at uniform centres, drawn until
  ``density`` of the map is covered (or after ``4 + 8 x target / feature_size^2`` shapes).

Only integer arithmetic and IEEE's exactly rounded operations (+, -, x, /, comparisons) decide a
cell, no transcendental function and no image library, so a seed gives the same map on every
machine with the same numpy (numpy does not promise that a ``Generator`` method's stream never
changes between versions; the methods used are ``random``, ``integers`` and ``uniform``).

Seeds (:data:`TRAIN_SEEDS`, :data:`HELD_OUT_SEEDS`, :func:`is_held_out`): training draws env
seeds from ``[0, 2**31)``; evaluation on maps no training run has seen uses the held-out seeds
``[2**31, 2**31 + 10000)`` (``docs/scenarios.md``, "Generated maps").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "DEFAULTS",
    "GENERATORS",
    "HELD_OUT_SEEDS",
    "PARAMETERS",
    "RANGES",
    "TRAIN_SEEDS",
    "generate",
    "is_held_out",
    "params_for",
]

GENERATORS = ("rooms", "cave", "field")

# What each kind reads, and its defaults. A Scenario field map_<key> = None takes the kind's.
PARAMETERS: dict[str, tuple[str, ...]] = {
    "rooms": ("room_size", "corridor_width", "door_width"),
    "cave": ("density", "feature_size"),
    "field": ("density", "feature_size"),
}
DEFAULTS: dict[str, dict[str, float]] = {
    "rooms": {"room_size": 24.0, "corridor_width": 6.0, "door_width": 3.0},
    "cave": {"density": 0.48, "feature_size": 3.0},
    "field": {"density": 0.12, "feature_size": 6.0},
}
# (lo, hi, what): a parameter's accepted values, lo <= v <= hi (the Scenario fields' ranges)
RANGES: dict[str, tuple[float, float, str]] = {
    "room_size": (4.0, 1000.0, "a length in [4, 1000] metres"),
    "corridor_width": (1.0, 100.0, "a length in [1, 100] metres"),
    "door_width": (1.0, 100.0, "a length in [1, 100] metres"),
    "density": (0.0, 0.8, "a fraction in [0, 0.8]"),
    "feature_size": (1.0, 200.0, "a length in [1, 200] metres"),
}

# Env seeds: training's and the held-out evaluation seeds no training run draws.
TRAIN_SEEDS = range(0, 2**31)
HELD_OUT_SEEDS = range(2**31, 2**31 + 10_000)


def is_held_out(seed: Any) -> bool:
    """Whether ``seed`` is one of the held-out evaluation seeds (:data:`HELD_OUT_SEEDS`)."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    return int(seed) in HELD_OUT_SEEDS


def params_for(kind: str, params: Mapping[str, Any] | None = None) -> dict[str, float]:
    """``kind``'s parameters: its defaults, updated by ``params`` (keys of :data:`PARAMETERS`
    that ``kind`` does not read are ignored, None values take the default), each checked."""
    _check_kind(kind)
    out = dict(DEFAULTS[kind])
    for key, value in (params or {}).items():
        if key not in RANGES:
            raise ValueError(
                f"map generator parameter {key!r} is unknown: expected one of {tuple(RANGES)}"
            )
        if value is None or key not in out:
            continue
        lo, hi, what = RANGES[key]
        if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)
        ):
            raise TypeError(f"map generator parameter {key} must be a number, got {value!r}")
        if not (math.isfinite(value) and lo <= value <= hi):
            raise ValueError(
                f"map generator parameter {key} = {value!r} is invalid: expected {what}"
            )
        out[key] = float(value)
    return out


def generate(
    kind: str,
    width: int,
    height: int,
    params: Mapping[str, Any] | None,
    rng: np.random.Generator,
) -> np.ndarray:
    """A fresh bool ``(width, height)`` array ``[ix, iy]``, True where the drawn map is free.

    ``params``: see :func:`params_for`; ``rng`` is the only source of randomness. The map is raw:
    it may hold free pockets no start reaches (``core.generation.episode_map`` fills them)."""
    p = params_for(kind, params)
    for name, side in (("width", width), ("height", height)):
        if isinstance(side, (bool, np.bool_)) or not isinstance(side, (int, np.integer)):
            raise TypeError(f"{name} must be an int, got {type(side).__name__}")
        if side < 1:
            raise ValueError(f"{name} = {side} is invalid: expected an integer >= 1")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    free = _KINDS[kind](int(width), int(height), p, rng)
    assert free.shape == (width, height) and free.dtype == np.bool_
    return free


def _check_kind(kind: Any) -> None:
    if kind in GENERATORS:
        return
    import difflib

    close = difflib.get_close_matches(str(kind)[:40], GENERATORS, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(
        f"map generator {str(kind)[:60]!r} is unknown{hint}: expected one of "
        f"{', '.join(map(repr, GENERATORS))}"
    )


# ---------------------------------------------------------------------- rooms


def _rooms(w: int, h: int, p: dict[str, float], rng: np.random.Generator) -> np.ndarray:
    free = np.ones((w, h), bool)
    if w < 3 or h < 3:
        return free
    size = p["room_size"]
    corridor = max(1, round(p["corridor_width"]))
    door = max(1, round(p["door_width"]))
    free[[0, -1], :] = False
    free[:, [0, -1]] = False
    # The main corridor, rows c0 .. c0 + corridor - 1, centred on y = h / 2; its walls at c0 - 1
    # and c0 + corridor belong to the blocks beside it.
    c0 = min(max(1, math.floor(h / 2 - corridor / 2)), max(1, h - 1 - corridor))
    rows = [(1, c0 - 1), (c0 + corridor + 1, h - 1)]  # the blocks' interiors [y0, y1)
    # Vertical corridors, evenly spaced with a jitter of up to a quarter of a room.
    n_vertical = max(0, round((w - 2) / (3 * size + corridor)) - 1)
    jitter = int(size // 4)
    columns, x = [], 1
    for j in range(n_vertical):
        a = round(1 + (j + 1) * (w - 2) / (n_vertical + 1) - corridor / 2)
        a += int(rng.integers(-jitter, jitter + 1))
        a = min(max(a, x + 1), w - 1 - corridor)
        columns.append((x, a - 1))  # the block's interior ends before the wall at a - 1
        x = a + corridor + 1
    columns.append((x, w - 1))
    min_room = max(3, math.ceil(size / 2))
    for x0, x1 in columns:
        for y0, y1 in rows:
            if x1 - x0 < 3 or y1 - y0 < 3:
                continue  # too small to hold a room: part of the corridors
            _block(free, rng, (x0, x1, y0, y1), size, min_room, door, (w, h))
    return free


def _block(free, rng, box, size, min_room, door, shape) -> None:
    """Walls round the block ``box`` = interior [x0, x1) x [y0, y1), its rooms and their doors."""
    x0, x1, y0, y1 = box
    w, h = shape
    free[x0 - 1, y0 - 1 : y1 + 1] = False
    free[x1, y0 - 1 : y1 + 1] = False
    free[x0 - 1 : x1 + 1, y0 - 1] = False
    free[x0 - 1 : x1 + 1, y1] = False
    rooms: list[tuple[int, int, int, int]] = []
    splits: list[tuple[int, int, int, int]] = []  # (axis, at, lo, hi): a wall line [lo, hi)
    stack = [box]
    while stack:
        a0, a1, b0, b1 = stack.pop()
        rw, rh = a1 - a0, b1 - b0
        axis = 0 if rw > rh else 1 if rh > rw else int(rng.integers(2))
        side = rw if axis == 0 else rh
        lo = max(min_room, math.floor(0.35 * side))
        hi = side - 1 - lo
        if side <= 1.4 * size or lo > hi:
            rooms.append((a0, a1, b0, b1))
            continue
        cut = (a0 if axis == 0 else b0) + int(rng.integers(lo, hi + 1))
        if axis == 0:
            free[cut, b0:b1] = False
            splits.append((0, cut, b0, b1))
            stack += [(a0, cut, b0, b1), (cut + 1, a1, b0, b1)]
        else:
            free[a0:a1, cut] = False
            splits.append((1, cut, a0, a1))
            stack += [(a0, a1, b0, cut), (a0, a1, cut + 1, b1)]
    for axis, at, lo, hi in splits:  # after every wall: a door opens onto room on both sides
        _door(free, rng, axis, at, lo, hi, door, at - 1, at + 1)
    # Doors to the corridors: sides of a room on the block's wall with a corridor beyond it.
    candidates = []
    for a0, a1, b0, b1 in rooms:
        for touches, axis, at, lo, hi, inside, outside in (
            (a0 == x0, 0, x0 - 1, b0, b1, x0, x0 - 2),
            (a1 == x1, 0, x1, b0, b1, x1 - 1, x1 + 1),
            (b0 == y0, 1, y0 - 1, a0, a1, y0, y0 - 2),
            (b1 == y1, 1, y1, a0, a1, y1 - 1, y1 + 1),
        ):
            if touches and 0 <= outside < (w if axis == 0 else h):
                candidates.append((axis, at, lo, hi, inside, outside))
    opened = False
    for c in candidates:
        if rng.random() < 0.5:
            opened |= _door(free, rng, *c[:4], door, c[4], c[5])
    if not opened and candidates:
        c = candidates[int(rng.integers(len(candidates)))]
        _door(free, rng, *c[:4], door, c[4], c[5])


def _door(free, rng, axis, at, lo, hi, width, before, after) -> bool:
    """Open ``width`` cells of the wall line ``at`` (x = at for axis 0, y = at for axis 1),
    somewhere in [lo, hi), where the cells on both sides (``before``, ``after``) are free; False
    if there is no such place."""
    line = (
        free[before, lo:hi] & free[after, lo:hi]
        if axis == 0
        else (free[lo:hi, before] & free[lo:hi, after])
    )
    width = min(width, hi - lo)
    if width < 1:
        return False
    # the starts s whose cells s .. s + width - 1 all have room on both sides
    run = np.convolve(line.astype(np.int64), np.ones(width, np.int64), mode="valid")
    starts = np.flatnonzero(run == width)
    if len(starts) == 0:
        return False
    s = lo + int(starts[int(rng.integers(len(starts)))])
    if axis == 0:
        free[at, s : s + width] = True
    else:
        free[s : s + width, at] = True
    return True


# ---------------------------------------------------------------------- cave


def _cave(w: int, h: int, p: dict[str, float], rng: np.random.Generator) -> np.ndarray:
    from scipy import ndimage

    cell = max(1, round(p["feature_size"]))
    nx, ny = -(-w // cell), -(-h // cell)
    rock = rng.random((nx, ny)) < p["density"]
    kernel = np.ones((3, 3), np.int64)
    for _ in range(5):
        neighbours = ndimage.convolve(rock.astype(np.int64), kernel, mode="constant", cval=1)
        rock = neighbours >= 5
    fine = np.repeat(np.repeat(rock, cell, axis=0), cell, axis=1)[:w, :h]
    if cell > 1:  # round the automaton's square corners: a majority over cell x cell metres
        r = cell // 2
        fine = 2 * _box_sums(fine, r) > (2 * r + 1) ** 2
    free = ~fine
    # The main gallery: its centre wanders within h / 16 of the middle, its half-width between
    # cell and 2 cell metres, by a metre at a time.
    x_lo, x_hi = math.floor(0.08 * w), math.ceil(0.92 * w)
    n = max(0, x_hi - x_lo)
    draws = rng.random((2, n))  # each metre: down / up (or narrower / wider) 15 % of the time each
    centre_steps = (draws[0] >= 0.85).astype(np.int64) - (draws[0] < 0.15)
    width_steps = (draws[1] >= 0.85).astype(np.int64) - (draws[1] < 0.15)
    reach = max(1, h // 16)
    low, high = cell, 2 * cell
    y, half = 0, (low + high) // 2
    yy = np.arange(h)
    mid = h // 2
    for j in range(n):
        y = min(max(y + int(centre_steps[j]), -reach), reach)
        half = min(max(half + int(width_steps[j]), low), high)
        free[x_lo + j] |= np.abs(yy - (mid + y)) <= half
    return free


def _box_sums(a: np.ndarray, r: int) -> np.ndarray:
    """Per cell, the count of True cells of ``a`` in the (2r + 1)^2 box round it, the edges
    repeated beyond the map (summed-area table: the cost does not grow with r)."""
    w, h = a.shape
    padded = np.pad(a.astype(np.int64), r, mode="edge")
    table = np.zeros((w + 2 * r + 1, h + 2 * r + 1), np.int64)
    np.cumsum(np.cumsum(padded, axis=0), axis=1, out=table[1:, 1:])
    k = 2 * r + 1
    return table[k:, k:] - table[:-k, k:] - table[k:, :-k] + table[:-k, :-k]


# ---------------------------------------------------------------------- field


def _field(w: int, h: int, p: dict[str, float], rng: np.random.Generator) -> np.ndarray:
    blocked = np.zeros((w, h), bool)
    size, target = p["feature_size"], p["density"] * w * h
    covered = 0
    for _ in range(4 + math.ceil(8 * target / (size * size))):
        if covered >= target:
            break
        shape = int(rng.integers(3))  # 0 disc, 1 rectangle, 2 ellipse
        cx, cy = rng.uniform(0.0, w), rng.uniform(0.0, h)
        a, b = size * rng.uniform(0.5, 1.5, size=2)
        if shape == 0:
            b = a
        ix0, ix1 = max(0, math.floor(cx - a)), min(w, math.ceil(cx + a) + 1)
        iy0, iy1 = max(0, math.floor(cy - b)), min(h, math.ceil(cy + b) + 1)
        if ix0 >= ix1 or iy0 >= iy1:
            continue
        dx = (np.arange(ix0, ix1) + 0.5 - cx)[:, None]
        dy = (np.arange(iy0, iy1) + 0.5 - cy)[None, :]
        if shape == 1:
            inside = (np.abs(dx) <= a) & (np.abs(dy) <= b)
        else:
            inside = (dx / a) ** 2 + (dy / b) ** 2 <= 1.0
        part = blocked[ix0:ix1, iy0:iy1]
        covered += int(np.count_nonzero(inside & ~part))
        part |= inside
    return ~blocked


_KINDS = {"rooms": _rooms, "cave": _cave, "field": _field}


# ---------------------------------------------------------------------- the docs' figure


def draw(folder: str | None = None, seeds: range = HELD_OUT_SEEDS[:4]) -> list[str]:
    """Write ``generated-KIND.png`` into ``folder`` (default ``docs/maps``): the maps of
    ``seeds`` (env seeds; the map seed is their generator's first 63-bit draw, as at a reset) of
    each kind at its preset's size, side by side; white: the largest 4-connected free region,
    grey: free pockets the world fills, black: blocked.
    ``python -c "from mrcov_env.maps.generate import draw; draw()"``."""
    from pathlib import Path

    import cv2
    from scipy import ndimage

    out = Path(folder) if folder else Path(__file__).resolve().parents[2] / "docs" / "maps"
    out.mkdir(parents=True, exist_ok=True)
    sizes = {"rooms": (240, 160), "cave": (240, 240), "field": (300, 300)}  # the presets'
    written = []
    for kind, (w, h) in sizes.items():
        tiles = []
        for seed in seeds:
            map_seed = int(np.random.default_rng(seed).integers(0, 2**63))
            free = generate(kind, w, h, None, np.random.default_rng(map_seed))
            labels, count = ndimage.label(free)
            sizes_ = np.bincount(labels.ravel())
            sizes_[0] = 0
            main = labels == int(np.argmax(sizes_)) if count else free
            tile = np.where(main, 255, np.where(free, 150, 0)).astype(np.uint8).T[::-1]
            tiles += [np.kron(tile, np.ones((2, 2), np.uint8)), np.full((2 * h, 8), 255, np.uint8)]
        path = out / f"generated-{kind}.png"
        cv2.imwrite(str(path), np.concatenate(tiles[:-1], axis=1))
        written.append(str(path))
    return written

