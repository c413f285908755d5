"""The path training takes against one env: ``agents.make_vec_env`` at K worlds in ``train.py``'s
configuration, side by side with one ``parallel_env`` (default observation) and with one
``parallel_env`` at the learner's view, in one run.

``train.py``'s configuration: thesis-multi5 (``TrainConfig(scenario="thesis-multi5")``) seen through its
``LearnerView`` (the crop in 4 m cells, the map pooled 2x, the frontier key, the critic's key,
direction-vector actions), the worlds in the calling thread (``make_vec_env``'s and
``train.py``'s default) and on numba's threads (``parallel=True``, as ``train.py --env-threads``
steps them). Every system is stepped with uniform random actions drawn before the clock starts, resets included (episodes of
``--episode-steps``), the best of ``--repeats`` timed windows of ``--seconds``; agent-steps/s =
robots x steps / second. Interleaved, so that the machine's load drifts over all of them alike.

    python benchmarks/bench_frontends.py --out bench_frontends.md   # about a minute
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

import mrcov_env
from agents.learning.training import TrainConfig


def parallel_env_rate(scenario, seconds: float, episode_steps: int, seed: int) -> float:
    env = mrcov_env.parallel_env(scenario, max_steps=episode_steps)
    rng = np.random.default_rng(seed)
    space = env.action_space(env.possible_agents[0])
    actions = rng.uniform(-1, 1, (4096, len(env.possible_agents), *space.shape)).astype(np.float32)
    env.reset(seed=seed)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if not env.agents:
            env.reset()
        env.step({a: actions[steps % 4096, i] for i, a in enumerate(env.agents)})
        steps += 1
    return steps * len(env.possible_agents) / (time.perf_counter() - start)


def vec_env_rate(view, scenario, k: int, seconds: float, episode_steps: int, seed: int,
                 parallel: bool) -> float:  # fmt: skip
    venv = view.make_vec_env(scenario, k, seed, max_episode_steps=episode_steps, parallel=parallel)
    rng = np.random.default_rng(seed)
    shape = venv.action_space.shape
    actions = rng.uniform(-1, 1, (64, venv.num_envs, *shape)).astype(np.float32)
    venv.reset()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        venv.step(actions[steps % 64])
        steps += 1
    rate = steps * venv.num_envs / (time.perf_counter() - start)
    venv.close()
    return rate


def main(argv=None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--ks",
        type=int,
        nargs="+",
        default=[1, 16, 64],
        help="worlds K of make_vec_env (default 1 16 64)",
    )
    p.add_argument(
        "--seconds", type=float, default=4.0, help="length of one timed window (default 4)"
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="timed windows per system, the best is reported (default 3)",
    )
    p.add_argument(
        "--episode-steps",
        type=int,
        default=100,
        help="episode length of every system (default 100)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the envs and of the drawn actions (default 0)"
    )
    p.add_argument("--out", help="also write the markdown table to this file")
    args = p.parse_args(argv)
    config = TrainConfig(scenario="thesis-multi5")
    [part] = config.validate()
    scenario = part.scenario
    view, [(_, seen)] = config.parts_at_view([part])
    steps, seed = args.episode_steps, args.seed
    systems = {
        "parallel_env, default observation": lambda t: parallel_env_rate(scenario, t, steps, seed),
        "parallel_env at the learner's view": lambda t: parallel_env_rate(seen, t, steps, seed),
    }
    for parallel, how in ((False, "serial kernels"), (True, "numba's threads (--env-threads)")):
        for k in args.ks:
            systems[f"make_vec_env K={k}, train.py's view, {how}"] = (
                lambda t, k=k, p=parallel: vec_env_rate(view, scenario, k, t, steps, seed, p)
            )
    for fn in systems.values():  # every kernel compiled before the clock starts
        fn(0.2)
    best = dict.fromkeys(systems, 0.0)
    for _ in range(args.repeats):
        for name, fn in systems.items():
            best[name] = max(best[name], fn(args.seconds))
    base = best["parallel_env, default observation"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load {load:.2f} at the end; scenario {config.scenario_name}, {scenario.n_robots} robots",
        "",
        "| system | agent-steps/s | / one parallel_env |",
        "|---|---:|---:|",
    ]
    lines += [f"| {name} | {rate:,.0f} | {rate / base:.2f}x |" for name, rate in best.items()]
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
