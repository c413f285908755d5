"""What the ``frontier_path`` key costs: ``env.step`` with ``obs_frontier_path`` on against the
same env without it (the held-out evaluation's worlds: line of sight on the maps), in lockstep on
one trajectory (the geodesic teacher drives both: the key
changes no dynamics), at the learner's cells (``obs_local_cell=4``, ``obs_global_cell=2``, the
``frontier`` key on in both), per map family; each step's two timings interleave, so load drift
hits both. Milliseconds per world-step, over the episode's first and second half (the floods grow
as the frontier moves away from the robots), and their ratio.

    python benchmarks/bench_frontier_paths.py                # every family, seeds 0-1 (minutes)
    python benchmarks/bench_frontier_paths.py --families rooms-5 --seeds 1 --steps 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import baselines
import mrcov_env
from agents.learning.dagger import GEODESIC_TEACHER
from experiments.held_out import FAMILIES as HELD_OUT

FAMILIES = ("rooms-5", "caves-5", "office-5", "fields-5", "obstacles-5")  # maps with walls
CELLS = {"obs_local_cell": 4, "obs_global_cell": 2, "obs_frontier": True}


def one_episode(family: str, seed: int, steps: int) -> np.ndarray:
    """(steps, 2) seconds of env.step without and with the key."""
    envs = [mrcov_env.parallel_env(family, **CELLS, **HELD_OUT[family], obs_frontier_path=on)
            for on in (False, True)]  # fmt: skip
    teacher = baselines.make_policy(GEODESIC_TEACHER[0], **GEODESIC_TEACHER[1])
    obs, _ = envs[0].reset(seed=seed)
    envs[1].reset(seed=seed)
    teacher.reset(envs[0], seed)
    out = []
    for _ in range(steps):
        if not envs[0].agents:
            break
        actions = teacher.act(obs, envs[0].unwrapped.world)
        row = []
        for j, env in enumerate(envs):
            t = time.perf_counter()
            got = env.step(actions)
            row.append(time.perf_counter() - t)
            if j == 0:
                obs = got[0]
        out.append(row)
    for env in envs:
        env.close()
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES,
                        help="map families (default: all)")  # fmt: skip
    parser.add_argument("--seeds", type=int, default=2, help="episodes per family (seeds 0..)")
    parser.add_argument("--steps", type=int, default=300, help="steps per episode at most")
    args = parser.parse_args()
    one_episode("rooms-5", 0, 2)  # compile
    print("| family | steps | without, first / second half (ms) | with | ratio, first / second |")
    print("|---|---:|---:|---:|---:|")
    for family in args.families:
        runs = [one_episode(family, s, args.steps) for s in range(args.seeds)]
        halves = [np.concatenate([r[: len(r) // 2] for r in runs]),
                  np.concatenate([r[len(r) // 2 :] for r in runs])]  # fmt: skip
        ms = [1e3 * h.mean(axis=0) for h in halves]
        print(f"| {family} | {sum(map(len, runs))} | {ms[0][0]:.2f} / {ms[1][0]:.2f} | "
              f"{ms[0][1]:.2f} / {ms[1][1]:.2f} | {ms[0][1] / ms[0][0]:.1f}x / "
              f"{ms[1][1] / ms[1][0]:.1f}x |")  # fmt: skip


if __name__ == "__main__":
    main()
