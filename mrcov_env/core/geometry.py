"""Angle wrapping and the sector sensor's quality: the geometry the world, the action codec, the
scripted controllers and the learned policy's heading head share.

**Convention.** A wrapped angle lies in ``(-pi, pi]``: an angle at an odd multiple of pi wraps to
``+pi``. ``wrap_angle`` is the reference arithmetic (``(a + pi) mod 2 pi - pi`` with Python's float
modulo, a zero remainder counted as ``2 pi``); the world's motion, the action encoder and the
tests use it. ``wrap_difference`` is the same convention for a difference of two wrapped angles
(``|a| <= 2 pi``): one compare-and-shift, exact for those inputs, where the modulo would round;
DisCoverage's recorded trajectories rest on its bits. ``wrap_angles`` is ``wrap_angle`` for numpy
arrays in their own dtype (the learned policy's float32 actions).

The scalar functions are ``numba.njit`` so that kernels and Python call the same code; the
``*_angles`` / ``*_differences`` / ``sector_qualities`` forms apply them to arrays. numba's cache
does not see edits here from the kernels that inline these functions: clear ``__pycache__``
after changing one.
"""

import math

import numpy as np
from numba import njit, vectorize

TWO_PI = 2.0 * math.pi


@njit(cache=True)
def wrap_angle(a):
    """Map an angle into (-pi, pi]."""
    r = (a + math.pi) % TWO_PI  # Python's float modulo: r in [0, 2 pi]
    if r == 0.0:
        r = TWO_PI
    return r - math.pi


@njit(cache=True, inline="always")
def wrap_difference(a):
    """Map ``a`` in [-2 pi, 2 pi] (a difference of two wrapped angles) into (-pi, pi]."""
    if a > math.pi:
        return a - TWO_PI
    if a <= -math.pi:
        return a + TWO_PI
    return a


wrap_differences = vectorize(["float64(float64)"], cache=True)(wrap_difference.py_func)
wrap_differences.__doc__ = "``wrap_difference`` element-wise (a numpy ufunc)."


def wrap_angles(a: np.ndarray, *, negative_pi: bool = False) -> np.ndarray:
    """``wrap_angle`` for an array, computed in its own dtype (float32 stays float32).

    ``negative_pi=True`` is the one exception to the convention: an exact odd multiple of pi
    wraps to ``-pi`` (the plain ``(a + pi) % 2 pi - pi``), which the direction-vector head of
    ``mrcov_env.actions`` keeps so that a target exactly behind turns clockwise, as it always has.
    """
    r = np.mod(a + math.pi, TWO_PI)
    if not negative_pi:
        r = np.where(r == 0.0, TWO_PI, r)
    return r - math.pi


@njit(cache=True, inline="always")
def footprint_box(x, y, radius, width, height):
    """(ix0, ix1, iy0, iy1): the inclusive range of cells whose centres can lie within
    ``radius`` of (x, y), clipped to the map; empty (ix0 > ix1) when none can."""
    ix0 = max(0, int(math.ceil(x - radius - 0.5)))
    ix1 = min(width - 1, int(math.floor(x + radius - 0.5)))
    iy0 = max(0, int(math.ceil(y - radius - 0.5)))
    iy1 = min(height - 1, int(math.floor(y + radius - 0.5)))
    return ix0, ix1, iy0, iy1


@njit(cache=True)
def sector_quality(d, alpha, radius, half_angle):
    """Anisotropic sensing quality ``p = (d - R)^2 (alpha - Theta)^2 / (R^2 Theta^2)`` of a point at
    distance ``d`` and unsigned angle ``alpha`` off the heading; 0 outside the sector
    ``{d <= R, alpha <= Theta}`` (docs/controllers.md §5a)."""
    if d > radius or alpha > half_angle:
        return 0.0
    e, a = d - radius, alpha - half_angle  # squared by products: Python's ** 2 is pow() and rounds
    return (e * e) * (a * a) / (radius * radius * half_angle * half_angle)


_sector_quality_ufunc = vectorize(["float64(float64, float64, float64, float64)"], cache=True)(
    sector_quality.py_func
)


@njit(cache=True)
def sector_quality_at(dx, dy, ch, sh, radius, half_angle):
    """``sector_quality`` of the point at offset (dx, dy) from a sensor heading (cos, sin) = (ch, sh)."""
    d = math.sqrt(dx * dx + dy * dy)
    if d > radius:
        return 0.0
    if d < 1e-9:
        alpha = 0.0
    else:
        c = (dx * ch + dy * sh) / d
        alpha = math.acos(min(1.0, max(-1.0, c)))
    return sector_quality(d, alpha, radius, half_angle)


def sector_qualities(dx, dy, ch, sh, radius: float, half_angle: float) -> np.ndarray:
    """``sector_quality`` of the points at offsets (dx, dy) (broadcast with the headings' cos and
    sin ``ch``, ``sh``), with numpy's ``hypot`` and ``arccos``: the world's mine draws and the B5
    gradient controller were recorded with those, so they are kept rather than the kernel's."""
    d = np.hypot(dx, dy)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = (dx * ch + dy * sh) / d
    alpha = np.where(d < 1e-9, 0.0, np.arccos(np.clip(c, -1.0, 1.0)))
    return _sector_quality_ufunc(d, alpha, radius, half_angle)
