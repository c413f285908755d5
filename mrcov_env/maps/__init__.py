"""Occupancy-map files for ``Scenario.map_file``, and the example maps shipped beside this module.

Three formats, told apart by the file's suffix:

* ``.yaml`` / ``.yml``: a ROS ``map_server`` map, the YAML (``image``, ``resolution``, ``origin``,
  ``negate``, ``occupied_thresh``, ``free_thresh``, optional ``mode``) beside its PGM/PNG image
  (``image`` is relative to the YAML's folder). A pixel of grey value ``x`` (colour channels
  averaged) has occupancy ``p = (255 - x) / 255``, or ``x / 255`` with ``negate``; it is occupied
  if ``p > occupied_thresh``, free if ``p < free_thresh`` and unknown otherwise (``mode: trinary``,
  the default). ``mode: scale`` classifies the same way, and a pixel that is not fully opaque is
  unknown (ROS's rule); ``mode: raw`` (the grey value is the occupancy itself) is refused.
  ``origin`` is checked but not applied: the world's ``(0, 0)`` is the map's lower-left corner.
* ``.npy``: a 2-D boolean array, True = occupied, indexed ``[ix, iy]`` like the world's grids
  (shape ``(width, height)``, 1 m per element).
* any other suffix: an image OpenCV reads (PNG, PGM, ...), 1 m per pixel; dark pixels (grey value
  below 128) are occupied, light ones free.

Unknown pixels count as obstacles. The image (row 0 at the top, as ROS draws it) is resampled to
the world's 1 m cells: a cell is free only if every pixel overlapping it is free, so one occupied or
unknown pixel blocks its cell; a map whose size in metres is not whole is rounded up, and the cells
it only partly covers are blocked. Loaded grids are cached by resolved path and the files' modified
time and size, so a rewritten file is read again and worker processes load their own copy.
"""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["EXAMPLE_MAPS", "example_map", "load_map"]

MAPS_DIR = Path(__file__).resolve().parent
EXAMPLE_MAPS = ("office-5", "field-5", "cave-5")  # made by mrcov_env/maps/make_examples.py

_ROS_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MODES = ("trinary", "scale")
_EPS = 1e-9  # pixel edges within this many pixels of a cell edge are on it (float rounding)


def example_map(name: str) -> str:
    """Absolute path of a shipped example map's YAML, e.g. ``example_map("office-5")``."""
    if name not in EXAMPLE_MAPS:
        raise ValueError(f"unknown example map {name!r}: expected one of {EXAMPLE_MAPS}")
    return str(MAPS_DIR / f"{name}.yaml")


def load_map(path: str | os.PathLike[str], max_side: int = 4096) -> np.ndarray:
    """Read-only bool ``(width, height)`` grid ``[ix, iy]`` of 1 m cells: True = blocked.

    Raises ``FileNotFoundError`` / ``ValueError`` naming the file and what is wrong with it.
    """
    p = Path(path).expanduser().resolve()
    stamp = _stamp(p, "map file")
    if p.suffix.lower() in (".yaml", ".yml"):
        meta = _read_yaml(str(p), stamp)
        image = Path(meta["image"])
        return _load_ros(
            str(p),
            str(image),
            _stamp(image, f"map file {str(p)!r}: image"),
            meta["resolution"],
            meta["negate"],
            meta["free_thresh"],
            meta["mode"],
            max_side,
        )
    if p.suffix.lower() == ".npy":
        return _load_npy(str(p), stamp, max_side)
    return _load_plain(str(p), stamp, max_side)


def _stamp(p: Path, what: str) -> tuple[int, int]:
    try:
        st = p.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {str(p)!r} not found") from None
    if p.is_dir():
        raise IsADirectoryError(f"{what} {str(p)!r} is a directory, expected a file")
    return st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=32)
def _read_yaml(path: str, stamp: tuple[int, int]) -> dict[str, Any]:
    """The checked fields of a ROS map YAML, with ``image`` made absolute."""
    import yaml

    def bad(what: str) -> ValueError:
        return ValueError(f"map file {path!r}: {what}")

    try:
        with open(path, encoding="utf-8-sig") as f:
            doc = yaml.safe_load(f)
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise bad(f"not valid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise bad(f"expected a YAML mapping with keys {_ROS_KEYS}, got {type(doc).__name__}")
    missing = [k for k in _ROS_KEYS if k not in doc]
    if missing:
        raise bad(f"missing key(s) {missing}: a ROS map_server YAML needs {_ROS_KEYS}")

    def number(key: str, lo: float, hi: float, low_open: bool = False) -> float:
        v = doc[key]
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if not ok or not (lo < v if low_open else lo <= v) or not v <= hi:
            interval = f"{'(' if low_open else '['}{lo:g}, {hi:g}]"
            raise bad(f"{key} = {v!r}, expected a number in {interval}")
        return float(v)

    image = doc["image"]
    if not isinstance(image, str) or not image:
        raise bad(f"image = {image!r}, expected the image's file name")
    resolution = number("resolution", 0.0, 1e6, low_open=True)
    occupied, free = number("occupied_thresh", 0, 1), number("free_thresh", 0, 1)
    if free > occupied:
        raise bad(
            f"thresholds out of order: free_thresh = {free:g} > occupied_thresh = "
            f"{occupied:g}, expected free_thresh <= occupied_thresh"
        )
    origin = doc["origin"]
    if not (
        isinstance(origin, list)
        and len(origin) == 3
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in origin)
    ):
        raise bad(f"origin = {origin!r}, expected [x, y, yaw]")
    negate = doc["negate"]
    if negate not in (0, 1) or isinstance(negate, float):
        raise bad(f"negate = {negate!r}, expected 0, 1, true or false")
    mode = doc.get("mode", "trinary")
    if mode == "raw":
        raise bad(
            "mode = 'raw' is not supported (its grey values are occupancies, not an "
            "occupied/free decision): expected mode 'trinary' or 'scale'"
        )
    if mode not in _MODES:
        raise bad(f"mode = {mode!r}, expected one of {_MODES}")
    return {
        "image": str((Path(path).parent / image).resolve()),
        "resolution": resolution,
        "negate": bool(negate),
        "free_thresh": free,
        "mode": mode,
    }


def _read_image(path: str, flags: int, what: str) -> np.ndarray:
    import cv2

    img = cv2.imread(path, flags)
    if img is None or img.size == 0:
        raise ValueError(
            f"{what} {path!r} is not an image OpenCV can read: expected a PGM or PNG "
            "(or, for map_file, a .yaml ROS map or a .npy boolean array)"
        )
    return img


@functools.lru_cache(maxsize=32)
def _load_ros(
    yaml_path: str,
    image: str,
    stamp: tuple[int, int],
    resolution: float,
    negate: bool,
    free_thresh: float,
    mode: str,
    max_side: int,
) -> np.ndarray:
    import cv2

    img = _read_image(image, cv2.IMREAD_UNCHANGED, f"map file {yaml_path!r}: image")
    top = 65535.0 if img.dtype == np.uint16 else 255.0
    img = img.astype(np.float64) * (255.0 / top)
    colour = img if img.ndim == 2 else img[..., : min(3, img.shape[2])].mean(axis=2)
    if img.ndim == 2 or img.shape[2] in (1, 3):
        opaque = np.ones(colour.shape, dtype=bool)
    else:
        opaque = img[..., -1] >= 255.0
    p = colour / 255.0 if negate else (255.0 - colour) / 255.0
    free = p < free_thresh  # occupied (p > occupied_thresh) and unknown are both blocked
    if mode == "scale":
        free &= opaque
    return _finish(yaml_path, _image_to_xy(~free), resolution, max_side)


@functools.lru_cache(maxsize=32)
def _load_plain(path: str, stamp: tuple[int, int], max_side: int) -> np.ndarray:
    import cv2

    grey = _read_image(path, cv2.IMREAD_GRAYSCALE, "map file")
    return _finish(path, _image_to_xy(grey < 128), 1.0, max_side)


@functools.lru_cache(maxsize=32)
def _load_npy(path: str, stamp: tuple[int, int], max_side: int) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise ValueError(f"map file {path!r} is not a readable .npy array ({exc})") from None
    if arr.ndim != 2 or arr.dtype != np.bool_ or arr.size == 0:
        raise ValueError(
            f"map file {path!r} holds a {arr.dtype} array of shape {arr.shape}: "
            "expected a non-empty 2-D boolean array, True = occupied, indexed "
            "[ix, iy]"
        )
    return _finish(path, arr, 1.0, max_side)


def _image_to_xy(blocked_rows: np.ndarray) -> np.ndarray:
    """Image order (row 0 at the top) to the world's ``[ix, iy]`` (iy = 0 at the bottom)."""
    return blocked_rows[::-1].T


def _finish(path: str, blocked: np.ndarray, resolution: float, max_side: int) -> np.ndarray:
    size = [max(1, math.ceil(n * resolution - _EPS)) for n in blocked.shape]
    if max(size) > max_side:
        raise ValueError(
            f"map file {path!r} is too large: {size[0]} x {size[1]} cells of 1 m "
            f"({blocked.shape[0]} x {blocked.shape[1]} pixels at {resolution:g} m "
            f"per pixel), expected at most {max_side} per side"
        )
    grid = blocked
    for axis in (0, 1):
        grid = _any_per_cell(grid, axis, size[axis], resolution)
    if grid.all():
        raise ValueError(
            f"map file {path!r} has no free cell ({size[0]} x {size[1]} cells of 1 m, "
            "every one occupied or unknown): expected some free space"
        )
    grid = np.ascontiguousarray(grid)
    grid.flags.writeable = False
    return grid


def _any_per_cell(blocked: np.ndarray, axis: int, n_cells: int, resolution: float) -> np.ndarray:
    """Along ``axis``: a cell is blocked if a blocked pixel overlaps it or it reaches past the
    image. Pixel k spans ``[k, k + 1) * resolution`` metres, cell i spans ``[i, i + 1)``."""
    n_px = blocked.shape[axis]
    i = np.arange(n_cells, dtype=np.float64)
    lo = np.floor(i / resolution + _EPS).astype(np.int64)
    hi_exact = (i + 1) / resolution - _EPS
    hi = np.minimum(np.ceil(hi_exact).astype(np.int64), n_px)
    counts = np.cumsum(np.moveaxis(blocked, axis, 0), axis=0, dtype=np.int32)
    counts = np.concatenate([np.zeros((1,) + counts.shape[1:], np.int32), counts])
    out = (counts[hi] - counts[np.minimum(lo, n_px)]) > 0
    out[hi_exact > n_px] = True  # the cell reaches past the image's edge: unknown
    return np.moveaxis(out, 0, axis)
