"""Plain numpy reference implementations of sensing, frontier, Voronoi labels, the VIG update,
line of sight and radio links, and shortest free paths on the grid.

Full-grid recomputation, written to be obviously right rather than fast: the incremental numba
kernels in ``kernels.py``, ``gain.py``, ``line_of_sight.py``, ``radio.py`` and ``paths.py`` are tested against
these on many random worlds (line of sight from its definition, in exact rational arithmetic).
"""

import heapq
import math

import numpy as np

from mrcov_env.core.kernels import GAIN


def cell_centres(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates, each of shape (width, height), indexed [ix, iy]."""
    cx, cy = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5, indexing="ij")
    return cx, cy


def disk_footprint(positions: np.ndarray, radius: float, width: int, height: int) -> np.ndarray:
    """Cells whose centre lies within ``radius`` of any robot."""
    cx, cy = cell_centres(width, height)
    hit = np.zeros((width, height), bool)
    for x, y in positions:
        hit |= (cx - x) ** 2 + (cy - y) ** 2 <= radius * radius
    return hit


def sector_quality(positions, headings, radius, half_angle, width, height) -> np.ndarray:
    """Per-robot quality p_i(q), shape (N, width, height) (docs/controllers.md §5a, unsigned angle)."""
    cx, cy = cell_centres(width, height)
    out = np.zeros((len(positions), width, height))
    for i, ((x, y), th) in enumerate(zip(positions, headings, strict=True)):
        dx, dy = cx - x, cy - y
        d = np.hypot(dx, dy)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = (dx * np.cos(th) + dy * np.sin(th)) / d
        alpha = np.where(d < 1e-9, 0.0, np.arccos(np.clip(c, -1.0, 1.0)))
        inside = (d <= radius) & (alpha <= half_angle)
        p = (d - radius) ** 2 * (alpha - half_angle) ** 2 / (radius**2 * half_angle**2)
        out[i] = np.where(inside, p, 0.0)
    return out


def frontier(explored: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Unexplored free cells with an explored 8-neighbour, edge-replicated padding (docs/controllers.md §0)."""
    padded = np.pad(explored, 1, mode="edge")
    w, h = explored.shape
    any_neighbour = np.zeros_like(explored)
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx or dy:
                any_neighbour |= padded[1 + dx : 1 + dx + w, 1 + dy : 1 + dy + h]
    return free & ~explored & any_neighbour


def voronoi_labels(positions: np.ndarray, width: int, height: int) -> np.ndarray:
    """Index of the nearest robot for every cell centre, ties to the lowest index."""
    cx, cy = cell_centres(width, height)
    d2 = (cx[None] - positions[:, 0, None, None]) ** 2 + (
        cy[None] - positions[:, 1, None, None]
    ) ** 2
    return np.argmin(d2, axis=0).astype(np.int32)


def add_gaussians(total, rows, n_rows, found, new, explored, unit, r, max_amplitude, box):
    """The VIG update of ``gain.add_gaussians`` as it first was: each new mine counts the found
    mines within ``r`` by scanning all of them, O(found x new).

    Plain loops over ``math`` functions only, so that ``numba.njit`` compiles it unchanged: the
    compiled copy is the bit-exact oracle of the kernel (numba's ``math.hypot`` is the C
    library's, Python's rounds differently in rare ties; on cell-centre inputs, the callers',
    the two agree)."""
    density = len(found) / max(explored, 1)  # running mean, mines per m^2
    w, h = total.shape
    changed = False
    for m in range(len(new)):
        x, y = new[m, 0], new[m, 1]
        if unit:
            amplitude = 1.0
        else:
            n_near = 0
            for j in range(len(found)):
                if math.hypot(found[j, 0] - x, found[j, 1] - y) <= r:
                    n_near += 1
            rel = n_near / (density * math.pi * r * r)
            if n_near < 2 or rel < 1.0:
                continue
            amplitude = min(max_amplitude, rel)
        k = n_rows[0]
        rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3] = x, y, r, amplitude
        n_rows[0] = k + 1
        ix0, ix1 = max(0, int(x - 4 * r)), min(w, int(x + 4 * r) + 1)
        iy0, iy1 = max(0, int(y - 4 * r)), min(h, int(y + 4 * r) + 1)
        two_s2 = 2.0 * r * r
        ey = np.empty(iy1 - iy0)
        for iy in range(iy0, iy1):
            ey[iy - iy0] = math.exp(-((iy + 0.5 - y) ** 2) / two_s2)
        for ix in range(ix0, ix1):
            ex = amplitude * math.exp(-((ix + 0.5 - x) ** 2) / two_s2)
            for iy in range(iy0, iy1):
                total[ix, iy] += ex * ey[iy - iy0]
        if not changed:
            box[0], box[1], box[2], box[3] = ix0, ix1, iy0, iy1
            changed = True
        else:
            box[0], box[1] = min(box[0], ix0), max(box[1], ix1)
            box[2], box[3] = min(box[2], iy0), max(box[3], iy1)
    return changed


def quantise_gain(total, scale, pad, factor, block_cells, planes, gplanes, box) -> None:
    """``gain.quantise_gain`` as it first was: Phi into the GAIN plane cell by cell inside
    ``box``, then each block's mean, its cells summed row by row (plain loops, for ``njit``)."""
    ix0, ix1, iy0, iy1 = box[0], box[1], box[2], box[3]
    w, h = total.shape
    for ix in range(ix0, ix1):
        for iy in range(iy0, iy1):
            planes[GAIN, pad + ix, pad + iy] = np.uint8(min(total[ix, iy] * scale, 255.0))
    f = factor
    for bx in range(ix0 // f, -(-ix1 // f)):
        for by in range(iy0 // f, -(-iy1 // f)):
            acc = 0.0
            for ix in range(bx * f, min(bx * f + f, w)):
                for iy in range(by * f, min(by * f + f, h)):
                    acc += total[ix, iy]
            mean = acc / block_cells[bx, by]
            gplanes[GAIN, bx, by] = np.uint8(min(mean * scale, 255.0))


def count_near(found, new, r):
    """For each new mine, the found mines within ``r`` (``math.hypot(dx, dy) <= r``), by scanning."""
    return np.array(
        [sum(math.hypot(fx - x, fy - y) <= r for fx, fy in found) for x, y in new], np.int64
    )


# ---------------------------------------------------------------------- line of sight and radio
def segment_blocked_runs(blocked: np.ndarray, p, q) -> int:
    """The walls the segment ``p -> q`` crosses on the bool grid ``blocked`` (``[ix, iy]``), from
    the definition in ``core/line_of_sight.py``, in exact rational arithmetic (``Fraction`` of a
    float is exact): every blocked cell other than the two cells holding ``p`` and ``q`` (floor,
    clamped into the map) gives the closed interval of t in [0, 1] where ``p + t (q - p)`` lies in
    its closed square; those that reach past the end points ``t = 0`` and ``t = 1`` are merged
    where they overlap or touch, and the pieces counted. No grid walk: the kernels walk, this
    does not. 0 when the segment is not blocked."""
    from fractions import Fraction

    w, h = blocked.shape
    (x0, y0), (x1, y1) = (float(v) for v in p), (float(v) for v in q)

    def cell(x, y):
        return min(max(math.floor(x), 0), w - 1), min(max(math.floor(y), 0), h - 1)

    own = {cell(x0, y0), cell(x1, y1)}
    if (x0, y0) == (x1, y1):
        return 0
    lo_x, hi_x = max(math.floor(min(x0, x1)) - 1, 0), min(math.floor(max(x0, x1)) + 1, w - 1)
    lo_y, hi_y = max(math.floor(min(y0, y1)) - 1, 0), min(math.floor(max(y0, y1)) + 1, h - 1)
    cand = np.argwhere(blocked[lo_x : hi_x + 1, lo_y : hi_y + 1]) + (lo_x, lo_y)
    if len(cand) == 0:
        return 0
    # a cell's square can touch the segment only if its centre is within sqrt(2) / 2 of it
    c = cand + 0.5
    d = np.array([x1 - x0, y1 - y0])
    t = np.clip(((c - (x0, y0)) @ d) / (d @ d), 0.0, 1.0)
    near = np.hypot(*(c - ((x0, y0) + t[:, None] * d)).T) <= 0.75
    X0, Y0, X1, Y1 = (Fraction(v) for v in (x0, y0, x1, y1))
    DX, DY = X1 - X0, Y1 - Y0
    intervals = []
    for ix, iy in cand[near]:
        if (int(ix), int(iy)) in own:
            continue
        lo, hi = Fraction(0), Fraction(1)
        for start, delta, edge in ((X0, DX, int(ix)), (Y0, DY, int(iy))):
            if delta == 0:
                if not edge <= start <= edge + 1:
                    lo, hi = Fraction(1), Fraction(0)
            else:
                t1, t2 = (edge - start) / delta, (edge + 1 - start) / delta
                lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
        if lo <= hi and hi > 0 and lo < 1:  # meets the segment at a point other than its ends
            intervals.append((lo, hi))
    runs, end = 0, None
    for a, b in sorted(intervals):
        if end is None or a > end:
            runs, end = runs + 1, b
        else:
            end = max(end, b)
    return runs


def sees(blocked: np.ndarray, p, cell) -> bool:
    """Whether a sensor at ``p`` sees the centre of ``cell`` (no wall on the segment)."""
    return segment_blocked_runs(blocked, p, (cell[0] + 0.5, cell[1] + 0.5)) == 0


def visible_disk(position, radius: float, blocked: np.ndarray) -> np.ndarray:
    """Free cells whose centre lies within ``radius`` of ``position`` and which it sees."""
    w, h = blocked.shape
    inside = disk_footprint(np.asarray(position, float)[None], radius, w, h) & ~blocked
    out = np.zeros((w, h), bool)
    for ix, iy in np.argwhere(inside):
        out[ix, iy] = sees(blocked, position, (ix, iy))
    return out


def radio_links(positions, model: str, comm_range: float, blocked: np.ndarray,
                tx_power_dbm: float, frequency_hz: float, wall_loss_db: float,
                sensitivity_dbm: float) -> np.ndarray:  # fmt: skip
    """``core.radio.links`` pair by pair from the definitions (module docstring there)."""
    n = len(positions)
    out = np.zeros((n, n), bool)
    for i in range(n):
        for j in range(i + 1, n):
            d = math.dist(positions[i], positions[j])
            dx, dy = positions[i] - positions[j]
            if dx * dx + dy * dy > comm_range * comm_range:
                continue
            walls = segment_blocked_runs(blocked, positions[i], positions[j])
            if model == "line_of_sight":
                up = walls == 0
            elif model == "multiwall":
                loss = 20 * math.log10(4 * math.pi * max(d, 1.0) * frequency_hz / 299_792_458.0)
                up = tx_power_dbm - loss - walls * wall_loss_db >= sensitivity_dbm
            else:
                up = True
            out[i, j] = out[j, i] = up
    return out


def grid_distances(blocked: np.ndarray, start) -> np.ndarray:
    """Shortest path length from cell ``start`` to every cell over the 8-connected free cells
    (steps 1 and sqrt 2, a diagonal only where both cells beside it are free; the start may be
    blocked); inf where unreachable. Dijkstra with a heap, every cell settled."""
    w, h = blocked.shape
    dist = np.full((w, h), np.inf)
    dist[start] = 0.0
    heap = [(0.0, tuple(start))]
    done = np.zeros((w, h), bool)
    while heap:
        d, (x, y) = heapq.heappop(heap)
        if done[x, y]:
            continue
        done[x, y] = True
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                nx, ny = x + dx, y + dy
                if (dx, dy) == (0, 0) or not (0 <= nx < w and 0 <= ny < h) or blocked[nx, ny]:
                    continue
                if dx and dy and (blocked[x + dx, y] or blocked[x, y + dy]):
                    continue
                v = d + (math.sqrt(2.0) if dx and dy else 1.0)
                if v < dist[nx, ny]:
                    dist[nx, ny] = v
                    heapq.heappush(heap, (v, (nx, ny)))
    return dist
