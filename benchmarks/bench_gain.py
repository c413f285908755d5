"""The VIG update's two kernels against the plain loops they replaced, in one process.

One Gaussian of ``vig_radius`` 20 m (thesis-multi5's; it spans 161 x 161 cells) added to Phi on a
300 x 300 map (``core.gain.add_gaussians``), then Phi requantised into the GAIN plane and the 9 m
blocks of the map image (``core.gain.quantise_gain``), against ``core.reference``'s loops
compiled with numba (the kernels' bit-exact oracles, tests/test_gain.py). Interleaved, CPU time,
the minimum and median of --repeats runs of --calls calls each.

    python benchmarks/bench_gain.py
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from numba import njit

from mrcov_env.core import gain as G
from mrcov_env.core import reference as R

SIDE, RADIUS, PAD, FACTOR = 300, 20.0, 32, 9


def cases() -> dict:
    """name -> a call of one kernel on one world's arrays."""
    total = G.static_gain(SIDE, SIDE, (150.0, 150.0), 60.0).copy()
    rows, n_rows = np.zeros((4, 4)), np.zeros(1, np.int64)
    new = np.array([[163.5, 126.5]])
    g = -(-SIDE // FACTOR)
    planes = np.zeros((5, SIDE + 2 * PAD, SIDE + 2 * PAD), np.uint8)
    gplanes = np.zeros((5, g, g), np.uint8)
    block_cells = np.full((g, g), float(FACTOR * FACTOR))
    box = np.empty(4, np.int64)

    def add(update):
        def call():
            n_rows[0] = 0
            update(total, rows, n_rows, new, new, 1000, True, RADIUS, 1.0, box)

        return call

    def quantise(kernel):
        return lambda: kernel(total, 1.0, PAD, FACTOR, block_cells, planes, gplanes, box)

    return {
        "add a Gaussian: the loops before": add(njit(R.add_gaussians)),
        "add a Gaussian: core.gain": add(G.add_gaussians),
        "requantise its box: the loops before": quantise(njit(R.quantise_gain)),
        "requantise its box: core.gain": quantise(G.quantise_gain),
    }


def main(argv=None) -> str:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--repeats", type=int, default=15, help="timed runs of each (default 15)")
    p.add_argument("--calls", type=int, default=100, help="calls a run (default 100)")
    args = p.parse_args(argv)
    if args.repeats < 1 or args.calls < 1:
        p.error(f"--repeats and --calls must be >= 1, got {args.repeats} and {args.calls}")
    calls = cases()
    for call in calls.values():
        call()  # compile
    times = {name: [] for name in calls}
    for _ in range(args.repeats):
        for name, call in calls.items():
            start = time.process_time()
            for _ in range(args.calls):
                call()
            times[name].append((time.process_time() - start) / args.calls * 1e6)
    lines = ["| kernel | min (us) | median (us) |", "|---|---:|---:|"]
    for name, t in times.items():
        lines.append(f"| {name} | {min(t):.1f} | {statistics.median(t):.1f} |")
    names = list(times)
    for before, after in ((names[0], names[1]), (names[2], names[3])):
        ratio = statistics.median(times[before]) / statistics.median(times[after])
        lines.append(f"\n{after.split(':')[0]}: {ratio:.2f}x faster (medians)")
    text = "\n".join(lines)
    print(text)
    return text


if __name__ == "__main__":
    main()
