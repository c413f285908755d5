"""Make the example maps shipped in this folder: ``python -m mrcov_env.maps.make_examples [DIR]``.

Each map is built on 1 m cells from a fixed seed, reduced to its largest 4-connected free region
(so every free cell is reachable from the presets' starts and full coverage is possible), and
written as a ROS ``map_server`` pair, ``NAME.yaml`` + ``NAME.png`` at 0.5 m per pixel: free 254,
walls (blocked cells next to free space) 0, the rest 205 (unknown), as a SLAM map draws them.

* ``office-5``, 240 x 160 m: a 10 m corridor along y = 75..85 with two rows of rooms each side,
  front and back, 4 m doors from the corridor, between front and back, and between some neighbours.
* ``field-5``, 300 x 300 m: open ground with elliptical no-go zones (clear of the start line
  y = 150) and an 8 m river across the top third, crossed by two 6 m bridges.
* ``cave-5``, 240 x 240 m: cellular-automaton passages (3 m cells, smoothed to 1 m) off a
  200 m main gallery, 8-16 m wide, along the start line y = 120.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
from scipy import ndimage

from mrcov_env.maps import MAPS_DIR

RESOLUTION = 0.5  # metres per pixel in the files; the loader resamples to 1 m cells
DOOR = 4  # metres
FREE, WALL, UNKNOWN = 254, 0, 205

_YAML = """\
# made by mrcov_env/maps/make_examples.py (seed {seed})
image: {name}.png
resolution: {resolution}
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
"""


def office(seed: int = 1) -> np.ndarray:
    """Free cells ``[ix, iy]`` of the office: rooms off a central corridor."""
    rng = np.random.default_rng(seed)
    w, h = 240, 160
    free = np.zeros((w, h), bool)
    free[1:-1, 1:-1] = True
    free[:, 74] = free[:, 85] = False  # corridor walls: the corridor is y = 75..84
    # Room walls across x, 30-50 m apart, then a wall between front and back rooms.
    xs = [1]
    while w - 1 - xs[-1] > 60:  # rooms 30-50 m wide, the last 30-60 m
        xs.append(xs[-1] + int(rng.integers(30, min(51, w - 1 - xs[-1] - 29))))
    xs.append(w - 1)
    for lo, hi, split in ((1, 74, 37), (85, h - 1, 122)):
        for x in xs[1:-1]:
            free[x, lo:hi] = False
        free[:, split] = False
        for a, b in zip(xs[:-1], xs[1:], strict=True):
            _door_x(free, rng, a, b, 74 if lo == 1 else 85)  # from the corridor
            _door_x(free, rng, a, b, split)  # front room to back room
        for x in xs[1:-1]:  # some neighbours share a door, in the front or the back room
            if rng.random() < 0.5:
                y0, y1 = (lo, split) if rng.random() < 0.5 else (split + 1, hi)
                y = int(rng.integers(y0 + 2, y1 - DOOR - 2))
                free[x, y : y + DOOR] = True
    return free


def _door_x(free: np.ndarray, rng: np.random.Generator, a: int, b: int, y: int) -> None:
    x = int(rng.integers(a + 3, b - DOOR - 2))
    free[x : x + DOOR, y] = True


def field(seed: int = 2) -> np.ndarray:
    """Free cells of the field: no-go ellipses and a river with two bridges."""
    rng = np.random.default_rng(seed)
    w = h = 300
    img = np.full((h, w), 255, np.uint8)  # cv2 drawing order: [y, x]
    xs = np.arange(w) + 0.5
    river = 215.0 + 18.0 * np.sin(2 * np.pi * xs / 230.0 + rng.uniform(0, 2 * np.pi))
    ys = np.arange(h)[:, None] + 0.5
    img[np.abs(ys - river[None, :]) < 4.0] = 0
    bridges = (75, 225)
    for bx in bridges:
        img[:, bx - 3 : bx + 3][np.abs(ys - river[None, bx - 3 : bx + 3]) < 4.5] = 255
    zones = 0
    while zones < 9:
        cx, cy = rng.uniform(15, w - 15), rng.uniform(15, h - 15)
        ax, ay = rng.uniform(8, 22, size=2)
        reach = max(ax, ay)
        if any(np.hypot(cx - bx, cy - river[bx]) < reach + 25 for bx in bridges):
            continue
        if abs(cy - 150.0) < reach + 10 or abs(cy - river[int(cx)]) < reach + 10:
            continue  # the start line y = 150 stays clear, and the river's banks
        cv2.ellipse(
            img, (int(cx), int(cy)), (int(ax), int(ay)), float(rng.uniform(0, 180)), 0, 360, 0, -1
        )
        zones += 1
    return (img > 0).T


def cave(seed: int = 3) -> np.ndarray:
    """Free cells of the cave: a smoothed cellular automaton around a central chamber."""
    rng = np.random.default_rng(seed)
    n, cell = 80, 3  # 80 x 80 automaton cells of 3 m: a 240 m map
    rock = rng.random((n, n)) < 0.48
    kernel = np.ones((3, 3), np.int64)
    for _ in range(5):
        neighbours = ndimage.convolve(rock.astype(np.int64), kernel, mode="constant", cval=1)
        rock = neighbours >= 5
    smooth = cv2.resize(
        rock.astype(np.float32), (n * cell, n * cell), interpolation=cv2.INTER_CUBIC
    )
    smooth = cv2.GaussianBlur(smooth, (0, 0), 1.5)
    free = smooth < 0.5
    free[[0, -1], :] = free[:, [0, -1]] = False
    # The main gallery along the start line y = 120, 8-16 m wide, winding gently.
    xs = np.arange(n * cell) + 0.5
    wobble = ndimage.gaussian_filter1d(rng.normal(size=n * cell), 12.0, mode="wrap")
    half = 6.0 + 2.0 * wobble / np.abs(wobble).max()
    centre = 120.0 + 2.0 * np.sin(xs / 17.0)
    yy = np.arange(n * cell)[None, :] + 0.5
    gallery = np.abs(yy - centre[:, None]) <= half[:, None]
    gallery[(xs < 20) | (xs > 220)] = False
    return free | gallery


def largest_region(free: np.ndarray) -> np.ndarray:
    """The largest 4-connected free region (robots cannot pass between diagonal cells)."""
    labels, count = ndimage.label(free)
    if count <= 1:
        return free
    sizes = np.bincount(labels.ravel())[1:]
    return labels == 1 + int(np.argmax(sizes))


MAPS = {"office-5": (office, 1), "field-5": (field, 2), "cave-5": (cave, 3)}


def write(name: str, folder: Path = MAPS_DIR) -> Path:
    """Build map ``name`` and write ``NAME.yaml`` + ``NAME.png`` into ``folder``."""
    make, seed = MAPS[name]
    free = largest_region(make(seed))
    near_free = ndimage.binary_dilation(free, np.ones((3, 3), bool))
    pixels = np.where(free, FREE, np.where(near_free, WALL, UNKNOWN)).astype(np.uint8)
    scale = round(1 / RESOLUTION)
    image = np.kron(pixels.T[::-1], np.ones((scale, scale), np.uint8))  # row 0 at the top
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f"{name}.png"), image)
    path = folder / f"{name}.yaml"
    path.write_text(_YAML.format(seed=seed, name=name, resolution=RESOLUTION), encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> None:
    folder = Path(argv[0]) if argv else MAPS_DIR
    for name in MAPS:
        print(write(name, folder))


if __name__ == "__main__":
    main(sys.argv[1:])
