"""The DAgger phase alone: how good is the imitated policy, for given rounds, episodes, epochs and
observation pools? Evaluated through the harness on train.py's learning-curve seeds.

    python benchmarks/bench_dagger.py                                   # train.py's defaults
    python benchmarks/bench_dagger.py --rounds 3 --episodes 6 --epochs 4
    python benchmarks/bench_dagger.py --pools local=2 global=1 --seed 1
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th


def main(argv=None) -> None:
    from agents.dagger import dagger, default_teacher
    from agents.heading_vector import HeadingVectorVecEnv
    from agents.obs_pool import DEFAULT_POOLS, PooledObservationVecEnv
    from agents.policy import LearnedPolicy
    from agents.ppo import make_ppo
    from agents.training import CURVE_SEED_BASE, DAGGER_SEED_BASE, TrainConfig
    from agents.vec_env import make_vec_env
    from baselines import make_policy
    from mrcov_env.evaluation import evaluate, summarise
    from mrcov_env.presets import get_scenario

    d = TrainConfig()
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--scenario", default=d.scenario, help="preset name")
    p.add_argument("--rounds", type=int, default=d.dagger_rounds, help="DAgger rounds")
    p.add_argument("--episodes", type=int, default=d.dagger_episodes, help="episodes per round")
    p.add_argument("--epochs", type=int, default=d.dagger_epochs, help="refit epochs per round")
    p.add_argument("--max-steps", type=int, default=d.dagger_max_steps, help="steps per episode")
    p.add_argument("--pools", nargs="*", default=[f"{k}={v}" for k, v in DEFAULT_POOLS.items()],
                   metavar="KEY=POOL", help="observation pools (agents.obs_pool)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="network initialisation and shuffling")
    p.add_argument("--final-lr", type=float, default=None, help="anneal each fit's lr to this")
    p.add_argument("--episodes-eval", type=int, default=d.curve_episodes, help="curve seeds")
    args = p.parse_args(argv)

    th.set_num_threads(1)
    overrides = {"start_jitter": d.start_jitter}
    pools = {k: int(v) for k, v in (a.split("=") for a in args.pools)}
    turn_rate = get_scenario(args.scenario, **overrides).max_turn_rate
    inner = make_vec_env(args.scenario, 1, 0, overrides, critic=True)
    model = make_ppo(
        HeadingVectorVecEnv(PooledObservationVecEnv(inner, pools), turn_rate), args.seed
    )
    name, params = default_teacher(args.scenario)
    t = time.perf_counter()
    print(
        "| round | beta | labels | rollout coverage@200 (%) | fit loss | s |\n|---:|---:|---:|---:|---:|---:|"
    )

    def show(r) -> None:
        cov = "–" if r.coverage_200 is None else f"{100 * r.coverage_200:.1f}"
        print(f"| {r.round} | {r.beta:.2f} | {r.total_labels} | {cov} | {r.loss:.4f} | {r.seconds:.0f} |",
              flush=True)  # fmt: skip

    dagger(model, make_policy(name, **params), args.scenario, overrides, rounds=args.rounds,
           episodes=args.episodes, epochs=args.epochs, seed_base=DAGGER_SEED_BASE,
           max_steps=args.max_steps, turn_rate=turn_rate, seed=args.seed, final_lr=args.final_lr,
           progress=show)  # fmt: skip
    seconds = time.perf_counter() - t
    seeds = range(CURVE_SEED_BASE, CURVE_SEED_BASE + args.episodes_eval)
    res = evaluate(LearnedPolicy(model), args.scenario, seeds, overrides=overrides)
    row = summarise(res)[0]
    t90 = [r.t90 if r.t90 is not None else r.steps for r in res]
    print(f"\nDAgger {seconds:.0f} s; the imitated policy on {len(res)} curve seeds: coverage@200 "
          f"{100 * row['coverage_200_mean']:.1f} ± {100 * row['coverage_200_sd']:.1f} %, T90 "
          f"{np.mean(t90):.1f} ({row['T90_n']}/{len(res)} reached), mines@100 "
          f"{row['mines_100_mean']:.1f}, collisions {row['collisions_mean']:.1f} robot-steps")  # fmt: skip


if __name__ == "__main__":
    main()
