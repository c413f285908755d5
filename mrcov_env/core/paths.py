"""Shortest free paths from a robot to the frontier: the ``frontier_path`` observation key.

The ``frontier`` key points along straight lines, through walls: on a floor plan the nearest
frontier cell is often behind one, and a policy that follows the key walks into it (BENCHMARKS.md
§5.6). This key has the same two targets -- the nearest frontier cell of the robot's own
(Euclidean) Voronoi cell, and the nearest frontier cell at all -- nearest *along free paths*,
and gives the direction of the path's first straight leg and the path's length: what a
geodesic teacher's labels depend on.

**Paths.** Dijkstra from the robot's cell over the 8-connected free cells of the obstacle plane
(steps 1 and sqrt 2; a diagonal step only where both cells beside it are free), stopped once both
targets are settled (a robot whose own cell holds no free frontier cell looks for the second
only). The first leg ends at the farthest cell of the path, counted from the robot, up to which
every path cell's centre is in the robot's line of sight (``line_of_sight.sees``): where a robot
that follows the path heads (the geodesic controllers' waypoint, docs/controllers.md §4a). The
length is the leg's plus the rest of the grid path. ``core.reference.grid_distances`` computes the
distances from their definition; tests/test_frontier_paths.py compares them on random maps.

**Cost.** A search settles the cells nearer than its targets, so it is cheap where the frontier
is near and up to the reachable map where it is not. A map without blocked cells needs no search:
the straight line is the shortest path, and the env gives the ``frontier`` key's values there
(``mrcov_env.observations``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrcov_env.core.kernels import _nearest
from mrcov_env.core.line_of_sight import MEMO, cell_index, sees

SQRT2 = math.sqrt(2.0)
OWN, ANY = 0, 1  # the two targets' rows


@njit(cache=True, nogil=True, inline="always")
def _push(keys, cells, n, key, cell):
    """Binary min-heap push; returns the new size."""
    j = n
    while j > 0:
        up = (j - 1) >> 1
        if keys[up] <= key:
            break
        keys[j], cells[j] = keys[up], cells[up]
        j = up
    keys[j], cells[j] = key, cell
    return n + 1


@njit(cache=True, nogil=True, inline="always")
def _pop(keys, cells, n):
    """Binary min-heap pop: ``(key, cell, new size)``."""
    key, cell = keys[0], cells[0]
    n -= 1
    if n > 0:
        lk, lc = keys[n], cells[n]
        j = 0
        while True:
            c = 2 * j + 1
            if c >= n:
                break
            if c + 1 < n and keys[c + 1] < keys[c]:
                c += 1
            if keys[c] >= lk:
                break
            keys[j], cells[j] = keys[c], cells[c]
            j = c
        keys[j], cells[j] = lk, lc
    return key, cell, n


@njit(cache=True, nogil=True)
def search(obstacle, frontier, pad, positions, i, own_left, mark, token, dist, parent, keys,
           cells, targets, lengths):  # fmt: skip
    """Robot i's two targets (module docstring): ``targets[OWN]``, ``targets[ANY]`` padded flat
    cells (``x * H' + y``; -1: none) and ``lengths`` their grid path lengths from the robot's
    cell. ``own_left``: free frontier cells of robot i's Voronoi cell (0: look for ANY only).
    ``mark`` holds ``token`` (reached) or ``token + 1`` (settled) for this search's cells and
    anything lower for the others; ``dist``/``parent`` are read only where it is ``token``-marked;
    ``keys``/``cells`` are the heap (8 entries per cell at most)."""
    hp = obstacle.shape[1]
    width, height = obstacle.shape[0] - 2 * pad, hp - 2 * pad
    reached, settled = token, token + 1
    s = (cell_index(positions[i, 0], width) + pad) * hp + cell_index(positions[i, 1], height) + pad
    dist[s] = 0.0
    parent[s] = -1
    mark[s] = reached
    n = _push(keys, cells, 0, 0.0, s)
    targets[:] = -1
    lengths[:] = np.inf
    while n > 0:
        d, c, n = _pop(keys, cells, n)
        if mark[c] == settled or d > dist[c]:
            continue
        mark[c] = settled
        x = c // hp
        y = c - x * hp
        if frontier[x, y] != 0 and obstacle[x, y] == 0:
            if targets[ANY] < 0:
                targets[ANY], lengths[ANY] = c, d
            if (own_left > 0 and targets[OWN] < 0
                    and _nearest(positions, x - pad + 0.5, y - pad + 0.5) == i):  # fmt: skip
                targets[OWN], lengths[OWN] = c, d
            if targets[OWN] >= 0 or own_left == 0:
                break  # ANY is settled no later than OWN
        for k in range(8):
            dx = 1 if k in (0, 4, 5) else -1 if k in (1, 6, 7) else 0
            dy = 1 if k in (2, 4, 6) else -1 if k in (3, 5, 7) else 0
            if obstacle[x + dx, y + dy] != 0:  # the padding is blocked: no bounds checks
                continue
            step = 1.0
            if dx != 0 and dy != 0:
                if obstacle[x + dx, y] != 0 or obstacle[x, y + dy] != 0:
                    continue  # no corner cutting
                step = SQRT2
            c2 = c + dx * hp + dy
            m = mark[c2]
            v = d + step
            if m == settled or (m == reached and v >= dist[c2]):
                continue
            mark[c2], dist[c2], parent[c2] = reached, v, c
            n = _push(keys, cells, n, v, c2)


@njit(cache=True, nogil=True)
def waypoint(obstacle, pad, parent, target, px, py, path, memo):
    """The padded flat cell the first leg of the path to ``target`` ends at (module docstring):
    the farthest path cell up to which every cell's centre is seen from (px, py); the next path
    cell where the robot sees none but its own (or the target, if the robot is on it)."""
    hp = obstacle.shape[1]
    n = 0
    c = target
    while c >= 0:  # path[n - 1] is the robot's cell, path[0] the target
        path[n] = c
        n += 1
        c = parent[c]
    memo[:] = -1
    best = n - 1
    for j in range(n - 2, -1, -1):
        x = path[j] // hp
        if not sees(obstacle, pad, px, py, x - pad, path[j] - x * hp - pad, memo):
            break
        best = j
    return path[max(best if best < n - 1 else n - 2, 0)]


@njit(cache=True, nogil=True, inline="always")
def _write(target, length, end, dist, hp, pad, px, py, diag, out, o):
    """Four values of the key at ``out[o:o + 4]``: the unit vector of the first leg, the path
    length over ``diag`` (clipped to 1), 1; all 0 without a target."""
    if target < 0:
        out[o : o + 4] = 0.0
        return
    x = end // hp
    dx = x - pad + 0.5 - px
    dy = end - x * hp - pad + 0.5 - py
    leg = math.sqrt(dx * dx + dy * dy)
    total = leg + length - dist[end]
    out[o] = dx / leg if leg > 0 else 0.0
    out[o + 1] = dy / leg if leg > 0 else 0.0
    out[o + 2] = min(total / diag, 1.0)
    out[o + 3] = 1.0


@njit(cache=True, nogil=True)
def frontier_paths(obstacle, frontier, pad, positions, robots, out):
    """The ``frontier_path`` key (float32 rows (8,): OWN's four values, then ANY's, as
    :func:`_write`) of each robot in ``robots`` into ``out[j]``, on the padded ``obstacle`` and
    ``frontier`` planes (map cell (ix, iy) at [ix + pad, iy + pad]; the padding must be blocked)
    with the robots at ``positions`` (N, 2), which also decide the Voronoi cells."""
    wp, hp = obstacle.shape
    width, height = wp - 2 * pad, hp - 2 * pad
    own = np.zeros(positions.shape[0], np.int64)
    total = 0
    for x in range(pad, pad + width):
        for y in range(pad, pad + height):
            if frontier[x, y] != 0 and obstacle[x, y] == 0:
                own[_nearest(positions, x - pad + 0.5, y - pad + 0.5)] += 1
                total += 1
    if total == 0:
        out[:] = 0.0
        return
    size = wp * hp
    mark = np.zeros(size, np.int32)
    dist = np.empty(size)
    parent = np.empty(size, np.int64)
    keys = np.empty(8 * size + 1)
    cells = np.empty(8 * size + 1, np.int64)
    path = np.empty(size, np.int64)
    memo = np.empty((MEMO, 4), np.int64)
    targets = np.empty(2, np.int64)
    lengths = np.empty(2)
    diag = math.hypot(width, height)
    for j in range(robots.shape[0]):
        i = robots[j]
        search(obstacle, frontier, pad, positions, i, own[i], mark, 2 * j + 1, dist, parent, keys,
               cells, targets, lengths)  # fmt: skip
        px, py = positions[i, 0], positions[i, 1]
        for t in range(2):
            end = -1
            if targets[t] >= 0:
                end = waypoint(obstacle, pad, parent, targets[t], px, py, path, memo)
            _write(targets[t], lengths[t], end, dist, hp, pad, px, py, diag, out[j], 4 * t)
