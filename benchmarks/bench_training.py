"""Training throughput: today's PPO setup against mrcov 0.1's, in one run, and the network options.

    python benchmarks/bench_training.py                 # all three parts, ~5 minutes
    python benchmarks/bench_training.py --timesteps 20000

1. Network options: forward + backward samples/s of the actor's features extractor at batch 256
   (one torch thread) for several observation poolings (``agents.observation.obs_pool``) and channel widths,
   and of the centralised critic's, on the full and the averaged state planes.
2. PPO samples/s on thesis-multi5 (2 env copies x 5 robots, in-process), side by side:
   mrcov 0.1's setup (its 32 x 32 map, one shared full-resolution extractor, SB3's ``PPO``,
   5 epochs, torch's default threads), today's pipeline with its earlier, wider networks, today's
   without the ``frontier`` key (``agents.observation.frontier_features``), and today's (``train.py``'s:
   observations pooled once, the frontier key, separate actor and centralised critic, the
   imitation term on, 3 epochs, one thread).
3. A learned policy's evaluation speed (env steps/s with 5 robots through the harness), with one
   torch thread and with torch's default.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th

DEFAULT_THREADS = th.get_num_threads()
OLD_MAP = 32  # mrcov 0.1's obs_global_size (36 since: SB3's stock CNN needs 36)
OLD_SCENARIO = {"obs_global_size": OLD_MAP}
# the default networks until the actor narrowed and the critic pooled its planes (BENCHMARKS §5.4)
BEFORE_NARROWING = {"critic_pool": 1, "features_extractor_kwargs": {"cnn_channels": (16, 16, 32)}}


def network_options(seconds: float) -> list[tuple[str, float, int]]:
    from gymnasium import spaces

    from agents.envs.critic_obs import CRITIC_KEY
    from agents.learning.features import CriticExtractor, MrcovExtractor
    from agents.observation.obs_pool import pool_observations, pooled_space
    from mrcov_env import parallel_env

    env = parallel_env("thesis-multi5")
    space = env.observation_space("robot_0")
    old_space = parallel_env("thesis-multi5", **OLD_SCENARIO).observation_space("robot_0")
    crop, side = space["local"].shape[-1], space["global"].shape[-1]
    old = {"pools": {}, "cnn_channels": (16, 32, 32)}
    options = [
        (f"mrcov 0.1: {crop}x{crop} crop + {OLD_MAP}x{OLD_MAP} map, (16, 32, 32)", {}, old),
        (f"crop pooled 2x ({crop // 2}x{crop // 2}), map {side}x{side}", {"local": 2},
         {"scale_images": True}),
        (f"crop pooled 4x ({crop // 4}x{crop // 4}), map {side}x{side}", {"local": 4},
         {"scale_images": True}),
        (f"crop 4x, map 2x ({side // 2}x{side // 2}), (16, 16, 32)", {"local": 4, "global": 2},
         {"scale_images": True}),
        ("crop 4x, map 2x, channels (8, 16, 16) [default]", {"local": 4, "global": 2},
         {"scale_images": True, "cnn_channels": (8, 16, 16)}),
    ]  # fmt: skip
    rng = np.random.default_rng(0)
    th.set_num_threads(1)
    nets = []
    for name, pools, kwargs in options:
        obs_space = old_space if kwargs is old else space
        raw = {k: rng.integers(0, 256, (256, *s.shape)).astype(s.dtype)
               for k, s in obs_space.items()}  # fmt: skip
        net = MrcovExtractor(pooled_space(obs_space, pools), **kwargs)
        batch = {k: th.as_tensor(v) for k, v in pool_observations(raw, pools).items()}
        if not kwargs.get("scale_images"):  # SB3's preprocessing, part of the cost
            batch = {k: v.float() / 255.0 if v.dtype == th.uint8 else v for k, v in batch.items()}
        nets.append((name, net, batch))
    # the centralised critic: state() (5 map planes, every robot's pose) + the robot's index
    planes = (5, side, side)
    n = env.state_space.shape[0] + len(env.possible_agents)  # as agents.envs.critic_obs builds it
    critic_space = spaces.Dict({CRITIC_KEY: spaces.Box(-1.0, 1.0, (n,), np.float32)})
    critic_batch = {CRITIC_KEY: th.as_tensor(rng.random((256, n), np.float32))}
    features = nets[-1][1].features_dim  # the critic's output matches the actor's
    for pool, label in (
        (1, f"{side}x{side}"),
        (2, f"averaged to {side // 2}x{side // 2} [default]"),
    ):
        net = CriticExtractor(critic_space, planes, features, pool=pool)
        nets.append((f"critic: state planes {label}", net, critic_batch))
    rows = []
    for name, net, batch in nets:
        opt = th.optim.Adam(net.parameters())
        done, t0 = -256, time.perf_counter()  # the first update warms up
        while done < 0 or time.perf_counter() - t0 < seconds:
            if done == 0:
                t0 = time.perf_counter()
            opt.zero_grad()
            net(batch).sum().backward()
            opt.step()
            done += 256
        rows.append(
            (name, done / (time.perf_counter() - t0), sum(p.numel() for p in net.parameters()))
        )
    return rows


def ppo_throughput(
    timesteps: int, old: bool, policy_kwargs: dict | None = None, frontier: bool = True
) -> float:
    """PPO samples/s: mrcov 0.1's setup (``old``) or today's, its ``policy_kwargs`` overridden,
    with or without the ``frontier`` key (``agents.observation.frontier_features``)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.envs.heading_vector import HeadingVectorVecEnv
    from agents.envs.vec_env import make_vec_env
    from agents.learning.features import MrcovExtractor
    from agents.learning.imitation import collect_demonstrations
    from agents.learning.ppo import make_ppo
    from agents.observation.frontier_features import geometry
    from agents.observation.obs_pool import (
        DEFAULT_POOLS,
        PooledObservationVecEnv,
        pool_observations,
    )
    from baselines import make_policy
    from mrcov_env.actions import turn_to_vector
    from mrcov_env.presets import get_scenario

    th.set_num_threads(DEFAULT_THREADS if old else 1)
    if old:
        venv = make_vec_env("thesis-multi5", 2, 0, overrides=OLD_SCENARIO)
        kwargs = {"features_extractor_class": MrcovExtractor,
                  "features_extractor_kwargs": {"pools": {}, "cnn_channels": (16, 32, 32)},
                  "net_arch": {"pi": [128, 128], "vf": [128, 128]}, "log_std_init": -0.5}  # fmt: skip
        model = PPO("MultiInputPolicy", venv, n_steps=256, batch_size=512, n_epochs=5,
                    policy_kwargs=kwargs, seed=0, device="cpu")  # fmt: skip
    else:
        inner = make_vec_env("thesis-multi5", 2, 0, critic=True, max_episode_steps=400)
        geom = geometry(get_scenario("thesis-multi5")) if frontier else None
        venv = PooledObservationVecEnv(inner, DEFAULT_POOLS, geom)
        venv = VecNormalize(HeadingVectorVecEnv(venv, np.pi), norm_obs=False)
        model = make_ppo(venv, 0, policy_kwargs=policy_kwargs)
        demos = collect_demonstrations(make_policy("discoverage"), "thesis-multi5", (0,),
                                       max_steps=100)  # fmt: skip
        obs = pool_observations(demos.observations, DEFAULT_POOLS, geom)
        vectors = turn_to_vector(demos.actions, demos.observations["state"], np.pi)
        model.set_imitation(obs, vectors, 1.0, 10 * timesteps)
    model.learn(2560)  # warm-up: one rollout and update
    t = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    rate = (model.num_timesteps - 2560) / (time.perf_counter() - t)
    venv.close()
    return rate


def evaluation_speed(threads: int, episodes: int) -> float:
    from agents.envs.heading_vector import HeadingVectorVecEnv
    from agents.envs.vec_env import make_vec_env
    from agents.learning.policy import LearnedPolicy
    from agents.learning.ppo import make_ppo
    from agents.observation.frontier_features import geometry
    from agents.observation.obs_pool import DEFAULT_POOLS, PooledObservationVecEnv
    from mrcov_env.evaluation import evaluate
    from mrcov_env.presets import get_scenario

    th.set_num_threads(threads)
    inner = make_vec_env("thesis-multi5", 1, 0, critic=True)
    venv = PooledObservationVecEnv(inner, DEFAULT_POOLS, geometry(get_scenario("thesis-multi5")))
    model = make_ppo(HeadingVectorVecEnv(venv, np.pi), 0)
    venv.close()
    t = time.perf_counter()
    res = evaluate(LearnedPolicy(model), "thesis-multi5", range(episodes),
                   overrides={"max_steps": 300})  # fmt: skip
    return sum(r.steps for r in res) / (time.perf_counter() - t)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--timesteps", type=int, default=20_480, help="PPO samples timed per setup")
    p.add_argument("--seconds", type=float, default=5.0, help="seconds per network option")
    p.add_argument("--episodes", type=int, default=3, help="episodes per evaluation-speed row")
    args = p.parse_args(argv)

    print("## Network options (forward + backward, batch 256, one torch thread)\n")
    print("| features extractor | samples/s | parameters |\n|---|---:|---:|")
    rows = network_options(args.seconds)
    for name, rate, params in rows:
        print(f"| {name} | {rate:,.0f} | {params:,} |")

    print("\n## PPO samples/s on thesis-multi5 (2 copies x 5 robots), same run\n")
    old = ppo_throughput(args.timesteps, old=True)
    before = ppo_throughput(args.timesteps, False, BEFORE_NARROWING, frontier=False)
    plain = ppo_throughput(args.timesteps, old=False, frontier=False)
    new = ppo_throughput(args.timesteps, old=False)
    print("| setup | samples/s | ratio |\n|---|---:|---:|")
    print(f"| mrcov 0.1 (shared full-resolution extractor, 5 epochs, {DEFAULT_THREADS} threads) "
          f"| {old:,.0f} | 1.00x |")  # fmt: skip
    print(f"| today's pipeline with the earlier networks (actor (16, 16, 32), critic on 36 x 36) "
          f"| {before:,.0f} | {before / old:.2f}x |")  # fmt: skip
    print(f"| today without the frontier key (actor (8, 16, 16) + centralised critic on 18 x 18, "
          f"imitation term, 3 epochs, 1 thread) | {plain:,.0f} | {plain / old:.2f}x |")  # fmt: skip
    print(f"| today (the same with the frontier key) | {new:,.0f} | {new / old:.2f}x |")

    print("\n## A learned policy's evaluation speed (5 robots, episodes of up to 300 steps)\n")
    print("| torch threads | env steps/s |\n|---|---:|")
    for threads in sorted({1, DEFAULT_THREADS}):
        print(f"| {threads} | {evaluation_speed(threads, args.episodes):,.0f} |")


if __name__ == "__main__":
    main()
