"""The DAgger phase alone: how good is the imitated policy, for given rounds, episodes, epochs,
observation pools, frontier key and teacher? Evaluated through the harness on train.py's
learning-curve seeds, after a table of its direction errors: on its own labels, and on the states
it visits alone in the curve's first --held-out episodes (labelled by the teacher, never fit), split
by whether the crop shows a frontier cell of the robot's own Voronoi cell.

    python benchmarks/bench_dagger.py                                   # train.py's defaults
    python benchmarks/bench_dagger.py --no-frontier                     # the images and state only
    python benchmarks/bench_dagger.py --teacher-param sigma_theta=0.5   # the thesis's spread
    python benchmarks/bench_dagger.py --rounds 3 --episodes 6 --epochs 4
    python benchmarks/bench_dagger.py --pools local=2 global=1 --seed 1
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th


def direction_errors(model, obs: dict, vectors: np.ndarray) -> np.ndarray:
    """Degrees between the model's direction (its Gaussian's mean) and the labelled one."""
    from agents.learning.ppo import actor_mean

    means = []
    for start in range(0, len(vectors), 1024):
        batch = {k: th.as_tensor(v[start : start + 1024]) for k, v in obs.items()}
        with th.no_grad():
            means.append(actor_mean(model.policy, batch).numpy())
    m = np.concatenate(means)
    diff = np.arctan2(m[:, 1], m[:, 0]) - np.arctan2(vectors[:, 1], vectors[:, 0])
    return np.degrees(np.abs((diff + np.pi) % (2 * np.pi) - np.pi))


def error_row(name: str, errors: np.ndarray, share: float) -> str:
    return (f"| {name} | {len(errors)} | {100 * share:.0f} % | {np.median(errors):.1f} | "
            f"{100 * (errors > 45).mean():.1f} % | {100 * (errors > 90).mean():.1f} % |")  # fmt: skip


def main(argv=None) -> None:
    from agents.envs.heading_vector import HeadingVectorVecEnv
    from agents.envs.vec_env import make_vec_env
    from agents.learning.dagger import dagger, default_teacher
    from agents.learning.imitation import collect_labelled
    from agents.learning.policy import LearnedPolicy
    from agents.learning.ppo import make_ppo
    from agents.learning.training import CURVE_SEED_BASE, DAGGER_SEED_BASE, TrainConfig
    from agents.observation.frontier_features import geometry
    from agents.observation.obs_pool import DEFAULT_POOLS, PooledObservationVecEnv
    from baselines import make_policy
    from mrcov_cli.args import parse_assignment
    from mrcov_env.actions import turn_to_vector
    from mrcov_env.evaluation import evaluate, summarise
    from mrcov_env.presets import get_scenario

    d = TrainConfig()
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--scenario", default="thesis-multi5", help="preset name")
    p.add_argument("--rounds", type=int, default=d.dagger_rounds, help="DAgger rounds")
    p.add_argument("--episodes", type=int, default=d.dagger_episodes, help="episodes per round")
    p.add_argument("--epochs", type=int, default=d.dagger_epochs, help="refit epochs per round")
    p.add_argument("--max-steps", type=int, default=d.dagger_max_steps, help="steps per episode")
    p.add_argument("--pools", nargs="*", default=[f"{k}={v}" for k, v in DEFAULT_POOLS.items()],
                   metavar="KEY=POOL", help="observation pools (agents.observation.obs_pool)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="network initialisation and shuffling")
    p.add_argument("--final-lr", type=float, default=None, help="anneal each fit's lr to this")
    p.add_argument("--episodes-eval", type=int, default=d.curve_episodes, help="curve seeds")
    p.add_argument(
        "--frontier",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the frontier observation key (agents.observation.frontier_features), as train.py",
    )
    p.add_argument(
        "--teacher-param",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="change the scenario's default teacher's parameters",
    )
    p.add_argument(
        "--held-out",
        type=int,
        default=4,
        help="curve episodes whose learner-visited states measure the direction error",
    )
    args = p.parse_args(argv)

    th.set_num_threads(1)
    overrides = {"start_jitter": d.start_jitter}
    pools = {k: int(v) for k, v in (a.split("=") for a in args.pools)}
    scenario = get_scenario(args.scenario, **overrides)
    turn_rate = scenario.max_turn_rate
    inner = make_vec_env(args.scenario, 1, 0, overrides, critic=True)
    geom = geometry(scenario) if args.frontier else None
    model = make_ppo(
        HeadingVectorVecEnv(PooledObservationVecEnv(inner, pools, geom), turn_rate), args.seed
    )
    name, params = default_teacher(args.scenario)
    params.update(parse_assignment(item) for item in args.teacher_param)
    print(f"teacher: {name} {params}, frontier key: {args.frontier}\n")
    t = time.perf_counter()
    print(
        "| round | beta | labels | rollout coverage@200 (%) | fit loss | s |\n|---:|---:|---:|---:|---:|---:|"
    )

    def show(r) -> None:
        cov = "–" if r.coverage_200 is None else f"{100 * r.coverage_200:.1f}"
        print(f"| {r.round} | {r.beta:.2f} | {r.total_labels} | {cov} | {r.loss:.4f} | {r.seconds:.0f} |",
              flush=True)  # fmt: skip

    data, _ = dagger(model, [(make_policy(name, **params), args.scenario, overrides, args.episodes)],
           rounds=args.rounds, epochs=args.epochs, seed_base=DAGGER_SEED_BASE,
           max_steps=args.max_steps, turn_rate=turn_rate, seed=args.seed, final_lr=args.final_lr,
           progress=show)  # fmt: skip
    seconds = time.perf_counter() - t
    learner = LearnedPolicy(model)
    held = collect_labelled(make_policy(name, **params), args.scenario,
                            range(CURVE_SEED_BASE, CURVE_SEED_BASE + args.held_out), overrides,
                            learner=learner, beta=0.0, max_steps=args.max_steps,
                            transform=learner.view)  # fmt: skip
    own = ((held.observations["local"][:, 1] > 0) & (held.observations["local"][:, 6] > 0)).any(
        axis=(1, 2)
    )
    errors = direction_errors(model, held.observations,
                              turn_to_vector(held.actions, held.observations["state"], turn_rate))  # fmt: skip
    print("\n| states | labels | share | median error (deg) | > 45 deg | > 90 deg |\n"
          "|---|---:|---:|---:|---:|---:|")  # fmt: skip
    print(error_row("its own labels (fit)", direction_errors(model, data.observations,
                                                            data.actions), 1.0))  # fmt: skip
    print(error_row("held out, learner alone", errors, 1.0))
    print(error_row("  of which the crop shows own-cell frontier", errors[own], own.mean()))
    print(error_row("  of which it does not", errors[~own], (~own).mean()))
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
