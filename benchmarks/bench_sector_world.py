"""Reset and one step of a very large sector world: the VIG update's cost with tens of thousands
of found mines (issue 23: it was O(found^2), 12.6 s; the goal is under 3 s).

``sector-5`` with 1,024 robots and 80,000 mines on its 300 x 300 m map, the robots spread out so
that the first step finds about 26,000 mines. Warm: each seed is timed after one untimed reset and
step have compiled (or loaded) every kernel.

    python benchmarks/bench_sector_world.py
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import mrcov_env


def once(seed: int, starts: str) -> tuple[float, int]:
    """Seconds for reset + one step, and the mines found by then."""
    env = mrcov_env.parallel_env("sector-5", n_robots=1024, n_mines=80_000, start_positions=starts)
    start = time.perf_counter()
    env.reset(seed=seed)
    env.step({a: np.zeros(1, np.float32) for a in env.agents})
    seconds = time.perf_counter() - start
    return seconds, int(env.world.mines_found.sum())


def main(argv=None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--seeds", type=int, default=3, help="timed seeds 1..N (default 3)")
    p.add_argument("--starts", default="spread", help="start_positions (default spread)")
    args = p.parse_args(argv)
    once(0, args.starts)  # compile
    print("| seed | reset + one step (s) | mines found |\n|---:|---:|---:|")
    for seed in range(1, args.seeds + 1):
        seconds, found = once(seed, args.starts)
        print(f"| {seed} | {seconds:.2f} | {found:,} |")


if __name__ == "__main__":
    main()
