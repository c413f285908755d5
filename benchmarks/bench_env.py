"""Throughput of mrcov_v0 against PettingZoo peers, measured side by side in one run.

Random actions, resets included, every env stepped through its ParallelEnv API for the same wall
time. Prints a markdown table (and writes it with --out): steps/s, agent-steps/s, the ratio to
mpe2's simple_spread (v4) with the same number of agents, reset time and memory per env.

    python benchmarks/bench_env.py --seconds 10
"""

import argparse
import gc
import time
import tracemalloc

import numpy as np

# PettingZoo's registry ids of the peers, pinned to a version so that a renamed or changed env is
# reported instead of silently compared (the `bench` extra installs versions that have them).
SPREAD_ID = "mpe/simple_spread-v4"
PURSUIT_ID = "sisl/pursuit-v6"


def registered(env_id: str, **kwargs):
    """A factory for the registered parallel env ``env_id``, or None after printing why not (not
    registered, another version only, or its dependencies missing)."""
    import pettingzoo

    try:
        from pettingzoo.env_registry.exceptions import PettingZooRegistryError
    except ImportError:
        print(f"{env_id} skipped: PettingZoo {pettingzoo.__version__} has no env registry; "
              "this script needs `pip install mrcov[bench]`")  # fmt: skip
        return None
    try:
        pettingzoo.make("parallel", env_id, **kwargs).close()
    except PettingZooRegistryError as exc:
        print(f"{env_id} skipped with PettingZoo {pettingzoo.__version__}: {str(exc)[:160]}")
        return None
    return lambda: pettingzoo.make("parallel", env_id, **kwargs)


def make_envs(n_robots: int):
    """(label, n_agents, factory) for mrcov and its peers at ``n_robots`` agents."""
    import mrcov_env

    scenario = "thesis-multi5" if n_robots == 5 else "swarm-20"
    out = [
        (
            f"mrcov_v0 {scenario}",
            n_robots,
            lambda: mrcov_env.parallel_env(scenario, n_robots=n_robots),
        )
    ]
    try:
        import mpe2  # noqa: F401  (registers the mpe/ envs)
    except ImportError:
        print("mpe2 not installed: pip install mrcov[bench]")
    else:
        spread = registered(SPREAD_ID, N=n_robots, max_cycles=25, continuous_actions=True)
        if spread is not None:
            out.append((f"mpe2 {SPREAD_ID} N={n_robots}", n_robots, spread))
    pursuit = registered(PURSUIT_ID)
    if pursuit is not None:
        out.append((f"pettingzoo {PURSUIT_ID} (8 pursuers)", 8, pursuit))
    return out


def measure(factory, seconds: float, seed: int = 0) -> dict:
    """Steps/s with random actions (resets included), mean reset time and memory of one env."""
    factory().reset(seed=seed)  # imports, numba caches and first-use allocations are not the env's
    gc.collect()
    tracemalloc.start()
    env = factory()
    env.reset(seed=seed)
    memory = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    # Actions are drawn with space.sample() beforehand and replayed, so that what is timed is the
    # env, not gymnasium's sampler (which costs about as much as a fast env step).
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    for i, a in enumerate(env.possible_agents):
        spaces[a].seed(seed + i)
    pool = [{a: sp.sample() for a, sp in spaces.items()} for _ in range(500)]
    # warm-up (numba kernels load from cache, first allocations)
    for k in range(20):
        if not env.agents:
            env.reset()
        env.step({a: pool[k][a] for a in env.agents})
    t_reset = time.perf_counter()
    for k in range(10):
        env.reset(seed=seed + k)
    reset_ms = (time.perf_counter() - t_reset) / 10 * 1e3
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for k in range(50):
            if not env.agents:
                env.reset()
            actions = pool[(steps + k) % len(pool)]
            env.step({a: actions[a] for a in env.agents})
        steps += 50
    elapsed = time.perf_counter() - start
    env.close()
    return {"steps_s": steps / elapsed, "reset_ms": reset_ms, "memory_mb": memory / 2**20}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--seconds", type=float, default=10.0, help="wall time each env is stepped for (default 10)"
    )
    parser.add_argument(
        "--robots",
        type=int,
        nargs="+",
        default=[5, 20],
        help="team sizes to compare at (default 5 20)",
    )
    parser.add_argument("--out", default=None, help="also write the markdown table to this file")
    args = parser.parse_args()
    rows = [
        "| env | agents | steps/s | agent-steps/s | vs simple_spread | reset ms | memory MB |",
        "|---|---|---|---|---|---|---|",
    ]
    for n in args.robots:
        results = [
            (label, n_agents, measure(factory, args.seconds))
            for label, n_agents, factory in make_envs(n)
        ]
        ref = next((r["steps_s"] * k for lab, k, r in results if "simple_spread" in lab), np.nan)
        for label, n_agents, r in results:
            agent_steps = r["steps_s"] * n_agents
            rows.append(
                f"| {label} | {n_agents} | {r['steps_s']:,.0f} | {agent_steps:,.0f} | "
                f"{agent_steps / ref:.2f}x | {r['reset_ms']:.2f} | {r['memory_mb']:.1f} |"
            )
            print(rows[-1], flush=True)
    table = "\n".join(rows)
    print("\n" + table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table + "\n")


if __name__ == "__main__":
    main()
