"""The own Voronoi cell of every robot's crop: ``core.kernels.own_intervals`` per robot, beside
the per-pixel nearest-robot labels it replaces (``core.kernels.voronoi_labels`` on the crop).

The robots' poses are those of thesis-multi5 (5 robots) and swarm-20 (20) worlds after seeded
random-action steps, every robot's crop at the scenario's 64 x 64 cells. CPU time per robot, the
minimum and median of --repeats runs, the two kernels interleaved. To compare two commits, run the
same file on each checkout.

    python benchmarks/bench_own_cell.py
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from numba import njit

from mrcov_env.batched import BatchedEnv
from mrcov_env.core import kernels as K


@njit(cache=True)
def _own_cells(positions, size, width, height, labels, lo, hi):
    """Every robot's own cell on its crop: ``own_intervals``, or with ``labels`` the crop's
    per-pixel labels (``voronoi_labels`` of the positions relative to the crop's corner)."""
    for k in range(positions.shape[0]):
        for i in range(positions.shape[1]):
            ox = min(max(int(np.floor(positions[k, i, 0])), 0), width - 1) - size // 2
            oy = min(max(int(np.floor(positions[k, i, 1])), 0), height - 1) - size // 2
            if labels:
                shifted = positions[k] - np.array([float(ox), float(oy)])
                lo[0] = K.voronoi_labels(shifted, size, size, 1.0)[0, 0]
            else:
                K.own_intervals(positions[k], i, ox, oy, size, size, lo, hi)


def poses(scenario: str, worlds: int, steps: int, seed: int):
    """(worlds * snapshots, N, 2) robot positions, one snapshot of each world every 10 steps,
    and the scenario."""
    env = BatchedEnv(scenario, n_envs=worlds, parallel=False)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    space = env.single_action_space
    snaps = []
    for t in range(steps):
        env.step(rng.uniform(space.low, space.high, (env.num_slots, *space.shape)))
        if t % 10 == 9:
            snaps.extend(w.positions.copy()[None] for w in env.worlds)
    return np.concatenate(snaps), env.scenario


def main(argv=None) -> str:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--repeats", type=int, default=7, help="timed runs of each (default 7)")
    p.add_argument("--steps", type=int, default=100, help="random-action steps (default 100)")
    p.add_argument("--worlds", type=int, default=8, help="worlds per scenario (default 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the worlds and actions")
    args = p.parse_args(argv)
    lines = ["| scenario | robots | kernel | min (us / robot) | median (us / robot) |",
             "|---|---:|---|---:|---:|"]  # fmt: skip
    for name in ("thesis-multi5", "swarm-20"):
        positions, s = poses(name, args.worlds, args.steps, args.seed)
        size = s.obs_local_size
        lo, hi = np.empty(size, np.int64), np.empty(size, np.int64)
        kernels = {"own_intervals": False, "per-pixel labels": True}  # name: labels
        times = {key: [] for key in kernels}
        _own_cells(positions[:1], size, s.width, s.height, False, lo, hi)  # compiled (or loaded)
        robots = positions.shape[0] * positions.shape[1]
        for _ in range(args.repeats):
            for key, labels in kernels.items():
                t = time.process_time()
                _own_cells(positions, size, s.width, s.height, labels, lo, hi)
                times[key].append((time.process_time() - t) / robots * 1e6)
        for key, t in times.items():
            lines.append(f"| {name} | {s.n_robots} | {key} | {min(t):.2f} | "
                         f"{statistics.median(t):.2f} |")  # fmt: skip
    text = "\n".join(lines)
    print(text)
    return text


if __name__ == "__main__":
    main()
