"""Occupancy-map files for ``Scenario.map_file``, and the example maps shipped beside this module.
Floor plans drawn per episode instead (``Scenario.map_generator``) are :mod:`mrcov_env.maps.generate`.

Three formats, told apart by the file's suffix:

* ``.yaml`` / ``.yml``: a ROS ``map_server`` map, the YAML (``image``, ``resolution``, ``origin``,
  ``negate``, ``occupied_thresh``, ``free_thresh``, optional ``mode``) beside its image (``image``
  is relative to the YAML's folder). A pixel of grey value ``x`` (colour channels averaged) has
  occupancy ``p = (255 - x) / 255``, or ``x / 255`` with ``negate``; it is occupied if
  ``p > occupied_thresh``, free if ``p < free_thresh`` and unknown otherwise (``mode: trinary``,
  the default). ``mode: scale`` classifies the same way, and a pixel that is not fully opaque is
  unknown (ROS's rule); ``mode: raw`` (the grey value is the occupancy itself) is refused.
  ``origin`` is checked (three finite numbers) but not applied: the world's ``(0, 0)`` is the
  map's lower-left corner. ``resolution`` (metres per pixel) must lie in
  [``MIN_RESOLUTION``, ``MAX_RESOLUTION``] = [1e-4, 1e4]; YAML 1.2 floats such as ``5e-1`` (which
  ROS reads as numbers and YAML 1.1 as strings) are numbers here.
* ``.npy``: a 2-D boolean array, True = occupied, indexed ``[ix, iy]`` like the world's grids
  (shape ``(width, height)``, 1 m per element).
* any other suffix: an image, 1 m per pixel; dark pixels (grey value below 128) are occupied, light
  ones free.

Images (the ROS ``image`` and plain map files) must be PNG, PNM (PBM/PGM/PPM, ``P1``-``P6``, width,
height and maxval within the first 64 KiB) or BMP, told apart by their first bytes; OpenCV decodes
them, 8 or 16 bits per channel. Other formats (JPEG, TIFF, WebP, PAM, ...) are refused: their sizes
are not checked before decoding.

Unknown pixels count as obstacles. The image (row 0 at the top, as ROS draws it) is resampled to
the world's 1 m cells: a cell is free only if every pixel overlapping it is free, so one occupied or
unknown pixel blocks its cell; a map whose size in metres is not whole is rounded up, and the cells
it only partly covers are blocked. Loaded grids are cached by resolved path and the files' modified
time and size, so a rewritten file is read again and worker processes load their own copy.

The files may come from others, so every read is bounded (:mod:`mrcov_env.untrusted`):

* only regular files are read: a FIFO, device or directory is refused before any byte is read;
* at most ``MAX_YAML_BYTES`` (64 KiB) of YAML, ``MAX_IMAGE_BYTES`` (256 MiB) of image and
  ``MAX_NPY_BYTES`` (64 MiB and 64 KiB) of ``.npy``, refused from the file's size;
* the YAML is read by PyYAML's safe loader without anchors or aliases (a ROS map needs none; they
  make a "billion laughs" of a few hundred bytes);
* an image's width and height are read from its header and checked before it is decoded: at most
  ``MAX_MAP_PIXELS`` (8192 x 8192) pixels, then at most ``max_side`` cells per side and
  ``MAX_MAP_CELLS`` (8192 x 8192) in all once resampled; a ``.npy``'s header (dtype, shape, byte
  length) is checked the same way before its data is used.

Every refusal is a one-line ``ValueError`` (:class:`~mrcov_env.untrusted.UntrustedInputError`)
naming the file, the key or field, the value (shortened) and what was expected;
``FileNotFoundError`` / ``IsADirectoryError`` for a missing file or a folder.
"""

from __future__ import annotations

import functools
import io
import math
import os
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np

from mrcov_env.untrusted import (
    UntrustedInputError,
    check_path_text,
    npy_header,
    read_regular,
    shorten,
)

__all__ = ["EXAMPLE_MAPS", "example_map", "load_map"]

MAPS_DIR = Path(__file__).resolve().parent
EXAMPLE_MAPS = ("office-5", "field-5", "cave-5")  # made by mrcov_env/maps/make_examples.py

MAX_YAML_BYTES = 64 * 1024  # a ROS map YAML is a few hundred bytes
# 256 MiB: an uncompressed 8-bit PPM (P6) of MAX_MAP_PIXELS is 192 MiB; a PNG is far smaller.
MAX_IMAGE_BYTES = 256 * 1024**2
# 8192 x 8192: the shipped maps are 600 x 600 pixels, a large SLAM map a few thousand per side.
# Decoding takes at most 8 bytes per pixel (16-bit RGBA), so at most 512 MiB, then ~3 per pixel.
MAX_MAP_PIXELS = 8192 * 8192
MAX_MAP_CELLS = 8192 * 8192  # 1 m cells in all; the worlds (scenario.MAX_MAP_SIDE) hold 4096^2
MAX_NPY_BYTES = MAX_MAP_CELLS + 64 * 1024  # one byte per cell, and the header
MIN_RESOLUTION, MAX_RESOLUTION = 1e-4, 1e4  # metres per pixel of a ROS map

_ROS_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MODES = ("trinary", "scale")
_FORMATS = "a PNG, a PNM (PBM/PGM/PPM, P1-P6) or a BMP image"
_EPS = 1e-9  # pixel edges within this many pixels of a cell edge are on it (float rounding)
_CHUNK = 1 << 22  # elements per slice of the float64 / cumulative-count temporaries


def example_map(name: str) -> str:
    """Absolute path of a shipped example map's YAML, e.g. ``example_map("office-5")``."""
    if name not in EXAMPLE_MAPS:
        raise ValueError(f"unknown example map {name!r}: expected one of {EXAMPLE_MAPS}")
    return str(MAPS_DIR / f"{name}.yaml")


def load_map(path: str | os.PathLike[str], max_side: int = 4096) -> np.ndarray:
    """Read-only bool ``(width, height)`` grid ``[ix, iy]`` of 1 m cells: True = blocked.

    Raises ``FileNotFoundError`` / ``IsADirectoryError`` / ``ValueError`` (one line) naming the file
    and what is wrong with it; see the module's docstring for the limits.
    """
    text = check_path_text(path, "map file")
    try:
        p = Path(text).expanduser().resolve()
    except (OSError, RuntimeError) as exc:
        raise UntrustedInputError(
            f"map file {_show(text)} cannot be resolved ({_line(exc)}): expected a file path"
        ) from None
    stamp = _stamp(p, "map file")
    if p.suffix.lower() in (".yaml", ".yml"):
        meta = _read_yaml(str(p), stamp)
        image = Path(meta["image"])
        return _load_ros(
            str(p),
            str(image),
            _stamp(image, f"map file {_show(p)}: image"),
            meta["resolution"],
            meta["negate"],
            meta["free_thresh"],
            meta["mode"],
            max_side,
        )
    if p.suffix.lower() == ".npy":
        return _load_npy(str(p), stamp, max_side)
    return _load_plain(str(p), stamp, max_side)


def _show(path: Any) -> str:
    """A path for a message: its repr, cut in the middle if it is very long."""
    text = repr(str(path))
    return text if len(text) <= 300 else f"{text[:150]}...{text[-150:]}"


def _line(value: Any, limit: int = 300) -> str:
    """``str(value)`` (an exception, a dtype) on one line, at most about ``limit`` characters."""
    text = " ".join(str(value)[: 4 * limit].split()) or type(value).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _stamp(p: Path, what: str) -> tuple[int, int]:
    try:
        st = p.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {_show(p)} not found") from None
    except OSError as exc:
        raise UntrustedInputError(
            f"{what} {_show(p)} cannot be read ({exc.strerror}): expected a file"
        ) from None
    if p.is_dir():
        raise IsADirectoryError(f"{what} {_show(p)} is a directory, expected a file")
    return st.st_mtime_ns, st.st_size


class _Refused(Exception):
    """Raised inside the YAML loader for a construct a map file must not use."""


@functools.cache
def _yaml_loader() -> type:
    """PyYAML's SafeLoader without anchors or aliases, and with YAML 1.2's exponent floats."""
    import yaml

    class MapLoader(yaml.SafeLoader):
        def compose_node(self, parent: Any, index: Any) -> Any:
            event = self.peek_event()
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
                mark = event.start_mark
                raise _Refused(
                    f"YAML {'alias' if isinstance(event, yaml.AliasEvent) else 'anchor'} at "
                    f"line {mark.line + 1}, column {mark.column + 1}: expected none (a ROS map "
                    "YAML needs no anchors or aliases)"
                )
            return super().compose_node(parent, index)

    # YAML 1.1 wants a dot and a signed exponent ("5.0e-1"); ROS (yaml-cpp) also reads "5e-1",
    # "1e3" and "1.5e3" as numbers. Integers and dotted floats keep their 1.1 resolvers.
    MapLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
        list("-+0123456789."),
    )
    return MapLoader


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond float's range
        return False


@functools.lru_cache(maxsize=32)
def _read_yaml(path: str, stamp: tuple[int, int]) -> dict[str, Any]:
    """The checked fields of a ROS map YAML, with ``image`` made absolute."""
    import yaml

    def bad(what: str) -> UntrustedInputError:
        return UntrustedInputError(f"map file {_show(path)}: {what}")

    data = read_regular(path, "map file", MAX_YAML_BYTES)
    try:
        doc = yaml.load(data.decode("utf-8-sig"), Loader=_yaml_loader())
    except _Refused as exc:
        raise bad(str(exc)) from None
    except RecursionError:
        raise bad("not valid YAML (nested too deeply): expected a flat ROS map YAML") from None
    except (yaml.YAMLError, ValueError) as exc:  # ValueError: bad UTF-8, a 5000-digit int
        raise bad(f"not valid YAML ({_line(exc)})") from None
    if not isinstance(doc, dict):
        raise bad(f"expected a YAML mapping with keys {_ROS_KEYS}, got {type(doc).__name__}")
    missing = [k for k in _ROS_KEYS if k not in doc]
    if missing:
        raise bad(f"missing key(s) {missing}: a ROS map_server YAML needs {_ROS_KEYS}")

    def number(key: str, lo: float, hi: float) -> float:
        v = doc[key]
        if not (_is_number(v) and _finite(v) and lo <= v <= hi):
            raise bad(f"{key} = {shorten(v)}, expected a number in [{lo:g}, {hi:g}]")
        return float(v)

    image = doc["image"]
    if not isinstance(image, str) or not image:
        raise bad(f"image = {shorten(image)}, expected the image's file name")
    if "\x00" in image:
        raise bad(f"image = {shorten(image)} contains a NUL byte, expected the image's file name")
    resolution = number("resolution", MIN_RESOLUTION, MAX_RESOLUTION)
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
        and all(_is_number(v) and _finite(v) for v in origin)
    ):
        raise bad(f"origin = {shorten(origin)}, expected [x, y, yaw], three finite numbers")
    negate = doc["negate"]
    if not (isinstance(negate, int) and negate in (0, 1)):  # bool is an int
        raise bad(f"negate = {shorten(negate)}, expected 0, 1, true or false")
    mode = doc.get("mode", "trinary")
    if mode == "raw":
        raise bad(
            "mode = 'raw' is not supported (its grey values are occupancies, not an "
            "occupied/free decision): expected mode 'trinary' or 'scale'"
        )
    if not (isinstance(mode, str) and mode in _MODES):
        raise bad(f"mode = {shorten(mode)}, expected one of {_MODES}")
    try:
        image_path = (Path(path).parent / image).resolve()
    except (OSError, RuntimeError) as exc:
        raise bad(f"image = {shorten(image)} cannot be resolved ({_line(exc)})") from None
    return {
        "image": str(image_path),
        "resolution": resolution,
        "negate": bool(negate),
        "free_thresh": free,
        "mode": mode,
    }


# ---------------------------------------------------------------------- image headers

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# A number of a PNM header after whitespace and comments, as OpenCV's ReadNumber reads it. Each
# comment runs to its line's end, so a text has one parse: matching takes linear time.
_SPACE = b" \t\n\v\f\r"
_PNM_NUMBER = re.compile(rb"(?:[ \t\n\v\f\r]|#[^\r\n]*[\r\n])*([0-9]+)")
_PNM_HEADER_BYTES = 64 * 1024  # where a PNM's width, height and maxval must be


def _image_size(data: bytes, what: str, path: str, expected: str = _FORMATS) -> tuple[int, int]:
    """``(width, height)`` from the header of a PNG, PNM or BMP image, without decoding it."""

    def bad(why: str) -> UntrustedInputError:
        return UntrustedInputError(f"{what} {_show(path)} {why}")

    if data.startswith(_PNG_MAGIC):
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise bad("is a PNG without its IHDR header: expected a valid PNG image")
        w, h = struct.unpack(">II", data[16:24])
    elif len(data) >= 3 and data[:1] == b"P" and data[1] in b"123456" and data[2] in _SPACE:
        kind = data[:2].decode()
        head = data[:_PNM_HEADER_BYTES]
        values, pos = [], 2
        for _ in range(2 if kind in ("P1", "P4") else 3):
            m = _PNM_NUMBER.match(head, pos)
            if len(data) > len(head) and (m is None or m.end() == len(head)):
                raise bad(
                    f"is a {kind} image whose header runs past its first {len(head):,} bytes: "
                    "expected its width, height and maxval there"
                )
            if m is None:
                raise bad(f"is a {kind} image with a broken header: expected its size in digits")
            digits = m.group(1)
            if len(digits) > 10 or int(digits) > 2**31 - 1:
                raise bad(
                    f"is a {kind} image whose header holds the number {shorten(digits.decode())}: "
                    f"expected sizes and maxval below 2^31"
                )
            values.append(int(digits))
            pos = m.end()
        w, h = values[:2]
        if len(values) == 3 and not 1 <= values[2] <= 65535:
            raise bad(f"is a {kind} image with maxval {values[2]}: expected 1 to 65535")
    elif data.startswith(b"BM") and len(data) >= 26:
        (header,) = struct.unpack("<I", data[14:18])
        if header == 12:
            w, h = struct.unpack("<HH", data[18:22])
        elif header >= 36:
            w, h = struct.unpack("<ii", data[18:26])
            h = abs(h)  # negative: rows stored top-down
        else:
            raise bad(f"is a BMP image with a {header}-byte info header: expected 12 or 40+")
    else:
        raise bad(
            f"is not an image OpenCV can read as a map: expected {expected} (it starts "
            f"{shorten(data[:8])})"
        )
    if w <= 0 or h <= 0:
        raise bad(f"is an image of {w} x {h} pixels: expected a non-empty image")
    if w * h > MAX_MAP_PIXELS:
        raise bad(
            f"is an image of {w} x {h} = {w * h:,} pixels: expected at most "
            f"{MAX_MAP_PIXELS:,} (MAX_MAP_PIXELS)"
        )
    return w, h


def _decode(data: bytes, flags: int, what: str, path: str, wh: tuple[int, int]) -> np.ndarray:
    """The image OpenCV decodes from ``data``, whose header said ``wh`` pixels."""
    import cv2

    why = "corrupt or truncated data"
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error as exc:
        img, why = None, _line(exc, 200)
    if img is None or img.size == 0:
        raise UntrustedInputError(
            f"{what} {_show(path)} is not an image OpenCV can read ({why}): expected {_FORMATS}"
        )
    if img.shape[:2] not in ((wh[1], wh[0]), wh) or img.dtype not in (np.uint8, np.uint16):
        raise UntrustedInputError(
            f"{what} {_show(path)} decodes to {img.dtype} pixels of shape {img.shape}, not the "
            f"{wh[0]} x {wh[1]} its header claims: expected an 8- or 16-bit image"
        )
    return img


def _free_pixels(img: np.ndarray, negate: bool, free_thresh: float, mode: str) -> np.ndarray:
    """The ROS rule on ``img`` (H, W[, C]): True where the pixel is free.

    Bit for bit the float64 formula ``x * (255 / top)``, channels averaged, ``p = (255 - x) / 255``
    (or ``x / 255``), ``p < free_thresh``: evaluated once per possible integer value (a lookup
    table) rather than once per pixel, or by slices of rows for 16-bit colour images.
    """
    top = 65535 if img.dtype == np.uint16 else 255
    scale = 255.0 / top

    def rule(colour: np.ndarray) -> np.ndarray:
        p = colour / 255.0 if negate else (255.0 - colour) / 255.0
        return p < free_thresh

    if img.ndim == 2 or img.shape[2] == 1:
        grey = img if img.ndim == 2 else img[..., 0]
        free = rule(np.arange(top + 1, dtype=np.float64) * scale)[grey]
    elif img.dtype == np.uint8:  # scale is 1: the float sum of the channels is the int sum
        n = min(3, img.shape[2])
        total = img[..., 0].astype(np.uint16)
        for c in range(1, n):
            total += img[..., c]
        free = rule(np.arange(255 * n + 1, dtype=np.float64) / n)[total]
    else:  # the rounded products' sum depends on each channel: the formula, by row slices
        free = np.empty(img.shape[:2], dtype=bool)
        step = max(1, _CHUNK // (img.shape[1] * img.shape[2]))
        for r in range(0, img.shape[0], step):
            part = img[r : r + step].astype(np.float64) * scale
            free[r : r + step] = rule(part[..., :3].mean(axis=2))
    if mode == "scale" and img.ndim == 3 and img.shape[2] not in (1, 3):
        opaque = (np.arange(top + 1, dtype=np.float64) * scale) >= 255.0
        free &= opaque[img[..., -1]]
    return free


# ---------------------------------------------------------------------- the three loaders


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

    what = f"map file {_show(yaml_path)}: image"
    data = read_regular(image, what, MAX_IMAGE_BYTES)
    w, h = _image_size(data, what, image)
    _check_size(yaml_path, (w, h), resolution, max_side)
    img = _decode(data, cv2.IMREAD_UNCHANGED, what, image, (w, h))
    del data
    free = _free_pixels(img, negate, free_thresh, mode)
    del img  # occupied (p > occupied_thresh) and unknown are both blocked
    return _finish(yaml_path, _image_to_xy(~free), resolution, max_side)


@functools.lru_cache(maxsize=32)
def _load_plain(path: str, stamp: tuple[int, int], max_side: int) -> np.ndarray:
    import cv2

    data = read_regular(path, "map file", MAX_IMAGE_BYTES)
    also = f"{_FORMATS} (or a .yaml ROS map, or a .npy boolean array)"
    w, h = _image_size(data, "map file", path, also)
    _check_size(path, (w, h), 1.0, max_side)
    grey = _decode(data, cv2.IMREAD_GRAYSCALE, "map file", path, (w, h))
    del data
    return _finish(path, _image_to_xy(grey < 128), 1.0, max_side)


@functools.lru_cache(maxsize=32)
def _load_npy(path: str, stamp: tuple[int, int], max_side: int) -> np.ndarray:
    data = read_regular(path, "map file", MAX_NPY_BYTES)
    f = io.BytesIO(data)
    shape, fortran, dtype = npy_header(f, f"map file {_show(path)}")
    if len(shape) != 2 or dtype != np.bool_ or min(shape) < 1:
        raise UntrustedInputError(
            f"map file {_show(path)} holds a {_line(dtype, 80)} array of shape "
            f"{shorten(shape)}: expected a non-empty 2-D boolean array, True = occupied, "
            "indexed [ix, iy]"
        )
    _check_size(path, shape, 1.0, max_side)
    offset = f.tell()
    expected = offset + shape[0] * shape[1]
    if len(data) != expected:
        raise UntrustedInputError(
            f"map file {_show(path)} is {len(data):,} bytes: expected {expected:,} for the "
            f"{shape[0]} x {shape[1]} boolean array its header claims"
        )
    arr = np.frombuffer(data, dtype=np.bool_, offset=offset)
    return _finish(path, arr.reshape(shape, order="F" if fortran else "C"), 1.0, max_side)


# ---------------------------------------------------------------------- resampling to 1 m cells


def _image_to_xy(blocked_rows: np.ndarray) -> np.ndarray:
    """Image order (row 0 at the top) to the world's ``[ix, iy]`` (iy = 0 at the bottom)."""
    return blocked_rows[::-1].T


def _cells(shape: tuple[int, ...], resolution: float) -> list[int]:
    return [max(1, math.ceil(n * resolution - _EPS)) for n in shape]


def _check_size(path: str, shape: tuple[int, ...], resolution: float, max_side: int) -> None:
    """Refuse a ``(width, height)`` pixel grid whose 1 m cells exceed ``max_side`` per side or
    ``MAX_MAP_CELLS`` in all, before anything of that size is allocated."""
    size = _cells(shape, resolution)
    if max(size) > max_side or size[0] * size[1] > MAX_MAP_CELLS:
        limit = (
            f"at most {max_side} per side"
            if max(size) > max_side
            else f"at most {MAX_MAP_CELLS:,} in all (MAX_MAP_CELLS)"
        )
        raise UntrustedInputError(
            f"map file {_show(path)} is too large: {size[0]} x {size[1]} cells of 1 m "
            f"({shape[0]} x {shape[1]} pixels at {resolution:g} m per pixel), expected {limit}"
        )


def _finish(path: str, blocked: np.ndarray, resolution: float, max_side: int) -> np.ndarray:
    _check_size(path, blocked.shape, resolution, max_side)
    size = _cells(blocked.shape, resolution)
    grid = blocked
    for axis in (0, 1):
        grid = _any_per_cell(grid, axis, size[axis], resolution)
    if grid.all():
        raise UntrustedInputError(
            f"map file {_show(path)} has no free cell ({size[0]} x {size[1]} cells of 1 m, "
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
    lo = np.clip(np.floor(i / resolution + _EPS), 0, n_px).astype(np.int64)
    hi_exact = (i + 1) / resolution - _EPS
    hi = np.clip(np.ceil(hi_exact), 0, n_px).astype(np.int64)
    src = np.moveaxis(blocked, axis, 0)
    out = np.empty((n_cells,) + src.shape[1:], dtype=bool)
    step = max(1, _CHUNK // max(1, n_px))  # columns per slice: bounded cumulative counts
    for c in range(0, src.shape[1], step):
        part = src[:, c : c + step]
        counts = np.zeros((n_px + 1, part.shape[1]), dtype=np.int32)
        np.cumsum(part, axis=0, dtype=np.int32, out=counts[1:])
        out[:, c : c + step] = (counts[hi] - counts[lo]) > 0
    out[hi_exact > n_px] = True  # the cell reaches past the image's edge: unknown
    return np.moveaxis(out, 0, axis)
