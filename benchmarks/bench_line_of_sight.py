"""Step time with line-of-sight sensing against without, side by side in one run (issue 24: on
office-5 a step with it must cost at most 1.5x a step without).

``office-5`` (5 robots on the 240 x 160 m office floor plan, disk sensor of 20 m), the same seeded
random heading actions for both variants (the motion does not depend on the sensing, so both
drive the same paths), ``--steps`` env steps from ``reset(seed)`` per timing, the variants
interleaved ``--repeats`` times so that a busy neighbour slows both alike; the medians. Timed in
CPU seconds of this process (``time.process_time``: steadier than the wall clock on a shared
machine; the wall clock is printed beside). Two levels: ``parallel_env.step`` (what a learner or
a controller pays, observations included) and the engine's ``WorldBatch.step`` alone (move,
sense, account). Prints a markdown table and the machine's CPU (lscpu).

    python benchmarks/bench_line_of_sight.py              # --steps 1000 --repeats 9, ~10 s warm
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import time

import numpy as np

import mrcov_env
from mrcov_env.core.batch import WorldBatch
from mrcov_env.presets import get_scenario

GOAL = 1.5  # at most this many times the step without line of sight


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown (no lscpu)"
    info = dict(line.split(":", 1) for line in out.splitlines() if ":" in line)
    name = info.get("Model name", "?").strip()
    return f"{name}, {info.get('CPU(s)', '?').strip()} CPUs"


def actions(n_robots: int, steps: int, seed: int) -> np.ndarray:
    """(steps, N) heading actions in [-1, 1] (the default action: heading change / max turn)."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, n_robots)).astype(np.float32)


def env_rollout(env, acts: np.ndarray, seed: int) -> tuple[float, float, float]:
    """(CPU s, wall s, coverage) of ``len(acts)`` env steps from ``reset(seed)``."""
    env.reset(seed=seed)
    agents = list(env.possible_agents)
    start_cpu, start = time.process_time(), time.perf_counter()
    for row in acts:
        if not env.agents:
            env.reset()
        env.step({a: row[i : i + 1] for i, a in enumerate(agents)})
    return time.process_time() - start_cpu, time.perf_counter() - start, env.world.coverage


def engine_rollout(batch: WorldBatch, acts: np.ndarray, seed: int) -> tuple[float, float, float]:
    """The same for the engine alone: controls are (turn [rad], speed [m]) per robot."""
    s = batch.scenario
    batch.reset(np.zeros(1, np.int64), [np.random.default_rng(seed)])
    controls = np.empty((len(acts), 1, s.n_robots, 2))
    controls[:, 0, :, 0] = acts * s.max_turn_rate
    controls[:, 0, :, 1] = s.speed
    start_cpu, start = time.process_time(), time.perf_counter()
    for c in controls:
        batch.step(c)
    w = batch.worlds[0]
    return time.process_time() - start_cpu, time.perf_counter() - start, w.coverage


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="office-5")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    base = get_scenario(args.scenario)
    acts = actions(base.n_robots, args.steps, args.seed)
    variants = {"without": False, "with": True}
    runs = {}
    for label, los in variants.items():
        s = base.replace(line_of_sight=los)
        env = mrcov_env.parallel_env(s)
        batch = WorldBatch(s, 1, parallel=False)
        env_rollout(env, acts[:5], args.seed)  # compile and warm
        engine_rollout(batch, acts[:5], args.seed)
        runs[label] = (env, batch)
    times = {(level, label): [] for level in ("env", "engine") for label in variants}
    coverage = {}
    for _ in range(args.repeats):
        for label, (env, batch) in runs.items():
            cpu, wall, cov = env_rollout(env, acts, args.seed)
            times["env", label].append((cpu, wall))
            coverage[label] = cov
            cpu, wall, _ = engine_rollout(batch, acts, args.seed)
            times["engine", label].append((cpu, wall))
    print(f"{args.scenario}, {args.steps} steps from reset(seed={args.seed}), median of "
          f"{args.repeats}; CPU: {cpu_model()}")  # fmt: skip
    print(f"coverage after the run: without {coverage['without']:.1%}, with line of sight "
          f"{coverage['with']:.1%}\n")  # fmt: skip
    print(
        "| level | line of sight | steps/s (CPU) | us/step (CPU) | us/step (wall) | ratio | goal |"
    )
    print("|---|---|---:|---:|---:|---:|---|")
    for level in ("env", "engine"):
        cpu0 = statistics.median(c for c, _ in times[level, "without"]) / args.steps
        for label in variants:
            cpu = statistics.median(c for c, _ in times[level, label]) / args.steps
            wall = statistics.median(w for _, w in times[level, label]) / args.steps
            ratio = cpu / cpu0
            goal = ""  # the goal is the env step's (what a learner or a controller pays)
            if level == "env" and label == "with":
                goal = f"<= {GOAL}x: {'met' if ratio <= GOAL else 'NOT met'}"
            name = "parallel_env.step" if level == "env" else "WorldBatch.step"
            print(f"| {name} | {label} | {1 / cpu:,.0f} | {cpu * 1e6:,.0f} | {wall * 1e6:,.0f} "
                  f"| {ratio:.2f}x | {goal} |")  # fmt: skip


if __name__ == "__main__":
    main()
