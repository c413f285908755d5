"""Plain numpy reference implementations of sensing, frontier, Voronoi labels and the VIG update.

Full-grid recomputation, written to be obviously right rather than fast: the incremental numba
kernels in ``kernels.py`` and ``gain.py`` are tested against these on many random worlds.
"""

import math

import numpy as np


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


def count_near(found, new, r):
    """For each new mine, the found mines within ``r`` (``math.hypot(dx, dy) <= r``), by scanning."""
    return np.array(
        [sum(math.hypot(fx - x, fy - y) <= r for fx, fy in found) for x, y in new], np.int64
    )
