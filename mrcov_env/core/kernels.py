"""numba kernels for the hot loops of a world step: motion, sensing, collisions, Voronoi labels.

Everything here works on plain arrays so it can be compiled (and cached) by numba. Grids are indexed
``[ix, iy]``; cell ``(ix, iy)`` has its centre at ``(ix + 0.5, iy + 0.5)``. The shared observation
planes are padded by ``pad`` cells on every side so that observation crops are plain slices; the map
interior of a plane is ``plane[pad:pad + width, pad:pad + height]``.

Each kernel has a plain numpy counterpart in ``reference.py`` and is tested against it.
"""

import math

import numpy as np
from numba import njit

from mrcov_env.core.geometry import footprint_box, sector_quality_at, wrap_angle
from mrcov_env.core.line_of_sight import MEMO, hidden_run, surely_through, walk

# Indices of the shared uint8 planes (map-wide, padded) that sensing keeps up to date.
EXPLORED, FRONTIER, GAIN, OBSTACLE, MINES = 0, 1, 2, 3, 4
N_SHARED_PLANES = 5
# Cells: how close an own-cell bound may come to a cell centre before own_intervals asks the
# exact test. With robots at least 0.5 m apart in y on maps of up to MAX_MAP_SIDE = 4096 m, the
# bounds' and the exact test's rounding errors are below 1e-7 cells.
BOUND_SLACK = 1e-6

SENSOR_DISK, SENSOR_SECTOR = 0, 1
UNICYCLE, HOLONOMIC = 0, 1


@njit(cache=True, nogil=True)
def _segment_hit(x0, y0, dx, dy, ox, oy, r):
    """Smallest t in [0, 1] at which x0 + t*dx enters the circle (ox, oy, r); 2.0 if it never does."""
    fx, fy = x0 - ox, y0 - oy
    a = dx * dx + dy * dy
    c = fx * fx + fy * fy - r * r
    if c <= 0.0:  # already touching or inside: may only move outward
        return 0.0 if (fx * dx + fy * dy) < 0.0 else 2.0
    if a == 0.0:
        return 2.0
    b = 2.0 * (fx * dx + fy * dy)
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return 2.0
    t = (-b - math.sqrt(disc)) / (2.0 * a)
    if 0.0 <= t <= 1.0:
        return t
    return 2.0


@njit(cache=True, nogil=True)
def move(positions, headings, controls, kinematics, width, height, obstacles, distance, blocked):
    """Move every robot in place by its control; returns nothing, fills ``distance`` and ``blocked``.

    unicycle controls are (turn [rad], speed [m]): turn first, then drive along the new heading
    (thesis eq. 2.6, one Euler step). holonomic controls are (vx [m], vy [m], yaw [rad]) (eq. 4.1-4.3).
    Map edges and obstacles as in ``advance``. The differential drive moves in ``dynamics.py``.
    """
    n = positions.shape[0]
    for i in range(n):
        if kinematics == UNICYCLE:
            th = wrap_angle(headings[i] + controls[i, 0])
            headings[i] = th
            dx = controls[i, 1] * math.cos(th)
            dy = controls[i, 1] * math.sin(th)
        else:
            headings[i] = wrap_angle(headings[i] + controls[i, 2])
            dx = controls[i, 0]
            dy = controls[i, 1]
        distance[i], blocked[i], _ = advance(positions, i, dx, dy, width, height, obstacles)


@njit(cache=True, nogil=True)
def advance(positions, i, dx, dy, width, height, obstacles):
    """Move robot i by (dx, dy) in place; returns (distance moved, stopped by an obstacle, clamped
    by the map edge). The map edge clamps the target; an obstacle stops the robot where the segment
    first touches it, so no move can pass through one."""
    x0, y0 = positions[i, 0], positions[i, 1]
    tx = min(max(x0 + dx, 0.0), float(width))
    ty = min(max(y0 + dy, 0.0), float(height))
    clamped = tx != x0 + dx or ty != y0 + dy
    dx, dy = tx - x0, ty - y0
    t = 1.0
    hit = False
    for k in range(obstacles.shape[0]):
        tk = _segment_hit(x0, y0, dx, dy, obstacles[k, 0], obstacles[k, 1], obstacles[k, 2])
        if tk < t or (tk <= 1.0 and tk == t):
            t = tk
            hit = True
    if hit:
        # stop just short of the contact point so the robot stays outside the obstacle
        seg = math.sqrt(dx * dx + dy * dy)
        t = max(0.0, t - 1e-6 / seg) if seg > 0.0 else 0.0
    positions[i, 0] = x0 + t * dx
    positions[i, 1] = y0 + t * dy
    return t * math.sqrt(dx * dx + dy * dy), hit, clamped


@njit(cache=True, nogil=True)
def _mark_explored(
    ix,
    iy,
    robot,
    pad,
    planes,
    mine_grid,
    find_mines,
    mine_finder,
    new_cells,
    gcounts,
    gplanes,
    gfree,
    factor,
):
    """Mark one free, unexplored cell explored; keep frontier, mines and global planes in step."""
    width = mine_grid.shape[0]
    height = mine_grid.shape[1]
    px, py = ix + pad, iy + pad
    planes[EXPLORED, px, py] = 255
    new_cells[robot] += 1
    bx, by = ix // factor, iy // factor
    gcounts[0, bx, by] += 1
    gplanes[EXPLORED, bx, by] = (255 * gcounts[0, bx, by]) // gfree[bx, by]
    if planes[FRONTIER, px, py] != 0:
        planes[FRONTIER, px, py] = 0
        gcounts[1, bx, by] -= 1
        if gcounts[1, bx, by] == 0:
            gplanes[FRONTIER, bx, by] = 0
    # Unexplored free 8-neighbours become frontier (cells outside the map are skipped: with
    # edge-replicated padding they would only repeat cells inside it).
    for ddx in range(-1, 2):
        nx = ix + ddx
        if nx < 0 or nx >= width:
            continue
        for ddy in range(-1, 2):
            ny = iy + ddy
            if ny < 0 or ny >= height:
                continue
            qx, qy = nx + pad, ny + pad
            if (
                planes[EXPLORED, qx, qy] == 0
                and planes[OBSTACLE, qx, qy] == 0
                and planes[FRONTIER, qx, qy] == 0
            ):
                planes[FRONTIER, qx, qy] = 255
                cbx, cby = nx // factor, ny // factor
                gcounts[1, cbx, cby] += 1
                gplanes[FRONTIER, cbx, cby] = 255
    m = mine_grid[ix, iy]
    if find_mines and m >= 0 and mine_finder[m] < 0:
        mine_finder[m] = robot
        planes[MINES, px, py] = 255
        gplanes[MINES, bx, by] = 255
        return 1
    return 0


@njit(cache=True, nogil=True)
def sense(
    positions,
    headings,
    sensor,
    radius,
    half_angle,
    threshold,
    pad,
    planes,
    quality,
    mine_grid,
    mine_finder,
    new_cells,
    gcounts,
    gplanes,
    gfree,
    factor,
    sensed,
    incremental,
    line_of_sight=False,
):
    """Sense from every robot's pose, in robot order; count each robot's newly explored cells.

    ``sensed`` (N, 2): the poses the last sensing was made from; with ``incremental`` (a step,
    not a reset) the disk sensor skips, column by column, the cells at least a cell inside that
    last disk: they were explored then (or are obstacles), so the full scan would skip each of
    them too, and the result is the same to the bit; only the cells a move can bring into range
    are visited.

    disk: a cell is explored when its centre lies within ``radius``; a mine is found with its cell.
    sector: each cell in the footprint accumulates ``q = 1 - (1 - q)(1 - p)`` with the quality
    ``p = (d - R)^2 (alpha - Theta)^2 / (R^2 Theta^2)`` (docs/controllers.md §5a) and is explored once
    ``q >= threshold``; its mines are found by ``detect_mines_sector`` instead, by chance.
    A newly explored cell is credited to the first robot (lowest index) that explores it.
    Returns the number of mines found.

    ``line_of_sight``: a robot senses a cell only if it sees the cell's centre
    (``core.line_of_sight.sees``: the segment touches no blocked cell but the robot's own;
    docs/sensing.md); a sector robot adds quality only to the unexplored cells it sees. The
    incremental skip is then off (a cell inside the last disk may have been hidden from the last
    pose and be seen from this one): every unexplored free cell of the footprint is tested, first
    against the walls that hid the robot's last cells tested (``memo``), whose hidden cells of a
    column are then settled together (``hidden_run``), else by the grid walk (``walk``).
    """
    found = 0
    width = mine_grid.shape[0]
    height = mine_grid.shape[1]
    r2 = radius * radius
    obstacle = planes[OBSTACLE]
    memo = np.full((MEMO, 4), -1, np.int64)  # the blocked cells that hid the last cells tested
    for i in range(positions.shape[0]):
        memo[:] = -1
        x, y = positions[i, 0], positions[i, 1]
        ch, sh = math.cos(headings[i]), math.sin(headings[i])
        ix0, ix1, iy0, iy1 = footprint_box(x, y, radius, width, height)
        for ix in range(ix0, ix1 + 1):
            dx = ix + 0.5 - x
            # The cells within the radius form one run of iy; a cell wider on each side covers
            # any rounding, and the exact test below decides.
            half = math.sqrt(max(r2 - dx * dx, 0.0))
            lo = max(iy0, int(math.floor(y - half - 0.5)) - 1)
            hi = min(iy1, int(math.ceil(y + half - 0.5)) + 1)
            skip_lo, skip_hi = hi + 1, hi  # none: the whole run is scanned
            hidden_to = lo - 1  # line of sight: the cells lo .. hidden_to are hidden
            if incremental and sensor == SENSOR_DISK and not line_of_sight:
                dxo = ix + 0.5 - sensed[i, 0]
                rest = r2 - dxo * dxo
                if (
                    rest > 4.0
                ):  # |dy| <= half_old - 1 gives d^2 <= r^2 - 3: inside, whatever rounding
                    half_old = math.sqrt(rest)
                    skip_lo = int(math.ceil(sensed[i, 1] - half_old - 0.5)) + 1
                    skip_hi = int(math.floor(sensed[i, 1] + half_old - 0.5)) - 1
            for part in range(2):
                if part == 0:
                    a0, a1 = lo, min(hi, skip_lo - 1)
                elif skip_lo <= skip_hi:
                    a0, a1 = max(lo, skip_hi + 1), hi
                else:
                    break
                for iy in range(a0, a1 + 1):
                    if sensor == SENSOR_DISK and planes[EXPLORED, ix + pad, iy + pad] != 0:
                        continue  # nothing left to do (obstacle cells are never explored)
                    dy = iy + 0.5 - y
                    d2 = dx * dx + dy * dy
                    if d2 > r2:
                        continue
                    if planes[OBSTACLE, ix + pad, iy + pad] != 0:
                        continue
                    if sensor == SENSOR_SECTOR:
                        p = sector_quality_at(dx, dy, ch, sh, radius, half_angle)
                        if p <= 0.0:
                            continue
                        if line_of_sight and planes[EXPLORED, ix + pad, iy + pad] != 0:
                            continue
                    if line_of_sight:
                        # core.line_of_sight.sees, its memo's test written out (as a call it
                        # costs twice as much), and a wall that surely hides this cell tried on
                        # the rest of the column at once
                        if iy <= hidden_to:
                            continue
                        hidden = False
                        if memo[0, 0] >= 0:
                            inv_dx = 1.0 / dx if dx != 0.0 else 0.0
                            inv_dy = 1.0 / dy if dy != 0.0 else 0.0
                            for k in range(MEMO):
                                bx, by = memo[k, 0], memo[k, 1]
                                if bx < 0:
                                    break
                                wx, wy = memo[k, 2] + 1 - bx, memo[k, 3] + 1 - by
                                if surely_through(x, y, dx, dy, inv_dx, inv_dy, bx, by, wx, wy):
                                    hidden = True
                                    hidden_to = hidden_run(x, y, ix, iy, a1, bx, by, wx, wy)
                                    break
                        if hidden or not walk(obstacle, pad, x, y, ix, iy, memo):
                            continue
                    if sensor == SENSOR_SECTOR:
                        quality[ix, iy] = 1.0 - (1.0 - quality[ix, iy]) * (1.0 - p)
                        if quality[ix, iy] < threshold:
                            continue
                    if planes[EXPLORED, ix + pad, iy + pad] == 0:
                        found += _mark_explored(
                            ix,
                            iy,
                            i,
                            pad,
                            planes,
                            mine_grid,
                            sensor == SENSOR_DISK,
                            mine_finder,
                            new_cells,
                            gcounts,
                            gplanes,
                            gfree,
                            factor,
                        )
    return found


@njit(cache=True, nogil=True)
def pair_collisions(positions, collision_distance, counts):
    """Count, per robot, the other robots closer than ``collision_distance``; return the pair count
    and the minimum pairwise distance (inf for a single robot)."""
    n = positions.shape[0]
    pairs = 0
    dmin = np.inf
    for i in range(n):
        counts[i] = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            d = math.sqrt(dx * dx + dy * dy)
            if d < dmin:
                dmin = d
            if d < collision_distance:
                counts[i] += 1
                counts[j] += 1
                pairs += 1
    return pairs, dmin


@njit(cache=True, nogil=True)
def _nearest(positions, cx, cy):
    """Index of the robot nearest to (cx, cy), ties to the lowest index (``argmin`` exactly)."""
    best = 0
    dx = cx - positions[0, 0]
    dy = cy - positions[0, 1]
    bd = dx * dx + dy * dy
    for j in range(1, positions.shape[0]):
        dx = cx - positions[j, 0]
        dy = cy - positions[j, 1]
        d = dx * dx + dy * dy
        if d < bd:
            bd = d
            best = j
    return best


@njit(cache=True, nogil=True)
def voronoi_labels(positions, width, height, spacing):
    """Label of every point ``((ix + .5) * spacing, (iy + .5) * spacing)``: index of the nearest
    robot, ties to the lowest index (exactly ``argmin`` of the squared distances; robot by robot
    over a whole column, a strictly smaller distance wins, which the compiler vectorises)."""
    out = np.zeros((width, height), np.int32)
    best = np.empty(height)
    cy = (np.arange(height) + 0.5) * spacing
    for ix in range(width):
        cx = (ix + 0.5) * spacing
        dx = cx - positions[0, 0]
        for iy in range(height):
            dy = cy[iy] - positions[0, 1]
            best[iy] = dx * dx + dy * dy
        row = out[ix]
        for j in range(1, positions.shape[0]):
            dx = cx - positions[j, 0]
            yj = positions[j, 1]
            for iy in range(height):
                dy = cy[iy] - yj
                d = dx * dx + dy * dy
                closer = d < best[iy]
                best[iy] = d if closer else best[iy]
                row[iy] = j if closer else row[iy]
    return out


@njit(cache=True, nogil=True)
def voronoi_labels_of_cells(positions, cells):
    """Voronoi label of each cell ``cells[k] = (ix, iy)`` (same rule as ``voronoi_labels``)."""
    out = np.empty(cells.shape[0], np.int32)
    for k in range(cells.shape[0]):
        out[k] = _nearest(positions, cells[k, 0] + 0.5, cells[k, 1] + 0.5)
    return out


@njit(cache=True, nogil=True)
def _owns(positions, i, near, k, cx, cy):
    """Exact test: robot i is the nearest robot to (cx, cy) among ``near[:k]``, ties to lower index."""
    dx = cx - positions[i, 0]
    dy = cy - positions[i, 1]
    di = dx * dx + dy * dy
    for m in range(k):
        j = near[m]
        dx = cx - positions[j, 0]
        dy = cy - positions[j, 1]
        dj = dx * dx + dy * dy
        if dj < di or (dj == di and j < i):
            return False
    return True


@njit(cache=True, nogil=True)
def own_intervals(positions, i, x0, y0, size_x, size_y, lo_out, hi_out):
    """Robot i's Voronoi cell on the ``size_x`` x ``size_y`` crop whose corner is map cell
    ``(x0, y0)``: crop column a holds it at rows ``lo_out[a] .. hi_out[a]`` (none where
    ``lo_out[a] > hi_out[a]``), the bisector bounds of each column settled by the exact nearest-robot
    test (the arithmetic of ``voronoi_labels``, ties to the lower index). A Voronoi cell is convex, so each column is one interval: the own cell
    costs O(robots) per column, not per cell, and a coarse crop is drawn from the intervals."""
    n = positions.shape[0]
    xi, yi = positions[i, 0], positions[i, 1]
    reach = math.sqrt(float(size_x * size_x + size_y * size_y)) + 2.0
    near = np.empty(n, np.int64)
    k = 0
    for j in range(n):
        if j != i:
            dx = positions[j, 0] - xi
            dy = positions[j, 1] - yi
            if dx * dx + dy * dy <= reach * reach:
                near[k] = j
                k += 1
    if k == 0:  # no robot can own a cell of the crop
        for a in range(size_x):
            lo_out[a], hi_out[a] = 0, size_y - 1
        return
    slope = np.empty(k)
    inv = np.empty(k)
    c0 = np.empty(k)
    c1 = np.empty(k)
    sharp = True  # every bisector's bound exact to BOUND_SLACK (no robot within 0.5 m in y)
    for m in range(k):
        xj, yj = positions[near[m], 0], positions[near[m], 1]
        slope[m] = 2.0 * (yi - yj)
        inv[m] = 1.0 / slope[m] if slope[m] != 0.0 else 0.0
        c0[m] = xj * xj - xi * xi + yj * yj - yi * yi
        c1[m] = -2.0 * (xj - xi)
        sharp = sharp and abs(slope[m]) >= 1.0
    for a in range(size_x):
        lo_out[a], hi_out[a] = 0, -1
        cx = x0 + a + 0.5
        lo_y, hi_y = -np.inf, np.inf
        for m in range(k):
            c = c0[m] + c1[m] * cx
            if slope[m] > 0.0:
                lo_y = max(lo_y, -c * inv[m])
            elif slope[m] < 0.0:
                hi_y = min(hi_y, -c * inv[m])
            elif c < 0.0:
                lo_y, hi_y = np.inf, -np.inf
        fl = min(max(lo_y - y0 - 0.5, -2.0), size_y + 2.0)
        fh = min(max(hi_y - y0 - 0.5, -2.0), size_y + 2.0)
        lo = max(int(math.ceil(fl)), 0)
        hi = min(int(math.floor(fh)), size_y - 1)
        if lo <= hi:
            # A sharp bound farther than BOUND_SLACK from a cell centre, or off the crop, rounded
            # to the right cell: the exact test settles only the ends a bound comes close to.
            if not sharp or (fl >= -0.5 and abs(fl - round(fl)) <= BOUND_SLACK):
                while lo <= hi and not _owns(positions, i, near, k, cx, y0 + lo + 0.5):
                    lo += 1
                while lo > 0 and _owns(positions, i, near, k, cx, y0 + lo - 0.5):
                    lo -= 1
            if not sharp or (fh <= size_y - 0.5 and abs(fh - round(fh)) <= BOUND_SLACK):
                while hi >= lo and not _owns(positions, i, near, k, cx, y0 + hi + 0.5):
                    hi -= 1
                while hi >= lo and hi < size_y - 1 and _owns(positions, i, near, k, cx,
                                                                y0 + hi + 1.5):  # fmt: skip
                    hi += 1
        else:
            # The interval is empty, unless rounding hid a cell next to where the bounds cross
            # (bound errors are ~1e-11 m, so a gap of more than a cell is a truly empty column).
            if not (lo_y - hi_y < 2.0):
                continue
            seed = -1
            for b in range(max(min(lo, hi) - 1, 0), min(max(lo, hi) + 2, size_y)):
                if _owns(positions, i, near, k, cx, y0 + b + 0.5):
                    seed = b
                    break
            if seed < 0:
                continue
            lo = hi = seed
            while hi < size_y - 1 and _owns(positions, i, near, k, cx, y0 + hi + 1.5):
                hi += 1
        lo_out[a], hi_out[a] = lo, hi


@njit(cache=True, nogil=True)
def own_cell_crop(positions, i, x0, y0, out):
    """Fill ``out[a, b] = 255`` where map cell ``(x0 + a, y0 + b)`` belongs to robot i's Voronoi
    cell (:func:`own_intervals` drawn at 1 m; equal to the brute-force ``voronoi_labels``)."""
    size_x, size_y = out.shape
    lo = np.empty(size_x, np.int64)
    hi = np.empty(size_x, np.int64)
    own_intervals(positions, i, x0, y0, size_x, size_y, lo, hi)
    for a in range(size_x):
        out[a, :] = 0
        out[a, lo[a] : hi[a] + 1] = 255
