"""Agent-steps/s of many worlds in one call: mrcov's BatchedEnv against VMAS discovery on CPU.

Every system is stepped with uniform random actions drawn before the clock starts, resets
included: episodes last --episode-steps for every system (VMAS ``max_steps``, the horizon
BenchMARL's VMAS discovery task uses; mrcov's ``max_episode_steps`` time limit, and the same
limit on the single-env peers), so each timed window of --steps holds the same share of resets.
VMAS and mrcov at the same (agents, envs) are built together and their repeats interleaved (this
machine's load drifts), median of --repeats. Also reported: the share of mrcov's step spent
writing observations (``env.observe()`` alone against ``env.step()``) with the default and the
compact observation, and the memory of one batch (``env.nbytes`` and the process RSS growth).

    python benchmarks/bench_batched.py --out bench_batched.md   # the full run (minutes)
    python benchmarks/bench_batched.py --quick --no-vmas         # seconds
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import time

import numpy as np
import psutil
from tqdm import tqdm

import mrcov_env
from mrcov_env.batched import BatchedEnv

SCENARIOS = {5: "thesis-multi5", 20: "swarm-20"}  # mrcov's preset at each agent count
COMPACT = {"obs_local_size": 16, "obs_global_size": 12}  # the learning issue's compact observation
FULL = {
    "ks": [1, 4, 8, 16, 64, 256, 1024],
    "steps": 100,
    "episode_steps": 100,
    "repeats": 3,
    "loop_envs": 32,
    "obs_envs": 256,
    "memory_envs": 256,
}
QUICK = {
    "ks": [1, 4],
    "steps": 10,
    "episode_steps": 5,
    "repeats": 1,
    "loop_envs": 2,
    "obs_envs": 4,
    "memory_envs": 4,
}
MEMORY_GOAL = 2 * 2**30  # bytes: a K=256 batch of thesis-multi5 must fit in 2 GB


def vmas_runner(n_agents: int, n_envs: int, steps: int, episode_steps: int, seed: int):
    """A warmed-up VMAS ``discovery`` batch (default parameters but ``n_agents``) and a closure
    stepping it ``steps`` times. Ended envs are reset as TorchRL's VmasEnv does: ``reset()`` when
    all are done, else ``reset_at(i)`` for each (VMAS 1.5 resets one index at a time), then one
    ``get_from_scenario`` for the observations the next step's policy would read."""
    import torch
    import vmas

    env = vmas.make_env(
        "discovery",
        num_envs=n_envs,
        device="cpu",
        continuous_actions=True,
        max_steps=episode_steps,
        seed=seed,
        n_agents=n_agents,
    )
    gen = torch.Generator().manual_seed(seed)
    actions = []
    for space in env.action_space:  # one Box per agent
        low, high = torch.from_numpy(space.low), torch.from_numpy(space.high)
        actions.append(low + (high - low) * torch.rand(steps, n_envs, *space.shape, generator=gen))
    actions = torch.stack(actions, dim=1)  # (steps, agents, envs, action)

    def run(n: int = steps) -> None:
        for joint in actions[:n]:
            _, _, done, _ = env.step(list(joint))
            if done.all():
                env.reset()
            elif done.any():
                for i in done.nonzero().flatten().tolist():
                    env.reset_at(i, return_observations=False)
                env.get_from_scenario(
                    get_observations=True, get_rewards=False, get_infos=False, get_dones=False
                )

    run(min(steps, 10))  # warm-up: torch's first calls are several times slower
    env.reset(seed=seed)
    return env, run


def uniform_actions(space, shape: tuple, seed: int) -> np.ndarray:
    """Uniform random actions in the Box ``space``, ``shape + space.shape``, float32."""
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, size=(*shape, *space.shape)).astype(np.float32)


def batched_runner(
    scenario: str, n_envs: int, steps: int, episode_steps: int, seed: int, **overrides
):
    """A warmed-up mrcov ``BatchedEnv`` and a closure stepping it ``steps`` times."""
    env = BatchedEnv(scenario=scenario, n_envs=n_envs, max_episode_steps=episode_steps, **overrides)
    actions = uniform_actions(env.single_action_space, (steps, env.num_slots), seed)

    def run(n: int = steps) -> None:
        for joint in actions[:n]:
            env.step(joint)

    env.reset(seed=seed)
    run(min(steps, 10))  # warm-up: numba kernels load from their cache, buffers are touched
    env.reset(seed=seed)
    return env, run


def loop_runner(scenario: str, n_envs: int, steps: int, episode_steps: int, seed: int):
    """``n_envs`` single mrcov ParallelEnvs in a Python loop (the batch's peer) and a closure
    stepping each ``steps`` times, resetting at the same episode length as the batch."""
    envs = [mrcov_env.parallel_env(scenario) for _ in range(n_envs)]
    agents = envs[0].possible_agents
    space = envs[0].action_space(agents[0])
    actions = uniform_actions(space, (steps, n_envs, len(agents)), seed)
    ages = [0] * n_envs

    def run(n: int = steps) -> None:
        for joint in actions[:n]:
            for k, env in enumerate(envs):
                if not env.agents or ages[k] == episode_steps:
                    env.reset()
                    ages[k] = 0
                env.step(dict(zip(agents, joint[k], strict=True)))
                ages[k] += 1

    for k, env in enumerate(envs):
        env.reset(seed=seed + k)
    run(min(steps, 10))
    for k, env in enumerate(envs):
        env.reset(seed=seed + k)
        ages[k] = 0
    return envs, run


def seconds(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def side_by_side(runners: dict, repeats: int, bar) -> dict:
    """Median seconds of each runner, repeats interleaved across runners."""
    times = {key: [] for key in runners}
    for _ in range(repeats):
        for key, run in runners.items():
            times[key].append(seconds(run))
            bar.update()
    medians = {key: statistics.median(t) for key, t in times.items()}
    bar.write(", ".join(f"{key}: {t:.3f} s" for key, t in medians.items()))  # a cut run keeps these
    return medians


def observation_share(
    scenario: str,
    n_envs: int,
    steps: int,
    episode_steps: int,
    seed: int,
    repeats: int,
    bar,
    **overrides,
) -> dict:
    """Seconds per step of ``env.step()`` and of ``env.observe()`` alone (medians, interleaved),
    and the observation bytes written per agent-step."""
    env, run = batched_runner(scenario, n_envs, steps, episode_steps, seed, **overrides)
    obs = env.observe()
    arrays = obs.values() if isinstance(obs, dict) else [obs]
    nbytes = sum(a.nbytes for a in arrays) / env.num_slots

    def observe() -> None:
        for _ in range(steps):
            env.observe()

    t = side_by_side({"step": run, "observe": observe}, repeats, bar)
    out = {
        "n": env.n_robots,
        "step": t["step"] / steps,
        "observe": t["observe"] / steps,
        "bytes": nbytes,
        "slots": env.num_slots,
    }
    env.close()
    return out


def memory(scenario: str, n_envs: int, steps: int, episode_steps: int, seed: int) -> dict:
    """``env.nbytes`` of one batch and the process RSS it adds once reset and stepped."""
    gc.collect()
    before = psutil.Process().memory_info().rss
    env, run = batched_runner(scenario, n_envs, steps, episode_steps, seed)
    run()
    grown = psutil.Process().memory_info().rss - before
    out = {"nbytes": env.nbytes, "rss": grown, "k": n_envs}
    env.close()
    return out


def fmt(x: float) -> str:
    return "n/a" if x != x else f"{x:,.0f}"


def ratio(a: float, b: float) -> str:
    return "n/a" if a != a or b != b else f"{a / b:.2f}x"


def report(results: dict, obs_rows: list, mem: dict, args, notes: list[str]) -> str:
    """The markdown tables and notes."""
    label = {
        "vmas": "VMAS discovery (CPU)",
        "batched": "mrcov BatchedEnv {s}",
        "single": "mrcov {s}, one parallel_env",
        "loop": "mrcov {s}, Python loop over envs",
    }
    lines = ["| system | agents | envs K | agent-steps/s |", "|---|---:|---:|---:|"]
    order = list(label)
    for (system, n, k), rate in sorted(
        results.items(), key=lambda r: (r[0][1], order.index(r[0][0]), r[0][2])
    ):
        lines.append(f"| {label[system].format(s=SCENARIOS[n])} | {n} | {k} | {fmt(rate)} |")
    lines += [
        "",
        "| agents | envs K | VMAS | mrcov batched | mrcov / VMAS |",
        "|---:|---:|---:|---:|---:|",
    ]
    for n in args.agents:
        for k in args.ks:
            v, m = results.get(("vmas", n, k), float("nan")), results[("batched", n, k)]
            lines.append(f"| {n} | {k} | {fmt(v)} | {fmt(m)} | {ratio(m, v)} |")
    lines += [
        "",
        "| agents | VMAS best (K) | mrcov batched best (K) | mrcov / VMAS |",
        "|---:|---:|---:|---:|",
    ]
    for n in args.agents:
        best = {}
        for system in ("vmas", "batched"):
            rates = {k: results[(system, n, k)] for k in args.ks if (system, n, k) in results}
            k, rate = max(rates.items(), key=lambda kv: kv[1]) if rates else (0, float("nan"))
            best[system] = (rate, f"{fmt(rate)} ({k})" if rates else "n/a")
        (v, v_text), (m, m_text) = best["vmas"], best["batched"]
        lines.append(f"| {n} | {v_text} | {m_text} | {ratio(m, v)} |")
    lines += [
        "",
        "| observation | agents | envs K | step ms | observe ms | share of step | "
        "bytes / agent-step | agent-steps/s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in obs_rows:
        lines.append(
            f"| {name} | {r['n']} | {r['slots'] // r['n']} | {1e3 * r['step']:.2f} | "
            f"{1e3 * r['observe']:.2f} | {100 * r['observe'] / r['step']:.0f} % | "
            f"{fmt(r['bytes'])} | {fmt(r['slots'] / r['step'])} |"
        )
    lines += [
        "",
        "| batch | envs K | env.nbytes / K | env.nbytes | RSS growth | goal |",
        "|---|---:|---:|---:|---:|---|",
        f"| mrcov BatchedEnv thesis-multi5 | {mem['k']} | {mem['nbytes'] / mem['k'] / 2**20:.2f} MiB | "
        f"{mem['nbytes'] / 2**20:,.0f} MiB | {mem['rss'] / 2**20:,.0f} MiB | "
        f"{'met' if max(mem['nbytes'], mem['rss']) < MEMORY_GOAL else 'missed'} (< 2 GiB) |",
    ]
    return "\n".join(lines + [""] + [f"- {note}" for note in notes]) + "\n"


def resolve(args) -> None:
    """Fill the options left unset from the full or the --quick sizes."""
    sizes = QUICK if args.quick else FULL
    for key, value in sizes.items():
        if getattr(args, key) is None:
            setattr(args, key, value)


def main(argv=None) -> str:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--steps", type=int, help="steps per timed run of every system (default 100; quick 10)"
    )
    p.add_argument(
        "--episode-steps",
        type=int,
        help="episode length of every system, VMAS max_steps and mrcov's time limit; "
        "at most --steps, so that each timed run holds resets (default 100; quick 5)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        help="timed runs per system, the median is reported (default 3; quick 1)",
    )
    p.add_argument(
        "--ks", type=int, nargs="+", help="batch sizes K (default 1 4 8 16 64 256 1024; quick 1 4)"
    )
    p.add_argument(
        "--agents",
        type=int,
        nargs="+",
        choices=sorted(SCENARIOS),
        default=[5, 20],
        help="agent counts N: mrcov thesis-multi5 at 5, swarm-20 at 20, VMAS n_agents=N (default 5 20)",
    )
    p.add_argument(
        "--loop-envs", type=int, help="single envs in the Python-loop peer (default 32; quick 2)"
    )
    p.add_argument(
        "--obs-envs", type=int, help="K of the observation-write rows (default 256; quick 4)"
    )
    p.add_argument(
        "--memory-envs", type=int, help="K of the memory row, thesis-multi5 (default 256; quick 4)"
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        default=2,
        help="torch.set_num_threads for VMAS (default 2)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the envs and of the drawn actions (default 0)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="tiny sizes (seconds, for the test); explicit options still win",
    )
    p.add_argument("--no-vmas", action="store_true", help="skip VMAS (its columns read n/a)")
    p.add_argument("--out", help="also write the markdown report to this file")
    args = p.parse_args(argv)
    resolve(args)
    counts = (args.steps, args.episode_steps, args.repeats, args.loop_envs, args.obs_envs)
    if min(*counts, args.memory_envs, args.torch_threads, *args.ks) < 1:
        p.error(
            "--steps, --episode-steps, --repeats, --ks, --*-envs and --torch-threads must be >= 1"
        )
    if args.episode_steps > args.steps:
        p.error(
            f"--episode-steps {args.episode_steps} > --steps {args.steps}: no reset would be timed"
        )

    import numba

    load = os.getloadavg()
    notes = [
        f"{args.steps} steps per timed run, median of {args.repeats}, uniform random actions drawn "
        f"beforehand, episodes of {args.episode_steps} steps for every system (resets included); "
        f"numba threads {numba.get_num_threads()} (mrcov, default: one per core)",
    ]
    if not args.no_vmas:
        import torch
        import vmas

        torch.set_num_threads(args.torch_threads)
        notes.append(
            f"VMAS {vmas.__version__} `discovery` on CPU with torch {torch.__version__} at "
            f"torch.set_num_threads({args.torch_threads}): the scenario's default parameters "
            f"(7 targets, 2 agents per target, lidar range 0.35, covering range 0.25, targets "
            f"respawn, no shared reward) but n_agents=N, continuous actions, "
            f"max_steps={args.episode_steps}: discovery's own end (every target covered once) "
            f"came in none of 64 envs x 1000 random-action steps, so the time limit makes the resets"
        )
    seed = args.seed
    # One episode of K=1 per system first: kernels load or compile, first-call paths (the
    # auto-reset included) run once, so no timed run and not the memory row pays for them.
    for n in args.agents:
        env, run = batched_runner(SCENARIOS[n], 1, args.episode_steps, args.episode_steps, seed)
        run()
        env.close()
        if not args.no_vmas:
            vmas_runner(n, 1, args.episode_steps, args.episode_steps, seed)[1]()
    # The memory row next, before other batches have grown the heap the RSS is measured on.
    mem = memory(SCENARIOS[5], args.memory_envs, args.steps, args.episode_steps, seed)

    per_n = 2 + len(args.ks) * (1 if args.no_vmas else 2) + 4  # timed runs per repeat and N
    total = args.repeats * len(args.agents) * per_n
    results, obs_rows = {}, []
    with tqdm(total=total, desc="bench_batched", unit="run") as bar:
        for n in args.agents:
            scenario = SCENARIOS[n]
            single, run_single = loop_runner(scenario, 1, args.steps, args.episode_steps, seed)
            loop, run_loop = loop_runner(
                scenario, args.loop_envs, args.steps, args.episode_steps, seed
            )
            t = side_by_side(
                {("single", n, 1): run_single, ("loop", n, args.loop_envs): run_loop},
                args.repeats,
                bar,
            )
            for key, s in t.items():
                results[key] = key[2] * n * args.steps / s
            for env in single + loop:
                env.close()
            for k in args.ks:
                runners = {}
                if not args.no_vmas:
                    runners[("vmas", n, k)] = vmas_runner(
                        n, k, args.steps, args.episode_steps, seed
                    )[1]
                env, runners[("batched", n, k)] = batched_runner(
                    scenario, k, args.steps, args.episode_steps, seed
                )
                t = side_by_side(runners, args.repeats, bar)
                for key, s in t.items():
                    results[key] = k * n * args.steps / s
                env.close()
                del runners, env  # freed before the next K's batches are built
                gc.collect()
            for name, overrides in (("default", {}), ("compact 16/12", COMPACT)):
                sizes = (args.obs_envs, args.steps, args.episode_steps, seed, args.repeats)
                row = observation_share(scenario, *sizes, bar, **overrides)
                obs_rows.append((f"{scenario} {name}", row))
    notes.append(
        "observation rows: `env.observe()` alone against `env.step()` (which ends with it); compact "
        "16/12 is `--set obs_local_size=16 --set obs_global_size=12`"
    )
    end = os.getloadavg()
    notes.append(
        f"load average (1/5/15 min) {load[0]:.2f}/{load[1]:.2f}/{load[2]:.2f} before, "
        f"{end[0]:.2f}/{end[1]:.2f}/{end[2]:.2f} after, {os.cpu_count()} CPUs"
    )
    text = report(results, obs_rows, mem, args, notes)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    return text


if __name__ == "__main__":
    main()
