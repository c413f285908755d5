"""Spawned worker processes for jobs of plain data: evaluation episodes, DAgger's rollouts,
the experiment suites' (family, controller) runs.

A spawned process starts clean (no inherited threads or locks: numba's OpenMP and torch are
unsafe to fork once they run), rebuilds what its job names, and sends back the result; a job
whose episodes are seeded gives the same results on any number of processes.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any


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
            done: Callable[[Any, int], None] | None = None) -> list[Any]:  # fmt: skip
        """``[fn(job) for job in jobs]``, on the workers (``fn`` a module-level function);
        ``done(job, n)`` is called as each job ends, ``n`` the jobs ended so far (a progress
        line's count)."""
        if self._pool is None:
            results = []
            for job in jobs:
                results.append(fn(job))
                if done is not None:
                    done(job, len(results))
            return results
        futures = {self._pool.submit(fn, job): job for job in jobs}
        for n, future in enumerate(as_completed(futures), 1):
            future.result()  # a job's error, raised as it ends
            if done is not None:
                done(futures[future], n)
        return [future.result() for future in futures]
