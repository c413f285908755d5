"""The VIG update (``core.gain.add_gaussians``) against the scan it replaced, bit for bit.

``core.reference.add_gaussians`` is the update as it first was: each new mine counts the found
mines within r by scanning all of them. Compiled with numba it uses the same ``math.hypot`` and
``math.exp`` as the kernel, so Phi, the Gaussian rows and the box must be equal to the last bit on
any input; run as plain Python it must agree on cell-centre positions (what the worlds pass).
"""

import math

import numpy as np
import pytest
from numba import njit

from mrcov_env.core import gain as G
from mrcov_env.core import reference as R

old_update = njit(R.add_gaussians)  # the original loop, compiled


def random_found(rng, w, h, n, layout, centres):
    """n distinct mine cells (or, without ``centres``, any points of the map and a little beyond)
    as float positions: uniform, clustered, along the map's edges, or all in one spot."""
    if layout == "uniform":
        cells = rng.choice(w * h, size=min(n, w * h), replace=False)
        xy = np.stack([cells // h, cells % h], axis=1).astype(np.float64)
    elif layout == "clustered":
        k = int(rng.integers(1, 4))
        centre = rng.uniform([0, 0], [w, h], size=(k, 2))
        xy = np.floor(centre[rng.integers(0, k, n)] + rng.normal(0, rng.uniform(1, 8), (n, 2)))
        xy = np.unique(np.clip(xy, 0, [w - 1, h - 1]), axis=0)
        xy = xy[rng.permutation(len(xy))]
    elif layout == "edge":
        x = rng.choice([0, 1, w - 2, w - 1], n).astype(np.float64)
        y = rng.integers(0, h, n).astype(np.float64)
        xy = np.where(
            rng.random((n, 1)) < 0.5, np.stack([x, y], 1), np.stack([y * w / h, x * h / w], 1)
        )
        xy = np.floor(xy)
    else:  # "spot": one cell's neighbourhood, as many repeats as asked
        xy = np.floor(rng.uniform([0, 0], [w, h]) + rng.integers(-2, 3, (n, 2)))
    if centres:
        return np.ascontiguousarray(xy + 0.5)
    return np.ascontiguousarray(xy + rng.uniform(-1.5, 1.5, xy.shape))  # off-centre, off-map too


def random_case(rng, centres=True, small=False):
    w, h = (
        (int(rng.integers(3, 30)), int(rng.integers(3, 30)))
        if small
        else (int(rng.integers(3, 90)), int(rng.integers(3, 90)))
    )
    layout = rng.choice(["uniform", "clustered", "edge", "spot"])
    found = random_found(
        rng, w, h, int(rng.integers(0, (150 if small else 900) + 1)), layout, centres
    )
    n_new = int(rng.integers(0, len(found) + 1)) if len(found) else 0
    new = found[rng.choice(len(found), n_new, replace=False)] if n_new else np.zeros((0, 2))
    if rng.random() < 0.2 and len(found):  # a new mine that is not among the found ones
        new = np.concatenate([new, random_found(rng, w, h, 3, "uniform", centres)])
    r = float(
        rng.choice([0.3, 0.5, 1.0, 1.5, 2.0, math.sqrt(2.0), 2.5, 5.0, 20.0, rng.uniform(0.1, 40)])
    )
    if rng.random() < 0.1:
        r = float(rng.uniform(1.0, 3.0) * max(w, h))  # r spanning the whole map
    explored = int(rng.integers(0, w * h + 1))
    return w, h, np.ascontiguousarray(found), np.ascontiguousarray(new), r, explored


def run_update(update, w, h, found, new, r, explored, unit, max_amplitude, seed):
    rng = np.random.default_rng(seed)
    total = rng.uniform(0, 1, (w, h))  # Phi_static and the Gaussians of earlier steps
    rows = np.full((len(new) + 3, 4), -7.0)
    n_rows = np.array([int(rng.integers(0, 3))], np.int64)
    box = np.full(4, -3, np.int64)
    changed = update(total, rows, n_rows, found, new, explored, unit, r, max_amplitude, box)
    return bool(changed), total, rows, n_rows, box if changed else None


def assert_same(a, b):
    assert a[0] == b[0]
    for x, y in zip(a[1:], b[1:], strict=True):
        assert (x is None and y is None) or np.array_equal(x, y)


@pytest.mark.parametrize("seed", range(40))
def test_update_matches_the_scan_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    for case in range(25):
        w, h, found, new, r, explored = random_case(rng, centres=bool(case % 3))
        unit = rng.random() < 0.15
        amp = float(rng.choice([1.0, 0.5, 3.0]))
        got = run_update(G.add_gaussians, w, h, found, new, r, explored, unit, amp, case)
        want = run_update(old_update, w, h, found, new, r, explored, unit, amp, case)
        assert_same(got, want)


@pytest.mark.parametrize("seed", range(40))
def test_bucketed_count_matches_the_scan(seed):
    """Forced through the grid whatever the sizes (count_near picks the scan when cheaper)."""
    rng = np.random.default_rng(seed)
    for case in range(25):
        w, h, found, new, r, _ = random_case(rng, centres=bool(case % 2))
        want = np.array([G._scan(found, x, y, r) for x, y in new], np.int64)
        assert np.array_equal(G.count_near_bucketed(found, new, r, w, h), want)
        assert np.array_equal(G.count_near(found, new, r, w, h), want)


@pytest.mark.parametrize("seed", range(6))
def test_update_matches_the_plain_python_reference_on_cell_centres(seed):
    rng = np.random.default_rng(100 + seed)
    for case in range(6):
        w, h, found, new, r, explored = random_case(rng, centres=True, small=True)
        r = min(r, 6.0)  # plain-Python Gaussians cost (8 r)^2 interpreted steps each
        unit = case == 0
        got = run_update(G.add_gaussians, w, h, found, new, r, explored, unit, 1.0, case)
        want = run_update(R.add_gaussians, w, h, found, new, r, explored, unit, 1.0, case)
        assert_same(got, want)
        if len(new):
            assert np.array_equal(G.count_near(found, new, r, w, h), R.count_near(found, new, r))


def test_mines_exactly_at_r_and_a_hair_either_side():
    """Pythagorean offsets land exactly on r; the d^2 shortcut must leave those and the
    near-ties to hypot."""
    w = h = 60
    x0 = y0 = 30.5
    offsets = [(3, 4), (4, 3), (-3, 4), (0, 5), (-5, 0), (5, 0), (0, -5), (-4, -3), (12, 16)]
    pts = [(x0 + dx, y0 + dy) for dx, dy in offsets]
    eps = [1e-15, 1e-12, 1e-10, 1e-8, 1e-6]
    for e in eps:
        for s in (-1, 1):
            pts += [(x0 + 5 * (1 + s * e), y0), (x0, y0 - 5 * (1 + s * e))]
            pts += [(x0 + 3 * (1 + s * e), y0 + 4 * (1 + s * e))]
    found = np.array(pts + [(x0, y0)])
    new = np.array([(x0, y0)])
    for r in (5.0, np.nextafter(5.0, 0.0), np.nextafter(5.0, 10.0), 20.0, 5.0 * (1 + 1e-9)):
        want = np.array([G._scan(found, x0, y0, r)])
        assert np.array_equal(G.count_near_bucketed(found, new, r, w, h), want)
    assert G._scan(found, x0, y0, 5.0) == R.count_near(found, new, 5.0)[0] > len(offsets) - 1


@pytest.mark.parametrize("r", [0.7, 1.5, 5.0, 20.0])
def test_mines_on_the_circle_of_radius_r(r):
    """Points on the circle: for many of them dx^2 + dy^2 rounds above r^2 while hypot(dx, dy)
    is <= r, so a count by d^2 alone would differ; the kernel's must not."""
    rng = np.random.default_rng(int(r * 10))
    x0, y0 = 30.5, 30.5
    t = rng.uniform(0, 2 * np.pi, 4000)
    found = np.stack([x0 + r * np.cos(t), y0 + r * np.sin(t)], axis=1)
    d = found - (x0, y0)
    by_d2 = int(np.sum(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= r * r))
    new = np.array([(x0, y0)] * 3)
    want = G._scan(found, x0, y0, r)
    assert want != by_d2  # the case this test is for
    assert np.array_equal(G.count_near_bucketed(found, new, r, 61, 61), [want] * 3)
    got = run_update(G.add_gaussians, 61, 61, found, new, r, 100, False, 1.0, 0)
    assert_same(got, run_update(old_update, 61, 61, found, new, r, 100, False, 1.0, 0))


def test_large_worlds_use_the_grid_and_agree():
    """The case the grid is for (a 300 x 300 map, thousands found at once, r = 20): it is the
    path taken, and the update is the scan's to the bit."""
    rng = np.random.default_rng(7)
    w = h = 300
    cells = rng.choice(w * h, 6000, replace=False)
    found = np.stack([cells // h, cells % h], axis=1) + 0.5
    new = np.ascontiguousarray(found[1000:5000])
    assert G.uses_buckets(len(found), len(new), 20.0, w, h)
    assert not G.uses_buckets(150, 3, 20.0, w, h)  # a thesis-size step keeps the plain scan
    assert not G.uses_buckets(6000, 4000, 400.0, w, h)  # r spanning the map: the scan
    for explored in (6000, 60_000, 90_000):  # no Gaussians ... one at about every other mine
        got = run_update(G.add_gaussians, w, h, found, new, 20.0, explored, False, 1.0, 0)
        want = run_update(old_update, w, h, found, new, 20.0, explored, False, 1.0, 0)
        assert_same(got, want)
    assert got[3][0] > 1000  # the last case added Gaussians


def test_no_found_or_no_new_mines():
    for found, new in ((np.zeros((0, 2)), np.zeros((0, 2))), (np.ones((4, 2)), np.zeros((0, 2)))):
        assert np.array_equal(G.count_near_bucketed(found, new, 2.0, 5, 5), np.zeros(len(new)))
        got = run_update(G.add_gaussians, 5, 5, found, new, 2.0, 3, False, 1.0, 0)
        assert_same(got, run_update(old_update, 5, 5, found, new, 2.0, 3, False, 1.0, 0))
    new = np.array([[2.5, 2.5]])
    assert np.array_equal(G.count_near_bucketed(np.zeros((0, 2)), new, 2.0, 5, 5), [0])


old_quantise = njit(R.quantise_gain)  # the requantisation as it first was, compiled


def quantise_case(rng, small=False):
    """A field Phi (values from far below to far above the 255 clip), a box inside it and the
    world's grid of blocks: any factor, partial blocks at the far edges."""
    w, h = (int(rng.integers(1, 25 if small else 320)) for _ in range(2))
    factor = int(rng.integers(1, 12))
    g = max(-(-w // factor), -(-h // factor))
    pad = int(rng.integers(0, 5))
    total = rng.uniform(0, 2.5, (w, h)) * rng.choice([1e-3, 1.0, 3.0])
    ix0, iy0 = int(rng.integers(0, w)), int(rng.integers(0, h))
    box = np.array([ix0, int(rng.integers(ix0 + 1, w + 1)), iy0, int(rng.integers(iy0 + 1, h + 1))])
    inside = np.zeros((factor * g, factor * g), bool)
    inside[:w, :h] = True
    block_cells = np.maximum(inside.reshape(g, factor, g, factor).sum(axis=(1, 3)), 1)
    scale = float(rng.choice([127.5, 255.0, 90.0]))
    return total, scale, pad, factor, block_cells, box, (w + 2 * pad, h + 2 * pad), g


def run_quantise(quantise, case, seed):
    total, scale, pad, factor, block_cells, box, side, g = case
    rng = np.random.default_rng(seed)  # earlier contents, which the box's outside keeps
    planes = rng.integers(0, 256, (5, *side), dtype=np.uint8)
    gplanes = rng.integers(0, 256, (5, g, g), dtype=np.uint8)
    quantise(total, scale, pad, factor, block_cells, planes, gplanes, box)
    return planes, gplanes


@pytest.mark.parametrize("seed", range(20))
def test_requantisation_matches_the_plain_loops_bit_for_bit(seed):
    rng = np.random.default_rng(1000 + seed)
    for case in range(20):
        c = quantise_case(rng)
        for got, want in zip(run_quantise(G.quantise_gain, c, case),
                             run_quantise(old_quantise, c, case), strict=True):  # fmt: skip
            assert np.array_equal(got, want)
    c = quantise_case(rng, small=True)  # and the reference run as plain Python
    for got, want in zip(run_quantise(G.quantise_gain, c, 0),
                         run_quantise(R.quantise_gain, c, 0), strict=True):  # fmt: skip
        assert np.array_equal(got, want)


@pytest.mark.parametrize("seed", range(10))
def test_block_sums_add_in_the_plain_loops_order(seed):
    """Each block's float sum, not only its uint8 mean (which hides a last-bit difference):
    the same additions in the same order as Python's loop over the block's rows, then columns."""
    rng = np.random.default_rng(2000 + seed)
    for _ in range(30):
        w, h, f = int(rng.integers(1, 60)), int(rng.integers(1, 60)), int(rng.integers(1, 10))
        total = rng.uniform(0, 1, (w, h)) * 10.0 ** rng.integers(-3, 4, (w, h))  # order matters
        bx, by0 = int(rng.integers(0, -(-w // f))), int(rng.integers(0, -(-h // f)))
        n = int(rng.integers(1, -(-h // f) - by0 + 1))
        got = np.full(n, np.nan)
        G.block_sums(total, f, bx, by0, got)
        for j in range(n):
            want = 0.0
            for ix in range(bx * f, min(bx * f + f, w)):
                for iy in range((by0 + j) * f, min((by0 + j) * f + f, h)):
                    want += float(total[ix, iy])
            assert got[j] == want
