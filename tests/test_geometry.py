"""mrcov_env.core.geometry: the (-pi, pi] convention and its one exception, the wrap of differences,
the sector quality; the numba-compiled and plain Python paths agree bit for bit."""

import math

import numpy as np
import pytest

from mrcov_env.core import geometry as G
from mrcov_env.core import reference as R

RNG_ANGLES = np.concatenate(
    [
        np.random.default_rng(0).uniform(-20.0, 20.0, 20000),
        -math.pi + np.random.default_rng(1).normal(0.0, 1e-15, 200),
        np.array([0.0, -0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 2 * math.pi, 1e-300]),
    ]
)


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_wrap_angle_range_and_period():
    for a in np.linspace(-20, 20, 4001):
        w = G.wrap_angle(a)
        assert -np.pi < w <= np.pi
        assert np.isclose(np.cos(w), np.cos(a)) and np.isclose(np.sin(w), np.sin(a))


@pytest.mark.parametrize("a", [math.pi, -math.pi, 3 * math.pi, -3 * math.pi])
def test_odd_multiples_of_pi_wrap_to_plus_pi(a):
    assert G.wrap_angle(a) == math.pi
    assert G.wrap_angles(np.array([a]))[0] == math.pi
    assert G.wrap_angles(np.array([a]), negative_pi=True)[0] == -math.pi


def test_wrap_angle_numba_and_python_agree():
    jit = np.array([G.wrap_angle(float(a)) for a in RNG_ANGLES])
    py = np.array([G.wrap_angle.py_func(float(a)) for a in RNG_ANGLES])
    assert same_bits(jit, py)
    assert same_bits(G.wrap_angles(RNG_ANGLES), jit)


def test_wrap_angles_keeps_the_dtype_and_differs_only_at_exact_pi():
    a = np.random.default_rng(2).uniform(-7.0, 7.0, 5000).astype(np.float32)
    a[:3] = [np.float32(np.pi), -np.float32(np.pi), 0.0]
    up, down = G.wrap_angles(a), G.wrap_angles(a, negative_pi=True)
    assert up.dtype == down.dtype == np.float32
    assert same_bits(down, (a + np.pi) % (2.0 * np.pi) - np.pi)  # the plain formula
    differ = up != down
    assert np.all(up[differ] == np.float32(np.pi)) and np.all(down[differ] == -np.float32(np.pi))
    assert differ[:2].all() and differ.sum() == 2


def test_wrap_difference():
    d = np.random.default_rng(3).uniform(-2 * math.pi, 2 * math.pi, 20000)
    d[:4] = [math.pi, -math.pi, 2 * math.pi, -2 * math.pi]
    jit = np.array([G.wrap_difference(float(x)) for x in d])
    assert same_bits(jit, np.array([G.wrap_difference.py_func(float(x)) for x in d]))
    assert same_bits(G.wrap_differences(d), jit)
    assert np.all((-math.pi < jit) & (jit <= math.pi))
    assert jit[0] == jit[1] == math.pi
    wrapped = np.array([G.wrap_angle(float(x)) for x in d])
    assert np.allclose(jit, wrapped, rtol=0.0, atol=1e-14)


def test_sector_quality_shape():
    R_, T = 5.0, 0.6
    assert G.sector_quality(0.0, 0.0, R_, T) == 1.0
    assert G.sector_quality(R_, 0.0, R_, T) == 0.0
    assert G.sector_quality(1.0, T, R_, T) == 0.0
    assert G.sector_quality(R_ + 1e-9, 0.0, R_, T) == 0.0
    assert G.sector_quality(1.0, T + 1e-9, R_, T) == 0.0
    assert G.sector_quality(2.5, 0.3, R_, T) == pytest.approx(0.25 * 0.25)


@pytest.mark.parametrize("radius, half_angle", [(3.0, 0.7), (8.0, math.pi / 4), (5.5, math.pi)])
def test_sector_quality_paths_agree(radius, half_angle):
    rng = np.random.default_rng(4)
    n = 4000
    dx, dy = rng.uniform(-12, 12, n), rng.uniform(-12, 12, n)
    dx[:10] = dy[:10] = 0.0
    th = rng.uniform(-np.pi, np.pi, n)
    ch, sh = np.cos(th), np.sin(th)
    args = list(zip(dx, dy, ch, sh, strict=True))
    jit = np.array([G.sector_quality_at(*v, radius, half_angle) for v in args])
    py = np.array([G.sector_quality_at.py_func(*v, radius, half_angle) for v in args])
    assert same_bits(jit, py)
    d = np.hypot(dx, dy)
    alpha = np.where(
        d < 1e-9, 0.0, np.arccos(np.clip((dx * ch + dy * sh) / np.where(d, d, 1), -1, 1))
    )
    scalar = np.array(
        [G.sector_quality.py_func(a, b, radius, half_angle) for a, b in zip(d, alpha, strict=True)]
    )
    vec = G.sector_qualities(dx, dy, ch, sh, radius, half_angle)
    assert same_bits(vec, scalar)
    assert np.allclose(vec, jit, rtol=0.0, atol=1e-12)


def test_sector_qualities_match_the_reference_grid():
    rng = np.random.default_rng(5)
    P = rng.uniform(0, 20, (3, 2))
    H = rng.uniform(-np.pi, np.pi, 3)
    ref = R.sector_quality(P, H, 6.0, 0.8, 20, 20)
    cx, cy = R.cell_centres(20, 20)
    for i in range(3):
        p = G.sector_qualities(cx - P[i, 0], cy - P[i, 1], np.cos(H[i]), np.sin(H[i]), 6.0, 0.8)
        assert np.allclose(p, ref[i], rtol=1e-14, atol=0.0)  # the reference squares by **


def test_footprint_box_holds_exactly_the_cells_a_disk_can_reach():
    rng = np.random.default_rng(7)
    for _ in range(300):
        w, h = (int(v) for v in rng.integers(1, 40, 2))
        x, y = rng.uniform(-5, w + 5), rng.uniform(-5, h + 5)
        r = float(rng.uniform(0, 12))
        ix0, ix1, iy0, iy1 = G.footprint_box(x, y, r, w, h)
        cx = np.arange(w) + 0.5
        cy = np.arange(h) + 0.5
        xs = np.flatnonzero(np.abs(cx - x) <= r)
        ys = np.flatnonzero(np.abs(cy - y) <= r)
        assert (ix0, ix1) == ((xs[0], xs[-1]) if len(xs) else (ix0, ix1))
        assert (iy0, iy1) == ((ys[0], ys[-1]) if len(ys) else (iy0, iy1))
        if not len(xs):
            assert ix0 > ix1
        if not len(ys):
            assert iy0 > iy1
