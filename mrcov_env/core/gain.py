"""The information-gain field Phi = Phi_static + Phi_dynamic shared by all robots (docs/controllers.md §1-2).

Phi_static is a Gaussian around ``gain_mu``. Phi_dynamic is the thesis's variable information gain:
after each sensing step, a Gaussian of width ``vig_radius`` is added at every newly found mine that
sits in a locally dense spot ("density" mode: at least two found mines within ``vig_radius`` and a
local density at least the running mean, amplitude ``min(vig_max_amplitude, relative density)``), or
at every newly found mine with amplitude 1 ("unit" mode, eq. 5.5 literally).
"""

import math

import numpy as np

from mrcov_env.core.kernels import GAIN
from mrcov_env.scenario import Scenario


class InformationGain:
    """Holds Phi on the grid and a uint8 image of it for observations."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        w, h = scenario.width, scenario.height
        cx, cy = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5, indexing="ij")
        mx, my = scenario.gain_centre
        self.static = np.exp(-((cx - mx) ** 2 + (cy - my) ** 2) / (2.0 * scenario.gain_sigma**2))
        self.dynamic = np.zeros((w, h))
        self.total = self.static.copy()
        # observation image: Phi scaled so that the static peak plus one full Gaussian is 255
        self.scale = 255.0 / (1.0 + scenario.vig_max_amplitude)
        self.gaussians: list[tuple[float, float, float, float]] = []  # (x, y, sigma, amplitude)
        # Bumps shared between fields (per-robot knowledge: many robots add the same Gaussian in
        # one step); None: computed every time.
        self.bumps: dict | None = None

    def reset(self) -> None:
        self.dynamic[:] = 0.0
        np.copyto(self.total, self.static)
        self.gaussians.clear()

    def update(self, found_xy: np.ndarray, new_xy: np.ndarray, explored_free: int):
        """Add the Gaussians earned by the mines ``new_xy`` (all found mines: ``found_xy``).

        Returns the (ix0, ix1, iy0, iy1) box of cells that changed, or None.
        """
        s = self.scenario
        if len(new_xy) == 0:
            return None
        r = s.vig_radius
        density = len(found_xy) / max(explored_free, 1)  # running mean, mines per m^2
        box = None
        for x, y in new_xy:
            if s.vig_mode == "unit":
                amplitude = 1.0
            else:
                n_near = int(np.count_nonzero(np.hypot(*(found_xy - (x, y)).T) <= r))
                rel = n_near / (density * math.pi * r * r)
                if n_near < 2 or rel < 1.0:
                    continue
                amplitude = min(s.vig_max_amplitude, rel)
            self.gaussians.append((float(x), float(y), r, amplitude))
            b = self._add(x, y, r, amplitude)
            box = (
                b
                if box is None
                else (min(box[0], b[0]), max(box[1], b[1]), min(box[2], b[2]), max(box[3], b[3]))
            )
        return box

    def _add(self, x: float, y: float, sigma: float, amplitude: float):
        """Add one Gaussian within +-4 sigma (beyond it, it is below 3.4e-4 of its peak)."""
        w, h = self.dynamic.shape
        ix0, ix1 = max(0, int(x - 4 * sigma)), min(w, int(x + 4 * sigma) + 1)
        iy0, iy1 = max(0, int(y - 4 * sigma)), min(h, int(y + 4 * sigma) + 1)
        key = (x, y, sigma, amplitude)
        bump = None if self.bumps is None else self.bumps.get(key)
        if bump is None:
            gx = (np.arange(ix0, ix1) + 0.5 - x) ** 2
            gy = (np.arange(iy0, iy1) + 0.5 - y) ** 2
            bump = amplitude * np.exp(-(gx[:, None] + gy[None, :]) / (2.0 * sigma * sigma))
            if self.bumps is not None:
                self.bumps[key] = bump
        self.dynamic[ix0:ix1, iy0:iy1] += bump
        self.total[ix0:ix1, iy0:iy1] = (
            self.static[ix0:ix1, iy0:iy1] + self.dynamic[ix0:ix1, iy0:iy1]
        )
        return ix0, ix1, iy0, iy1


def quantise_gain(total, scale, pad, factor, block_cells, planes, gplanes, box) -> None:
    """Requantise Phi (``total``) into the padded GAIN plane of ``planes`` and the block means of
    ``gplanes`` inside ``box`` = (ix0, ix1, iy0, iy1): the world's planes, or one robot's."""
    ix0, ix1, iy0, iy1 = box
    p, f = pad, factor
    img = np.minimum(total[ix0:ix1, iy0:iy1] * scale, 255.0).astype(np.uint8)
    planes[GAIN, p + ix0 : p + ix1, p + iy0 : p + iy1] = img
    bx0, bx1, by0, by1 = ix0 // f, -(-ix1 // f), iy0 // f, -(-iy1 // f)
    sub = np.zeros(((bx1 - bx0) * f, (by1 - by0) * f))
    part = total[bx0 * f : bx1 * f, by0 * f : by1 * f]
    sub[: part.shape[0], : part.shape[1]] = part
    sums = sub.reshape(bx1 - bx0, f, by1 - by0, f).sum(axis=(1, 3))
    mean = sums / block_cells[bx0:bx1, by0:by1]
    gplanes[GAIN, bx0:bx1, by0:by1] = np.minimum(mean * scale, 255.0).astype(np.uint8)
