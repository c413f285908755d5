"""Jobs on spawned worker processes: train.py's DAgger rollouts, learning curve and final
table, and ``experiments.held_out``.

A job is plain data: its policies are named by a checkpoint's path or a scripted controller's
name and parameters, and a spawned process rebuilds them. Each job's episodes are seeded and its
policies are rebuilt from the same file, so the results are the same, in the same order, on any
number of processes (on one machine; floating point differs across machines). Why: the default
job trains on one core (one torch thread, the worlds in the calling thread), and its rollouts
and final table ran on that core while the other waited.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from mrcov_env.evaluation import EpisodeResult, evaluate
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


class Workers:
    """``processes`` spawned worker processes, a context manager; 1: none, the jobs run in the
    calling process (entered or not).

    A spawned worker imports the caller's ``__main__`` script first: a script that starts workers
    (or calls ``train``) must do so under ``if __name__ == "__main__":``, as with any spawned
    process. ``concurrent.futures``' pool, not ``multiprocessing.Pool``: a worker that dies makes
    it raise (``BrokenProcessPool``) where ``Pool`` starts new ones and waits for ever
    (bpo-22393)."""

    def __init__(self, processes: int):
        self.processes = processes
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> Workers:
        if self.processes > 1:
            context = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(self.processes, mp_context=context)
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            done: Callable[[Any], None] | None = None) -> list[Any]:  # fmt: skip
        """``[fn(job) for job in jobs]``, on the workers (``fn`` a module-level function);
        ``done(job)`` is called as each job ends (a progress bar's update)."""
        if self._pool is None:
            results = []
            for job in jobs:
                results.append(fn(job))
                if done is not None:
                    done(job)
            return results
        futures = {self._pool.submit(fn, job): job for job in jobs}
        for future in as_completed(futures):
            future.result()  # a job's error, raised as it ends
            if done is not None:
                done(futures[future])
        return [future.result() for future in futures]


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
             done: Callable[[EvaluationJob], None] | None = None,
             ) -> list[list[EpisodeResult]]:  # fmt: skip
    """Every job's episodes, in the jobs' order, on ``processes`` workers (:class:`Workers`)."""
    with Workers(min(processes, len(jobs))) as workers:
        return workers.map(run_job, jobs, done)
