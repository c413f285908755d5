"""Jobs for spawned worker processes (``mrcov_env.evaluation.processes.Workers``): train.py's
DAgger rollouts, learning curve and final table, and ``experiments.held_out``.

A job is plain data: its policies are named by a checkpoint's path or a scripted controller's
name and parameters, and a spawned process rebuilds them. Each job's episodes are seeded and its
policies are rebuilt from the same file, so the results are the same, in the same order, on any
number of processes (on one machine; floating point differs across machines). Why: the default
job trains on one core (one torch thread, the worlds in the calling thread), and its rollouts
and final table ran on that core while the other waited.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

from mrcov_env.evaluation import EpisodeResult, evaluate
from mrcov_env.evaluation.processes import Workers
from mrcov_env.scenario import Scenario

#: a scripted controller for ``baselines.make_policy``: (name, parameters)
ControllerSpec = tuple[str, dict[str, Any]]


def build_policy(spec: str | ControllerSpec, torch_threads: int = 1) -> Any:
    """The policy ``spec`` names: a checkpoint's path (a ``LearnedPolicy`` on ``torch_threads``
    threads) or a scripted controller's (name, parameters)."""
    if isinstance(spec, str):
        from agents.learning.policy import load_policy

        return load_policy(spec, torch_threads=torch_threads)
    from baselines import make_policy

    name, params = spec
    return make_policy(name, **params)


@dataclasses.dataclass(frozen=True)
class EvaluationJob:
    """``policy`` (:func:`build_policy`'s spec) on ``scenario``'s ``seeds``; a learned policy
    runs at its own view of ``scenario``, the same worlds observed as it reads them. The rest
    goes to ``evaluate``."""

    policy: str | ControllerSpec
    scenario: Scenario
    seeds: tuple[int, ...]
    policy_name: str
    scenario_name: str
    step_limit: int | None = None
    torch_threads: int = 1


def run_job(job: EvaluationJob) -> list[EpisodeResult]:
    """The job's episodes, one per seed, in this process."""
    policy = build_policy(job.policy, job.torch_threads)
    scenario = job.scenario
    if isinstance(job.policy, str):
        scenario = policy.learner_view.env_scenario(scenario)
    return evaluate(policy, scenario, job.seeds, policy_name=job.policy_name,
                    scenario_name=job.scenario_name, step_limit=job.step_limit)  # fmt: skip


def run_jobs(jobs: Sequence[EvaluationJob], processes: int = 1,
             done: Callable[[EvaluationJob, int], None] | None = None,
             ) -> list[list[EpisodeResult]]:  # fmt: skip
    """Every job's episodes, in the jobs' order, on ``processes`` workers (:class:`Workers`)."""
    with Workers(min(processes, len(jobs))) as workers:
        return workers.map(run_job, jobs, done)
