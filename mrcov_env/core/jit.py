"""One source, two compilations: a kernel over the worlds, on numba's threads and in the caller's.

A loop over K worlds is written once, with ``prange``. :func:`parallel_and_serial` compiles it
twice: ``parallel=True`` (the worlds spread over numba's threads) and plain (``prange`` is then
``range``: every world in the calling thread, for batches too small to share or a process whose
cores belong to torch). The serial twin is a copy of the function under its own qualified name,
so numba's on-disk cache keeps the two compilations apart.
"""

from __future__ import annotations

import types
from collections.abc import Callable

from numba import njit

__all__ = ["parallel_and_serial"]


def parallel_and_serial(fn: Callable) -> tuple[Callable, Callable]:
    """``(parallel, serial)`` compilations of ``fn`` (nopython, nogil, cached)."""
    serial = types.FunctionType(
        fn.__code__, fn.__globals__, f"{fn.__name__}_serial", fn.__defaults__, fn.__closure__
    )
    serial.__qualname__ = f"{fn.__qualname__}_serial"
    serial.__doc__ = fn.__doc__
    return njit(cache=True, nogil=True, parallel=True)(fn), njit(cache=True, nogil=True)(serial)
