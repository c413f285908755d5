"""S4 multi-robot boustrophedon coverage planner for known maps (``docs/controllers.md`` §6a).

Planned once per episode, at reset, from the map the robots are given (``WorldView.free``, read
afresh every reset: maps may be drawn per episode) and their start positions; then followed.

1. **Where lanes may run**: the free cells whose centre is at least ``clearance`` metres from
   every blocked cell and from the map edge (a distance transform), so that a robot moving a
   whole step at constant speed never reaches a wall from a lane.
2. **Boustrophedon cellular decomposition** (Choset & Pignon 1997; Choset 2000) of that mask
   with a vertical sweep line, on the grid: walking the columns left to right, each column's
   maximal free runs continue the cell of the run they overlap in the previous column when the
   overlap is one to one; any other overlap (an obstacle begins or ends: a split or a merge, the
   method's critical events) closes those cells and opens new ones. Every cell is x-monotone
   with one free run per column, so a vertical lane through it is free from end to end.
3. **Sweeping a cell**: lanes ``overlap * 2 * R`` apart (R: the sensing radius; as the lawnmower),
   placed as the lawnmower places them over the cell's extent widened by ``clearance`` on each
   side (so the first lane is about ``s / 2`` from the wall, not from the lane mask), travelled
   alternately up and down, joined along the cell's top or bottom boundary (Choset's boundary
   following). Each cell can be swept left to right or right to left, starting up or down.
4. **One tour**: from the cell end farthest (geodesically) from the robots, greedily the nearest
   cell entry next (geodesic distance over the free cells, ``baselines.geodesic``), the legs
   between cells being geodesic paths. The plain check: every free cell reachable from the starts
   must lie within ``sqrt(R^2 - v^2 / 4) - 0.5`` m of a point of the tour (the robots sense once a
   step of v metres and keep within 0.5 m of it, 6), and with the scenario's ``line_of_sight`` in
   its sight. Cells it misses (pockets the lane mask leaves out: door recesses, narrow passages)
   get *patch points* (the reachable cell with clearance nearest to the first missed cell, in
   row-major order, repeatedly), which join the greedy tour as one-point cells; the tour is
   rebuilt, and anything still missed gets an out-and-back detour from the nearest tour point.
5. **Split among the robots** as MSTC splits its one spanning-tree tour (Hazon & Kaminka 2005):
   into N contiguous pieces, each travelled in whichever direction starts nearer its robot.
   Balanced by time, not area alone: a robot's load is its geodesic approach to its piece plus
   the piece's length; the piece lengths are adjusted (30 rounds, each moving every piece halfway
   towards the mean load) and robots assigned to pieces to minimise the largest load (every
   permutation up to 7 robots, the Hungarian method on the sum beyond); the split with the
   smallest largest load is kept.
6. **Following**: each robot's route is its approach path and its piece, a polyline through cell
   centres at most 1 m apart. Every step the robot moves its progress index to the farthest
   route point within the next ``2 v`` metres of route that it has reached (within 0.5 m where it
   can stop, else within ``v / 2``, as the lawnmower's waypoints), or else to the nearest one
   within ``v`` of it, and heads for the farthest point within ``v`` metres of route ahead that it
   sees (``geodesic.clear_fraction``) and that cuts no corner of the route by more than 0.5 m
   (``FOLLOW_DEVIATION``: a sweep's lane ends are reached, not cut; the plan's check radius is
   0.5 m short to match). A step that would leave free space (at constant speed a robot cannot
   shorten its step) turns to the nearest of 72 headings whose step is free. A robot that lost its
   route (nothing ahead in sight) goes back to it along a geodesic path.
7. **Skipping what is explored** (``skip_explored``, default on): at reset each route point gets
   the cells it is the first of its route to cover; a robot skips ahead to the first point still
   owning an unexplored cell (teammates' sensing, and with disk sensing through walls, often sees
   parts of a piece first), and is done when none is left. Off, the robots sweep their plans in
   full. Done: ``finished="help"`` (default) makes a robot a geodesic nearest-frontier explorer for
   whatever is left (which also mops up what sensing missed, e.g. under line-of-sight sensing
   where the env's rule and the plan's may differ at a corner); ``"stop"`` keeps it where it is.

On an open map the decomposition is one cell, the tour the lawnmower's lanes over the whole map,
and the split N pieces of about equal time. Deterministic: the plan depends on the map, the
starts and the parameters only.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numba import njit
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from baselines import geodesic as geo
from baselines._common import (
    ScriptedPolicy,
    check_bool,
    check_choice,
    check_positive,
    frontier_cells,
)
from baselines.lawnmower import lane_positions
from mrcov_env.core.geometry import wrap_differences

FINISHED = ("help", "stop")
BALANCE_ROUNDS = 30
MAX_BRUTE_FORCE = 7  # robots up to which the assignment tries every permutation
PLAN_PASSES = 3  # greedy tours built at most (each adds patch points for what the last missed)
FOLLOW_DEVIATION = 0.5  # metres: the follower cuts no corner of its route by more than this


# ---------------------------------------------------------------------------- decomposition
def column_runs(column: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a 1-D bool array, as inclusive (lo, hi) index pairs."""
    c = np.concatenate([[False], np.asarray(column, bool), [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(c))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


class Cell:
    """One cell of the decomposition: columns ``x0 .. x1`` and in each the free run
    ``lo[k] .. hi[k]`` (cell rows, inclusive) of column ``x0 + k``."""

    __slots__ = ("x0", "lo", "hi")

    def __init__(self, x0: int):
        self.x0 = x0
        self.lo: list[int] = []
        self.hi: list[int] = []

    @property
    def x1(self) -> int:
        return self.x0 + len(self.lo) - 1

    @property
    def area(self) -> int:
        return int(sum(h - lo + 1 for lo, h in zip(self.lo, self.hi, strict=True)))

    def run(self, x: int) -> tuple[int, int]:
        return self.lo[x - self.x0], self.hi[x - self.x0]

    def mask(self, shape) -> np.ndarray:
        m = np.zeros(shape, bool)
        for k, (lo, hi) in enumerate(zip(self.lo, self.hi, strict=True)):
            m[self.x0 + k, lo : hi + 1] = True
        return m


def decompose(mask: np.ndarray) -> list[Cell]:
    """Boustrophedon cellular decomposition of ``mask`` ((W, H) bool, [ix, iy]) with a sweep
    line along x: a run continues its predecessor's cell iff it overlaps exactly one run of the
    previous column and that run overlaps only it; otherwise a new cell starts. The cells
    partition the mask's True cells, in the order they open."""
    cells: list[Cell] = []
    prev: list[tuple[int, int, int]] = []  # (lo, hi, cell) of the previous column's runs
    for x in range(mask.shape[0]):
        runs = column_runs(mask[x])
        overlaps = [[k for k, (plo, phi, _) in enumerate(prev) if plo <= hi and lo <= phi]
                    for lo, hi in runs]  # fmt: skip
        count = [0] * len(prev)
        for ov in overlaps:
            for k in ov:
                count[k] += 1
        cur = []
        for (lo, hi), ov in zip(runs, overlaps, strict=True):
            if len(ov) == 1 and count[ov[0]] == 1:
                c = prev[ov[0]][2]
            else:
                c = len(cells)
                cells.append(Cell(x))
            cells[c].lo.append(lo)
            cells[c].hi.append(hi)
            cur.append((lo, hi, c))
        prev = cur
    return cells


def lane_columns(cell: Cell, spacing: float, widen: float) -> list[int]:
    """The columns of a cell's lanes: ``lane_positions`` over its extent widened by ``widen`` on
    both sides, clipped into the cell, duplicates dropped."""
    xs = lane_positions(cell.x0 - widen, cell.x1 + 1 + widen, spacing)
    cols = np.clip(np.floor(xs).astype(np.int64), cell.x0, cell.x1)
    return sorted(set(int(c) for c in cols))


def _vertical(x: int, y0: int, y1: int) -> list[tuple[int, int]]:
    """Cells (x, y) from y0 to y1 inclusive, either direction."""
    step = 1 if y1 >= y0 else -1
    return [(x, y) for y in range(y0, y1 + step, step)]


def _boundary(cell: Cell, xa: int, ya: int, xb: int, top: bool) -> list[tuple[int, int]]:
    """Cells from (xa, ya) to column xb's top (or bottom) end, along the cell's top (bottom)
    boundary, through the cell only; excludes the start."""
    out: list[tuple[int, int]] = []
    step = 1 if xb > xa else -1
    x, y = xa, ya
    while x != xb:
        nx = x + step
        lo = max(cell.run(x)[0], cell.run(nx)[0])
        hi = min(cell.run(x)[1], cell.run(nx)[1])
        ym = min(max(y, lo), hi)
        out += _vertical(x, y, ym)[1:]
        x, y = nx, ym
        out.append((x, y))
    end = cell.run(xb)[1] if top else cell.run(xb)[0]
    out += _vertical(xb, y, end)[1:]
    return out


def sweep_path(cell: Cell, cols: list[int], reverse: bool, up: bool) -> np.ndarray:
    """(M, 2) cell centres of a cell's boustrophedon sweep: its lanes ``cols`` (right to left if
    ``reverse``), the first travelled upwards if ``up``, joined along the boundary."""
    cols = cols[::-1] if reverse else cols
    cells: list[tuple[int, int]] = []
    for x in cols:
        lo, hi = cell.run(x)
        lane = _vertical(x, lo, hi) if up else _vertical(x, hi, lo)
        if cells:
            cells += _boundary(cell, cells[-1][0], cells[-1][1], x, not up)[:-1]
        cells += lane
        up = not up
    return np.asarray(cells, np.float64) + 0.5


# ---------------------------------------------------------------------------- geometry helpers
@njit(cache=True, nogil=True)
def first_cover(points, radius, free, line_of_sight, out):
    """``out[ix, iy]`` (int64, -1 on entry where unset): the index of the first point whose
    disk of ``radius`` holds the cell (a free cell, in line of sight with ``line_of_sight``)."""
    w, h = free.shape
    r2 = radius * radius
    none = np.zeros((0, 3))
    for k in range(points.shape[0]):
        px, py = points[k, 0], points[k, 1]
        x0 = max(0, int(math.floor(px - radius)))
        x1 = min(w - 1, int(math.floor(px + radius)))
        y0 = max(0, int(math.floor(py - radius)))
        y1 = min(h - 1, int(math.floor(py + radius)))
        for ix in range(x0, x1 + 1):
            dx = ix + 0.5 - px
            for iy in range(y0, y1 + 1):
                dy = iy + 0.5 - py
                if out[ix, iy] >= 0 or not free[ix, iy] or dx * dx + dy * dy > r2:
                    continue
                if line_of_sight and geo.clear_fraction(free, none, px, py, ix + 0.5,
                                                        iy + 0.5) < 1.0:  # fmt: skip
                    continue
                out[ix, iy] = k


def cover_disks(points, radius, free, line_of_sight, out) -> None:
    """Set ``out[ix, iy]`` for every free cell whose centre is within ``radius`` of a point (and,
    with ``line_of_sight``, in its line of sight: ``geodesic.clear_fraction`` over the free cells,
    a lattice corner passed only between two free cells, as the env's rule has it): the cells of
    :func:`first_cover`'s footprint."""
    first = np.full(free.shape, -1, np.int64)
    first_cover(points, radius, free, line_of_sight, first)
    out |= first >= 0


def densify(points: np.ndarray, step: float = 1.0) -> np.ndarray:
    """The polyline through ``points`` with points added so that none is more than ``step``
    from the next (the original points are kept, in order)."""
    points = np.asarray(points, np.float64).reshape(-1, 2)
    if len(points) < 2:
        return points
    a, b = points[:-1], points[1:]
    n = np.maximum(np.ceil(np.hypot(*(b - a).T) / step).astype(np.int64), 1)  # pieces per segment
    seg = np.repeat(np.arange(len(a)), n)
    t = (np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = a[seg] + t[:, None] * (b - a)[seg]
    return np.concatenate([out, points[-1:]])


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """Cumulative length along a polyline, starting at 0."""
    if len(points) == 0:
        return np.zeros(0)
    seg = np.hypot(*np.diff(points, axis=0).T) if len(points) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def field_path(field: geo.GeodesicField, cell, parent: np.ndarray | None = None) -> np.ndarray:
    """(M, 2) cell centres of the field's path to ``cell`` (ix, iy), from the first cell its
    source sees to ``cell``; empty if unreached. ``parent``: a saved copy of ``field.parent``
    (with ``field.dist`` finite wherever it leads)."""
    parent = field.parent if parent is None else parent
    c = int(field.index(cell)[0])
    if parent is field.parent and not np.isfinite(field.dist[c]):
        return np.zeros((0, 2))
    chain = []
    while c >= 0:
        chain.append(c)
        c = int(parent[c])
    x, y = np.divmod(np.asarray(chain[::-1], np.int64), field.hp)
    return np.column_stack([x - 0.5, y - 0.5])


def cell_of_point(p) -> np.ndarray:
    return np.floor(np.asarray(p, np.float64)).astype(np.int64)


def sweep_radius(scenario) -> tuple[float, float]:
    """``(R, r)``: the radius the lane spacing is set from (``overlap * 2 R``: the vision radius)
    and the radius of the plan's coverage check, ``r = sqrt(R^2 - v^2/4) - 0.5`` (a robot senses
    once every v metres, the lawnmower's no-gap bound, and keeps within ``FOLLOW_DEVIATION`` of
    its route). Planned for the disk sensor: the sector sensor explores a far narrower band
    (about 0.85 m either side of the path with the defaults, where a cell needs quality 0.5),
    whose sweep would take tens of kilometres of lanes; under it the plan is the disk's and the
    robots' ``finished="help"`` phase explores what the sweep left."""
    s = scenario
    r = math.sqrt(max(s.vision_radius**2 - s.speed**2 / 4.0, 0.0)) - FOLLOW_DEVIATION
    return s.vision_radius, max(r, 0.5)


# ---------------------------------------------------------------------------- the plan
class Plan:
    """The plan of one map and start set: ``cells`` (the decomposition), ``tour`` ((M, 2) the
    one tour), ``routes`` (per robot, (M_i, 2): approach and piece), ``patches`` (points added for
    missed cells), ``covered`` (the free cells the tour's footprints cover), ``reachable``."""

    def __init__(self, free, obstacles, starts, check_radius, speed, spacing, clearance,
                 line_of_sight=False):  # fmt: skip
        self.free = np.ascontiguousarray(free, bool)
        self.line_of_sight = bool(line_of_sight)
        self.obstacles = np.asarray(obstacles, np.float64).reshape(-1, 3)
        self.starts = np.asarray(starts, np.float64).reshape(-1, 2)
        self.speed = float(speed)
        self.spacing = float(spacing)
        self.clearance = float(clearance)
        self.field = geo.GeodesicField(self.free, self.obstacles)
        self.check_radius = float(check_radius)
        self._lanes()
        self._tour()
        self._split()

    # ------------------------------------------------------------------ 1-3: cells and sweeps
    def _lanes(self) -> None:
        padded = np.pad(self.free, 1, constant_values=False)
        dist = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] - 0.5  # to the nearest wall face
        self.clear = self.free & (dist >= self.clearance)
        field = self.field
        field.compute(self.starts)
        d, _ = field.grids()
        self.reachable = self.free & np.isfinite(d)
        self.lane_mask = self.clear & self.reachable
        self.cells = decompose(self.lane_mask)
        lanes = [(c, x) for c, cell in enumerate(self.cells)
                 for x in lane_columns(cell, self.spacing, self.clearance)]  # fmt: skip
        keep = self._prune(lanes)
        self.lanes = [lane for lane, k in zip(lanes, keep, strict=True) if k]
        self.options = []  # per cell with lanes: its sweeps (direction x first way up or down)
        for c, cell in enumerate(self.cells):
            cols = [x for cc, x in self.lanes if cc == c]
            if cols:
                self.options.append([sweep_path(cell, cols, rev, up)
                                     for rev in (False, True) for up in (True, False)])  # fmt: skip

    def _prune(self, lanes) -> np.ndarray:
        """Which lanes to keep: each lane is placed for its own cell, so beside a small obstacle
        the cells on either side may both put one where one would do. In order of footprint
        size (smallest first; ties: the earlier lane), a lane goes if every reachable cell its
        footprint covers is covered by another lane still kept."""
        feet = []
        for c, x in lanes:
            lo, hi = self.cells[c].run(x)
            pts = np.column_stack([np.full(hi - lo + 1, x + 0.5), np.arange(lo, hi + 1) + 0.5])
            f = np.zeros(self.free.shape, bool)
            cover_disks(pts, self.check_radius, self.free, self.line_of_sight, f)
            feet.append(f & self.reachable)
        count = np.sum(feet, axis=0) if feet else np.zeros(self.free.shape, np.int64)
        keep = np.ones(len(lanes), bool)
        for k in sorted(range(len(lanes)), key=lambda k: (int(feet[k].sum()), k)):
            if (count[feet[k]] >= 2).all():
                keep[k] = False
                count -= feet[k]
        return keep

    # ------------------------------------------------------------------ 4: the tour and its check
    def _tour(self) -> None:
        self.patches = np.zeros((0, 2))
        for _ in range(PLAN_PASSES):
            nodes = self.options + [[p[None]] for p in self.patches]
            self.tour = self._greedy(nodes)
            missed = self._missed(self.tour)
            if not missed.any():
                break
            self.patches = np.concatenate([self.patches, self._patch_points(missed)])
        else:
            for p in self._patch_points(missed):
                self.tour = self._detour(self.tour, p)
        self.tour = densify(self.tour)
        self.covered = self.footprint(self.tour)

    def footprint(self, points: np.ndarray) -> np.ndarray:
        """(W, H) bool: the free cells within the check radius of the polyline ``points``."""
        out = np.zeros(self.free.shape, bool)
        if len(points):
            cover_disks(densify(points), self.check_radius, self.free, self.line_of_sight, out)
        return out

    def _missed(self, points: np.ndarray) -> np.ndarray:
        return self.reachable & ~self.footprint(points)

    def _greedy(self, nodes: list[list[np.ndarray]]) -> np.ndarray:
        """Nodes (each a list of alternative paths) joined into one tour: first the path whose
        start is farthest from the robots, then repeatedly the unused node with the nearest start
        from the current end (ties: lower node, then option), joined by geodesic paths."""
        if not nodes:
            return self.starts[:1].copy()
        field = self.field
        starts = np.array([cell_of_point(o[0]) for opts in nodes for o in opts])
        owner = np.array([k for k, opts in enumerate(nodes) for _ in opts])
        which = np.array([j for opts in nodes for j in range(len(opts))])
        field.compute(self.starts)
        d = field.distance(starts)
        d = np.where(np.isfinite(d), d, -np.inf)
        first = int(np.argmax(d))
        used = np.zeros(len(nodes), bool)
        path = nodes[owner[first]][which[first]]
        used[owner[first]] = True
        parts = [path]
        end = path[-1]
        while not used.all():
            field.compute(end[None])
            d = np.where(used[owner], np.inf, field.distance(starts))
            k = int(np.argmin(d))
            if not np.isfinite(d[k]):
                break  # the rest cannot be reached from here (cannot happen: all reachable)
            leg = field_path(field, starts[k])
            path = nodes[owner[k]][which[k]]
            parts += [leg, path]
            used[owner[k]] = True
            end = path[-1]
        return np.concatenate(parts)

    def _patch_points(self, missed: np.ndarray) -> np.ndarray:
        """Points that cover ``missed`` cells: repeatedly, for the first missed cell (row-major),
        the reachable cell nearest to it with the most clearance available (lane clearance, else
        any reachable), within the check radius; its footprint is struck off."""
        missed = missed.copy()
        pts = []
        spots = [np.argwhere(self.lane_mask), np.argwhere(self.reachable)]
        r = self.check_radius
        none = np.zeros((0, 3))
        while missed.any():
            u = np.argwhere(missed)[0]
            p = None
            for cand in spots:
                d2 = ((cand - u) ** 2).sum(axis=1)
                for k in np.argsort(d2, kind="stable"):
                    if d2[k] > (r - 1.0) ** 2:
                        break
                    q = cand[k] + 0.5
                    seen = not self.line_of_sight or geo.clear_fraction(
                        self.free, none, q[0], q[1], u[0] + 0.5, u[1] + 0.5) >= 1.0  # fmt: skip
                    if seen:
                        p = q
                        break
                if p is not None:
                    break
            if p is None:  # nothing reachable near: the cell itself, if reachable
                p = u + 0.5
            pts.append(p)
            before = missed.sum()
            cover = np.zeros_like(missed)
            cover_disks(p[None], r, self.free, self.line_of_sight, cover)
            missed &= ~cover
            missed[u[0], u[1]] = False  # never loop on a cell no point can cover
            assert missed.sum() < before
        return np.asarray(pts, np.float64).reshape(-1, 2)

    def _detour(self, tour: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The tour with an out-and-back detour to ``p`` from its geodesically nearest point."""
        field = self.field
        field.compute(p[None])
        d = field.distance(cell_of_point(tour))
        k = int(np.argmin(d))
        if not np.isfinite(d[k]):
            return tour
        back = field_path(field, cell_of_point(tour[k]))[::-1]  # from tour[k] towards p
        out = np.concatenate([back, p[None]])
        return np.concatenate([tour[: k + 1], out, out[::-1][1:], tour[k + 1 :]])

    # ------------------------------------------------------------------ 5: the split
    def _split(self) -> None:
        n = len(self.starts)
        tour = self.tour
        cum = arc_lengths(tour)
        total = cum[-1]
        field = self.field
        cells = cell_of_point(tour)
        approach = np.empty((n, len(tour)))
        parents = []  # each robot's field, for its approach path
        for i in range(n):
            field.compute(self.starts, sources=np.arange(n) == i)
            approach[i] = field.distance(cells)
            parents.append(field.parent.copy())
        approach = np.where(np.isfinite(approach), approach, 1e12)
        target = np.full(n, total / n)
        best = None
        for _ in range(BALANCE_ROUNDS):
            bounds = np.searchsorted(cum, np.concatenate([[0.0], np.cumsum(target)[:-1]]))
            bounds = np.concatenate([bounds, [len(tour)]])
            bounds = np.maximum.accumulate(np.clip(bounds, 0, len(tour)))
            pieces = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
            load, assign, forward = self._assign(pieces, cum, approach)
            worst = max(load)
            if best is None or worst < best[0] - 1e-9:
                best = (worst, pieces, assign, forward)
            mean = float(np.mean(load))
            target = np.maximum(target + 0.5 * (mean - np.asarray(load)), 0.0)
            if target.sum() <= 0:
                break
            target *= total / target.sum()
        _, pieces, assign, forward = best
        self.pieces = pieces
        self.routes = [None] * n
        self.load = np.zeros(n)
        for c, (a, b) in enumerate(pieces):
            i = assign[c]
            piece = tour[a:b] if forward[c] else tour[a:b][::-1]
            if len(piece) == 0:
                self.routes[i] = self.starts[i][None].copy()
                continue
            if approach[i, a if forward[c] else b - 1] < 1e12:
                lead = field_path(field, cell_of_point(piece[0]), parents[i])[:-1]
            else:  # another component than the robot's: it will find no way and stay
                lead = np.zeros((0, 2))
            self.routes[i] = densify(np.concatenate([self.starts[i][None], lead, piece]))
            self.load[i] = arc_lengths(self.routes[i])[-1]

    def _assign(self, pieces, cum, approach):
        """Robot per piece and direction minimising the largest load (approach + length)."""
        n = len(pieces)
        length = np.array([cum[b - 1] - cum[a] if b > a else 0.0 for a, b in pieces])
        fwd = np.array([[approach[i, a] if b > a else 0.0 for a, b in pieces] for i in range(n)])
        rev = np.array([[approach[i, b - 1] if b > a else 0.0 for a, b in pieces]
                        for i in range(n)])  # fmt: skip
        near = np.minimum(fwd, rev)
        cost = near + length[None, :]  # cost[i, c]: robot i on piece c
        if n <= MAX_BRUTE_FORCE:
            best = None
            for perm in itertools.permutations(range(n)):  # perm[c] = robot on piece c
                loads = cost[list(perm), np.arange(n)]
                key = (loads.max(), loads.sum())
                if best is None or key < best[0]:
                    best = (key, perm)
            assign = list(best[1])
        else:
            rows, cols = linear_sum_assignment(cost)
            assign = [0] * n
            for r, c in zip(rows, cols, strict=True):
                assign[c] = int(r)
        load = [float(cost[assign[c], c]) for c in range(n)]
        forward = [bool(fwd[assign[c], c] <= rev[assign[c], c]) for c in range(n)]
        return load, assign, forward


def _off_chord(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance of ``points`` from the segment a-b."""
    ab = b - a
    den = float(ab @ ab)
    t = np.clip((points - a) @ ab / den, 0.0, 1.0) if den > 0 else np.zeros(len(points))
    return float(np.hypot(*(points - a - t[:, None] * ab).T).max())


# ---------------------------------------------------------------------------- the policy
class BoustrophedonPlanner(ScriptedPolicy):
    """S4: boustrophedon decomposition of the known map, one tour split among the robots,
    followed along geodesic paths (module docstring; ``docs/controllers.md`` §6a).

    Parameters (keyword only):
        overlap: lane spacing ``overlap * 2 * R`` (0.95, as the lawnmower), R the vision radius
            (``sweep_radius``: planned for the disk sensor).
        clearance: metres from every wall and the map edge a lane keeps (None: ``speed / 2 + 1``).
        finished: what a robot does once its piece is done: "help" (geodesic nearest-frontier
            over what is left) or "stop" (stay).
        skip_explored: skip route stretches whose cells are all explored already, and finish
            when the rest of the route would cover nothing new (True); False: sweep in full.
    """

    name = "boustrophedon"

    def __init__(self, *, overlap: float = 0.95, clearance: float | None = None,
                 finished: str = "help", skip_explored: bool = True):  # fmt: skip
        check_positive("overlap", overlap)
        if clearance is not None:
            check_positive("clearance", clearance)
        check_choice("finished", finished, FINISHED)
        check_bool("skip_explored", skip_explored)
        self.overlap = float(overlap)
        self.clearance = clearance
        self.finished = finished
        self.skip_explored = bool(skip_explored)
        self.plan: Plan | None = None

    per_robot_state = ("progress", "done")

    def reset(self, env, seed):
        super().reset(env, seed)
        s = self.scenario
        base = getattr(env, "unwrapped", env)
        world = base.world
        self.sweep_radius, check = sweep_radius(s)
        self.spacing = self.overlap * 2.0 * self.sweep_radius
        clearance = s.speed / 2.0 + 1.0 if self.clearance is None else float(self.clearance)
        free = world.free
        self.plan = Plan(free, s.obstacles, world.positions, check, s.speed, self.spacing,
                         clearance, line_of_sight=bool(getattr(s, "line_of_sight", False)))  # fmt: skip
        self.routes = self.plan.routes
        self.cums = [arc_lengths(r) for r in self.routes]
        n = s.n_robots
        self.progress = np.zeros(n, np.int64)
        # a route point counts as reached this close: exactly where the robot can stop, else
        # within half a step (as the lawnmower's waypoints)
        self.reach = FOLLOW_DEVIATION if self.codec.can_stop else s.speed / 2.0
        self.done = np.zeros(n, bool)
        self.field = self.plan.field
        self.thetas = -math.pi + 2.0 * math.pi * np.arange(72) / 72
        self.first = []  # per robot: (W, H) index of the route point that first covers each cell
        if self.skip_explored:
            for route in self.routes:
                first = np.full(free.shape, -1, np.int64)
                first_cover(route, self.plan.check_radius, self.plan.free,
                            self.plan.line_of_sight, first)  # fmt: skip
                self.first.append(first)

    def act(self, observations, world):
        """Every live robot's action; each robot's own view under limited communication."""
        return self.act_each(observations, world, self._act)

    def _act(self, observations, world):
        P, th = world.positions, world.headings
        out = {}
        helpers = []
        unexplored = self.plan.free & ~world.explored if self.skip_explored else None
        for agent in self.live_agents(observations):
            i = self.index[agent]
            wanted = None if self.done[i] else self._follow(i, P, th, unexplored)
            if self.done[i] and self.finished == "help":
                helpers.append(agent)
                continue
            out[agent] = geo.encode(self.codec, wanted, th[i])
        if helpers:
            cells, _ = frontier_cells(world)
            for agent in helpers:
                i = self.index[agent]
                wanted = None
                if len(cells):
                    self.field.compute(P, sources=np.arange(len(P)) == i, targets=cells)
                    d = self.field.distance(cells)
                    if np.isfinite(d).any():
                        wanted = geo.motion(self.field, i, cells[int(np.argmin(d))], P,
                                            self.scenario.speed)  # fmt: skip
                out[agent] = geo.encode(self.codec, self._safe(i, wanted, P, th), th[i])
        return out

    def _follow(self, i, P, th, unexplored=None):
        """Robot i's wanted motion along its route (module docstring, 6); marks it done at the
        route's end, or with ``unexplored`` (``skip_explored``) once no unexplored cell is left
        that the rest of its route would be the first to cover, skipping ahead to the first
        point that would."""
        route, cum = self.routes[i], self.cums[i]
        v = self.scenario.speed
        p = P[i]
        j = int(self.progress[i])
        m = len(route)
        if unexplored is not None:
            first = self.first[i][unexplored]
            first = first[first >= j]
            if len(first) == 0:
                self.done[i] = True
                return None
            j = max(j, int(first.min()))
        hi = int(np.searchsorted(cum, cum[j] + 2.0 * v, side="right"))
        window = route[j:hi]
        d = np.hypot(*(window - p).T)
        reached = np.flatnonzero(d <= self.reach)
        if len(reached):  # the farthest point ahead the robot is at (a corner it has turned)
            j += int(reached[-1])
        elif d.min() <= v:  # else the nearest, if the robot is on the route at all
            j += int(np.argmin(d))
        self.progress[i] = j
        tol = 1e-3 if self.codec.can_stop else v / 2.0
        if j >= m - 1 and math.hypot(*(route[-1] - p)) <= tol:
            self.done[i] = True
            return None
        end = int(np.searchsorted(cum, cum[j] + v, side="right"))
        end = max(min(end, m), j + 1)
        target = None
        free, obst = self.field.free, self.field.obstacles
        for t in range(j, end):
            q = route[t]
            if geo.clear_fraction(free, obst, float(p[0]), float(p[1]), float(q[0]),
                                  float(q[1])) < 1.0:  # fmt: skip
                break
            if t > j + 1 and _off_chord(route[j + 1 : t], p, q) > FOLLOW_DEVIATION:
                break  # the route turns: go to the corner first, so the sweep's ends are swept
            target = q
        if target is None or math.hypot(*(target - p)) < 1e-9:
            if j + 1 < m and target is not None:
                target = route[j + 1]
            else:  # off the route: back to it along the geodesic path
                self.field.compute(P, sources=np.arange(len(P)) == i,
                                   targets=cell_of_point(route[j])[None])  # fmt: skip
                return self._safe(i, geo.motion(self.field, i, cell_of_point(route[j]), P, v),
                                  P, th)  # fmt: skip
        dx, dy = target[0] - p[0], target[1] - p[1]
        wanted = (math.atan2(dy, dx), min(1.0, math.hypot(dx, dy) / v))
        return self._safe(i, wanted, P, th)

    def _safe(self, i, wanted, P, th):
        """The wanted motion, or where its step would leave free space the nearest heading of 72
        whose step does not (at constant speed the step is always a whole one)."""
        if wanted is None:
            return None
        v = self.scenario.speed
        length = v * (wanted[1] if self.codec.can_stop else 1.0)
        free, obst = self.field.free, self.field.obstacles
        cand = np.concatenate([[wanted[0]], self.thetas])
        moves = geo.achieved_headings(self.codec, cand, float(th[i]))
        ok = np.empty(len(cand), np.bool_)
        geo.clear_steps(free, obst, float(P[i, 0]), float(P[i, 1]), moves[:1], float(length), ok)
        if ok[0]:
            return wanted
        geo.clear_steps(free, obst, float(P[i, 0]), float(P[i, 1]), moves, float(length), ok)
        if not ok.any():
            return wanted
        dev = np.abs(wrap_differences(cand - wanted[0]))
        k = int(np.argmin(np.where(ok, dev, np.inf)))
        return float(cand[k]), wanted[1]
