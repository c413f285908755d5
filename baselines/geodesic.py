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

from mrcov_env.core.geometry import wrap_differences
from mrcov_env.scenario import blocked_cells

BLOCKED, NEAR, CLEAR = 0, 1, 2
CORNER_TOL = 1e-9  # segment parameter: grid-line crossings this close pass through a corner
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
    lattice corner, crossed within ``CORNER_TOL``, only where both cells beside it are free) and
    keeps out of every circular obstacle; 1.0: line of sight. Cells outside the map count as
    blocked."""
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
        if abs(tx - ty) <= CORNER_TOL:  # through a lattice corner (within rounding)
            t = min(tx, ty)
            cx, cy = x + sx, y + sy
            # both cells beside the corner must be free: the env's wall walk settles an exact
            # tie by one of them (``mrcov_env.core.walls``), so passing beside a single blocked
            # cell's corner could stop the robot there
            if not (0 <= x + sx < w and free[x + sx, y]) or not (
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
def _same_inputs(last, positions, sources, idx) -> bool:
    """Whether ``compute``'s inputs equal those of the field held (``GeodesicField._last``)."""
    p, s, t = last
    if (t is None) != (idx is None):
        return False
    return (np.array_equal(p, positions) and np.array_equal(s, sources)
            and (t is None or np.array_equal(t, idx)))  # fmt: skip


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
        self._last = None  # (positions, sources, target indices) of the field now held

    def index(self, cells: np.ndarray) -> np.ndarray:
        """Padded flat indices of (K, 2) cells (ix, iy)."""
        cells = np.asarray(cells, np.int64).reshape(-1, 2)
        return (cells[:, 0] + 1) * self.hp + cells[:, 1] + 1

    def compute(self, positions: np.ndarray, sources=None, targets=None) -> None:
        """The field of the robots at ``positions`` (only those with ``sources[i]``, if given);
        with ``targets`` ((K, 2) cells) it stops once those are settled.

        A call with the same inputs as the last keeps the field held: under limited
        communication every robot of a connected team decides on the same view, so a team
        computes one field per step, not one per robot (the kernel is deterministic)."""
        positions = np.ascontiguousarray(positions, np.float64).reshape(-1, 2)
        sources = (np.ones(len(positions), np.bool_) if sources is None
                   else np.asarray(sources, np.bool_))  # fmt: skip
        idx = None if targets is None else self.index(targets)
        if self._last is not None and _same_inputs(self._last, positions, sources, idx):
            return
        self.positions = positions.copy()
        self._last = (self.positions, sources.copy(), None if idx is None else idx.copy())
        n_targets = -1
        if targets is not None:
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


def motion(field: GeodesicField, i: int, cell, P: np.ndarray, speed: float):
    """Robot i's wanted motion towards ``cell`` of its region, ``(heading, fraction)``: head for
    the waypoint, the whole step or only up to the waypoint where the robot can shorten a step;
    None (stay) if there is no waypoint or the robot is on it."""
    wp = field.waypoint(i, cell)
    if wp is None:
        return None
    dx, dy = wp[0] - P[i, 0], wp[1] - P[i, 1]
    length = math.hypot(dx, dy)
    if length == 0.0:
        return None
    return math.atan2(dy, dx), min(1.0, length / speed)


def encode(codec, wanted, heading: float):
    """The env action of a wanted motion ``(heading, fraction)``, or of staying (None)."""
    if wanted is None:
        return codec.encode_stay(float(heading))
    return codec.encode_heading(wanted[0], float(heading), wanted[1])


def follow(field: GeodesicField, i: int, cell, P: np.ndarray, th: np.ndarray, codec, speed: float):
    """Robot i's action towards ``cell`` of its region (``motion``, encoded)."""
    return encode(codec, motion(field, i, cell, P, speed), th[i])


def same_map(field, free: np.ndarray, obstacles=()) -> bool:
    """Whether ``field`` (a ``GeodesicField`` or None) was built for this free mask and these
    circular obstacles: controllers rebuild theirs at reset only when the map changed (maps may
    be drawn per episode)."""
    if field is None:
        return False
    obstacles = np.asarray(obstacles, np.float64).reshape(-1, 3)
    return (field.free.shape == free.shape and np.array_equal(field.free, free)
            and np.array_equal(field.obstacles, obstacles))  # fmt: skip


# ---------------------------------------------------------------------------- collision avoidance
@njit(cache=True, nogil=True)
def clear_steps(free, obstacles, px, py, headings, length, out):
    """``out[k]``: whether the step of ``length`` metres from (px, py) along ``headings[k]`` stays
    in free cells, inside the map and out of every circular obstacle (``clear_fraction`` 1)."""
    for k in range(headings.shape[0]):
        bx = px + length * math.cos(headings[k])
        by = py + length * math.sin(headings[k])
        out[k] = clear_fraction(free, obstacles, px, py, bx, by) >= 1.0


def predicted_positions(free, obstacles, P, th, stopped, speed) -> np.ndarray:
    """B3's prediction of every robot's next position from the snapshot: one step along its
    heading, cut where that step would leave the free space (the env stops a robot at a wall); a
    robot that stayed put last step stays."""
    pred = P.astype(np.float64).copy()
    for j in range(len(P)):
        if stopped[j]:
            continue
        bx, by = P[j, 0] + speed * math.cos(th[j]), P[j, 1] + speed * math.sin(th[j])
        t = clear_fraction(free, obstacles, float(P[j, 0]), float(P[j, 1]), bx, by)
        pred[j] = P[j, 0] + t * (bx - P[j, 0]), P[j, 1] + t * (by - P[j, 1])
    return pred


AVOID_CONE = (
    0.5 * math.pi
)  # rad: avoidance candidates deviate less than this from the wanted heading


def achieved_headings(codec, targets: np.ndarray, heading: float) -> np.ndarray:
    """The headings a robot at ``heading`` actually moves along when told ``targets``: the target
    itself when holonomic, else the heading turned by the nearest available (discrete) or the
    clipped (``max_turn_rate``) turn."""
    targets = np.asarray(targets, np.float64)
    if codec.holonomic:
        return targets
    turn = wrap_differences(targets - heading)
    if codec.discrete:
        turn = codec.turns[np.argmin(np.abs(codec.turns[None, :] - turn[:, None]), axis=1)]
    else:
        turn = np.clip(turn, -codec.max_turn, codec.max_turn)
    return heading + turn


def avoid_collisions(wanted, P, th, stopped, free, obstacles, thetas, speed, codec, radius):
    """B3 collision avoidance applied to the wanted motions of the path-following controllers
    (``docs/controllers.md`` §4b).

    ``wanted`` maps robot indices to ``(heading, fraction)`` or None (stays); returns a new dict
    with the same keys. For a moving robot i the candidates are its wanted heading and those of
    the K ``thetas`` less than ``AVOID_CONE`` (90 degrees) from it, so that every step still makes
    progress along the path (a robot is never pushed back, and a pass narrower than ``radius`` is
    still taken); each with the wanted step length (the full ``speed`` where the robot cannot
    shorten a step), along the heading the robot will really move (``achieved_headings``). Kept:
    candidates whose step stays in free space (``clear_steps``; if none does, the wanted motion
    stands); then those of smallest violation ``sum_j max(0, radius - |p_i* - p_j*|)`` with
    ``p_j*`` from ``predicted_positions``; then the one closest to the wanted heading (ties: the
    wanted heading itself, then the lowest k). A wanted step that is free and clear of everyone
    is kept as it is, so with nobody within reach the robot follows its path exactly as without
    avoidance. A robot that would stay makes room (``_make_room``), and at constant speed does not
    reverse into a wall."""
    n = len(P)
    out = dict(wanted)
    if n < 2 or not wanted:
        return out
    pred = predicted_positions(free, obstacles, P, th, stopped, speed)
    thetas = np.asarray(thetas, np.float64)
    for i, m in wanted.items():
        if m is None:
            out[i] = _make_room(i, P, th, pred, free, obstacles, thetas, speed, codec, radius)
            continue
        phi, frac = m
        dev = np.abs(wrap_differences(thetas - phi))
        cone = dev < AVOID_CONE
        cand = np.concatenate([[phi], thetas[cone]])
        dev = np.concatenate([[0.0], dev[cone]])
        moves = achieved_headings(codec, cand, float(th[i]))
        length = speed * (frac if codec.can_stop else 1.0)
        fwd = P[i] + length * np.column_stack([np.cos(moves), np.sin(moves)])
        others = np.arange(n) != i
        d = np.sqrt(((fwd[:, None, :] - pred[None, others, :]) ** 2).sum(axis=-1))
        viol = np.maximum(0.0, radius - d).sum(axis=1)
        ok = np.empty(len(cand), np.bool_)
        clear_steps(free, obstacles, float(P[i, 0]), float(P[i, 1]), moves[:1], float(length), ok)
        if ok[0] and viol[0] == 0.0:  # the wanted step is free and clear of everyone: keep it
            continue
        clear_steps(free, obstacles, float(P[i, 0]), float(P[i, 1]), moves, float(length), ok)
        if not ok.any():
            continue
        viol = np.where(ok, viol, np.inf)
        keep = viol <= viol.min() + 1e-9
        k = int(np.argmin(np.where(keep, dev, np.inf)))
        out[i] = (float(cand[k]), frac)
    return out


def _make_room(i, P, th, pred, free, obstacles, thetas, speed, codec, radius):
    """A robot that would stay (None) but whose stay (in place, or at constant speed the reversal
    ``encode_stay`` makes) ends within ``radius`` of another's predicted position takes a full
    step along the candidate whose step stays in free space with the smallest violation, if that
    is smaller than staying's (ties: the smallest turn, then the lowest k); otherwise it stays
    (None). At constant speed a reversal that would run into a wall is replaced by the free step
    of smallest violation, the one nearest the reversal's heading."""
    others = np.arange(len(P)) != i
    stay, stay_free, back = P[i], True, float(th[i])
    if not codec.can_stop:  # "stay" turns as far as it can and moves on (``encode_stay``)
        back = float(achieved_headings(codec, np.array([th[i] + codec.max_turn]), float(th[i]))[0])
        u = np.array([math.cos(back), math.sin(back)])
        end = P[i] + speed * u
        t = clear_fraction(free, obstacles, float(P[i, 0]), float(P[i, 1]), float(end[0]),
                           float(end[1]))  # fmt: skip
        stay, stay_free = P[i] + speed * t * u, t >= 1.0
    here = np.maximum(0.0, radius - np.sqrt(((stay - pred[others]) ** 2).sum(axis=-1))).sum()
    if here == 0.0 and stay_free:
        return None
    moves = achieved_headings(codec, thetas, float(th[i]))
    fwd = P[i] + speed * np.column_stack([np.cos(moves), np.sin(moves)])
    d = np.sqrt(((fwd[:, None, :] - pred[None, others, :]) ** 2).sum(axis=-1))
    viol = np.maximum(0.0, radius - d).sum(axis=1)
    ok = np.empty(len(thetas), np.bool_)
    clear_steps(free, obstacles, float(P[i, 0]), float(P[i, 1]), moves, float(speed), ok)
    viol = np.where(ok, viol, np.inf)
    best = viol.min()
    if not np.isfinite(best) or (stay_free and not best < here - 1e-9):
        return None
    turn = np.abs(wrap_differences(moves - (float(th[i]) if stay_free else back)))
    k = int(np.argmin(np.where(viol <= best + 1e-9, turn, np.inf)))
    return float(thetas[k]), 1.0
