"""DAgger (Ross et al. 2011): imitation that learns on the states the learner itself visits.

Behaviour cloning fits the teacher on the teacher's own states; the learner's small errors take it
to states the teacher never visited, where the clone errs more (measured on thesis-multi5: 5 deg
median direction error on the teacher's states, 25 deg on the learner's). Each DAgger round rolls
out a mixture -- every robot executes the teacher's action with probability ``beta`` and the
learner's otherwise, ``beta`` annealed linearly from 1 (round 0: plain demonstrations) to 0 (the
last round: the learner alone) -- labels every visited state with the teacher's action on that
same state, adds the labels to the data set and refits the learner on all of it.

The teacher is any scripted controller by name and parameters. Its labels must be functions of
what a robot observes: DisCoverage's default ``idle_mode="stop"`` reverses an idle robot in place
at constant speed, which nothing in the observation predicts, so the default teachers idle with
``"global"`` (DisCoverage over every frontier cell) instead. :data:`DEFAULT_TEACHERS` holds each
preset's teacher, chosen on seeds of their own (``TEACHER_SELECTION_SEEDS``, apart from every
seed range of training and evaluation) by the measurement in BENCHMARKS.md §5.2.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from agents.learning.checkpoint import save_checkpoint
from agents.learning.imitation import Demonstrations, collect_labelled, pretrain_bc
from agents.learning.jobs import ControllerSpec, build_policy
from agents.learning.policy import LearnedPolicy
from mrcov_env.actions import turn_to_vector
from mrcov_env.evaluation.processes import Workers

__all__ = [
    "DEFAULT_TEACHER",
    "GEODESIC_TEACHER",
    "DEFAULT_TEACHERS",
    "TEACHER_SELECTION_SEEDS",
    "DaggerRound",
    "betas",
    "default_teacher",
    "dagger",
]

# What the default teachers were chosen on (BENCHMARKS.md §5.2): none of training's, DAgger's, the
# learning curve's or the final table's seeds (agents.learning.training).
TEACHER_SELECTION_SEEDS = range(30_000, 30_040)
# Chosen on TEACHER_SELECTION_SEEDS: "global" beats the thesis's "stop" everywhere, and a wider
# heading spread (sigma_theta = 1, the thesis 0.5) makes a faster teacher (T90 13 steps sooner on
# thesis-multi5, 9 on obstacles-5). The learned policy follows it once it reads the frontier key
# (agents.observation.frontier_features); without it, it ended where the 0.5 teacher's did (BENCHMARKS.md §5.2).
DEFAULT_TEACHER: tuple[str, dict[str, Any]] = (
    "discoverage",
    {"idle_mode": "global", "sigma_theta": 1.0},
)
# Presets whose measured best teacher differs from DEFAULT_TEACHER. On clustered-5 a strong pull to
# the frontier beside every find (mine_gain, docs/controllers.md §2a) finds more mines in 100 steps
# than VIG; its learner reads the mine_frontier key (agents.observation.frontier_features, by default).
# On maps with walls the straight-line teacher stalls behind them (a learner imitating it covered
# 11.5 % of office-5, BENCHMARKS.md §11): there the teacher plans along geodesic distances and keeps
# the robots apart. On 10 selection seeds of rooms-5 and caves-5 (line of sight, 600 steps) it,
# its sigma_theta = 0.5 twin and geodesic nearest-frontier all covered 99.4-100 % in 200 steps,
# T90 within 7 steps of each other; sigma_theta = 1 keeps it the open maps' teacher's twin.
GEODESIC_TEACHER: tuple[str, dict[str, Any]] = (
    "discoverage",
    {"idle_mode": "global", "sigma_theta": 1.0, "geodesic": True, "collision_avoidance": True},
)
MAP_PRESETS = ("office-5", "field-5", "cave-5", "rooms-5", "caves-5", "fields-5")
DEFAULT_TEACHERS: dict[str, tuple[str, dict[str, Any]]] = {
    "clustered-5": (
        "discoverage",
        {"idle_mode": "global", "sigma_theta": 1.0, "mine_gain": 1000.0},
    ),
    **{name: GEODESIC_TEACHER for name in MAP_PRESETS},
}


def default_teacher(scenario: str) -> tuple[str, dict[str, Any]]:
    """The teacher ``train.py`` uses for a preset (``DEFAULT_TEACHER`` for others)."""
    name, params = DEFAULT_TEACHERS.get(scenario, DEFAULT_TEACHER)
    return name, dict(params)


def betas(rounds: int) -> list[float]:
    """The teacher's share in each round: 1, ..., 0 in equal steps (``rounds + 1`` values)."""
    return [1.0 - r / rounds for r in range(rounds + 1)] if rounds > 0 else [1.0]


@dataclasses.dataclass
class DaggerRound:
    """What one round did: its ``beta``, labels added and in all, the rollouts' mean coverage
    after 200 steps (the learner's own when ``beta`` is 0), the fit's last loss and its time."""

    round: int
    beta: float
    labels: int
    total_labels: int
    coverage_200: float | None
    loss: float
    seconds: float


@dataclasses.dataclass(frozen=True)
class _Rollouts:
    """One task of one round as plain data, for a worker process: the learner as the round's
    checkpoint, the teacher by name and parameters; the rest as :func:`_collect` takes it."""

    learner: str
    teacher: ControllerSpec
    torch_threads: int
    args: tuple


def _collect(teacher, learner, scenario, overrides, seeds, beta, max_steps, rng_seed,
             turn_rate) -> Demonstrations:  # fmt: skip
    """One task's episodes of one round, labelled by ``teacher``."""
    got = collect_labelled(
        teacher,
        scenario,
        seeds,
        overrides,
        learner=learner,  # reset in every episode, so its view knows the env
        beta=beta,
        max_steps=max_steps,
        rng_seed=rng_seed,
        transform=learner.view,
    )
    if turn_rate is not None:  # the labels are env actions: heading changes
        got = dataclasses.replace(
            got, actions=turn_to_vector(got.actions, got.observations["state"], turn_rate)
        )
    return got


def _collect_in_worker(job: _Rollouts) -> Demonstrations:
    learner = build_policy(job.learner, job.torch_threads)
    return _collect(build_policy(job.teacher), learner, *job.args)


def dagger(
    model: Any,
    tasks: Sequence[tuple[Any, Any, dict | None, int]],
    *,
    rounds: int,
    epochs: int,
    seed_base: int,
    max_steps: int | None = None,
    turn_rate: float | None = None,
    seed: int = 0,
    final_lr: float | None = None,
    progress: Any = None,
    workers: Workers | None = None,
) -> tuple[Demonstrations, list[DaggerRound]]:
    """Round 0 (demonstrations) plus ``rounds`` DAgger rounds, each running every task
    ``(teacher, scenario, overrides, episodes)``: ``episodes`` episodes of ``scenario`` labelled by
    ``teacher`` (a ``Policy``, or a scripted controller's (name, parameters)) (a mixture of
    scenarios: one task each, refit on all of them together).

    Round ``r`` runs seeds ``seed_base + r * E + i``, ``E`` the episodes of all tasks and ``i``
    counting on from one task to the next; ``max_steps`` cuts its episodes;
    ``turn_rate`` (not None) converts the teacher's heading changes to the direction vectors the
    model acts with (``mrcov_env.actions.turn_to_vector``); observations are recorded as the
    model reads them (``LearnedPolicy.view``, its ``agents.observation.view.LearnerView``: give ``scenario``
    at the view, ``LearnerView.env_scenario``, and they come from the env as they are; a plain
    scenario's are pooled, the same values). After each round the actor is refit for
    ``epochs`` epochs on everything gathered so far (the learning rate annealed to ``final_lr``
    within each fit, if given). ``progress(round)`` is called after each round.
    ``workers`` (``mrcov_env.evaluation.processes.Workers``; None: this process): each round's tasks
    run on them, the learner saved for them as a checkpoint; with worker processes every teacher
    must be a (name, parameters) spec. The data are the same on any number of processes.
    Returns the aggregated data and one :class:`DaggerRound` per round.
    """
    workers = workers if workers is not None else Workers(1)
    specs = [isinstance(task[0], tuple) for task in tasks]
    if workers.processes > 1 and not all(specs):
        raise ValueError("dagger on worker processes needs every teacher as a (name, parameters) "
                         "spec")  # fmt: skip
    if workers.processes <= 1:  # the teachers act here; on workers, each job builds its own
        teachers = [build_policy(task[0]) if spec else task[0]
                    for task, spec in zip(tasks, specs, strict=True)]  # fmt: skip
    data: Demonstrations | None = None
    report: list[DaggerRound] = []
    learner = LearnedPolicy(model, deterministic=True)
    per_round = sum(task[3] for task in tasks)
    with tempfile.TemporaryDirectory() as tmp:
        for r, beta in enumerate(betas(rounds)):
            t = time.perf_counter()
            first = seed_base + r * per_round
            args = []
            for j, (_, scenario, overrides, episodes) in enumerate(tasks):
                seeds = list(range(first, first + episodes))
                first += episodes
                rng_seed = seed_base + r + j * (rounds + 1)  # task 0: as with one task
                args.append((scenario, overrides, seeds, beta, max_steps, rng_seed, turn_rate))
            if workers.processes > 1:
                path = str(Path(tmp) / "learner.zip")  # the learner of this round
                save_checkpoint(model, path)
                jobs = [_Rollouts(path, task[0], th.get_num_threads(), a)
                        for task, a in zip(tasks, args, strict=True)]  # fmt: skip
                parts = workers.map(_collect_in_worker, jobs)
            else:
                parts = [_collect(teacher, learner, *a)
                         for teacher, a in zip(teachers, args, strict=True)]  # fmt: skip
            new = parts[0]
            for got in parts[1:]:
                new = new + got
            data = new if data is None else data + new
            losses = pretrain_bc(model, data, epochs=epochs, seed=seed + r, final_lr=final_lr)
            covs = [e["coverage_200"] for e in new.episodes if e["coverage_200"] is not None]
            report.append(
                DaggerRound(
                    round=r,
                    beta=beta,
                    labels=len(new),
                    total_labels=len(data),
                    coverage_200=float(np.mean(covs)) if covs else None,
                    loss=losses[-1],
                    seconds=time.perf_counter() - t,
                )
            )
            if progress is not None:
                progress(report[-1])
    return data, report
