"""Hostile map files (issue 22): ``load_map`` refuses them before allocating, in one line naming the
file (and key), the value and what was expected; and its lean decode keeps every grid bit for bit.

The inputs that exhausted memory or hung (a YAML "billion laughs", PNG / PNM / ``.npy`` headers
claiming huge sizes, FIFOs) are replayed in a child process under ``RLIMIT_AS`` and a timeout."""

from __future__ import annotations

import io
import json
import math
import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from mrcov_env import maps
from mrcov_env.maps import MAX_IMAGE_BYTES, MAX_MAP_PIXELS, MAX_YAML_BYTES, load_map

ROOT = Path(__file__).resolve().parents[1]
MEMORY_LIMIT = 1536 * 1024**2  # address space of the child: the old code needed 3 to > 20 GB
QUICK = 5.0  # seconds one refusal may take in the child (it takes milliseconds)

ROS = {
    "image": "m.png",
    "resolution": "1.0",
    "origin": "[0.0, 0.0, 0.0]",
    "negate": "0",
    "occupied_thresh": "0.65",
    "free_thresh": "0.196",
}


def ros_yaml(folder: Path, name: str = "bad", prefix: str = "", **values: str) -> Path:
    """A ROS map YAML: the keys of ``ROS``, some replaced by ``values`` (raw YAML text)."""
    fields = {**ROS, **values}
    path = folder / f"{name}.yaml"
    path.write_text(prefix + "".join(f"{k}: {v}\n" for k, v in fields.items()), encoding="utf-8")
    return path


def free_png(folder: Path, name: str = "m.png", w: int = 4, h: int = 3) -> Path:
    cv2.imwrite(str(folder / name), np.full((h, w), 254, np.uint8))
    return folder / name


def refusal(path, *parts: str, max_side: int = 4096, exc=ValueError) -> str:
    """``load_map(path)``'s error: of type ``exc``, one line, holding each of ``parts``."""
    with pytest.raises(exc) as info:
        load_map(path, max_side)
    message = str(info.value)
    assert "\n" not in message and len(message) < 800, message
    for part in parts:
        assert part in message, (part, message)
    return message


_CHILD = r"""
import json, resource, sys, time, types
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
# mrcov_env's own modules only: the package's __init__ (PettingZoo, gymnasium) adds a second
pkg = types.ModuleType("mrcov_env")
pkg.__path__ = [sys.argv[2]]
sys.modules["mrcov_env"] = pkg
from mrcov_env.maps import load_map
import cv2, yaml
for arg in sys.argv[3:]:
    path, max_side = json.loads(arg)
    start = time.perf_counter()
    try:
        load_map(path, max_side)
        out = "loaded"
    except BaseException as exc:
        out = f"{type(exc).__name__}: {exc}"
    print(json.dumps([out, time.perf_counter() - start]), flush=True)
"""


def in_child(*cases: Path | tuple[Path, int], timeout: float = 30) -> list[str]:
    """``load_map`` on each case (a path, or a path and max_side) in a fresh process limited to
    ``MEMORY_LIMIT`` of address space; each answer (``"Type: message"``) came in ``QUICK``."""
    args = [json.dumps(c if isinstance(c, tuple) else (c, 4096), default=str) for c in cases]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    run = subprocess.run(
        [sys.executable, "-c", _CHILD, str(MEMORY_LIMIT), str(ROOT / "mrcov_env"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    answers = [json.loads(line) for line in run.stdout.splitlines()]
    assert len(answers) == len(cases), run.stdout
    for (out, seconds), case in zip(answers, cases, strict=True):
        assert seconds < QUICK, (case, seconds, out[:300])
        assert "\n" not in out and len(out) < 800, out[:2000]
    return [out for out, _ in answers]


# ---------------------------------------------------------------------- the YAML


def laughs(key: str) -> str:
    """A billion laughs (9^9 strings once expanded) as the value of ``key``: 420-odd bytes."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + f"\n{key}: *i\n"


@pytest.mark.parametrize("key", ["resolution", "image", "origin", "mode"])
def test_a_billion_laughs_is_refused_without_expanding_it(tmp_path, key):
    free_png(tmp_path)
    fields = {k: v for k, v in ROS.items() if k != key}
    path = ros_yaml(tmp_path, prefix=laughs(key), **fields)
    text = path.read_text()
    path.write_text(text.replace(f"{key}: {ROS.get(key, '')}\n", ""))  # the alias is the value
    assert len(path.read_bytes()) < 500
    (out,) = in_child(path)
    assert out.startswith("UntrustedInputError: map file "), out
    assert "bad.yaml" in out and "YAML anchor at line 1, column 4: expected none" in out


def test_yaml_aliases_anywhere_are_refused_in_process(tmp_path):
    free_png(tmp_path)
    refusal(ros_yaml(tmp_path, negate="&n 0", free_thresh="0.196"), "bad.yaml", "YAML anchor")
    path = ros_yaml(tmp_path, prefix="x: &x 0.5\n", resolution="*x")
    refusal(path, "bad.yaml", "YAML anchor at line 1")
    path.write_text(path.read_text().replace("&x ", ""))
    refusal(path, "bad.yaml", "YAML alias at line 3, column 13: expected none")


def test_the_yaml_is_capped_and_its_errors_are_one_line(tmp_path):
    free_png(tmp_path)
    big = ros_yaml(tmp_path, prefix="# " + "x" * MAX_YAML_BYTES + "\n")
    refusal(big, "map file", "bad.yaml", f"expected at most {MAX_YAML_BYTES:,}")
    refusal(ros_yaml(tmp_path, image="[unclosed"), "bad.yaml", "not valid YAML (")
    refusal(ros_yaml(tmp_path, origin="[" * 20000), "bad.yaml", "nested too deeply")
    refusal(ros_yaml(tmp_path, resolution="1" * 5000), "bad.yaml", "not valid YAML (")
    (tmp_path / "latin.yaml").write_bytes(b"image: \xff.png\n")
    refusal(tmp_path / "latin.yaml", "latin.yaml", "not valid YAML (")
    many = ros_yaml(tmp_path, mode="[" + ", ".join(["x" * 50] * 500) + "]")
    assert len(refusal(many, "bad.yaml", "mode = ['xxx", "expected one of")) < 300


@pytest.mark.parametrize("text", ["5e-1", "5E-1", "+5e-1", "50e-2", ".5e0", "0.5e0", "5.0e-1"])
def test_yaml_1_2_exponent_floats_are_numbers(tmp_path, text):
    png = free_png(tmp_path, w=8, h=6)
    expected = load_map(ros_yaml(tmp_path, name="plain", resolution="0.5"))
    assert expected.shape == (4, 3)
    np.testing.assert_array_equal(load_map(ros_yaml(tmp_path, resolution=text)), expected)
    assert png.exists()


@pytest.mark.parametrize("text", ["1.0e-300", "1e-5", "0", "-1", "1.0e300", "1e5", ".nan", ".inf"])
def test_resolution_is_bounded(tmp_path, text):
    free_png(tmp_path)
    refusal(ros_yaml(tmp_path, resolution=text), "bad.yaml", "resolution = ",
            "expected a number in [0.0001, 10000]")  # fmt: skip


def test_resampling_never_indexes_out_of_range():
    blocked = np.zeros((3, 5), bool)
    for resolution in (1e-300, 1e-12, 1e-4):  # one cell, reaching past the image: blocked
        with pytest.raises(ValueError, match="has no free cell"):
            maps._finish("m", blocked, resolution, 4096)
    for resolution in (1e300, 1e12, 1e4):
        with pytest.raises(ValueError, match="is too large"):
            maps._finish("m", blocked, resolution, 4096)


@pytest.mark.parametrize(
    "origin", ["[.nan, .inf, 0]", "[0, 0, .nan]", "[-.inf, 0, 0]", "[1" + "0" * 400 + ", 0, 0]"]
)
def test_non_finite_origins_are_refused(tmp_path, origin):
    free_png(tmp_path)
    message = refusal(ros_yaml(tmp_path, origin=origin), "bad.yaml", "origin = [",
                      "expected [x, y, yaw], three finite numbers")  # fmt: skip
    assert len(message) < 400


def test_nul_bytes_are_refused_naming_the_file_and_key(tmp_path):
    free_png(tmp_path)
    refusal(ros_yaml(tmp_path, image='"m\\0.png"'), "bad.yaml", "image = 'm\\x00.png'",
            "contains a NUL byte, expected the image's file name")  # fmt: skip
    refusal(str(tmp_path / "m\x00.yaml"), "map file", "m\\x00.yaml", "contains a NUL byte")
    refusal(tmp_path / "m.png\x00", "map file", "m.png\\x00", "NUL byte")


def test_other_wrong_values_are_shown_short(tmp_path):
    free_png(tmp_path)
    long = "x" * 5000
    for key, value, expected in (
        ("image", f"[{long}]", "expected the image's file name"),
        ("negate", long, "expected 0, 1, true or false"),
        ("mode", long, "expected one of ('trinary', 'scale')"),
        ("free_thresh", long, "expected a number in [0, 1]"),
    ):
        assert (
            len(refusal(ros_yaml(tmp_path, **{key: value}), "bad.yaml", f"{key} = ", expected))
            < 300
        )


# ---------------------------------------------------------------------- images


def png_bytes(width: int, height: int, depth: int, colour: int, row: bytes, level=1) -> bytes:
    """A PNG of ``height`` copies of ``row`` (filter byte included), made chunk by chunk."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    z = zlib.compressobj(level)
    data = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", data) + chunk(b"IEND", b"")


@pytest.fixture(scope="module")
def huge_pngs(tmp_path_factory):
    """A valid 30000^2 1-bit PNG (about 0.5 MB; 0.9 GB once decoded, 7 GB as float64) and a valid
    10000^2 8-bit one (about 0.5 MB; the old decode peaked at 3 GB)."""
    folder = tmp_path_factory.mktemp("huge")
    (folder / "h30k.png").write_bytes(png_bytes(30000, 30000, 1, 0, b"\x00" + b"\xff" * 3750))
    (folder / "h10k.png").write_bytes(png_bytes(10000, 10000, 8, 0, b"\x00" + b"\xfe" * 10000))
    return folder


def test_huge_png_headers_are_refused_before_decoding(huge_pngs):
    a = ros_yaml(huge_pngs, "a", image="h30k.png", resolution="0.1")  # 3000 x 3000 cells
    b = ros_yaml(huge_pngs, "b", image="h10k.png", resolution="0.1")  # 1000 x 1000 cells
    outs = in_child(a, b, (huge_pngs / "h30k.png", 10**6))
    for out, size in zip(outs, ("30000 x 30000", "10000 x 10000", "30000 x 30000"), strict=True):
        assert out.startswith("UntrustedInputError: map file "), out
        assert f"is an image of {size} = " in out, out
        assert f"expected at most {MAX_MAP_PIXELS:,} (MAX_MAP_PIXELS)" in out
    assert "a.yaml': image '" in outs[0] and "h30k.png' is an image" in outs[0]
    assert "b.yaml': image '" in outs[1] and "h10k.png' is an image" in outs[1]
    assert "map file '" in outs[2] and "h30k.png' is an image" in outs[2]


def pnm(kind: str, header: str, body: bytes = b"\x80" * 6) -> bytes:
    return f"{kind}\n{header}\n".encode() + body


def test_oversized_pnm_headers_are_one_line_naming_the_file(tmp_path):
    cases = {
        "digits.pgm": pnm("P5", "99999999999 1 255"),
        "wide.pgm": pnm("P5", "2000000 1 255"),  # OpenCV asserts: width above 2^20
        "square.pgm": pnm("P5", "30000 30000 255"),
        "pbm.pbm": pnm("P4", "# a comment\n40000 40000"),
        "maxval.pgm": pnm("P2", "3 2 70000"),
        "broken.ppm": pnm("P6", "3 x"),
        "spaces.pgm": b"P5" + b" " * 60000 + b"x",  # a backtracking parser takes 2^n steps
        "hashes.pgm": b"P5 " + b"#" * 60000,
        "comments.pgm": pnm("P5", "#\n" * 40000 + "3 2 255"),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    ros_yaml(tmp_path, image="square.pgm", resolution="0.1")
    outs = in_child(
        tmp_path / "digits.pgm",
        tmp_path / "wide.pgm",
        (tmp_path / "wide.pgm", 10**7),
        (tmp_path / "square.pgm", 10**5),
        tmp_path / "bad.yaml",
        (tmp_path / "pbm.pbm", 10**5),
        tmp_path / "maxval.pgm",
        tmp_path / "broken.ppm",
        tmp_path / "spaces.pgm",
        tmp_path / "hashes.pgm",
        tmp_path / "comments.pgm",
    )
    for out in outs:
        assert out.startswith("UntrustedInputError: map file "), out
    assert "digits.pgm' is a P5 image whose header holds the number '99999999999'" in outs[0]
    assert "too large: 2000000 x 1 cells" in outs[1]
    assert "wide.pgm' is not an image OpenCV can read (" in outs[2]
    assert "CV_IO_MAX_IMAGE_WIDTH" in outs[2]
    assert "square.pgm' is an image of 30000 x 30000 = 900,000,000 pixels" in outs[3]
    assert "bad.yaml': image '" in outs[4] and "square.pgm' is an image of 30000" in outs[4]
    assert "pbm.pbm' is an image of 40000 x 40000" in outs[5]
    assert "maxval.pgm' is a P2 image with maxval 70000: expected 1 to 65535" in outs[6]
    assert "broken.ppm' is a P6 image with a broken header" in outs[7]
    assert "spaces.pgm' is a P5 image with a broken header" in outs[8]
    assert "hashes.pgm' is a P5 image with a broken header" in outs[9]
    assert "comments.pgm' is a P5 image whose header runs past its first 65,536 bytes" in outs[10]


def test_the_header_sizes_are_the_decoded_sizes(tmp_path):
    rng = np.random.default_rng(0)
    grey = np.where(rng.random((7, 11)) < 0.3, 0, 254).astype(np.uint8)
    colour = np.dstack([grey, grey, grey])
    written = [
        ("g.png", grey, ()),
        ("g16.png", grey.astype(np.uint16) * 257, ()),
        ("c.png", np.dstack([colour, np.full_like(grey, 255)]), ()),
        ("g.pgm", grey, ()),
        ("a.pgm", grey, (cv2.IMWRITE_PXM_BINARY, 0)),  # P2
        ("c.ppm", colour, ()),
        ("a.ppm", colour, (cv2.IMWRITE_PXM_BINARY, 0)),  # P3
        ("b.pbm", grey, ()),  # P4
        ("a.pbm", grey, (cv2.IMWRITE_PXM_BINARY, 0)),  # P1
        ("g.bmp", grey, ()),
        ("c.bmp", colour, ()),
    ]
    for name, img, params in written:
        assert cv2.imwrite(str(tmp_path / name), img, params)
        data = (tmp_path / name).read_bytes()
        assert maps._image_size(data, "map file", name) == (11, 7), name
        np.testing.assert_array_equal(load_map(tmp_path / name), (grey < 128)[::-1].T, name)
    commented = b"P5 # made by hand\n# size:\n11\t7 #\n255\n" + grey.tobytes()
    assert maps._image_size(commented, "map file", "c.pgm") == (11, 7)
    (tmp_path / "hand.pgm").write_bytes(commented)
    np.testing.assert_array_equal(load_map(tmp_path / "hand.pgm"), (grey < 128)[::-1].T)
    top_down = bytearray((tmp_path / "c.bmp").read_bytes())
    top_down[22:26] = struct.pack("<i", -7)
    assert maps._image_size(bytes(top_down), "map file", "t.bmp") == (11, 7)
    limit = png_bytes(8192, 8192, 1, 0, b"\x00")[:40]  # the cap itself passes the header check
    assert maps._image_size(limit, "map file", "l.png") == (8192, 8192)


def test_other_formats_and_cut_headers_are_refused_listing_the_supported_ones(tmp_path):
    _, jpg = cv2.imencode(".jpg", np.full((4, 4), 254, np.uint8))
    (tmp_path / "m.jpg").write_bytes(jpg.tobytes())
    refusal(tmp_path / "m.jpg", "m.jpg' is not an image OpenCV can read as a map: expected a PNG, "
            "a PNM (PBM/PGM/PPM, P1-P6) or a BMP image", "(or a .yaml ROS map")  # fmt: skip
    ros_yaml(tmp_path, image="m.jpg")
    refusal(tmp_path / "bad.yaml", "bad.yaml': image '", "m.jpg' is not an image", "a BMP image")
    png = (tmp_path / "m.png").write_bytes(png_bytes(4, 4, 8, 0, b"\x00" + b"\xfe" * 4)[:30])
    assert png == 30
    refusal(tmp_path / "m.png", "m.png' is not an image OpenCV can read (")
    (tmp_path / "ihdr.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 8)
    refusal(tmp_path / "ihdr.png", "ihdr.png' is a PNG without its IHDR header")
    (tmp_path / "zero.png").write_bytes(png_bytes(0, 4, 8, 0, b"\x00"))
    refusal(tmp_path / "zero.png", "zero.png' is an image of 0 x 4 pixels: expected a non-empty")


def test_image_bytes_are_capped_from_the_file_size(tmp_path):
    with open(tmp_path / "m.png", "wb") as f:
        f.truncate(MAX_IMAGE_BYTES + 1)  # sparse: nothing is written, nothing is read
    refusal(tmp_path / "m.png", "map file", "m.png", f"expected at most {MAX_IMAGE_BYTES:,}")
    ros_yaml(tmp_path)
    refusal(tmp_path / "bad.yaml", "bad.yaml': image '", f"expected at most {MAX_IMAGE_BYTES:,}")


# ---------------------------------------------------------------------- .npy


def npy(shape, descr="|b1", fortran=False, body=b"\x00" * 16, version=(1, 0)) -> bytes:
    buf = io.BytesIO()
    header = {"descr": descr, "fortran_order": fortran, "shape": shape}
    write = {
        (1, 0): np.lib.format.write_array_header_1_0,
        (2, 0): np.lib.format.write_array_header_2_0,
    }
    write[version](buf, header)
    return buf.getvalue() + body


def test_npy_headers_are_checked_before_loading(tmp_path):
    cases = {
        "tera.npy": npy((10**6, 10**6)),
        "ints.npy": npy((10**6, 10**6), "<i8"),
        "short.npy": npy((100, 100), body=b"\x00" * 99),
        "long.npy": npy((2, 2), body=b"\x00" * 5),
        "flat.npy": npy((10**12,)),
        "empty.npy": npy((0, 5), body=b""),
        "junk.npy": b"\x93NUMPY\x01\x00\x08\x00{'a': 1}",
        "text.npy": b"not a numpy file",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    names = list(cases)
    outs = in_child(tmp_path / "tera.npy", (tmp_path / "tera.npy", 10**7),
                    *(tmp_path / n for n in names[1:]))  # fmt: skip
    for out in outs:
        assert out.startswith("UntrustedInputError: map file "), out
    assert "tera.npy' is too large: 1000000 x 1000000 cells" in outs[0]
    assert "at most 4096 per side" in outs[0]
    assert "at most 67,108,864 in all (MAX_MAP_CELLS)" in outs[1]
    assert (
        "ints.npy' holds a int64 array of shape (1000000, 1000000): expected a non-empty 2-D"
        in outs[2]
    )
    assert "short.npy' is " in outs[3] and "bytes: expected 10,128 for the 100 x 100" in outs[3]
    assert "long.npy' is 133 bytes: expected 132 for the 2 x 2 boolean array" in outs[4]
    assert "flat.npy' holds a bool array of shape (1000000000000,)" in outs[5]
    assert "empty.npy' holds a bool array of shape (0, 5)" in outs[6]
    assert "junk.npy' is not a readable .npy array (" in outs[7]
    assert "text.npy' is not a readable .npy array (" in outs[8]


def test_npy_layouts_and_versions_load_as_numpy_saves_them(tmp_path):
    arr = np.random.default_rng(1).random((6, 9)) < 0.3
    for order in ("C", "F"):
        np.save(tmp_path / f"{order}.npy", np.asarray(arr, order=order))
        np.testing.assert_array_equal(load_map(tmp_path / f"{order}.npy"), arr)
    (tmp_path / "v2.npy").write_bytes(npy((6, 9), body=arr.tobytes(), version=(2, 0)))
    np.testing.assert_array_equal(load_map(tmp_path / "v2.npy"), arr)
    (tmp_path / "f.npy").write_bytes(npy((6, 9), fortran=True, body=arr.T.tobytes()))
    np.testing.assert_array_equal(load_map(tmp_path / "f.npy"), arr)


# ---------------------------------------------------------------------- FIFOs


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_fifos_are_refused_without_blocking(tmp_path):
    for name in ("map.yaml", "map.npy", "map.png", "img.png"):
        os.mkfifo(tmp_path / name)
    ros_yaml(tmp_path, image="img.png")
    outs = in_child(*(tmp_path / n for n in ("map.yaml", "map.npy", "map.png", "bad.yaml")))
    for out, name in zip(outs, ("map.yaml", "map.npy", "map.png", "img.png"), strict=True):
        assert out.startswith("UntrustedInputError: map file "), out
        assert f"{name}' is a FIFO (named pipe), expected a regular file" in out
    assert "bad.yaml': image '" in outs[3]


# ---------------------------------------------------------------------- the lean decode


def reference_free(img: np.ndarray, negate: bool, free_thresh: float, mode: str) -> np.ndarray:
    """The float64 rule as it was before the lookup tables (issue 22)."""
    top = 65535.0 if img.dtype == np.uint16 else 255.0
    img = img.astype(np.float64) * (255.0 / top)
    colour = img if img.ndim == 2 else img[..., : min(3, img.shape[2])].mean(axis=2)
    if img.ndim == 2 or img.shape[2] in (1, 3):
        opaque = np.ones(colour.shape, dtype=bool)
    else:
        opaque = img[..., -1] >= 255.0
    p = colour / 255.0 if negate else (255.0 - colour) / 255.0
    free = p < free_thresh
    if mode == "scale":
        free &= opaque
    return free


def reference_any_per_cell(blocked, axis, n_cells, resolution):
    n_px = blocked.shape[axis]
    i = np.arange(n_cells, dtype=np.float64)
    lo = np.floor(i / resolution + maps._EPS).astype(np.int64)
    hi_exact = (i + 1) / resolution - maps._EPS
    hi = np.minimum(np.ceil(hi_exact).astype(np.int64), n_px)
    counts = np.cumsum(np.moveaxis(blocked, axis, 0), axis=0, dtype=np.int32)
    counts = np.concatenate([np.zeros((1,) + counts.shape[1:], np.int32), counts])
    out = (counts[hi] - counts[np.minimum(lo, n_px)]) > 0
    out[hi_exact > n_px] = True
    return np.moveaxis(out, 0, axis)


@pytest.mark.parametrize("chunk", [maps._CHUNK, 5])
def test_the_lean_decode_is_the_float64_rule_bit_for_bit(monkeypatch, chunk):
    monkeypatch.setattr(maps, "_CHUNK", chunk)
    rng = np.random.default_rng(22)
    for trial in range(120):
        dtype = (np.uint8, np.uint16)[trial % 2]
        top = np.iinfo(dtype).max
        channels = (None, 1, 2, 3, 4)[trial % 5]
        shape = (int(rng.integers(1, 30)), int(rng.integers(1, 30)))
        shape += () if channels is None else (channels,)
        if trial % 3:
            img = rng.integers(0, top + 1, size=shape).astype(dtype)
        else:  # grey values at the thresholds, alpha at and below opaque
            near = np.array([0, 1, 50, 100, 204, 205, 206, 253, 254, 255]) * (top // 255)
            img = rng.choice(np.concatenate([near, near + 1, near[1:] - 1]), size=shape)
            img = img.astype(dtype)
        free_thresh = float(rng.choice([0.196, 0.0, 1.0, 0.2, 0.5, 1 / 3, 0.25]))
        for negate in (False, True):
            for mode in ("trinary", "scale"):
                np.testing.assert_array_equal(
                    maps._free_pixels(img, negate, free_thresh, mode),
                    reference_free(img, negate, free_thresh, mode),
                    err_msg=str((trial, negate, mode, free_thresh)),
                )
    for _ in range(60):
        blocked = rng.random(tuple(rng.integers(1, 60, size=2))) < 0.1
        resolution = float(rng.choice([0.05, 0.1, 0.3, 0.5, 1.0, 1.7, 2.0, 1 / 3]))
        size = [max(1, math.ceil(n * resolution - maps._EPS)) for n in blocked.shape]
        for axis in (0, 1):
            np.testing.assert_array_equal(
                maps._any_per_cell(blocked, axis, size[axis], resolution),
                reference_any_per_cell(blocked, axis, size[axis], resolution),
            )


def test_the_example_maps_keep_their_grids():
    """Digests of the grids the loader gave before issue 22's rewrite."""
    import hashlib

    grids = {name: load_map(maps.example_map(name)) for name in maps.EXAMPLE_MAPS}
    digests = {
        name: (g.shape, hashlib.sha256(np.packbits(g).tobytes()).hexdigest()[:16])
        for name, g in grids.items()
    }
    assert digests == {
        "office-5": ((240, 160), "7c7df0e9828ff95f"),
        "field-5": ((300, 300), "47b883e839990583"),
        "cave-5": ((240, 240), "fa2aaaac4464e8d6"),
    }
