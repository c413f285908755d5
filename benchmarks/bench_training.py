"""Training throughput: today's PPO setup against mrcov 0.1's, in one run, and the network options.

    python benchmarks/bench_training.py                 # all three parts, ~4 minutes
    python benchmarks/bench_training.py --timesteps 20000

1. Network options: forward + backward samples/s of the actor's features extractor at batch 256
   (one torch thread) for several local-crop poolings and channel widths.
2. PPO samples/s on thesis-multi5 (2 env copies x 5 robots, in-process), side by side:
   mrcov 0.1's setup (one shared full-resolution extractor, SB3's ``PPO``, 5 epochs, torch's
   default threads) and today's (``agents.make_ppo``: separate actor and centralised critic, the
   imitation term on, 4 epochs, one thread).
3. A learned policy's evaluation speed (env steps/s with 5 robots through the harness), with one
   torch thread and with torch's default.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch as th

DEFAULT_THREADS = th.get_num_threads()


def network_options(seconds: float) -> list[tuple[str, float, int]]:
    from agents.features import MrcovExtractor
    from mrcov_env import parallel_env

    space = parallel_env("thesis-multi5").observation_space("robot_0")
    options = [
        ("mrcov 0.1: full resolution, (16, 32, 32)", {"pools": {}, "cnn_channels": (16, 32, 32)}),
        ("local pooled 2x, (16, 16, 32)", {"pools": {"local": 2}}),
        ("local pooled 4x, (16, 16, 32) [default]", {}),
        ("local 4x + global 2x, (16, 16, 32)", {"pools": {"local": 4, "global": 2}}),
        ("local pooled 4x, (8, 16, 16)", {"cnn_channels": (8, 16, 16)}),
    ]
    rng = np.random.default_rng(0)
    batch = {k: th.as_tensor(rng.random((256, *s.shape), np.float32)) for k, s in space.items()}
    rows = []
    th.set_num_threads(1)
    for name, kwargs in options:
        net = MrcovExtractor(space, **kwargs)
        opt = th.optim.Adam(net.parameters())
        n, t0 = 0, None
        while t0 is None or time.perf_counter() - t0 < seconds:
            if n == 512:  # warmed up
                n, t0 = 0, time.perf_counter()
            opt.zero_grad()
            net(batch).sum().backward()
            opt.step()
            n += 256
        rows.append((name, n / (time.perf_counter() - t0), sum(p.numel() for p in net.parameters())))
    return rows


def ppo_throughput(timesteps: int, old: bool) -> float:
    from stable_baselines3 import PPO

    from agents.features import MrcovExtractor
    from agents.imitation import collect_demonstrations
    from agents.ppo import make_ppo
    from agents.vec_env import make_vec_env
    from baselines import make_policy

    th.set_num_threads(DEFAULT_THREADS if old else 1)
    if old:
        venv = make_vec_env("thesis-multi5", 2, 0)
        kwargs = {"features_extractor_class": MrcovExtractor,
                  "features_extractor_kwargs": {"pools": {}, "cnn_channels": (16, 32, 32)},
                  "net_arch": {"pi": [128, 128], "vf": [128, 128]}, "log_std_init": -0.5}  # fmt: skip
        model = PPO("MultiInputPolicy", venv, n_steps=256, batch_size=512, n_epochs=5,
                    policy_kwargs=kwargs, seed=0, device="cpu")  # fmt: skip
    else:
        venv = make_vec_env("thesis-multi5", 2, 0, critic=True, max_episode_steps=400)
        model = make_ppo(venv, 0)
        demos = collect_demonstrations(make_policy("discoverage"), "thesis-multi5", (0,),
                                       max_steps=100)  # fmt: skip
        model.set_imitation(demos.observations, demos.actions, 1.0, 10 * timesteps)
    model.learn(2560)  # warm-up: one rollout and update
    t = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    rate = (model.num_timesteps - 2560) / (time.perf_counter() - t)
    venv.close()
    return rate


def evaluation_speed(threads: int, episodes: int) -> float:
    from agents.policy import LearnedPolicy
    from agents.ppo import make_ppo
    from agents.vec_env import make_vec_env
    from mrcov_env.evaluation import evaluate

    th.set_num_threads(threads)
    venv = make_vec_env("thesis-multi5", 1, 0, critic=True)
    model = make_ppo(venv, 0)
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
    print("| actor features extractor | samples/s | parameters |\n|---|---:|---:|")
    rows = network_options(args.seconds)
    for name, rate, params in rows:
        print(f"| {name} | {rate:,.0f} | {params:,} |")

    print("\n## PPO samples/s on thesis-multi5 (2 copies x 5 robots), same run\n")
    old = ppo_throughput(args.timesteps, old=True)
    new = ppo_throughput(args.timesteps, old=False)
    print("| setup | samples/s | ratio |\n|---|---:|---:|")
    print(f"| mrcov 0.1 (shared full-resolution extractor, 5 epochs, {DEFAULT_THREADS} threads) "
          f"| {old:,.0f} | 1.00x |")  # fmt: skip
    print(f"| today (actor + centralised critic, imitation term, 4 epochs, 1 thread) | {new:,.0f} "
          f"| {new / old:.2f}x |")  # fmt: skip

    print("\n## A learned policy's evaluation speed (5 robots, episodes of up to 300 steps)\n")
    print("| torch threads | env steps/s |\n|---|---:|")
    for threads in sorted({1, DEFAULT_THREADS}):
        print(f"| {threads} | {evaluation_speed(threads, args.episodes):,.0f} |")


if __name__ == "__main__":
    main()
