"""Evaluation episodes on worker processes: train.py's final table and
``experiments.held_out`` as a list of (policy, scenario, seeds) jobs.

A job names its policy by a checkpoint's path or a scripted controller's name and parameters, so
it is plain data that a spawned process rebuilds the policy from. Each job's episodes are seeded
and its policy is rebuilt from the same file, so the results are the same, in the same order, on
any number of processes (on one machine; floating point differs across machines). Why: the
default job trains on one core (one torch thread, the worlds in the calling thread), and its
final table, a few hundred episodes of scripted controllers and learned policies, ran on that one
core while the other waited.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from mrcov_env.evaluation import EpisodeResult, evaluate
from mrcov_env.scenario import Scenario


@dataclasses.dataclass(frozen=True)
class EvaluationJob:
    """``policy``: a checkpoint's path (a learned policy: it runs at its own view of
    ``scenario``, the same worlds observed as it reads them, on ``torch_threads`` threads) or
    ``(name, parameters)`` of ``baselines.make_policy``. The rest goes to ``evaluate``."""

    policy: str | tuple[str, dict[str, Any]]
    scenario: Scenario
    seeds: tuple[int, ...]
    policy_name: str
    scenario_name: str
    step_limit: int | None = None
    torch_threads: int = 1


def run_job(job: EvaluationJob) -> list[EpisodeResult]:
    """The job's episodes, one per seed, in this process."""
    scenario = job.scenario
    if isinstance(job.policy, str):
        from agents.learning.policy import load_policy

        policy = load_policy(job.policy, torch_threads=job.torch_threads)
        scenario = policy.learner_view.env_scenario(scenario)
    else:
        from baselines import make_policy

        name, params = job.policy
        policy = make_policy(name, **params)
    return evaluate(policy, scenario, job.seeds, policy_name=job.policy_name,
                    scenario_name=job.scenario_name, step_limit=job.step_limit)  # fmt: skip


def run_jobs(jobs: Sequence[EvaluationJob], processes: int = 1,
             done: Callable[[EvaluationJob], None] | None = None,
             ) -> list[list[EpisodeResult]]:  # fmt: skip
    """Every job's results, in the jobs' order, on ``processes`` spawned worker processes (1: in
    this process). ``done(job)`` is called as each job ends (a progress bar's update).

    A spawned worker imports the caller's ``__main__`` script first: a script that calls this
    (or ``train``) must do so under ``if __name__ == "__main__":``, as with any spawned process.
    Workers, not ``multiprocessing.Pool``'s: a worker that dies makes the pool raise
    (``BrokenProcessPool``) where ``Pool`` starts new ones and waits for ever (bpo-22393)."""
    if processes <= 1 or len(jobs) <= 1:
        results = []
        for job in jobs:
            results.append(run_job(job))
            if done is not None:
                done(job)
        return results
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(min(processes, len(jobs)), mp_context=context) as pool:
        futures = {pool.submit(run_job, job): job for job in jobs}
        for future in as_completed(futures):
            future.result()  # a job's error, raised as it ends
            if done is not None:
                done(futures[future])
        return [future.result() for future in futures]
