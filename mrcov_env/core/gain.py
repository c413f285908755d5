"""The information-gain field Phi = Phi_static + Phi_dynamic shared by all robots (docs/controllers.md §1-2).

Phi_static is a Gaussian around ``gain_mu``. Phi_dynamic is the thesis's variable information gain:
after each sensing step, a Gaussian of width ``vig_radius`` is added at every newly found mine that
sits in a locally dense spot ("density" mode: at least two found mines within ``vig_radius`` and a
local density at least the running mean, amplitude ``min(vig_max_amplitude, relative density)``), or
at every newly found mine with amplitude 1 ("unit" mode, eq. 5.5 literally).

The update and the requantisation are numba kernels (:func:`add_gaussians`, :func:`quantise_gain`)
that the single world, each robot's knowledge and the batched world (``core.batch``) all call, so
their fields agree to the bit (numpy's vectorised ``exp`` and sums differ from scalar ones in the
last place). The density count (:func:`count_near`) looks up the found mines near each new one
through a grid of cells, O(found + new x r^2) a step instead of O(found x new), with exactly the
counts of the scan over all found mines (``core.reference.add_gaussians``, tests/test_gain.py).
"""

import functools
import math

import numpy as np
from numba import njit

from mrcov_env.core.kernels import GAIN
from mrcov_env.scenario import Scenario


@functools.lru_cache(maxsize=16)
def static_gain(width: int, height: int, centre: tuple, sigma: float) -> np.ndarray:
    """Read-only Phi_static, shared by every field of one scenario."""
    cx, cy = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5, indexing="ij")
    mx, my = centre
    field = np.exp(-((cx - mx) ** 2 + (cy - my) ** 2) / (2.0 * sigma**2))
    field.flags.writeable = False
    return field


class InformationGain:
    """Holds Phi on the grid; ``arrays(name, shape, dtype)`` supplies its storage (the world's)."""

    def __init__(self, scenario: Scenario, arrays=None):
        self.scenario = s = scenario
        w, h = s.width, s.height
        alloc = arrays or (lambda name, shape, dtype: np.zeros(shape, dtype))
        self.static = static_gain(w, h, s.gain_centre, float(s.gain_sigma))
        self.total = alloc("gain_total", (w, h), np.float64)  # static, then each Gaussian added
        np.copyto(self.total, self.static)
        # observation image: Phi scaled so that the static peak plus one full Gaussian is 255
        self.scale = 255.0 / (1.0 + s.vig_max_amplitude)
        # at most one Gaussian per mine: (x, y, sigma, amplitude) rows, the first n_gaussians[0] set
        self.gaussian_rows = alloc("gain_gaussians", (s.n_mines, 4), np.float64)
        self.n_gaussians = alloc("gain_n_gaussians", (1,), np.int64)
        self.unit = s.vig_mode == "unit"

    @property
    def gaussians(self) -> list[tuple[float, float, float, float]]:
        """The Gaussians of Phi_dynamic as (x, y, sigma, amplitude), in the order they were added."""
        return [tuple(map(float, row)) for row in self.gaussian_rows[: self.n_gaussians[0]]]

    def reset(self) -> None:
        np.copyto(self.total, self.static)
        self.n_gaussians[0] = 0

    def update(self, found_xy: np.ndarray, new_xy: np.ndarray, explored_free: int):
        """Add the Gaussians earned by the mines ``new_xy`` (all found mines: ``found_xy``).

        Returns the (ix0, ix1, iy0, iy1) box of cells that changed (int64, as ``quantise_gain``
        takes it from every caller: one compilation), or None.
        """
        s = self.scenario
        box = np.empty(4, np.int64)
        changed = add_gaussians(
            self.total, self.gaussian_rows, self.n_gaussians,
            found_xy, new_xy, explored_free, self.unit, float(s.vig_radius),
            float(s.vig_max_amplitude), box,
        )  # fmt: skip
        return box if changed else None


@njit(cache=True, nogil=True)
def add_gaussians(total, rows, n_rows, found, new, explored, unit, r, max_amplitude, box):
    """The VIG update for the newly found mines ``new`` (all found: ``found``), in order: append a
    Gaussian row for each mine that earns one and add it to ``total`` (Phi_static plus the
    Gaussians so far, in the order they came). Fills ``box`` with the (ix0, ix1, iy0, iy1) cells
    that changed; returns whether any did.

    In "density" mode a mine's count of found mines within ``r`` (``math.hypot(dx, dy) <= r``)
    comes from :func:`count_near`, which visits only the found mines near it: the same counts as
    a scan of all found mines (``core.reference.add_gaussians``), in O(found + new x r^2)."""
    density = len(found) / max(explored, 1)  # running mean, mines per m^2
    w, h = total.shape
    near = np.zeros(0, np.int64) if unit else count_near(found, new, r, w, h)
    changed = False
    for m in range(len(new)):
        x, y = new[m, 0], new[m, 1]
        if unit:
            amplitude = 1.0
        else:
            n_near = near[m]
            rel = n_near / (density * math.pi * r * r)
            if n_near < 2 or rel < 1.0:
                continue
            amplitude = min(max_amplitude, rel)
        k = n_rows[0]
        rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3] = x, y, r, amplitude
        n_rows[0] = k + 1
        # within +-4 sigma (beyond it, a Gaussian is below 3.4e-4 of its peak)
        ix0, ix1 = max(0, int(x - 4 * r)), min(w, int(x + 4 * r) + 1)
        iy0, iy1 = max(0, int(y - 4 * r)), min(h, int(y + 4 * r) + 1)
        # separable: amplitude exp(-dx^2 / 2 s^2) exp(-dy^2 / 2 s^2), one exp per row and column
        two_s2 = 2.0 * r * r
        ey = np.empty(iy1 - iy0)
        for iy in range(iy0, iy1):
            ey[iy - iy0] = math.exp(-((iy + 0.5 - y) ** 2) / two_s2)
        for ix in range(ix0, ix1):
            ex = amplitude * math.exp(-((ix + 0.5 - x) ** 2) / two_s2)
            row = total[ix, iy0:iy1]  # a row view indexed from 0: the compiler vectorises it
            for b in range(row.size):
                row[b] += ex * ey[b]
        if not changed:
            box[0], box[1], box[2], box[3] = ix0, ix1, iy0, iy1
            changed = True
        else:
            box[0], box[1] = min(box[0], ix0), max(box[1], ix1)
            box[2], box[3] = min(box[2], iy0), max(box[3], iy1)
    return changed


# The bucketed count: boxes with edges this far inside +-2^53 keep floor() and the one-cell
# margin exact (a mine beyond it is counted by the scan), r * r far from underflow.
_GRID_LIMIT = 1e12
_TINY = 1e-100


@njit(cache=True, nogil=True)
def count_near(found, new, r, w, h):
    """For each row (x, y) of ``new``, how many rows (fx, fy) of ``found`` have
    ``math.hypot(fx - x, fy - y) <= r``: int64 (len(new),). By :func:`count_near_bucketed` when
    that does less work than scanning all found mines for each new one (many found and new mines,
    r small next to the map), else by the scan; the counts are the same either way."""
    if uses_buckets(len(found), len(new), r, w, h):
        return count_near_bucketed(found, new, r, w, h)
    near = np.zeros(len(new), np.int64)
    for m in range(len(new)):
        near[m] = _scan(found, new[m, 0], new[m, 1], r)
    return near


@njit(cache=True, nogil=True)
def uses_buckets(n_found, n_new, r, w, h):
    """Whether :func:`count_near` buckets: setting up costs about w * h + n_found, then each new
    mine visits (2 r + 3)^2 cells, against n_found for each in the scan."""
    side = 2.0 * r + 3.0
    per_mine = min(side, w) * min(side, h)
    bucketed = w * h + n_found + n_new * per_mine < n_new * n_found
    return bucketed and _TINY < r < _GRID_LIMIT


@njit(cache=True, nogil=True)
def count_near_bucketed(found, new, r, w, h):
    """:func:`count_near` through the w x h grid of cells: the found mines are sorted by the cell
    that holds them (an edge cell also holds those beyond it) and each new mine tests, with the
    scan's ``hypot(dx, dy) <= r``, only those in the cells that a point within r of it can lie in,
    plus one cell each way (in floating point too hypot(dx, dy) >= |dx| and |dy|, so no mine
    within r is left out). The same counts as the scan for any r and positions."""
    nf, nn = len(found), len(new)
    near = np.zeros(nn, np.int64)
    if nf == 0 or nn == 0:
        return near
    # counting sort by cell ix * h + iy: the found mines of cell c are xs, ys[start[c]:start[c + 1]]
    start = np.zeros(w * h + 1, np.int64)
    cell = np.empty(nf, np.int64)
    for j in range(nf):
        cell[j] = _cell(found[j, 0], w) * h + _cell(found[j, 1], h)
        start[cell[j] + 1] += 1
    for c in range(w * h):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    xs, ys = np.empty(nf), np.empty(nf)
    for j in range(nf):
        c = cell[j]
        xs[fill[c]], ys[fill[c]] = found[j, 0], found[j, 1]
        fill[c] += 1
    # d2 = dx^2 + dy^2 below inner: surely hypot(dx, dy) <= r; above outer: surely not; between,
    # hypot decides. The margin, 1e-9 relative, is millions of times the rounding of d2, r * r
    # and hypot, so the shortcut never disagrees with hypot.
    fast = _TINY < r < _GRID_LIMIT
    inner, outer = r * r * (1.0 - 1e-9), r * r * (1.0 + 1e-9)
    for m in range(nn):
        x, y = new[m, 0], new[m, 1]
        if not (fast and abs(x) + r < _GRID_LIMIT and abs(y) + r < _GRID_LIMIT):
            near[m] = _scan(found, x, y, r)
            continue
        ix0, ix1 = _cell(math.floor(x - r) - 1.0, w), _cell(math.floor(x + r) + 1.0, w)
        iy0, iy1 = _cell(math.floor(y - r) - 1.0, h), _cell(math.floor(y + r) + 1.0, h)
        n_near = 0
        for ix in range(ix0, ix1 + 1):
            for j in range(start[ix * h + iy0], start[ix * h + iy1 + 1]):
                dx, dy = xs[j] - x, ys[j] - y
                d2 = dx * dx + dy * dy
                if d2 < inner or (d2 <= outer and math.hypot(dx, dy) <= r):
                    n_near += 1
        near[m] = n_near
    return near


@njit(cache=True, nogil=True)
def _scan(found, x, y, r):
    """The found mines within r of (x, y), by scanning them all (the update's original loop)."""
    n_near = 0
    for j in range(len(found)):
        if math.hypot(found[j, 0] - x, found[j, 1] - y) <= r:
            n_near += 1
    return n_near


@njit(cache=True, nogil=True)
def _cell(v, n):
    """The cell of an axis of n cells that holds coordinate v; beyond the axis, the edge cell."""
    return int(min(max(math.floor(v), 0.0), n - 1.0))


@njit(cache=True, nogil=True)
def quantise_gain(total, scale, pad, factor, block_cells, planes, gplanes, box) -> None:
    """Requantise Phi (``total``) into the padded GAIN plane of ``planes`` and the block means of
    ``gplanes`` inside ``box`` = (ix0, ix1, iy0, iy1): the world's planes, or one robot's
    (``core.reference.quantise_gain`` to the bit)."""
    ix0, ix1, iy0, iy1 = box[0], box[1], box[2], box[3]
    gain = planes[GAIN]
    for ix in range(ix0, ix1):
        src = total[ix, iy0:iy1]  # row views indexed from 0: the compiler vectorises them
        dst = gain[pad + ix, pad + iy0 : pad + iy1]
        for b in range(src.size):
            dst[b] = np.uint8(min(src[b] * scale, 255.0))
    by0, by1 = iy0 // factor, -(-iy1 // factor)
    sums = np.empty(by1 - by0)
    for bx in range(ix0 // factor, -(-ix1 // factor)):
        block_sums(total, factor, bx, by0, sums)
        for j in range(by1 - by0):
            mean = sums[j] / block_cells[bx, by0 + j]
            gplanes[GAIN, bx, by0 + j] = np.uint8(min(mean * scale, 255.0))


@njit(cache=True, nogil=True)
def block_sums(total, f, bx, by0, out):
    """``out[j]``: the sum of ``total``'s cells in block (bx, by0 + j) of f x f cells (fewer at
    the map's far edges), added in the plain loop's order: row by row, each row from low iy to
    high. Each row feeds all the blocks at once, so their sums are independent chains the CPU
    overlaps (one block at a time, each addition waits on the one before: about 3x slower)."""
    w, h = total.shape
    n = out.size
    full = min(n, h // f - by0)  # blocks of f whole columns; at most one partial block follows
    out[:] = 0.0
    for ix in range(bx * f, min(bx * f + f, w)):
        row = total[ix, by0 * f :]
        for db in range(f):
            for j in range(full):
                out[j] += row[j * f + db]
        for j in range(full, n):
            for iy in range(j * f, min(j * f + f, h - by0 * f)):
                out[j] += row[iy]
