"""Line of sight on the grid: which blocked cells a straight segment touches (``line_of_sight``
sensing and the ``radio`` link models; docs/sensing.md).

**The rule.** A segment from ``p`` to ``q`` is blocked by a blocked cell (a map-file wall or a
cell a circular obstacle covers: the world's obstacle plane) when it touches the cell's *closed*
square at a point other than ``p`` and ``q``, unless that cell holds ``p`` or ``q`` (the cell
``(floor x, floor y)``, clamped into the map, as ``scenario.cell_of``; a robot's own cell never
blocks). So a segment that runs exactly through a grid vertex is blocked if any of the four
cells around the vertex is blocked (in particular by either of the two cells it touches only
at the vertex: a diagonal, 8-connected wall is opaque), and a segment that runs along a grid line
is blocked by a blocked cell on either side of it; a segment that only starts or ends on the
boundary of a blocked cell is not blocked by it. Cells outside the map never block.

For sensing, ``q`` is the centre of the cell sensed (:func:`sees`); its own cell is free, and a
robot always sees its own cell's centre. For radio, ``p`` and ``q`` are the two robots and
:func:`walls_crossed` counts the *walls crossed*: the connected pieces of the part of the segment
that lies in blocked closed squares (other than the robots' cells, the end points excluded), so a
wall three cells thick counts once, two walls with a free cell between them twice, and grazing a
wall's corner once; a segment is blocked exactly when it crosses at least one wall.

**How.** Amanatides and Woo's traversal of the cells from ``p``'s cell to ``q``'s, which at each
step crosses the nearer of the next vertical and horizontal grid lines, comparing the crossings'
parameters ``t_x = e_x / |dx|`` and ``t_y = e_y / |dy|`` as the products ``e_x |dy|`` and ``e_y
|dx|`` (``e_x`` the distance from ``p`` to the next line, computed afresh from the line's integer
coordinate at each step, not accumulated): equal products are a vertex. This is exact when those
differences and products are (coordinates with few fractional bits: the cell centres, and starts
on the integer grid), and otherwise decides in double precision only what a segment passing
within about 1e-12 m of a vertex does. ``core.reference.segment_blocked_runs`` computes the same
thing from its definition in exact rational arithmetic; tests/test_line_of_sight.py compares them
on many random maps.

**Shortcuts** (sensing scans a whole disk, most of it hidden behind a few walls): a walk that stops
at a blocked cell remembers the runs of blocked cells through it (``memo``), and the next cells are
first tested against those rectangles (:func:`surely_through`: a point of the segment lies inside
one by a margin far above rounding, so the segment truly crosses a blocked square). The cells of a
column that one rectangle hides form an interval (:func:`hidden_run`), found by a few such tests.
A shortcut only ever concludes "hidden" where the walk would; whatever it does not settle is
walked, so the result is the walk's, cell for cell.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Blocked runs remembered by the caller (``memo``) are tested first: a segment that surely runs
# through one of them (by this margin, in metres, whatever rounding) is blocked without a walk.
_MARGIN = 1e-9
MEMO = 4  # rectangles remembered: a column's and a row's run at each of the last two walls hit
_RUN = 32  # cells a remembered run extends at most on each side of the cell a walk stopped at


def new_memo() -> np.ndarray:
    """An empty ``memo`` for :func:`sees`: int64 (MEMO, 4), rows (ix0, iy0, ix1, iy1) of blocked
    rectangles (cells ix0..ix1 x iy0..iy1), ix0 = -1: none."""
    return np.full((MEMO, 4), -1, np.int64)


@njit(cache=True, nogil=True)
def cell_index(v, n):
    """The cell ``floor(v)`` holding coordinate ``v`` of a map ``n`` cells wide, clamped to
    ``[0, n - 1]`` (the far edge belongs to the last cell)."""
    return min(max(int(math.floor(v)), 0), n - 1)


@njit(cache=True, nogil=True)
def surely_through(x0, y0, dx, dy, inv_dx, inv_dy, bx, by, wx, wy):
    """Whether the segment ``(x0, y0) + t (dx, dy)``, t in [0, 1], surely runs through the open
    rectangle ``[bx, bx + wx] x [by, by + wy]``: the point of the segment halfway through the
    t-interval where it is inside (``inv_dx`` = 1 / dx, 0 if dx = 0; the same for y) lies inside
    the rectangle by ``_MARGIN`` m on every side. The point is computed to within 1e-11 m, so the
    segment truly has a point inside; an end point cannot be one (the own cell and the target are
    not in the rectangle). Sufficient, not necessary: a segment it does not settle is walked."""
    lo, hi = 0.0, 1.0
    if dx != 0.0:
        t1 = (bx - x0) * inv_dx
        t2 = (bx + wx - x0) * inv_dx
        lo = max(lo, min(t1, t2))
        hi = min(hi, max(t1, t2))
    if dy != 0.0:
        t1 = (by - y0) * inv_dy
        t2 = (by + wy - y0) * inv_dy
        lo = max(lo, min(t1, t2))
        hi = min(hi, max(t1, t2))
    if hi < lo:
        return False
    t = 0.5 * (lo + hi)
    px = x0 + t * dx
    py = y0 + t * dy
    return (bx + _MARGIN < px < bx + wx - _MARGIN) and (by + _MARGIN < py < by + wy - _MARGIN)


@njit(cache=True, nogil=True)
def _column_hides(x0, y0, dx, inv_dx, iy, bx, by, wx, wy):
    dy = iy + 0.5 - y0
    return surely_through(x0, y0, dx, dy, inv_dx, 1.0 / dy if dy != 0.0 else 0.0, bx, by, wx, wy)


@njit(cache=True, nogil=True)
def hidden_run(x0, y0, tx, iy, top, bx, by, wx, wy):
    """The last row ``j <= top`` such that the rectangle ``[bx, bx + wx] x [by, by + wy]`` hides
    the centres of cells ``(tx, iy) .. (tx, j)`` from ``(x0, y0)``, given that it surely hides
    ``(tx, iy)``'s (:func:`surely_through`).

    The points ``q`` of a line whose segment from ``p`` runs through an open convex set form an
    interval (the segment from ``p`` to a point between two such points crosses the set's chord
    between their segments), so once two cells of a column are surely hidden by the rectangle,
    so is every cell between them: doubling steps, then bisection, find the last one at the cost
    of a few tests instead of one per cell."""
    dx = tx + 0.5 - x0
    inv_dx = 1.0 / dx if dx != 0.0 else 0.0
    if top > iy and _column_hides(x0, y0, dx, inv_dx, top, bx, by, wx, wy):
        return top  # the common case: the wall hides the rest of the column
    good, step = iy, 1
    bad = top + 1 if top == iy else top
    while good < bad - 1:
        j = min(good + step, bad - 1)
        if _column_hides(x0, y0, dx, inv_dx, j, bx, by, wx, wy):
            good = j
            step *= 2
        else:
            bad = j
            break
    while bad - good > 1:
        j = (good + bad) // 2
        if _column_hides(x0, y0, dx, inv_dx, j, bx, by, wx, wy):
            good = j
        else:
            bad = j
    return good


@njit(cache=True, nogil=True)
def _remember(memo, obstacle, pad, bx, by, ox, oy):
    """Put the blocked runs through cell (bx, by) in front of ``memo``: the column's and the
    row's, each up to ``_RUN`` cells either side, inside the map and short of the own cell
    (ox, oy), which never blocks. A segment through either rectangle's interior touches one of
    its blocked squares at an inner point (through a square or along an edge between two)."""
    width = obstacle.shape[0] - 2 * pad
    height = obstacle.shape[1] - 2 * pad
    lo, hi = by, by
    while (
        lo > max(by - _RUN, 0)
        and obstacle[bx + pad, lo - 1 + pad] != 0
        and not (bx == ox and lo - 1 == oy)
    ):
        lo -= 1
    while (
        hi < min(by + _RUN, height - 1)
        and obstacle[bx + pad, hi + 1 + pad] != 0
        and not (bx == ox and hi + 1 == oy)
    ):
        hi += 1
    left, right = bx, bx
    while (
        left > max(bx - _RUN, 0)
        and obstacle[left - 1 + pad, by + pad] != 0
        and not (left - 1 == ox and by == oy)
    ):
        left -= 1
    while (
        right < min(bx + _RUN, width - 1)
        and obstacle[right + 1 + pad, by + pad] != 0
        and not (right + 1 == ox and by == oy)
    ):
        right += 1
    for k in range(memo.shape[0] - 1, 1, -1):
        memo[k, :] = memo[k - 2, :]
    memo[0, 0], memo[0, 1], memo[0, 2], memo[0, 3] = bx, lo, bx, hi
    memo[1, 0], memo[1, 1], memo[1, 2], memo[1, 3] = left, by, right, by


@njit(cache=True, nogil=True, inline="always")
def sees(obstacle, pad, x0, y0, tx, ty, memo):
    """Whether a sensor at ``(x0, y0)`` sees the centre of the free cell ``(tx, ty)`` (module
    docstring): no blocked cell but the sensor's own touches the segment between them.

    ``obstacle`` is the padded obstacle plane (``planes[OBSTACLE]``, non-zero: blocked; map cell
    ``(ix, iy)`` at ``[ix + pad, iy + pad]``). ``memo`` (:func:`new_memo`, for one sensor
    position: clear it when the sensor moves) holds blocked rectangles to try first: a segment
    that surely runs through one of them is hidden without a walk. A walk that stops at a blocked
    cell puts the runs of blocked cells through it in front, so the next cells of a scan, usually
    hidden by the same wall, are settled by a few products each.
    """
    dx = tx + 0.5 - x0
    dy = ty + 0.5 - y0
    hidden = False
    if memo[0, 0] >= 0:
        inv_dx = 1.0 / dx if dx != 0.0 else 0.0
        inv_dy = 1.0 / dy if dy != 0.0 else 0.0
        for k in range(memo.shape[0]):
            bx, by = memo[k, 0], memo[k, 1]
            if bx < 0:
                break
            wx, wy = memo[k, 2] + 1 - bx, memo[k, 3] + 1 - by
            if surely_through(x0, y0, dx, dy, inv_dx, inv_dy, bx, by, wx, wy):
                hidden = True
                break
    return not hidden and walk(obstacle, pad, x0, y0, tx, ty, memo)


@njit(cache=True, nogil=True)
def walk(obstacle, pad, x0, y0, tx, ty, memo):
    """:func:`sees` by the grid walk (module docstring), remembering the wall it stops at."""
    width = obstacle.shape[0] - 2 * pad
    height = obstacle.shape[1] - 2 * pad
    dx = tx + 0.5 - x0
    dy = ty + 0.5 - y0
    ix = cell_index(x0, width)
    iy = cell_index(y0, height)
    sx = 1 if dx > 0.0 else -1
    sy = 1 if dy > 0.0 else -1
    adx, ady = abs(dx), abs(dy)
    ox, oy = ix, iy
    while True:
        if ix == tx:
            if iy == ty:
                return True
            iy += sy  # the rest of the segment lies in the target's column
        elif iy == ty:
            ix += sx
        else:
            ex = (ix + 1.0 - x0) if sx > 0 else (x0 - ix)  # from p to the next vertical line
            ey = (iy + 1.0 - y0) if sy > 0 else (y0 - iy)
            a = ex * ady  # t_x |dx| |dy|
            b = ey * adx  # t_y |dx| |dy|
            if a < b:
                ix += sx
            elif b < a:
                iy += sy
            else:  # through the vertex: the two cells that touch it only there count too
                if a > 0.0:  # (not at p itself, an end point)
                    if obstacle[ix + sx + pad, iy + pad] != 0:
                        _remember(memo, obstacle, pad, ix + sx, iy, ox, oy)
                        return False
                    if obstacle[ix + pad, iy + sy + pad] != 0:
                        _remember(memo, obstacle, pad, ix, iy + sy, ox, oy)
                        return False
                ix += sx
                iy += sy
        if (ix != tx or iy != ty) and obstacle[ix + pad, iy + pad] != 0:
            _remember(memo, obstacle, pad, ix, iy, ox, oy)
            return False


@njit(cache=True, nogil=True)
def _blocked(obstacle, pad, width, height, ix, iy, ax, ay, bx, by):
    """Whether cell (ix, iy) blocks: inside the map, not an end point's cell, and blocked."""
    if ix < 0 or iy < 0 or ix >= width or iy >= height:
        return False
    if (ix == ax and iy == ay) or (ix == bx and iy == by):
        return False
    return obstacle[ix + pad, iy + pad] != 0


@njit(cache=True, nogil=True)
def walls_crossed(obstacle, pad, x0, y0, x1, y1, limit):
    """The walls the segment from ``(x0, y0)`` to ``(x1, y1)`` crosses (module docstring: the
    connected pieces of it that lie in blocked cells other than the end points' own cells),
    counting up to ``limit`` (1: whether it is blocked at all). ``obstacle`` and ``pad`` as in
    :func:`sees`. Symmetric: ``(x1, y1) -> (x0, y0)`` gives the same count."""
    width = obstacle.shape[0] - 2 * pad
    height = obstacle.shape[1] - 2 * pad
    ax, ay = cell_index(x0, width), cell_index(y0, height)
    bx, by = cell_index(x1, width), cell_index(y1, height)
    dx, dy = x1 - x0, y1 - y0
    if dx == 0.0 and dy == 0.0:
        return 0
    runs = 0
    if (dx == 0.0 and x0 == math.floor(x0)) or (dy == 0.0 and y0 == math.floor(y0)):
        # Along a grid line: the cells on both sides of it touch every point of it. Rows (or
        # columns) in order; consecutive ones share a point, so blocked ones in a row are one wall.
        vertical = dx == 0.0
        line = int(x0) if vertical else int(y0)
        lo, hi = (y0, y1) if vertical else (x0, x1)
        step = 1 if hi > lo else -1
        first = int(math.floor(min(lo, hi)))
        last = int(math.ceil(max(lo, hi))) - 1
        k = first if step > 0 else last
        inside = False
        for _ in range(last - first + 1):
            if vertical:
                here = _blocked(obstacle, pad, width, height, line - 1, k, ax, ay, bx, by) or (
                    _blocked(obstacle, pad, width, height, line, k, ax, ay, bx, by)
                )
            else:
                here = _blocked(obstacle, pad, width, height, k, line - 1, ax, ay, bx, by) or (
                    _blocked(obstacle, pad, width, height, k, line, ax, ay, bx, by)
                )
            if here and not inside:
                runs += 1
                if runs >= limit:
                    return runs
            inside = here
            k += step
        return runs
    ix, iy = ax, ay
    sx = 1 if dx > 0.0 else -1
    sy = 1 if dy > 0.0 else -1
    adx, ady = abs(dx), abs(dy)
    inside = False  # whether the point last crossed lies in a blocked cell (p's cell: exempt)
    while True:
        # the next crossings, if they come before q (t < 1 is e < |d|: q on a line is t = 1)
        ex = (ix + 1.0 - x0) if sx > 0 else (x0 - ix)
        ey = (iy + 1.0 - y0) if sy > 0 else (y0 - iy)
        can_x = dx != 0.0 and ex < adx
        can_y = dy != 0.0 and ey < ady
        if not (can_x or can_y):
            return runs
        side = False
        if can_x and can_y:
            a = ex * ady
            b = ey * adx
            if a < b:
                ix += sx
            elif b < a:
                iy += sy
            else:
                if a > 0.0:
                    side = _blocked(obstacle, pad, width, height, ix + sx, iy, ax, ay, bx, by) or (
                        _blocked(obstacle, pad, width, height, ix, iy + sy, ax, ay, bx, by)
                    )
                ix += sx
                iy += sy
        elif can_x:
            ix += sx
        else:
            iy += sy
        here = _blocked(obstacle, pad, width, height, ix, iy, ax, ay, bx, by)
        if (here or side) and not inside:
            runs += 1
            if runs >= limit:
                return runs
        inside = here


@njit(cache=True, nogil=True)
def sees_cells(obstacle, pad, positions, robots, cells):
    """Bool per pair k: robot ``robots[k]`` (a row of ``positions``) sees the centre of cell
    ``cells[k]`` (:func:`sees`)."""
    out = np.empty(len(robots), np.bool_)
    memo = np.full((MEMO, 4), -1, np.int64)
    last = -1
    for k in range(len(robots)):
        i = robots[k]
        if i != last:  # a memo holds one sensor position's walls
            memo[:] = -1
            last = i
        out[k] = sees(obstacle, pad, positions[i, 0], positions[i, 1], cells[k, 0], cells[k, 1],
                      memo)  # fmt: skip
    return out
