"""Shortest free paths from the robots to the frontier: the ``frontier_path`` observation key.

The ``frontier`` key points along straight lines, through walls: on a floor plan the nearest
frontier cell is often behind one, and a policy that follows the key walks into it (BENCHMARKS.md
§5.6). This key has two targets like it -- the nearest frontier cell of the robot's own cell and
the nearest frontier cell at all -- both nearest *along free paths*, the own cell being the
robot's geodesic Voronoi cell (the free cells no other robot reaches by a shorter path: the
geodesic controllers' partition, docs/controllers.md §4a), and gives the direction of the path's
first straight leg and the path's length: what a geodesic teacher's labels depend on.

**Paths.** Shortest paths over the 8-connected free cells of the obstacle plane (steps 1 and
sqrt 2; a diagonal step only where both cells beside it are free), from each robot's cell (which
may itself be blocked: the robot is there). Per world, each flood settling a cell at most once:

- OWN: one flood from all the robots at once (a cell goes to the robot with the shortest path,
  ties to the lower index), stopped once every robot's nearest own frontier cell is settled;
- ANY: a flood from each robot that has an own target, no farther than that target, where those
  discs hold fewer cells than the map; for the others (idle, usually far from the frontier), or
  for all, one flood from all the free frontier cells at once, stopped once their cells are
  settled.

Every flood keeps Dijkstra's order in a bucket queue of width 1 (all steps are >= 1, so a
bucket's cells are final when it is reached: Dinitz's refinement of Dial's algorithm; three
circular buckets hold every live distance, as steps are < 2). The first leg ends at the farthest
cell of the path, counted from the robot, up to which every path cell's centre is in the robot's
line of sight (``line_of_sight.sees``): where a robot that follows the path heads (the geodesic
controllers' waypoint). The length is the leg's plus the rest of the grid path.
``core.reference.grid_distances`` computes the distances from their definition;
tests/test_frontier_paths.py compares them on random maps.

Memory: a world's floods take at most ``PATH_BYTES`` a padded cell, in work arrays that the env
keeps between steps (:func:`path_scratch`, one row per chunk of worlds that numba's threads run
at once: allocated each call, their pages went back to the system and came back zeroed, up to a
third of the key's time on a 300 x 300 map); ``Scenario``'s memory estimate counts them. A map
without blocked cells needs no search: the straight line is the shortest path, and the env gives
the ``frontier`` key's values there (``mrcov_env.observations``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrcov_env.core.line_of_sight import MEMO, cell_index, sees

SQRT2 = math.sqrt(2.0)
# bytes a padded cell: mark, start flag, distance, label, parent, path, distance along it, and
# the bucket queue's entries (at most 9 a cell: the sources, then one per improvement)
PATH_BYTES = 4 + 1 + 8 + 4 + 4 + 8 + 8 + 9 * (4 + 4)
OWN, ANY = 0, 1  # the two targets' rows


def path_scratch(cells: int, n_robots: int, rows: int = 1) -> tuple[np.ndarray, ...]:
    """The floods' work arrays for padded maps of ``cells`` cells and ``n_robots`` robots, with
    ``rows`` rows (:func:`scratch_row`), one for each chunk of worlds run at the same time: mark,
    start flags, distances, labels, parents, the bucket queue's entries (next, cell), the path and
    its distances."""
    entries = 9 * cells + n_robots  # every entry ever pushed: the sources, then <= 8 a cell
    return (np.zeros((rows, cells), np.int32), np.zeros((rows, cells), np.bool_),
            np.empty((rows, cells)), np.empty((rows, cells), np.int32),
            np.empty((rows, cells), np.int32), np.empty((rows, entries), np.int32),
            np.empty((rows, entries), np.int32), np.empty((rows, cells), np.int64),
            np.empty((rows, cells)))  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def scratch_row(scratch, t):
    """Row ``t`` of :func:`path_scratch`'s arrays: what one call of :func:`frontier_paths`
    takes. (Not the thread's own row by ``numba.get_thread_id``: a cached function that calls it
    crashes the next process that loads it, numba 0.68.)"""
    return (scratch[0][t], scratch[1][t], scratch[2][t], scratch[3][t], scratch[4][t],
            scratch[5][t], scratch[6][t], scratch[7][t], scratch[8][t])  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _push(c, v, head, nxt, node, n_entries):
    """Put cell c (at distance v) into bucket int(v) mod 3 (a linked list of entries through
    ``node``/``nxt``; an entry whose cell was settled or improved since is skipped when popped);
    returns the new entry count."""
    b = int(v) % 3
    node[n_entries] = c
    nxt[n_entries] = head[b]
    head[b] = n_entries
    return n_entries + 1


@njit(cache=True, nogil=True)
def flood(obstacle, starts, is_start, sources, src_label, forward, frontier, total, mark, token,
          dist, label, parent, head, nxt, node, best, targets):  # fmt: skip
    """Dijkstra from the padded flat cells ``sources`` (distance 0, labels ``src_label``; the
    first of a cell's equal sources wins) over the free cells; the flood from the frontier also
    ends in the robots' cells (``is_start``, flat), blocked or not (the robot is there).

    ``forward``: the flood from the robots. A settled free frontier cell (``frontier``, the flat
    plane) of label i that is nearer than ``best[i]`` becomes ``targets[i]``; the flood stops
    once every robot's target is settled or all ``total`` free frontier cells are. Otherwise the
    flood from the frontier; it stops once every cell of ``starts`` is settled. ``mark`` holds
    ``token`` (reached) or ``token + 1`` (settled) for this flood's cells; ``dist``, ``label``
    and ``parent`` are valid where it does."""
    hp = obstacle.shape[1]
    ob = obstacle.reshape(-1)
    # the 8 neighbours as flat offsets: 4 axis steps, then 4 diagonals with their two side cells
    step_x = np.array([1, -1, 0, 0, 1, 1, -1, -1]) * hp
    step_y = np.array([0, 0, 1, -1, 1, -1, 1, -1])
    reached, settled = token, token + 1
    head[:] = -1
    n_entries = 0
    for j in range(sources.shape[0]):
        c = sources[j]
        if mark[c] == reached:
            continue
        mark[c], dist[c], label[c], parent[c] = reached, 0.0, src_label[j], -1
        n_entries = _push(c, 0.0, head, nxt, node, n_entries)
    robots = best.shape[0]
    done = 0  # robots whose target is final (forward) / starts settled (backward)
    found = 0  # free frontier cells settled (forward)
    b = 0
    empty = 0  # consecutive empty buckets: three mean the queue is empty
    while empty < 3:
        e = head[b % 3]
        if e < 0:
            b += 1
            empty += 1
            if forward:  # targets nearer than the new bucket are final
                done = 0
                for i in range(robots):
                    done += best[i] < b
                if done == robots:
                    return
            continue
        empty = 0
        head[b % 3] = nxt[e]
        c = node[e]
        if mark[c] == settled or int(dist[c]) != b:
            continue
        mark[c] = settled
        d, lab = dist[c], label[c]
        if forward:
            if frontier[c] != 0 and ob[c] == 0:
                if d < best[lab]:
                    best[lab], targets[lab] = d, c
                found += 1
                if found == total:
                    return
        elif is_start[c]:
            for j in range(starts.shape[0]):
                done += starts[j] == c
            if done == starts.shape[0]:
                return
        if ob[c] != 0 and parent[c] >= 0:
            continue  # a robot's blocked cell ends a path, it is not on one
        for k in range(8):
            c2 = c + step_x[k] + step_y[k]
            # the padding is blocked and holds no robot: no bounds checks; the flood from the
            # frontier enters a robot's cell blocked or not (the robot is there)
            if ob[c2] != 0 and (forward or not is_start[c2]):
                continue
            step = 1.0
            if k >= 4:
                if ob[c + step_x[k]] != 0 or ob[c + step_y[k]] != 0:
                    continue  # no corner cutting
                step = SQRT2
            m = mark[c2]
            if m == settled:
                continue
            v = d + step
            if m != reached or v < dist[c2] or (v == dist[c2] and lab < label[c2]):
                mark[c2], dist[c2], label[c2], parent[c2] = reached, v, lab, c
                n_entries = _push(c2, v, head, nxt, node, n_entries)


@njit(cache=True, nogil=True)
def first_leg(obstacle, pad, path, n, px, py, memo):
    """Where in ``path[0 .. n-1]`` (the robot's cell first, the target last) the first leg
    ends: the farthest path cell up to which every cell's centre is seen from
    (px, py); the path's second cell where the robot sees none but its own, the target if the
    path is the robot's cell alone."""
    hp = obstacle.shape[1]
    memo[:] = -1
    best = 0
    for j in range(1, n):
        x = path[j] // hp
        if not sees(obstacle, pad, px, py, x - pad, path[j] - x * hp - pad, memo):
            break
        best = j
    return max(best, min(1, n - 1))


@njit(cache=True, nogil=True, inline="always")
def _write(end, rest, hp, pad, px, py, diag, out, o):
    """Four values of the key at ``out[o:o + 4]``: the unit vector of the first leg (to cell
    ``end``), the path length (the leg, then ``rest`` metres of grid path) over ``diag``
    (clipped to 1), 1; all 0 without a target (``end`` < 0)."""
    if end < 0:
        out[o : o + 4] = 0.0
        return
    x = end // hp
    dx = x - pad + 0.5 - px
    dy = end - x * hp - pad + 0.5 - py
    leg = math.sqrt(dx * dx + dy * dy)
    out[o] = dx / leg if leg > 0 else 0.0
    out[o + 1] = dy / leg if leg > 0 else 0.0
    out[o + 2] = min((leg + rest) / diag, 1.0)
    out[o + 3] = 1.0


@njit(cache=True, nogil=True, inline="always")
def _trace(parent, c, path, backwards):
    """The parent chain from cell c into ``path``; returns its length. ``backwards``: the
    chain runs target to robot (the flood from the robots) and is stored reversed."""
    m = 0
    while c >= 0:
        path[m] = c
        m += 1
        c = parent[c]
    if backwards:
        path[:m] = path[:m][::-1].copy()
    return m


@njit(cache=True, nogil=True, inline="always")
def _target(obstacle, pad, p, path, along, m, memo, j, t, targets, lengths, ends, rests):
    """Row (j, t) of :func:`key_cells`' outputs from the path ``path[:m]`` (robot first),
    ``along`` its cells' distances from the robot."""
    targets[j, t], lengths[j, t] = path[m - 1], along[m - 1]
    q = first_leg(obstacle, pad, path, m, p[0], p[1], memo)
    ends[j, t], rests[j, t] = path[q], along[m - 1] - along[q]


@njit(cache=True, nogil=True)
def key_cells(obstacle, frontier, pad, positions, robots, targets, lengths, ends, rests, scratch):
    """Both floods of the module docstring for the robots at ``positions`` (N, 2), and for
    each robot ``robots[j]`` and target t (OWN, ANY): ``targets[j, t]`` (a padded flat cell;
    -1: none), ``lengths[j, t]`` (the grid path length from the robot's cell), ``ends[j, t]``
    (where the first leg ends, :func:`first_leg`) and ``rests[j, t]`` (the grid path length from
    there to the target). ``scratch``: a row of :func:`path_scratch` for this map and team."""
    wp, hp = obstacle.shape
    width, height = wp - 2 * pad, hp - 2 * pad
    n = positions.shape[0]
    targets[:] = -1
    ends[:] = -1
    lengths[:] = np.inf
    rests[:] = np.inf
    total = 0
    for x in range(pad, pad + width):
        for y in range(pad, pad + height):
            total += frontier[x, y] != 0 and obstacle[x, y] == 0
    if total == 0:
        return
    mark, is_start, d, label, parent, nxt, node, path, along = scratch
    if mark.shape[0] < wp * hp or nxt.shape[0] < 9 * wp * hp + n:
        raise ValueError("the path scratch is smaller than the map and team (path_scratch)")
    mark[:] = 0
    is_start[:] = False
    head = np.empty(3, np.int64)
    memo = np.empty((MEMO, 4), np.int64)
    starts = np.empty(n, np.int64)
    for i in range(n):
        starts[i] = ((cell_index(positions[i, 0], width) + pad) * hp
                     + cell_index(positions[i, 1], height) + pad)  # fmt: skip
        is_start[starts[i]] = True
    best = np.full(n, np.inf)
    own = np.full(n, -1, np.int64)
    fr = frontier.reshape(-1)
    # constants go in as np.int64 / np.bool_: numba compiles a callee once per literal value
    flood(obstacle, starts, is_start, starts, np.arange(n).astype(np.int32), np.bool_(True), fr,
          np.int64(total), mark, np.int64(1), d, label, parent, head, nxt, node, best, own)  # fmt: skip
    for j in range(robots.shape[0]):
        i = robots[j]
        if own[i] >= 0:
            m = _trace(parent, own[i], path, True)
            for q in range(m):
                along[q] = d[path[q]]
            _target(obstacle, pad, positions[i], path, along, m, memo, j, OWN, targets, lengths,
                    ends, rests)  # fmt: skip
    # ANY: robots with an own target search from themselves, no farther than that target, where
    # those discs hold fewer cells than the map; the others (idle, usually far from the
    # frontier), or all, share one flood from the frontier
    token = 3
    one = np.zeros(1, np.int32)
    best1 = np.empty(1)
    any1 = np.empty(1, np.int64)
    discs = 0.0
    for j in range(robots.shape[0]):
        if own[robots[j]] >= 0:
            discs += math.pi * best[robots[j]] ** 2
    alone = discs < width * height
    idle = 0
    for j in range(robots.shape[0]):
        i = robots[j]
        if own[i] < 0 or not alone:
            idle += 1
            continue
        best1[0], any1[0] = np.inf, -1
        flood(obstacle, starts[i : i + 1], is_start, starts[i : i + 1], one, np.bool_(True), fr,
              np.int64(total), mark, np.int64(token), d, label, parent, head, nxt, node, best1,
              any1)  # fmt: skip
        token += 2
        m = _trace(parent, any1[0], path, True)
        for q in range(m):
            along[q] = d[path[q]]
        _target(obstacle, pad, positions[i], path, along, m, memo, j, ANY, targets, lengths,
                ends, rests)  # fmt: skip
    if idle == 0:
        return
    cells = np.empty(total, np.int64)
    m = 0
    for x in range(pad, pad + width):
        for y in range(pad, pad + height):
            if frontier[x, y] != 0 and obstacle[x, y] == 0:
                cells[m] = x * hp + y
                m += 1
    mine = np.empty(idle, np.int64)  # the flood from the frontier stops at these robots
    m = 0
    for j in range(robots.shape[0]):
        if own[robots[j]] < 0 or not alone:
            mine[m] = starts[robots[j]]
            m += 1
    flood(obstacle, mine, is_start, cells, np.zeros(total, np.int32), np.bool_(False), fr,
          np.int64(total), mark, np.int64(token), d, label, parent, head, nxt, node, best,
          own)  # fmt: skip
    for j in range(robots.shape[0]):
        i = robots[j]
        c = starts[i]
        if (own[i] >= 0 and alone) or mark[c] != token + 1:
            continue  # searched above, or no frontier cell reachable
        m = _trace(parent, c, path, False)
        for q in range(m):  # distances from the robot, not to the frontier
            along[q] = d[c] - d[path[q]]
        _target(obstacle, pad, positions[i], path, along, m, memo, j, ANY, targets, lengths,
                ends, rests)  # fmt: skip


@njit(cache=True, nogil=True)
def frontier_paths(obstacle, frontier, pad, positions, robots, out, scratch):
    """The ``frontier_path`` key (float32 rows (8,): OWN's four values, then ANY's, as
    :func:`_write`) of each robot in ``robots`` into ``out[j]``, on the padded ``obstacle`` and
    ``frontier`` planes (map cell (ix, iy) at [ix + pad, iy + pad]; the padding must be blocked)
    with the robots at ``positions`` (N, 2), which also decide the own cells; ``scratch``: a row
    of :func:`path_scratch` for this map and team (:func:`scratch_row`)."""
    wp, hp = obstacle.shape
    k = robots.shape[0]
    targets = np.empty((k, 2), np.int64)
    ends = np.empty((k, 2), np.int64)
    lengths = np.empty((k, 2))
    rests = np.empty((k, 2))
    key_cells(obstacle, frontier, pad, positions, robots, targets, lengths, ends, rests, scratch)
    diag = math.hypot(wp - 2 * pad, hp - 2 * pad)
    for j in range(k):
        i = robots[j]
        for t in range(2):
            _write(ends[j, t], rests[j, t], hp, pad, positions[i, 0], positions[i, 1], diag,
                   out[j], 4 * t)  # fmt: skip
