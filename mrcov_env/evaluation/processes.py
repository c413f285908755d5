"""Spawned worker processes for jobs of plain data: evaluation episodes, DAgger's rollouts,
the experiment suites' (family, controller) runs.

Jobs whose inputs are known early (train.py's scripted rows of the final table) can wait for the
workers' spare time (:meth:`Workers.spare`): while the caller computes on its own core (DAgger's
refits, PPO), one worker fewer than there are runs them; while it waits for its own jobs, they fill
the workers those leave idle.

A spawned process starts clean (no inherited threads or locks: numba's OpenMP and torch are
unsafe to fork once they run), rebuilds what its job names, and sends back the result; a job
whose episodes are seeded gives the same results on any number of processes.
"""

from __future__ import annotations

import multiprocessing
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import BrokenExecutor, Future, ProcessPoolExecutor, as_completed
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
        self._lock = threading.Lock()
        self._waiting = 0  # the caller's jobs not yet ended (it waits: its core is free)
        self._spare: list[SpareJobs] = []

    def __enter__(self) -> Workers:
        if self.processes > 1:
            context = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(self.processes, mp_context=context)
        return self

    def __exit__(self, *exc) -> None:
        with self._lock:
            pool, self._pool = self._pool, None  # spare jobs ending now submit nothing more
        if pool is not None:
            pool.shutdown(cancel_futures=True)

    def spare(self, fn: Callable[[Any], Any], jobs: Sequence[Any]) -> SpareJobs:
        """``jobs`` for the workers' spare time, started now: :meth:`SpareJobs.results` gives
        ``[fn(job) for job in jobs]``, running what is left then. Without worker processes they
        all run there, in the calling process. Keep each job short (one episode): a job of the
        caller's own waits for the spare ones already running."""
        spare = SpareJobs(self, fn, list(jobs))
        with self._lock:
            self._spare.append(spare)
        self._fill()
        return spare

    def _fill(self) -> None:
        """Submit spare jobs onto the workers that neither the caller's jobs nor the caller
        itself (while it computes, one core) occupy."""
        started: list[Future] = []
        with self._lock:
            if self._pool is None:
                return
            free = self.processes - (self._waiting if self._waiting else 1)
            free -= sum(not f.done() for s in self._spare for f in s.futures.values())
            try:
                for spare in self._spare:
                    while free > 0 and spare.next < len(spare.jobs):
                        future = self._pool.submit(spare.fn, spare.jobs[spare.next])
                        spare.futures[spare.next] = future
                        spare.next += 1
                        free -= 1
                        started.append(future)
            except BrokenExecutor:  # a worker died: the caller's next job raises it
                pass
        for future in started:  # outside the lock: a done future calls back at once
            future.add_done_callback(lambda _: self._fill())  # an ended one frees its worker

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            done: Callable[[Any, int], None] | None = None) -> list[Any]:  # fmt: skip
        """``[fn(job) for job in jobs]``, on the workers (``fn`` a module-level function);
        ``done(job, n)`` is called as each job ends, ``n`` the jobs ended so far (a progress
        line's count)."""
        return self._run(fn, list(jobs), {}, done)

    def _run(self, fn: Callable[[Any], Any], jobs: list[Any], started: dict[int, Future],
             done: Callable[[Any, int], None] | None) -> list[Any]:  # fmt: skip
        """:meth:`map`, where the jobs ``started`` (by index: spare ones) run already."""
        if self._pool is None:  # nothing was started early either
            results = []
            for job in jobs:
                results.append(fn(job))
                if done is not None:
                    done(job, len(results))
            return results
        with self._lock:
            self._waiting += len(jobs)
        try:
            futures = {i: started.get(i) or self._pool.submit(fn, job)
                       for i, job in enumerate(jobs)}  # fmt: skip
            index = {future: i for i, future in futures.items()}
            for n, future in enumerate(as_completed(index), 1):
                future.result()  # a job's error, raised as it ends
                with self._lock:
                    self._waiting -= 1
                self._fill()  # the last jobs leave workers idle: spare jobs take them
                if done is not None:
                    done(jobs[index[future]], n)
            return [futures[i].result() for i in range(len(jobs))]
        finally:
            with self._lock:
                self._waiting = 0


class SpareJobs:
    """Jobs waiting for the workers' spare time (:meth:`Workers.spare`)."""

    def __init__(self, workers: Workers, fn: Callable[[Any], Any], jobs: list[Any]):
        self.workers, self.fn, self.jobs = workers, fn, jobs
        self.futures: dict[int, Future] = {}  # started on a worker, by job index
        self.next = 0  # the first job not started

    def results(self, done: Callable[[Any, int], None] | None = None,
                first: Sequence[Any] = ()) -> list[Any]:
        """``[fn(job) for job in first]`` and then every spare job's result, in the jobs' order.
        ``first`` and the spare jobs not started yet run now, as the caller's own
        (:meth:`Workers.map`, ``done`` as there), ``first`` ahead of them."""
        with self.workers._lock:
            self.next = len(self.jobs)  # none starts as a spare job any more
            self.workers._spare.remove(self)
            started = {len(first) + i: future for i, future in self.futures.items()}
        return self.workers._run(self.fn, [*first, *self.jobs], started, done)
