"""Throughput of the centralised Gymnasium env in SB3 ``SubprocVecEnv`` workers.

Starts ``--workers`` processes (forkserver by default) each running one ``CentralisedCoverageEnv``,
steps them with pre-sampled random joint actions (auto-reset included) for ``--steps`` env steps
in total, and prints the start-up time, env steps/s (all workers together) and, with
``--baseline``, the same env stepped in this process for comparison.

    python benchmarks/bench_subproc.py --workers 8 --steps 100000
    python benchmarks/bench_subproc.py --workers 2 --steps 2000 --set n_robots=2 --baseline
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from mrcov_cli.args import parse_assignment


def make_venv(workers: int, scenario: str, overrides: dict, start_method: str):
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from mrcov_env.wrappers.centralised import env_factory

    fns = [env_factory(scenario, **overrides) for _ in range(workers)]
    return SubprocVecEnv(fns, start_method=start_method)


def bench_subproc(args, overrides: dict) -> dict:
    t0 = time.perf_counter()
    venv = make_venv(args.workers, args.scenario, overrides, args.start_method)
    venv.seed(args.seed)
    venv.reset()
    startup = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    pool = rng.uniform(-1, 1, (64, args.workers, *venv.action_space.shape)).astype(np.float32)
    vec_steps = max(1, args.steps // args.workers)
    done = 0
    t0 = time.perf_counter()
    for k in range(vec_steps):
        _, _, dones, _ = venv.step(pool[k % len(pool)])
        done += int(dones.sum())
    elapsed = time.perf_counter() - t0
    t_close = time.perf_counter()
    venv.close()
    close_s = time.perf_counter() - t_close
    return {
        "startup_s": startup,
        "env_steps": vec_steps * args.workers,
        "episodes": done,
        "seconds": elapsed,
        "steps_per_s": vec_steps * args.workers / elapsed,
        "close_s": close_s,
    }


def bench_inprocess(args, overrides: dict, steps: int) -> float:
    from mrcov_env.wrappers.centralised import CentralisedCoverageEnv

    env = CentralisedCoverageEnv(args.scenario, **overrides)
    env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    pool = rng.uniform(-1, 1, (64, *env.action_space.shape)).astype(np.float32)
    for k in range(20):  # warm-up
        if any(env.step(pool[k])[2:4]):
            env.reset()
    t0 = time.perf_counter()
    for k in range(steps):
        _, _, term, trunc, _ = env.step(pool[k % len(pool)])
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--workers", type=int, default=8, help="worker processes (default 8)")
    parser.add_argument(
        "--steps", type=int, default=100_000, help="env steps, all workers together (default 1e5)"
    )
    parser.add_argument("--scenario", default="thesis-multi5")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="Scenario override"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--start-method", default="forkserver", choices=["forkserver", "spawn", "fork"]
    )
    parser.add_argument(
        "--baseline", action="store_true", help="also time the env in this process (no workers)"
    )
    args = parser.parse_args(argv)
    overrides = dict(parse_assignment(item) for item in args.set)
    r = bench_subproc(args, overrides)
    line = (
        f"SubprocVecEnv x{args.workers} ({args.start_method}) {args.scenario}"
        f"{' ' + str(overrides) if overrides else ''}: {r['env_steps']:,} env steps, "
        f"{r['episodes']:,} episodes in {r['seconds']:.1f} s = {r['steps_per_s']:,.0f} steps/s "
        f"({r['steps_per_s'] / args.workers:,.0f} per worker); start-up {r['startup_s']:.1f} s, "
        f"close {r['close_s']:.2f} s"
    )
    if args.baseline:
        single = bench_inprocess(args, overrides, min(r["env_steps"], 20_000))
        line += f"; in-process {single:,.0f} steps/s ({r['steps_per_s'] / single:.2f}x)"
    print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
