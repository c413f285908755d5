"""Step time of per-robot maps (``comm_range``) against the one shared map, side by side in one run.

thesis-multi5 with 5 and 20 robots (``n_robots`` overridden, the preset's line start), the same
seeded random actions for every variant, resets included: the median of ``--repeats`` timings of
``--steps`` env steps each, the variants interleaved so that a noisy neighbour slows them alike.
Prints a markdown table: ms per step, the ratio to the shared map, the knowledge's memory.

    python benchmarks/bench_comm.py --steps 300 --repeats 5
"""

import argparse
import time

import numpy as np

import mrcov_env

GOALS = {5: 2.0, 20: 3.0}  # at most this many times the shared map's step time


def rollout(env, steps: int, seed: int = 0) -> float:
    """Seconds for ``steps`` env steps (resetting at episode ends), random turn actions."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
        env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print("| robots | maps | ms / step | ratio to shared | knowledge memory (MB) | goal |")
    print("|---:|---|---:|---:|---:|---|")
    for n in GOALS:
        variants = {"shared": {}, "comm_range=75": {"comm_range": 75.0}}
        envs = {k: mrcov_env.parallel_env("thesis-multi5", n_robots=n, **v)
                for k, v in variants.items()}  # fmt: skip
        for env in envs.values():
            rollout(env, 5)  # compile and warm
        times = {k: [] for k in envs}
        for _ in range(args.repeats):
            for k, env in envs.items():
                times[k].append(rollout(env, args.steps) / args.steps * 1e3)
        base = float(np.median(times["shared"]))
        for k, env in envs.items():
            ms = float(np.median(times[k]))
            know = env.unwrapped._world.knowledge
            mem = "–" if know is None else f"{know.nbytes / 1e6:.1f}"
            goal = (
                ""
                if know is None
                else f"≤ {GOALS[n]:g}×: {'met' if ms / base <= GOALS[n] else 'missed'}"
            )
            print(f"| {n} | {k} | {ms:.2f} | {ms / base:.2f} | {mem} | {goal} |")


if __name__ == "__main__":
    main()
