"""Soak test: a long run of random actions with resets and periodic renders, watching memory.

Steps one ``mrcov_v0`` ParallelEnv (``render_mode="rgb_array"``) with seeded random actions,
resetting at every episode end and rendering a frame every ``--render-every`` steps. The resident
set size (RSS) is sampled every ``--sample-every`` steps; the baseline is taken after
``--warmup`` steps (numba kernels, renderer and first-episode allocations are not a leak). Prints
one summary line: throughput, RSS baseline / final / peak, growth over the baseline, and the slope
of a least-squares fit of RSS against steps (a leak shows as a steady slope, a one-time allocation
does not). Exits 1 when ``--max-growth-mb`` is given and exceeded.

    python benchmarks/soak.py --steps 1000000 --render-every 1000 --scenario thesis-multi5
    python benchmarks/soak.py --steps 20000 --set n_robots=10 --max-growth-mb 20
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time

import numpy as np

from mrcov_cli.args import parse_assignment


def rss_mb() -> float:
    """Current resident set size in MiB (psutil, else /proc, else the peak from getrusage)."""
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except ImportError:
        pass
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / (2**20 if sys.platform == "darwin" else 2**10)


def soak(
    scenario: str,
    steps: int,
    render_every: int,
    sample_every: int,
    warmup: int,
    seed: int,
    overrides: dict,
    progress: bool = True,
) -> dict:
    import mrcov_env

    env = mrcov_env.parallel_env(scenario, render_mode="rgb_array", **overrides)
    rng = np.random.default_rng(seed)
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    discrete = env.scenario.discrete_turns
    shape = spaces[env.possible_agents[0]].shape
    env.reset(seed=seed)
    episodes, renders = 1, 0
    samples: list[tuple[int, float]] = []
    baseline = None
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=steps, unit="step", mininterval=1.0, smoothing=0.05)
        except ImportError:
            bar = None
    start = time.perf_counter()
    t_warm = start
    for t in range(1, steps + 1):
        if not env.agents:
            env.reset()
            episodes += 1
        if discrete:
            acts = rng.integers(discrete, size=len(env.agents))
            actions = {a: int(acts[i]) for i, a in enumerate(env.agents)}
        else:
            acts = rng.uniform(-1.0, 1.0, (len(env.agents), *shape)).astype(np.float32)
            actions = {a: acts[i] for i, a in enumerate(env.agents)}
        env.step(actions)
        if render_every and t % render_every == 0:
            frame = env.render()
            assert frame is not None and frame.dtype == np.uint8
            renders += 1
        if t == warmup:
            gc.collect()
            baseline = rss_mb()
            t_warm = time.perf_counter()
            samples.append((t, baseline))
        elif t > warmup and t % sample_every == 0:
            samples.append((t, rss_mb()))
            if bar is not None:
                bar.set_postfix(rss=f"{samples[-1][1]:.0f}MB", refresh=False)
        if bar is not None and t % 1000 == 0:
            bar.update(1000)
    elapsed = time.perf_counter() - start
    if bar is not None:
        bar.update(steps - bar.n)
        bar.close()
    env.close()
    gc.collect()
    final = rss_mb()
    if baseline is None:  # fewer steps than the warm-up: report what there is
        baseline = samples[0][1] if samples else final
    samples.append((steps, final))
    xs = np.array([s for s, _ in samples], float)
    ys = np.array([m for _, m in samples], float)
    slope = float(np.polyfit(xs, ys, 1)[0]) * 1e5 if len(samples) >= 3 and np.ptp(xs) else 0.0
    measured = max(steps - warmup, 0)
    return {
        "scenario": scenario,
        "overrides": overrides,
        "steps": steps,
        "episodes": episodes,
        "renders": renders,
        "seconds": elapsed,
        "steps_per_s": steps / elapsed,
        "steps_per_s_after_warmup": measured / max(time.perf_counter() - t_warm, 1e-9)
        if measured
        else float("nan"),
        "rss_baseline_mb": baseline,
        "rss_final_mb": final,
        "rss_peak_mb": float(ys.max()),
        "rss_growth_mb": float(ys.max()) - baseline,
        "rss_slope_mb_per_100k_steps": slope,
        "rss_samples": [[int(s), round(m, 2)] for s, m in samples],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=1_000_000, help="env steps (default 1e6)")
    parser.add_argument(
        "--render-every", type=int, default=1000, help="rgb_array frame every N steps (0: never)"
    )
    parser.add_argument(
        "--scenario", default="thesis-multi5", help="preset (default thesis-multi5)"
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="Scenario override"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--warmup", type=int, default=5000, help="steps before the RSS baseline (default 5000)"
    )
    parser.add_argument("--sample-every", type=int, default=1000, help="RSS sample period (steps)")
    parser.add_argument(
        "--max-growth-mb", type=float, default=None, help="exit 1 if RSS grows more than this"
    )
    parser.add_argument("--json", default=None, help="also write the results to this file")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm progress bar")
    args = parser.parse_args(argv)
    r = soak(
        args.scenario,
        args.steps,
        args.render_every,
        max(1, args.sample_every),
        args.warmup,
        args.seed,
        dict(parse_assignment(item) for item in args.set),
        progress=not args.no_progress,
    )
    print(
        f"soak {r['scenario']}{' ' + str(r['overrides']) if r['overrides'] else ''}: "
        f"{r['steps']:,} steps, {r['episodes']:,} episodes, {r['renders']:,} renders in "
        f"{r['seconds']:.1f} s ({r['steps_per_s']:,.0f} steps/s); RSS baseline "
        f"{r['rss_baseline_mb']:.1f} MB, final {r['rss_final_mb']:.1f} MB, peak "
        f"{r['rss_peak_mb']:.1f} MB, growth {r['rss_growth_mb']:+.1f} MB, slope "
        f"{r['rss_slope_mb_per_100k_steps']:+.2f} MB/100k steps",
        flush=True,
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(r, f, indent=2)
    if args.max_growth_mb is not None and r["rss_growth_mb"] > args.max_growth_mb:
        print(f"FAIL: RSS grew {r['rss_growth_mb']:.1f} MB > {args.max_growth_mb} MB")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
