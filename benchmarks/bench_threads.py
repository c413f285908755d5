"""Env steps/s of T threads stepping one env each against one thread stepping one env.

The numba kernels are compiled with ``nogil=True``, so threads overlap inside them; the rest of
``env.step`` (action decoding, reward and info dicts, numpy glue) holds the GIL. Both layouts are
measured in the same run, alternating, and the median of ``--repeats`` is reported. Actions are
random, drawn per env before the clock starts; resets are included. ``--profile`` also times every
kernel call made from Python in one env, to show how much of a step can run in parallel at all.

    python benchmarks/bench_threads.py
    python benchmarks/bench_threads.py --steps 4000 --threads 2 --profile
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import threading
import time

from numba.core.registry import CPUDispatcher

import mrcov_env

KERNEL_MODULES = ("mrcov_env.core.kernels", "mrcov_env.observations")


def make_runner(scenario: str, seed: int, steps: int):
    """An env (reset and warmed up) and a closure that steps it ``steps`` times."""
    env = mrcov_env.parallel_env(scenario)
    env.reset(seed=seed)
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    for i, space in enumerate(spaces.values()):
        space.seed(seed + i)
    actions = [{a: space.sample() for a, space in spaces.items()} for _ in range(steps)]

    def run() -> None:
        for joint in actions:
            if not env.agents:
                env.reset()
            env.step(joint)

    run()  # warm-up: numba caches load, first allocations
    env.reset(seed=seed)
    return run


def threaded_steps_per_s(runners, steps: int) -> float:
    """Env steps/s of every runner in its own thread, all started together."""
    start = threading.Barrier(len(runners) + 1)

    def worker(run):
        start.wait()
        run()

    threads = [threading.Thread(target=worker, args=(r,)) for r in runners]
    for t in threads:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    return len(runners) * steps / (time.perf_counter() - t0)


def _timed(fn, key: str, spent: dict[str, float]):
    def timed(*args):
        t = time.perf_counter()
        try:
            return fn(*args)
        finally:
            spent[key] = spent.get(key, 0.0) + time.perf_counter() - t

    return timed


def kernel_share(scenario: str, seed: int, steps: int) -> tuple[float, dict[str, float]]:
    """Fraction of one env's step time spent in numba kernels called from Python, and the seconds
    per kernel; the kernels are wrapped in timers for this run only."""
    spent: dict[str, float] = {}
    saved = []
    for name in KERNEL_MODULES:
        module = importlib.import_module(name)
        for attr, fn in list(vars(module).items()):
            if isinstance(fn, CPUDispatcher):
                saved.append((module, attr, fn))
                setattr(module, attr, _timed(fn, f"{name.rsplit('.', 1)[-1]}.{attr}", spent))
    try:
        run = make_runner(scenario, seed, steps)
        spent.clear()
        t0 = time.perf_counter()
        run()
        total = time.perf_counter() - t0
    finally:
        for module, attr, fn in saved:
            setattr(module, attr, fn)
    return sum(spent.values()) / total, spent


def main(argv=None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )  # fmt: skip
    p.add_argument("--scenario", default="thesis-multi5", help="preset (default: thesis-multi5)")
    p.add_argument("--threads", type=int, default=2, help="threads, one env each (default: 2)")
    p.add_argument("--steps", type=int, default=1500, help="steps per env and run (default: 1500)")
    p.add_argument("--repeats", type=int, default=3, help="runs of each layout (default: 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", action="store_true", help="also time the kernels of one env")
    args = p.parse_args(argv)
    if min(args.threads, args.steps, args.repeats) < 1:
        p.error("--threads, --steps and --repeats must be >= 1")

    runners = [make_runner(args.scenario, args.seed + 1000 * i, args.steps)
               for i in range(args.threads)]  # fmt: skip
    single, multi = [], []
    for _ in range(args.repeats):
        single.append(threaded_steps_per_s(runners[:1], args.steps))
        multi.append(threaded_steps_per_s(runners, args.steps))
    one, many = statistics.median(single), statistics.median(multi)
    print(f"{args.scenario}, {args.steps} steps per env, median of {args.repeats}:")
    print(f"  1 thread  x 1 env : {one:8,.0f} env steps/s  (runs: "
          + ", ".join(f"{x:,.0f}" for x in single) + ")")  # fmt: skip
    print(f"  {args.threads} threads x 1 env : {many:8,.0f} env steps/s  (runs: "
          + ", ".join(f"{x:,.0f}" for x in multi) + ")")  # fmt: skip
    print(f"  ratio {many / one:.2f}x (ideal {args.threads}x)")
    if args.profile:
        share, spent = kernel_share(args.scenario, args.seed, args.steps)
        per_step = {
            k: 1e6 * v / args.steps for k, v in sorted(spent.items(), key=lambda kv: -kv[1])
        }
        print(f"  one env: {100 * share:.0f} % of env.step in nogil kernels, "
              f"{100 * (1 - share):.0f} % holding the GIL; us/step: "
              + ", ".join(f"{k} {v:.0f}" for k, v in per_step.items()))  # fmt: skip


if __name__ == "__main__":
    main()
