"""Rendering of the world: an RGB frame drawn with OpenCV, and an optional matplotlib window.

:class:`Renderer` turns a :class:`~mrcov_env.core.WorldView` (plus the robots' trajectories) into a
``uint8`` RGB image with the map's y axis pointing up. Layers, bottom to top: the information-gain
heat map (dimmed where unexplored), obstacles, frontier cells, Voronoi boundaries, mines (unfound:
dim hollow circles; found: filled dots), trajectories, each robot's sensing footprint, the robots
with their headings, and a text header (step, coverage, mines found).

Everything is drawn at cell resolution first (lookup tables, no per-frame colour maths) and scaled
up once; only the vector overlays (circles, lines, text) are drawn at pixel resolution.

:class:`HumanWindow` shows frames in a matplotlib window (``pip install mrcov[plot]``); without a
display it draws to an offscreen figure instead of failing.
"""

from __future__ import annotations

import math
import os
import sys

import cv2
import numpy as np

from mrcov_env.core.view import WorldView

__all__ = [
    "FOUND_MINE_COLOUR",
    "FRONTIER_COLOUR",
    "OBSTACLE_COLOUR",
    "PALETTE",
    "HumanWindow",
    "Renderer",
    "robot_colour",
]

#: Per-robot colours (RGB), tab10-like, cycled for more robots. Orange and red are left out: they
#: are the frontier's and the mines' colours.
PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),  # blue
    (44, 160, 44),  # green
    (148, 103, 189),  # purple
    (227, 119, 194),  # pink
    (23, 190, 207),  # cyan
    (188, 189, 34),  # olive
    (140, 86, 75),  # brown
    (255, 255, 255),  # white
    (127, 127, 127),  # grey
    (174, 199, 232),  # light blue
)
FRONTIER_COLOUR = (255, 140, 0)
OBSTACLE_COLOUR = (55, 55, 60)
VORONOI_COLOUR = (235, 235, 235)
FOUND_MINE_COLOUR = (230, 25, 25)
UNFOUND_MINE_COLOUR = (170, 60, 60)
TEXT_COLOUR = (255, 255, 255)

_SHIFT = 4  # fractional bits for sub-pixel drawing with cv2
_ONE = 1 << _SHIFT
_UNEXPLORED_BRIGHTNESS = 0.4
_VORONOI_ALPHA = 0.55


def robot_colour(i: int) -> tuple[int, int, int]:
    """RGB colour of robot ``i`` (the palette, cycled)."""
    return PALETTE[i % len(PALETTE)]


# Cell codes into the lookup table: 0..255 gain level (explored), +_DIM unexplored, then obstacle
# and frontier; +_EDGE for the same on a Voronoi boundary.
_DIM, _OBSTACLE, _FRONTIER, _EDGE = 256, 512, 513, 514


def _colour_lut() -> np.ndarray:
    """(2 * _EDGE, 3) uint8 RGB colour of every cell code."""
    bgr = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(-1, 1), cv2.COLORMAP_VIRIDIS)
    bright = bgr.reshape(256, 3)[:, ::-1].astype(np.float64)
    base = np.concatenate(
        [bright, bright * _UNEXPLORED_BRIGHTNESS, [OBSTACLE_COLOUR, FRONTIER_COLOUR]]
    )
    edge = base * (1.0 - _VORONOI_ALPHA) + np.array(VORONOI_COLOUR) * _VORONOI_ALPHA
    edge[_OBSTACLE] = OBSTACLE_COLOUR
    return np.concatenate([base, edge]).round().astype(np.uint8)


class Renderer:
    """Draws frames of one scenario's world.

    ``scale`` is pixels per cell; by default the image's longer side is about 600 px (at least 1
    pixel per cell). The frame is ``(height * scale, width * scale, 3)`` uint8 RGB, row 0 at the top
    of the map (y = height).
    """

    def __init__(self, scenario, scale: int | None = None):
        self.scenario = scenario
        self.width, self.height = int(scenario.width), int(scenario.height)
        if scale is None:
            scale = max(1, round(600 / max(self.width, self.height)))
        scale = int(scale)
        if scale < 1:
            raise ValueError(f"scale must be a positive integer (pixels per cell), got {scale}")
        self.scale = scale
        self.shape = (self.height * scale, self.width * scale, 3)
        self._lut = _colour_lut()
        self._sector = scenario.sensor == "sector"
        self._half_angle = float(scenario.sensor_half_angle)
        self._radius = float(scenario.vision_radius)
        self._obstacles: np.ndarray | None = None  # static obstacle cells, set on the first draw
        self._map_seed: int | None = None  # ... and again when a generated map changes
        self._trails = _TrailLayer(self.shape[:2], 1 if scale < 2 else 2)
        # pixel sizes of the vector overlays
        self._robot_r = max(4, round(1.5 * scale) + 2)
        self._line_w = 1 if scale < 2 else 2
        self._font_scale = float(np.clip(self.shape[1] / 1100.0, 0.35, 0.8))
        self._font_w = 1 if self._font_scale < 0.6 else 2

    # ------------------------------------------------------------------ coordinates
    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """Map positions (..., 2) in metres to pixel (col, row) floats (y up)."""
        xy = np.asarray(xy, np.float64)
        out = np.empty(xy.shape, np.float64)
        out[..., 0] = xy[..., 0] * self.scale
        out[..., 1] = (self.height - xy[..., 1]) * self.scale
        return out

    def _fixed(self, xy: np.ndarray) -> np.ndarray:
        """Positions (..., 2) in metres to int32 fixed-point pixels for cv2 (``shift=_SHIFT``)."""
        return np.round(self.to_pixels(xy) * _ONE).astype(np.int32)

    # ------------------------------------------------------------------ drawing
    def draw(self, view: WorldView, trails: np.ndarray | None = None) -> np.ndarray:
        """Draw one frame of ``view``; ``trails`` is (T, N, 2) positions so far, or None."""
        if self._obstacles is None or view.map_seed != self._map_seed:  # a generated map's new
            self._obstacles, self._map_seed = ~view.free, view.map_seed
        cells = self._cells(view)
        s = self.scale
        if s > 1:
            img = cv2.resize(
                cells, (self.shape[1], self.shape[0]), interpolation=cv2.INTER_NEAREST_EXACT
            )
        else:
            img = cells
        self._draw_obstacles(img)
        self._draw_mines(img, view)
        positions, headings = view.positions, view.headings
        if trails is not None:
            self._draw_trails(img, np.asarray(trails, np.float64))
        if not view.shared:  # limited communication: this step's exchange graph
            self._draw_links(img, positions, view.links)
        self._draw_robots(img, positions, headings)
        self._draw_header(img, view)
        return img

    def _cells(self, view: WorldView) -> np.ndarray:
        """Cell-resolution RGB (height, width, 3): gain map, obstacles, frontier, Voronoi edges.

        Each cell gets a code into one lookup table (gain level, dimmed if unexplored, obstacle,
        frontier; plus an offset on Voronoi edges), so the colouring is a single gather.
        """
        gain = view.gain
        top = float(gain.max(initial=0.0))
        gain *= 255.0 / top if top > 0.0 else 0.0
        code = gain.astype(np.int16)
        np.minimum(code, 255, out=code)
        code[~view.explored] += _DIM
        code[self._obstacles] = _OBSTACLE
        code[view.frontier] = _FRONTIER
        if view.n_robots > 1:
            lab = view.voronoi_labels()
            edge = np.zeros(lab.shape, bool)
            edge[1:, :] = lab[1:, :] != lab[:-1, :]
            edge[:, 1:] |= lab[:, 1:] != lab[:, :-1]
            edge &= ~self._obstacles
            code[edge] += _EDGE
        return np.take(self._lut, code.T[::-1], axis=0)

    def _draw_obstacles(self, img: np.ndarray) -> None:
        """Smooth the obstacles' cell outline with anti-aliased discs."""
        obstacles = np.asarray(self.scenario.obstacles, np.float64).reshape(-1, 3)
        if len(obstacles) == 0:
            return
        centres = self._fixed(obstacles[:, :2])
        for (cx, cy), r in zip(centres, obstacles[:, 2], strict=True):
            cv2.circle(
                img,
                (int(cx), int(cy)),
                int(round(r * self.scale * _ONE)),
                OBSTACLE_COLOUR,
                -1,
                cv2.LINE_AA,
                _SHIFT,
            )

    def _draw_mines(self, img: np.ndarray, view: WorldView) -> None:
        mines = view.mines
        if len(mines) == 0:
            return
        found = view.mines_found
        pts = self._fixed(mines)
        r = max(2, round(0.8 * self.scale) + 1) * _ONE
        for x, y in pts[~found]:
            cv2.circle(img, (int(x), int(y)), r, UNFOUND_MINE_COLOUR, 1, cv2.LINE_AA, _SHIFT)
        for x, y in pts[found]:
            cv2.circle(img, (int(x), int(y)), r, FOUND_MINE_COLOUR, -1, cv2.LINE_AA, _SHIFT)

    def _draw_trails(self, img: np.ndarray, trails: np.ndarray) -> None:
        if trails.ndim != 3 or trails.shape[-1] != 2:
            raise ValueError(f"trails must be (T, N, 2) positions, got shape {trails.shape}")
        self._trails.update(self._fixed(trails))
        self._trails.blend_onto(img)

    def _draw_links(self, img: np.ndarray, positions: np.ndarray, links: np.ndarray) -> None:
        pts = self._fixed(positions)
        for i, j in np.argwhere(np.triu(links, 1)):
            a, b = (int(pts[i, 0]), int(pts[i, 1])), (int(pts[j, 0]), int(pts[j, 1]))
            cv2.line(img, a, b, TEXT_COLOUR, self._line_w, cv2.LINE_AA, _SHIFT)

    def _draw_robots(self, img: np.ndarray, positions: np.ndarray, headings: np.ndarray) -> None:
        s, r_px = self.scale, self._robot_r
        centres = self._fixed(positions)
        radius = int(round(self._radius * s * _ONE))
        # footprints first, so that no footprint covers a robot
        for i, ((cx, cy), th) in enumerate(zip(centres, headings, strict=True)):
            colour = robot_colour(i)
            if self._sector:
                a = th + np.linspace(-self._half_angle, self._half_angle, 33)
                arc = positions[i] + self._radius * np.column_stack([np.cos(a), np.sin(a)])
                poly = np.vstack([positions[i][None], arc])
                cv2.polylines(
                    img, [self._fixed(poly)], True, colour, self._line_w, cv2.LINE_AA, _SHIFT
                )
            else:
                cv2.circle(
                    img, (int(cx), int(cy)), radius, colour, self._line_w, cv2.LINE_AA, _SHIFT
                )
        for i, ((cx, cy), th) in enumerate(zip(centres, headings, strict=True)):
            colour = robot_colour(i)
            tip = (
                int(cx + 2.2 * r_px * _ONE * math.cos(th)),
                int(cy - 2.2 * r_px * _ONE * math.sin(th)),
            )
            cv2.line(img, (int(cx), int(cy)), tip, (0, 0, 0), self._line_w + 2, cv2.LINE_AA, _SHIFT)
            cv2.line(
                img, (int(cx), int(cy)), tip, (255, 255, 255), self._line_w, cv2.LINE_AA, _SHIFT
            )
            cv2.circle(
                img, (int(cx), int(cy)), (r_px + 1) * _ONE, (0, 0, 0), -1, cv2.LINE_AA, _SHIFT
            )
            cv2.circle(img, (int(cx), int(cy)), r_px * _ONE, colour, -1, cv2.LINE_AA, _SHIFT)

    def _draw_header(self, img: np.ndarray, view: WorldView) -> None:
        found = view.mines_found
        text = (
            f"step {view.step_count}   coverage {100.0 * view.coverage:.1f}%   "
            f"mines {int(found.sum())}/{len(found)}"
        )
        font, fs, fw = cv2.FONT_HERSHEY_SIMPLEX, self._font_scale, self._font_w
        (tw, th), base = cv2.getTextSize(text, font, fs, fw)
        pad = max(3, th // 3)
        h = min(img.shape[0], th + base + 2 * pad)
        w = min(img.shape[1], tw + 2 * pad)
        band = img[:h, :w]
        band[:] = (band * 0.35).astype(np.uint8)
        cv2.putText(img, text, (pad, pad + th), font, fs, TEXT_COLOUR, fw, cv2.LINE_AA)


class _TrailLayer:
    """Trajectories kept in their own layer and drawn incrementally.

    Each frame draws only the segments added since the previous one (the layer is rebuilt when the
    trails given are not a continuation of the ones drawn: a new episode), then alpha-blends the
    layer over the frame: constant cost per frame however long the episode.
    """

    def __init__(self, shape: tuple[int, int], line_w: int):
        self.shape, self.line_w = shape, line_w
        self.colour = np.zeros((*shape, 3), np.uint8)
        self.alpha = np.zeros(shape, np.uint8)
        self.n = 0  # points drawn per robot
        self.first = self.last = None  # fixed-point (N, 2) first and last points drawn
        self.box = None  # (r0, r1, c0, c1) pixel box holding every stroke
        self.weights = None  # float32 alpha and 1 - alpha inside box, made on demand

    def update(self, pts: np.ndarray) -> None:
        """Bring the layer up to the fixed-point trails ``pts`` (T, N, 2)."""
        t = pts.shape[0]
        fresh = (
            self.n == 0
            or t < self.n
            or pts.shape[1:] != self.first.shape
            or not np.array_equal(pts[0], self.first)
            or not np.array_equal(pts[self.n - 1], self.last)
        )
        if fresh:
            self.colour[:] = 0
            self.alpha[:] = 0
            self.n, self.box, self.weights = 0, None, None
        if t == 0 or t == self.n:
            return
        new = pts[max(self.n - 1, 0) :]
        if len(new) >= 2:
            lines = np.ascontiguousarray(new.transpose(1, 0, 2))  # (N, k, 2)
            for i, line in enumerate(lines):
                cv2.polylines(
                    self.colour, [line], False, robot_colour(i), self.line_w + 2, cv2.LINE_8, _SHIFT
                )
                cv2.polylines(self.alpha, [line], False, 255, self.line_w, cv2.LINE_AA, _SHIFT)
            m = self.line_w + 3
            lo = new.reshape(-1, 2).min(axis=0) // _ONE - m
            hi = new.reshape(-1, 2).max(axis=0) // _ONE + m + 1
            h, w = self.shape
            box = (max(int(lo[1]), 0), min(int(hi[1]), h), max(int(lo[0]), 0), min(int(hi[0]), w))
            if self.box is not None:
                box = (
                    min(box[0], self.box[0]),
                    max(box[1], self.box[1]),
                    min(box[2], self.box[2]),
                    max(box[3], self.box[3]),
                )
            self.box, self.weights = box, None
        self.n, self.first, self.last = t, pts[0].copy(), pts[-1].copy()

    def blend_onto(self, img: np.ndarray) -> None:
        if self.box is None:
            return
        r0, r1, c0, c1 = self.box
        if r0 >= r1 or c0 >= c1:
            return
        if self.weights is None:
            a = self.alpha[r0:r1, c0:c1].astype(np.float32) * np.float32(1 / 255)
            self.weights = (a, 1.0 - a)
        a, b = self.weights
        region = img[r0:r1, c0:c1]
        region[:] = cv2.blendLinear(self.colour[r0:r1, c0:c1], np.ascontiguousarray(region), a, b)


def _display_available() -> bool:
    """False on Linux/BSD without an X11 or Wayland display."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


class HumanWindow:
    """A matplotlib window showing frames, opened lazily on the first :meth:`show`.

    Without a display (no ``DISPLAY``, or a non-interactive backend such as ``MPLBACKEND=Agg``) the
    frames go to an offscreen figure, so ``render_mode="human"`` never fails on a headless machine.
    """

    def __init__(self, title: str = "mrcov"):
        self.title = title
        self._fig = None
        self._im = None
        self._plt = None  # pyplot, only when a real window is open
        self.interactive = False

    def _open(self, frame: np.ndarray) -> None:
        try:
            import matplotlib
        except ImportError as e:  # pragma: no cover - depends on the installation
            raise ImportError(
                "render_mode='human' needs matplotlib: pip install mrcov[plot]"
            ) from e
        h, w = frame.shape[:2]
        figsize = (max(w, 1) / 100.0, max(h, 1) / 100.0)
        fig = None
        backend = str(matplotlib.get_backend()).lower()
        if _display_available() and backend not in _NON_INTERACTIVE:
            try:
                import matplotlib.pyplot as plt

                fig = plt.figure(figsize=figsize, dpi=100)
                try:
                    fig.canvas.manager.set_window_title(self.title)
                except AttributeError:
                    pass
                self._plt = plt
                self.interactive = True
            except Exception:  # no usable GUI toolkit: fall back to an offscreen figure
                fig, self._plt, self.interactive = None, None, False
        if fig is None:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=figsize, dpi=100)
            FigureCanvasAgg(fig)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        self._im = ax.imshow(frame, interpolation="nearest")
        self._fig = fig
        if self.interactive:
            self._plt.show(block=False)

    def show(self, frame: np.ndarray) -> None:
        """Show one (H, W, 3) uint8 RGB frame."""
        frame = np.asarray(frame)
        if self._fig is None:
            self._open(frame)
        elif self._im.get_array().shape != frame.shape:
            self._im.set_extent((-0.5, frame.shape[1] - 0.5, frame.shape[0] - 0.5, -0.5))
        self._im.set_data(frame)
        if self.interactive:
            self._fig.canvas.draw_idle()
            self._fig.canvas.flush_events()
        else:
            self._fig.canvas.draw()

    @property
    def is_open(self) -> bool:
        """Whether a figure exists (a window or the offscreen one)."""
        return self._fig is not None

    def close(self) -> None:
        """Close the window (idempotent)."""
        if self._fig is not None and self._plt is not None:
            self._plt.close(self._fig)
        self._fig = self._im = self._plt = None
        self.interactive = False
