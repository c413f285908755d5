"""Plain numpy reference implementations of sensing, frontier and Voronoi labels.

Full-grid recomputation, written to be obviously right rather than fast: the incremental numba
kernels in ``kernels.py`` are tested against these on many random worlds.
"""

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
