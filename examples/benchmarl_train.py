"""MAPPO, IPPO or MASAC (any BenchMARL algorithm) on an mrcov task, with BenchMARL.

    pip install -e ".[benchmarl]" && pip install --no-deps "benchmarl==1.5.2"
    python examples/benchmarl_train.py --small                      # smoke run, ~20 s on 2 cores
    python examples/benchmarl_train.py --algorithm ippo --task office-5 --frames 1_000_000

The whole of it is ``make_experiment(task, algorithm, ...).run()``
(``agents.integrations.benchmarl``): BenchMARL's default configs for the algorithm, its MLP, an
``Experiment`` on the batched env (world k seeded ``seed + k``). BenchMARL writes CSV logs (with
the env's ``collection/mrcov/*`` and ``eval/mrcov/*`` metrics), a marl-eval JSON and checkpoints
under ``--out``. The same run from BenchMARL's command line::

    python -m agents.integrations.benchmarl algorithm=mappo task=mrcov/thesis_multi5 seed=0
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

# --small: a map and batches small enough for a smoke run
SMALL_OVERRIDES: dict[str, Any] = dict(width=60, height=60, n_robots=3, n_mines=20, max_steps=40)
SMALL_EXPERIMENT: dict[str, Any] = dict(
    on_policy_collected_frames_per_batch=240,
    on_policy_n_envs_per_worker=4,
    on_policy_minibatch_size=60,
    on_policy_n_minibatch_iters=2,
    off_policy_collected_frames_per_batch=240,
    off_policy_n_envs_per_worker=4,
    off_policy_train_batch_size=60,
    off_policy_n_optimizer_steps=2,
    off_policy_memory_size=1_000,
    evaluation_interval=240,
    evaluation_episodes=2,
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="benchmarl_train.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--algorithm", default="mappo", help="a BenchMARL algorithm (default: mappo)")
    p.add_argument(
        "--task", default="thesis-multi5", help="an mrcov task or preset (default: %(default)s)"
    )
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default: %(default)s)")
    p.add_argument(
        "--frames", type=int, default=None, help="env steps to train (default: BenchMARL's, 3M)"
    )
    p.add_argument("--small", action="store_true", help="smoke-run map and batches (480 frames)")
    p.add_argument(
        "--out", default="runs/benchmarl", help="BenchMARL's save folder (default: %(default)s)"
    )
    return p


def main(argv: list[str] | None = None):
    """Train; returns the finished ``Experiment``."""
    args = build_parser().parse_args(argv)
    import torch

    from agents.integrations.benchmarl import make_experiment

    torch.set_num_threads(1)  # small MLPs: more threads only compete with the env for the cores
    experiment: dict[str, Any] = dict(SMALL_EXPERIMENT) if args.small else {}
    frames = args.frames or (2 * SMALL_EXPERIMENT["evaluation_interval"] if args.small else None)
    if frames is not None:
        experiment["max_n_frames"] = frames
    Path(args.out).mkdir(parents=True, exist_ok=True)
    run = make_experiment(
        args.task,
        args.algorithm,
        seed=args.seed,
        overrides=SMALL_OVERRIDES if args.small else None,
        save_folder=args.out,
        **experiment,
    )
    run.run()
    return run


if __name__ == "__main__":
    main(sys.argv[1:])
