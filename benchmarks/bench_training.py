"""Training throughput: train.py's PPO against its setup before issue 25, side by side in one run;
the history against mrcov 0.1, the network options and a learned policy's evaluation speed.

    python benchmarks/bench_training.py                     # PPO, before issue 25 vs today, ~3 min
    python benchmarks/bench_training.py --breakdown         # + each change of issue 25 on its own
    python benchmarks/bench_training.py --windows 8 --window 5120
    python benchmarks/bench_training.py --only threads & python benchmarks/bench_training.py --only threads
    python benchmarks/bench_training.py --parts all         # + the three parts below, ~8 minutes

``ppo`` (the default part): PPO samples/s of ``train.py``'s PPO phase on thesis-multi5 -- its
TrainConfig's envs (in-process copies x 5 robots, at the learner's view, the centralised critic's
key, VecNormalize'd rewards), :func:`agents.learning.ppo.make_ppo` with ``TrainConfig.ppo_steps``,
the imitation term on (DisCoverage's labels), the fine-tuning settings (``training._fine_tuning``:
its learning rate, no entropy bonus), one torch thread -- for three setups built in the same
process: the default before issue 25 (:data:`BEFORE_25`: 2 copies x 256 steps, 3 epochs of
512-sample minibatches, SB3's rollout loop with the critic at every step, SB3's minibatches,
torch's adaptive / average pooling kernels, serial env kernels), today's defaults (the env's
kernels in the calling thread), and today's defaults with ``--env-threads`` (the env's worlds on
numba's threads). Every update runs all its epochs: the fine-tuning's target-KL stop never fired
in train.py (approximate KL at most 0.005 an update; 0.03 stops one), while this benchmark's actor, imitated for no step, would trip it at
random (``--target-kl``: keep it). Each setup learns one rollout and update to warm up; then they
learn ``--window`` samples each, in turn, ``--windows`` times (the machine's load moves:
alternate windows see the same load). Printed per setup: the best and the median window's
samples/s in wall-clock time and in this process's CPU time, their ratios to the first setup's,
the paired ratio (the median over rounds of each window's samples/s over the first setup's
window of the same round: the machine's speed drifts between rounds, by 2x on a shared host),
and the gradient steps per update. ``--breakdown`` adds one
setup per change of issue 25, each on top of the one before.

``networks``: forward + backward samples/s of the actor's features extractor at batch 256 (one
torch thread) for several observation poolings and channel widths, and of the centralised
critic's. ``history``: PPO samples/s of mrcov 0.1's setup (its 32 x 32 map, one shared
full-resolution extractor, SB3's ``PPO``, 5 epochs, torch's default threads) against the
pipeline of issue 8, one after the other (BENCHMARKS.md §5.4). ``evaluation``: a learned policy's
evaluation speed (env steps/s with 5 robots through the harness), with one torch thread and with
torch's default.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch as th

DEFAULT_THREADS = th.get_num_threads()
OLD_MAP = 32  # mrcov 0.1's obs_global_size (36 since: SB3's stock CNN needs 36)
OLD_SCENARIO = {"obs_global_size": OLD_MAP}
# the default networks until the actor narrowed and the critic pooled its planes (BENCHMARKS §5.4)
BEFORE_NARROWING = {"critic_pool": 1, "features_extractor_kwargs": {"cnn_channels": (16, 16, 32)}}
# make_ppo's defaults from issue 8 until issue 25 (what `history` runs as issue 8's pipeline)
ISSUE_8 = {
    "n_steps": 256,
    "batch_size": 512,
    "n_epochs": 3,
    "policy_kwargs": {
        "critic_pool": 2,
        "features_extractor_kwargs": {"cnn_channels": (8, 16, 16)},
        "net_arch": {"pi": [128, 128], "vf": [128, 128]},
    },
}
# train.py's PPO before issue 25: 2 env copies, make_ppo's defaults of then, SB3's rollout loop
# (the critic at every step), torch's pooling kernels
BEFORE_25 = {"n_envs": 2, "ppo": ISSUE_8, "batched_values": False, "fused_minibatches": False,
             "torch_pooling": True}  # fmt: skip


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
    """PPO samples/s: mrcov 0.1's setup (``old``) or issue 8's pipeline (pooled in a wrapper),
    its ``policy_kwargs`` overridden, with or without the ``frontier`` key
    (``agents.observation.frontier_features``); one setup after the other (``history``)."""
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
        issue_8 = copy.deepcopy(ISSUE_8)
        pk = issue_8.pop("policy_kwargs")
        pk.update(policy_kwargs or {})
        model = make_ppo(venv, 0, policy_kwargs=pk, **issue_8)
        model.batched_values = model.fused_minibatches = False  # issue 8's loops and kernels
        torch_pooling(model.policy)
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


def torch_pooling(policy) -> None:
    """Put torch's own pooling modules back where ``agents.learning.features`` has its faster
    ones (the same values): the networks as they ran before issue 25."""
    from torch import nn

    from agents.learning.features import _AdaptiveMean, _BlockMean

    for module in policy.modules():
        for name, child in module.named_children():
            if isinstance(child, _AdaptiveMean):
                setattr(module, name, nn.AdaptiveAvgPool2d(child.side))
            elif isinstance(child, _BlockMean):
                setattr(module, name, nn.AvgPool2d(child.pool, ceil_mode=True))


def train_setup(setup: dict, seed: int = 0, target_kl: bool = True):
    """A model and its VecEnv as ``agents.learning.training.train`` builds them for PPO (the
    TrainConfig's defaults but ``setup``'s), the imitation term on with DisCoverage's labels, the
    fine-tuning settings applied. ``setup``: ``n_envs``, ``ppo`` (``make_ppo`` overrides),
    ``batched_values``, ``torch_pooling`` and ``parallel`` (the env's worlds on numba's threads, as
    ``train.py --env-threads`` steps them)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.envs.vec_env import make_vec_env
    from agents.learning.imitation import collect_demonstrations
    from agents.learning.ppo import make_ppo
    from agents.learning.training import TrainConfig, _fine_tuning
    from baselines import make_policy
    from mrcov_env.actions import turn_to_vector

    config = TrainConfig(scenario="thesis-multi5", n_envs=setup.get("n_envs"), progress=False)
    [part] = config.validate()
    scenario = part.scenario
    view, [(_, seen)] = config.parts_at_view([part])
    venv = view.wrap(make_vec_env(seen, config.copies, seed, critic=view.critic,
                                  max_episode_steps=config.train_max_steps,
                                  parallel=setup.get("parallel", False)), scenario)  # fmt: skip
    venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=0.99)
    ppo = {"n_steps": config.ppo_steps, **copy.deepcopy(setup.get("ppo", {}))}
    model = make_ppo(venv, seed, view=view, **ppo)
    model.batched_values = setup.get("batched_values", True)
    model.fused_minibatches = setup.get("fused_minibatches", True)
    if setup.get("torch_pooling"):
        torch_pooling(model.policy)
    demos = collect_demonstrations(make_policy("discoverage"), seen, (0,), max_steps=200)
    vectors = turn_to_vector(demos.actions, demos.observations["state"], scenario.max_turn_rate)
    model.set_imitation(demos.observations, vectors, config.imitation_coef, 10**9)
    _fine_tuning(model, config)
    if not target_kl:  # every update runs its n_epochs in full: the same work in every setup
        model.target_kl = None
    return model, venv


def ppo_side_by_side(
    setups: dict[str, dict], windows: int, window: int, target_kl: bool = False
) -> dict[str, dict[str, float]]:
    """Build every setup, warm each up (one rollout and update), then learn ``window`` samples
    with each in turn, ``windows`` times. Per setup: the best and median window's samples/s in
    wall-clock and CPU time, the rollout size and the gradient steps per update."""
    th.set_num_threads(1)
    models = {name: train_setup(setup, target_kl=target_kl) for name, setup in setups.items()}
    steps = dict.fromkeys(models, 0)
    for name, (model, _) in models.items():
        model.learn(model.n_steps * model.env.num_envs)
        step = model.policy.optimizer.step

        def counted(*args, _step=step, _name=name, **kwargs):
            steps[_name] += 1
            return _step(*args, **kwargs)

        model.policy.optimizer.step = counted
    wall: dict[str, list[float]] = {name: [] for name in models}
    cpu: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(windows):
        for name, (model, _) in models.items():
            start, t, c = model.num_timesteps, time.perf_counter(), time.process_time()
            model.learn(window, reset_num_timesteps=False)
            done = model.num_timesteps - start
            wall[name].append(done / (time.perf_counter() - t))
            cpu[name].append(done / (time.process_time() - c))
    out = {}
    first = next(iter(models))
    for name, (model, venv) in models.items():
        rollout = model.n_steps * model.env.num_envs
        updates = windows * window / rollout
        # this setup's window over the first setup's window just before it, in each round
        paired = np.median(np.array(wall[name]) / np.array(wall[first]))
        out[name] = {"best": max(wall[name]), "median": float(np.median(wall[name])),
                     "cpu_best": max(cpu[name]), "cpu_median": float(np.median(cpu[name])),
                     "paired": float(paired), "rollout": rollout,
                     "steps_per_update": steps[name] / updates}  # fmt: skip
        venv.close()
    return out


def machine() -> str:
    """The CPU's model name and the core count (lscpu's, or the platform's)."""
    import os
    import platform
    import subprocess

    try:
        text = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        name = next(line.split(":", 1)[1].strip() for line in text.splitlines()
                    if line.startswith("Model name"))  # fmt: skip
    except (OSError, subprocess.CalledProcessError, StopIteration):
        name = platform.processor() or platform.machine()
    return f"{name}, {os.cpu_count()} cores"


def load() -> str:
    import os

    try:
        return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average unknown"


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


def issue_25_steps() -> dict[str, dict]:
    """The setups of ``--breakdown``: before issue 25, then each of its changes on top of the one
    before; the next to last is today's defaults, the last adds ``--env-threads``."""
    kernels = {**BEFORE_25, "torch_pooling": False}
    batched = {**kernels, "batched_values": True}
    fused = {**batched, "fused_minibatches": True}
    copies = {**fused, "n_envs": 16, "ppo": {**ISSUE_8, "n_steps": 64}}
    return {
        "before issue 25 (2 copies x 256 steps, 3 epochs of 512, SB3's rollout loop and "
        "minibatches, torch's pooling kernels)": BEFORE_25,
        "+ pooling as strided sums (the same values)": kernels,
        "+ the critic once per rollout, batched (the same values)": batched,
        "+ minibatches read in place, shared state planes once, the imitation batch in the "
        "actor's pass, the buffer's arrays kept (the same values)": fused,
        "+ 16 copies x 64 steps (5,120-sample rollouts, 30 steps an update)": copies,
        "+ 1 epoch of 256-sample minibatches (today's defaults)": {},
        "+ --env-threads (the env's worlds on numba's threads)": {"parallel": True},
    }  # fmt: skip


ONLY = {"before": 0, "serial": -2, "threads": -1}  # --only: one default setup, by its index


def print_ppo(windows: int, window: int, breakdown: bool, target_kl: bool,
              only: str | None = None) -> None:  # fmt: skip
    steps = issue_25_steps()
    names = list(steps)
    if only:  # one setup alone, e.g. two processes at once: how runs side by side share the cores
        names = [names[ONLY[only]]]
    shown = names if breakdown or only else (names[0], names[-2], names[-1])
    setups = {name: steps[name] for name in shown}
    print("## PPO samples/s on thesis-multi5, train.py's PPO phase, side by side\n")
    print(f"{machine()}; torch {th.__version__}; before: {load()}")
    rows = ppo_side_by_side(setups, windows, window, target_kl)
    base = rows[names[0]]
    print(f"after: {load()}; {windows} windows of {window:,} samples per setup, in turn; "
          f"target-KL stop {'on' if target_kl else 'off'}\n")  # fmt: skip
    print("| setup | rollout | steps/update | samples/s best | median | ratio: best, median, "
          "paired | CPU-time samples/s best | median | ratio: best, median |\n"
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|")  # fmt: skip
    for name, r in rows.items():
        print(f"| {name} | {r['rollout']:,} | {r['steps_per_update']:.1f} | {r['best']:,.0f} | "
              f"{r['median']:,.0f} | {r['best'] / base['best']:.2f}x, "
              f"{r['median'] / base['median']:.2f}x, {r['paired']:.2f}x | {r['cpu_best']:,.0f} | "
              f"{r['cpu_median']:,.0f} | {r['cpu_best'] / base['cpu_best']:.2f}x, "
              f"{r['cpu_median'] / base['cpu_median']:.2f}x |")  # fmt: skip


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--parts", nargs="+", default=["ppo"],
                   choices=["ppo", "networks", "history", "evaluation", "all"],
                   help="what to measure (default: ppo)")  # fmt: skip
    p.add_argument("--windows", type=int, default=8, help="timed windows per PPO setup")
    p.add_argument("--window", type=int, default=5120, help="PPO samples per timed window")
    p.add_argument("--breakdown", action="store_true", help="one PPO setup per change")
    p.add_argument("--only", choices=list(ONLY),
                   help="one PPO setup alone: before issue 25, today's defaults (serial env "
                        "kernels) or today's with --env-threads; run two at once to see how "
                        "runs side by side share the cores")  # fmt: skip
    p.add_argument("--target-kl", action="store_true",
                   help="keep the fine-tuning's target-KL stop (default: full updates)")  # fmt: skip
    p.add_argument("--timesteps", type=int, default=20_480, help="PPO samples per history setup")
    p.add_argument("--seconds", type=float, default=5.0, help="seconds per network option")
    p.add_argument("--episodes", type=int, default=3, help="episodes per evaluation-speed row")
    args = p.parse_args(argv)
    parts = {"ppo", "networks", "history", "evaluation"} if "all" in args.parts else set(args.parts)

    if "ppo" in parts:
        print_ppo(args.windows, args.window, args.breakdown, args.target_kl, args.only)
    if "networks" in parts:
        print("\n## Network options (forward + backward, batch 256, one torch thread)\n")
        print("| features extractor | samples/s | parameters |\n|---|---:|---:|")
        for name, rate, params in network_options(args.seconds):
            print(f"| {name} | {rate:,.0f} | {params:,} |")
    if "history" in parts:
        print("\n## PPO samples/s against mrcov 0.1 (2 copies x 5 robots), one after the other\n")
        old = ppo_throughput(args.timesteps, old=True)
        before = ppo_throughput(args.timesteps, False, BEFORE_NARROWING, frontier=False)
        plain = ppo_throughput(args.timesteps, old=False, frontier=False)
        new = ppo_throughput(args.timesteps, old=False)
        print("| setup | samples/s | ratio |\n|---|---:|---:|")
        print(f"| mrcov 0.1 (shared full-resolution extractor, 5 epochs, {DEFAULT_THREADS} "
              f"threads) | {old:,.0f} | 1.00x |")  # fmt: skip
        print(f"| issue 8's pipeline with the earlier networks (actor (16, 16, 32), critic on "
              f"36 x 36) | {before:,.0f} | {before / old:.2f}x |")  # fmt: skip
        print(f"| issue 8 without the frontier key (actor (8, 16, 16) + centralised critic on "
              f"18 x 18, imitation term, 3 epochs, 1 thread) | {plain:,.0f} | "
              f"{plain / old:.2f}x |")  # fmt: skip
        print(f"| issue 8 (the same with the frontier key) | {new:,.0f} | {new / old:.2f}x |")
    if "evaluation" in parts:
        print("\n## A learned policy's evaluation speed (5 robots, episodes of up to 300 steps)\n")
        print("| torch threads | env steps/s |\n|---|---:|")
        for threads in sorted({1, DEFAULT_THREADS}):
            print(f"| {threads} | {evaluation_speed(threads, args.episodes):,.0f} |")


if __name__ == "__main__":
    main()
