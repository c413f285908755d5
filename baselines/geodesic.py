"""Geodesic distance fields over the free cells, the geodesic Voronoi partition and the
path-following waypoint of the obstacle-aware controllers (``docs/controllers.md`` §4a).

**The field.** One multi-source shortest-path pass over the 8-connected free cells (octile steps
1 and sqrt 2, no corner cutting, a step into a cell next to an obstacle costs ``wall_cost`` times
more so that paths keep off walls) gives, per cell, the distance to its geodesically nearest robot,
that robot (the partition: ties to the lower index, as in the Euclidean Voronoi) and the cell's
parent on its path. Every cell a robot sees (a clear cell whose centre is in line of sight) is
seeded with its straight-line distance, so on an empty map the field *is* the Euclidean distance
and the partition the Euclidean Voronoi; only cells in shadow get octile path lengths (at most
8 % long). Seeds also carry ``via``: the seen cell where the path leaves the robot's sight, whose
bearing is the direction the geodesic path starts in.

**Why this algorithm.** All step weights are >= 1, so a bucket queue of width 1 (Dinitz's
refinement of Dial's algorithm) settles every cell exactly in Dijkstra order with O(1) queue
operations, with no dependency beyond numba (scikit-fmm solves the eikonal equation with a heap,
and its first-order front is not exactly Euclidean even on an empty map). Stopping once the
frontier cells are settled keeps a decision on office-5 near 2 ms (BENCHMARKS.md §2). Visibility is found by propagation from the robot outwards in
Manhattan rings: a cell is seen when it is clear and each of its neighbours towards the robot is
seen, so its cost is the seen area, not area x distance.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrcov_env.scenario import blocked_cells

BLOCKED, NEAR, CLEAR = 0, 1, 2
SQRT2 = math.sqrt(2.0)


def cell_codes(free: np.ndarray, obstacles=(), margin: float = 1.0) -> np.ndarray:
    """(W + 2, H + 2) uint8, padded by a BLOCKED border: BLOCKED (not free), NEAR (free, with a
    blocked 8-neighbour or its centre within ``margin`` of a circular obstacle) or CLEAR. The map
    edge is not a wall: cells along it are CLEAR unless an obstacle is near."""
    free = np.asarray(free, bool)
    blocked = ~free
    w, h = free.shape
    pad = np.pad(blocked, 1, constant_values=False)
    near = np.zeros_like(free)
    for dx in (0, 1, 2):
        for dy in (0, 1, 2):
            near |= pad[dx : dx + w, dy : dy + h]
    if len(obstacles):
        near |= blocked_cells(w, h, tuple((x, y, r + margin) for x, y, r in obstacles))
    codes = np.full((w + 2, h + 2), BLOCKED, np.uint8)
    inner = codes[1:-1, 1:-1]
    inner[:] = CLEAR
    inner[near] = NEAR
    inner[blocked] = BLOCKED
    return codes


# ---------------------------------------------------------------------------- kernels
# Cells are flat indices into the padded grid, c = (x + 1) * hp + (y + 1) with hp = H + 2, so that
# neighbours are fixed offsets and the BLOCKED border replaces bounds checks.
@njit(cache=True, nogil=True)
def _visible(codes, hp, px, py, mark, token, queue, seen):
    """Cells seen from (px, py): the robot's own cell, then every CLEAR cell whose neighbours
    towards the robot (one step along each axis where it is over half a cell away, and the
    diagonal) are all seen. Decided in Manhattan rings by a 4-neighbour BFS: those neighbours are
    a ring nearer, hence decided first. Approximate (a seen cell's segment may clip a corner of a
    NEAR cell), which is why seen cells must be CLEAR. Writes them to ``seen`` (and sets
    ``mark[c] = token``); returns how many."""
    wp = codes.shape[0]
    x0 = min(max(int(math.floor(px)), 0), wp - 3)
    y0 = min(max(int(math.floor(py)), 0), hp - 3)
    c0 = (x0 + 1) * hp + y0 + 1
    mark[c0] = token
    seen[0] = c0
    queue[0] = c0
    n = 1
    head = 0
    tail = 1
    tried = token + 1  # considered, not seen
    while head < tail:
        c = queue[head]
        head += 1
        x = c // hp - 1
        y = c - (x + 1) * hp - 1
        ring = abs(x - x0) + abs(y - y0) + 1
        for k in range(4):
            if k == 0:
                nx, ny, nc = x + 1, y, c + hp
            elif k == 1:
                nx, ny, nc = x - 1, y, c - hp
            elif k == 2:
                nx, ny, nc = x, y + 1, c + 1
            else:
                nx, ny, nc = x, y - 1, c - 1
            m = mark[nc]
            if m == token or m == tried or abs(nx - x0) + abs(ny - y0) != ring:
                continue
            ok = codes.flat[nc] == CLEAR
            if ok:
                dx = px - (nx + 0.5)
                dy = py - (ny + 0.5)
                sx = 0 if abs(dx) <= 0.5 else (hp if dx > 0 else -hp)
                sy = 0 if abs(dy) <= 0.5 else (1 if dy > 0 else -1)
                if sx != 0 and mark[nc + sx] != token:
                    ok = False
                elif sy != 0 and mark[nc + sy] != token:
                    ok = False
                elif sx != 0 and sy != 0 and mark[nc + sx + sy] != token:
                    ok = False
            if ok:
                mark[nc] = token
                seen[n] = nc
                n += 1
                queue[tail] = nc
                tail += 1
            else:
                mark[nc] = tried
    return n


@njit(cache=True, nogil=True)
def _push(c, v, node, nxt, head, n_entries, top):
    """Put cell c at distance v into bucket int(v) (a linked list through ``node``/``nxt``);
    returns the new entry count and the highest bucket in use."""
    b = int(v)
    node[n_entries] = c
    nxt[n_entries] = head[b]
    head[b] = n_entries
    return n_entries + 1, max(top, b)


@njit(cache=True, nogil=True)
def field_kernel(codes, positions, sources, targets, n_targets, wall_cost, dist, label, parent,
                 via, mark, stamp, queue, seen, head, nxt, node):  # fmt: skip
    """The multi-source field of the robots with ``sources[i]`` (module docstring) over the padded
    ``codes``; per-cell arrays are flat over the padded grid.

    Fills ``dist`` (inf where not settled), ``label`` (-1 there), ``parent`` (-1 for seeds) and
    ``via``. Stops once the ``n_targets`` cells with ``targets[c]`` are settled (``n_targets < 0``:
    settle every reachable cell); settled values are final either way. ``mark`` is scratch kept
    between calls with ``stamp`` the last stamp used (returns the new one); ``queue``, ``seen``
    (cells), ``head`` (buckets, all -1), ``nxt`` and ``node`` (entries) are workspace."""
    hp = codes.shape[1]
    flat = codes.ravel()
    nc = flat.shape[0]
    dist[:] = np.inf
    label[:] = -1
    n_entries = 0
    top = 0
    for i in range(positions.shape[0]):
        if not sources[i]:
            continue
        px, py = positions[i, 0], positions[i, 1]
        stamp += 2
        n = _visible(codes, hp, px, py, mark, stamp, queue, seen)
        for j in range(n):
            c = seen[j]
            x = c // hp
            dx = x - 0.5 - px
            dy = c - x * hp - 0.5 - py
            v = math.sqrt(dx * dx + dy * dy)
            if v < dist[c]:
                dist[c] = v
                label[c] = i
                parent[c] = -1
                via[c] = c
                n_entries, top = _push(c, v, node, nxt, head, n_entries, top)
    stamp += 2
    done = stamp
    left = n_targets
    b = 0
    while b <= top and left != 0:
        e = head[b]
        if e < 0:
            b += 1
            continue
        head[b] = nxt[e]
        c = node[e]
        if mark[c] == done or int(dist[c]) != b:
            continue
        mark[c] = done
        if targets[c]:
            left -= 1
        d = dist[c]
        lab = label[c]
        vc = via[c]
        for k in range(8):
            if k < 4:
                n2 = c + (hp if k == 0 else -hp if k == 1 else 1 if k == 2 else -1)
                step = 1.0
            else:  # diagonals, only where neither side cell is blocked (no corner cutting)
                ax = hp if k < 6 else -hp
                ay = 1 if k % 2 == 0 else -1
                if flat[c + ax] == BLOCKED or flat[c + ay] == BLOCKED:
                    continue
                n2 = c + ax + ay
                step = SQRT2
            code = flat[n2]
            if code == BLOCKED:
                continue
            if code == NEAR:
                step *= wall_cost
            v = d + step
            if v < dist[n2] or (v == dist[n2] and lab < label[n2] and mark[n2] != done):
                dist[n2] = v
                label[n2] = lab
                parent[n2] = c
                via[n2] = vc
                n_entries, top = _push(n2, v, node, nxt, head, n_entries, top)
    # cells left unsettled read as unreached; empty the buckets for the next call
    for c in range(nc):
        if mark[c] != done:
            dist[c] = np.inf
            label[c] = -1
    for k in range(top + 1):
        head[k] = -1
    return stamp


@njit(cache=True, nogil=True)
def clear_fraction(free, obstacles, ax, ay, bx, by):
    """Largest t in [0, 1] such that the segment a -> a + t (b - a) crosses only free cells (a
    corner between two blocked cells blocks) and keeps out of every circular obstacle; 1.0: line
    of sight. Cells outside the map count as blocked."""
    w, h = free.shape
    dx = bx - ax
    dy = by - ay
    # crossings of the grid lines, merged in order (DDA); each interval lies in one cell
    t = 0.0
    x = int(math.floor(ax))
    y = int(math.floor(ay))
    if x < 0 or y < 0 or x >= w or y >= h:
        return 0.0  # (the robot's own cell may be marked blocked: it is there)
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    tdx = abs(1.0 / dx) if dx != 0 else np.inf
    tdy = abs(1.0 / dy) if dy != 0 else np.inf
    tx = ((x + 1 - ax) if dx > 0 else (ax - x)) * tdx if dx != 0 else np.inf
    ty = ((y + 1 - ay) if dy > 0 else (ay - y)) * tdy if dy != 0 else np.inf
    limit = 1.0
    while True:
        if tx >= 1.0 and ty >= 1.0:
            break
        if tx == ty:  # through a lattice corner
            t = tx
            cx, cy = x + sx, y + sy
            if not (0 <= x + sx < w and free[x + sx, y]) and not (
                0 <= y + sy < h and free[x, y + sy]
            ):
                limit = t
                break
            x, y = cx, cy
            tx += tdx
            ty += tdy
        elif tx < ty:
            t = tx
            x += sx
            tx += tdx
        else:
            t = ty
            y += sy
            ty += tdy
        if x < 0 or y < 0 or x >= w or y >= h or not free[x, y]:
            limit = t
            break
    for k in range(obstacles.shape[0]):
        ox, oy, r = obstacles[k, 0], obstacles[k, 1], obstacles[k, 2]
        fx, fy = ax - ox, ay - oy
        a = dx * dx + dy * dy
        c = fx * fx + fy * fy - r * r
        if a == 0.0 or c <= 0.0:
            continue  # a robot touching an obstacle may move anywhere the cells allow
        bq = 2.0 * (fx * dx + fy * dy)
        disc = bq * bq - 4.0 * a * c
        if disc >= 0.0:
            t0 = (-bq - math.sqrt(disc)) / (2.0 * a)
            if 0.0 <= t0 < limit:
                limit = t0
    return limit


@njit(cache=True, nogil=True)
def waypoint_kernel(free, obstacles, parent, via, hp, px, py, target, out):
    """The farthest cell centre along the field's path from ``via[target]`` to ``target`` (padded
    flat indices) that the robot at (px, py) sees (``clear_fraction`` 1), stopping at the first it
    does not; if it does not see even the first, the point 0.2 m short of where its view of it
    ends. Writes ``out`` (x, y); returns False if ``target`` has no path."""
    if via[target] < 0:
        return False
    n = 0
    c = target
    while c >= 0:
        n += 1
        c = parent[c]
    path = np.empty(n, np.int64)
    c = target
    for j in range(n - 1, -1, -1):
        path[j] = c
        c = parent[c]
    best = -1
    for j in range(n):
        x = path[j] // hp
        if clear_fraction(free, obstacles, px, py, x - 0.5, path[j] - x * hp - 0.5) < 1.0:
            break
        best = j
    if best >= 0:
        x = path[best] // hp
        out[0], out[1] = x - 0.5, path[best] - x * hp - 0.5
        return True
    x = path[0] // hp
    cx, cy = x - 0.5, path[0] - x * hp - 0.5
    t = clear_fraction(free, obstacles, px, py, cx, cy)
    length = math.sqrt((cx - px) ** 2 + (cy - py) ** 2)
    t = max(0.0, t - 0.2 / length) if length > 0 else 0.0
    out[0], out[1] = px + t * (cx - px), py + t * (cy - py)
    return True


# ---------------------------------------------------------------------------- the object
class GeodesicField:
    """Per-map workspace. ``compute(positions)`` fills the field of every robot (or of those in
    ``sources``); the accessors take (K, 2) cells (ix, iy); ``waypoint(i, cell)`` gives robot i's
    next point towards a cell of its region."""

    def __init__(self, free: np.ndarray, obstacles=(), wall_cost: float = 2.0, margin: float = 1.0):
        self.free = np.ascontiguousarray(free, bool)
        self.obstacles = np.asarray(obstacles, np.float64).reshape(-1, 3)
        self.codes = cell_codes(self.free, obstacles, margin)
        self.width, self.height = self.free.shape
        self.hp = self.height + 2
        self.wall_cost = float(wall_cost)
        n = self.codes.size
        self.dist = np.empty(n)
        self.label = np.empty(n, np.int32)
        self.parent = np.empty(n, np.int64)
        self.via = np.empty(n, np.int64)
        self._mark = np.zeros(n, np.int64)
        self._stamp = 0
        self._queue = np.empty(n, np.int64)
        self._seen = np.empty(n, np.int64)
        # every value is below the map's diagonal plus the longest possible path
        nb = int(math.hypot(self.width, self.height) + SQRT2 * self.wall_cost * n) + 2
        self._head = np.full(nb, -1, np.int64)
        self._targets = np.zeros(n, np.bool_)
        self._entries = 0
        self.positions = np.zeros((0, 2))

    def index(self, cells: np.ndarray) -> np.ndarray:
        """Padded flat indices of (K, 2) cells (ix, iy)."""
        cells = np.asarray(cells, np.int64).reshape(-1, 2)
        return (cells[:, 0] + 1) * self.hp + cells[:, 1] + 1

    def compute(self, positions: np.ndarray, sources=None, targets=None) -> None:
        """The field of the robots at ``positions`` (only those with ``sources[i]``, if given);
        with ``targets`` ((K, 2) cells) it stops once those are settled."""
        self.positions = np.ascontiguousarray(positions, np.float64).reshape(-1, 2)
        sources = (np.ones(len(self.positions), np.bool_) if sources is None
                   else np.asarray(sources, np.bool_))  # fmt: skip
        n_targets = -1
        if targets is not None:
            idx = self.index(targets)
            self._targets[idx] = True
            n_targets = int(np.count_nonzero(self._targets[idx]))
        cap = (int(np.count_nonzero(sources)) + 8) * self.codes.size + 1  # seeds + improvements
        if cap > self._entries:
            self._nxt = np.empty(cap, np.int64)
            self._node = np.empty(cap, np.int64)
            self._entries = cap
        self._stamp = field_kernel(self.codes, self.positions, sources, self._targets, n_targets,
                                   self.wall_cost, self.dist, self.label, self.parent, self.via,
                                   self._mark, self._stamp, self._queue, self._seen, self._head,
                                   self._nxt, self._node)  # fmt: skip
        if targets is not None:
            self._targets[idx] = False

    def distance(self, cells: np.ndarray) -> np.ndarray:
        """Geodesic distance of each cell to its robot (inf: not reached)."""
        return self.dist[self.index(cells)]

    def owner(self, cells: np.ndarray) -> np.ndarray:
        """Robot whose geodesic cell holds each cell (-1: not reached)."""
        return self.label[self.index(cells)]

    def bearings(self, cells: np.ndarray) -> np.ndarray:
        """Bearing from each cell's robot to its ``via`` cell: the direction its path starts in."""
        idx = self.index(cells)
        v = self.via[idx]
        p = self.positions[np.maximum(self.label[idx], 0)]
        vx, vy = np.divmod(v, self.hp)
        return np.arctan2(vy - 0.5 - p[:, 1], vx - 0.5 - p[:, 0])

    def grids(self) -> tuple[np.ndarray, np.ndarray]:
        """(W, H) copies of the distance and the owner of every cell."""
        shape = self.codes.shape
        return (self.dist.reshape(shape)[1:-1, 1:-1].copy(),
                self.label.reshape(shape)[1:-1, 1:-1].copy())  # fmt: skip

    def waypoint(self, i: int, cell) -> np.ndarray | None:
        """Robot i's next point (x, y) on the path to ``cell`` (ix, iy) of its region, or None."""
        out = np.empty(2)
        p = self.positions[i]
        ok = waypoint_kernel(self.free, self.obstacles, self.parent, self.via, self.hp,
                             float(p[0]), float(p[1]), int(self.index(cell)[0]), out)  # fmt: skip
        return out if ok else None


def follow(field: GeodesicField, i: int, cell, P: np.ndarray, th: np.ndarray, codec, speed: float):
    """Robot i's action towards ``cell`` of its region: head for the waypoint, moving the whole
    step, or only up to the waypoint where the robot can shorten a step; stay if there is none."""
    wp = field.waypoint(i, cell)
    if wp is None:
        return codec.encode_stay(float(th[i]))
    dx, dy = wp[0] - P[i, 0], wp[1] - P[i, 1]
    length = math.hypot(dx, dy)
    if length == 0.0:
        return codec.encode_stay(float(th[i]))
    return codec.encode_heading(math.atan2(dy, dx), float(th[i]), min(1.0, length / speed))
