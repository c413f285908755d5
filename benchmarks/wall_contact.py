"""How long robots stay pressed against walls: learned checkpoints beside the geodesic teacher
on a map family, through the env API (deterministic actions, the ±5 m start jitter, line of
sight, as the default mixture trains).

Per policy, summed over the seeds' first ``--steps`` steps: robot-steps whose move a wall, an
obstacle or the map's edge cut short (``World.blocked``), the robot-steps of contacts that lasted
at least ``--stuck`` steps in a row (a robot that does not get free), and coverage after 200 steps.

    python benchmarks/wall_contact.py runs/mix0/model.zip               # rooms-5, 10 seeds
    python benchmarks/wall_contact.py old.zip new.zip --family caves-5 --seeds 20
"""

from __future__ import annotations

import argparse

import numpy as np

import baselines
import mrcov_env
from agents.learning.dagger import GEODESIC_TEACHER
from agents.learning.policy import load_policy
from agents.learning.training import EVAL_SEED_BASE
from agents.learning.worlds import MAP_SET
from mrcov_env.evaluation.policy import observed_scenario
from mrcov_env.presets import DEFAULT_START_JITTER

MAP_FAMILIES = ("rooms-5", "caves-5", "office-5", "field-5", "cave-5", "fields-5")


def contacts(policy, family: str, seeds: list[int], steps: int, stuck: int) -> tuple[int, int, float]:
    """(robot-steps in contact, robot-steps of contacts >= ``stuck`` steps, mean coverage@200)."""
    overrides = {"start_jitter": DEFAULT_START_JITTER, **MAP_SET}
    env = mrcov_env.parallel_env(observed_scenario(policy, family, overrides))
    touching = held = 0
    covered = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        policy.reset(env, seed)
        world = env.unwrapped.world
        run = np.zeros(env.unwrapped.scenario.n_robots, np.int64)  # current contact streaks
        coverage = None
        for t in range(steps):
            if not env.agents:
                break
            obs, *_ = env.step(policy.act(obs, world))
            blocked = world.blocked
            touching += int(blocked.sum())
            ended = (run >= stuck) & ~blocked
            held += int(run[ended].sum())
            run = np.where(blocked, run + 1, 0)
            if t + 1 == 200:
                coverage = world.coverage
        held += int(run[run >= stuck].sum())
        covered.append(1.0 if coverage is None else coverage)  # ended before 200: covered
    env.close()
    return touching, held, 100.0 * float(np.mean(covered))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="+", help="checkpoints saved by train.py")
    ap.add_argument("--family", default="rooms-5", choices=MAP_FAMILIES, help="default: rooms-5")
    ap.add_argument("--seeds", type=int, default=10, help="the final table's first N seeds")
    ap.add_argument("--steps", type=int, default=300, help="steps per episode at most")
    ap.add_argument("--stuck", type=int, default=10, help="a contact this long counts as stuck")
    args = ap.parse_args()
    for what, v, lo, hi in (("--seeds", args.seeds, 1, 1000), ("--steps", args.steps, 1, 2000),
                            ("--stuck", args.stuck, 1, 2000)):  # fmt: skip
        if not lo <= v <= hi:
            ap.error(f"{what} {v}: expected {lo} to {hi}")
    policies = [(path, load_policy(path)) for path in args.models]  # checked before any work
    name, params = GEODESIC_TEACHER
    policies.append(("teacher: geodesic DisCoverage", baselines.make_policy(name, **params)))
    seeds = list(range(EVAL_SEED_BASE, EVAL_SEED_BASE + args.seeds))
    print(f"{args.family}, seeds {seeds[0]}-{seeds[-1]}, {args.steps} steps at most\n")
    print(f"| policy | robot-steps in contact | in contacts of >= {args.stuck} steps | "
          "coverage@200 (%) |")
    print("|---|---:|---:|---:|")
    for label, policy in policies:
        touching, held, cov = contacts(policy, args.family, seeds, args.steps, args.stuck)
        print(f"| {label} | {touching} | {held} | {cov:.1f} |", flush=True)


if __name__ == "__main__":
    main()
