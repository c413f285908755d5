"""agents/learning/jobs.py on mrcov_env.evaluation.processes.Workers: jobs run on worker processes
give the episodes one process gives, in the jobs' order, a learned policy at its own view."""

import time

import numpy as np
import pytest

from agents.learning.jobs import EvaluationJob, run_job, run_jobs
from mrcov_env.presets import get_scenario

TINY = {"width": 40, "height": 40, "n_robots": 2, "n_mines": 5, "obs_local_size": 16,
        "obs_global_size": 8, "max_steps": 25, "start_jitter": 5.0}  # fmt: skip


def _same(a, b) -> bool:
    fields = ("policy", "scenario", "seed", "steps", "t50", "final_coverage", "mines_found",
              "total_distance", "collisions")  # fmt: skip
    return all(getattr(a, f) == getattr(b, f) for f in fields) and all(
        np.array_equal(getattr(a, f), getattr(b, f)) for f in ("coverage", "positions")
    )


def test_worker_processes_give_one_process_episodes_in_the_jobs_order(tmp_path, one_torch_thread):
    from agents.envs.vec_env import make_vec_env
    from agents.learning.checkpoint import save_checkpoint
    from agents.learning.ppo import make_ppo
    from agents.learning.training import TrainConfig

    scenario = get_scenario("thesis-multi5").replace(**TINY)
    view = TrainConfig().view(scenario)  # what train.py's policy reads: 4 m cells, its keys
    venv = view.wrap(make_vec_env(view.env_scenario(scenario), 1, 0, critic=True), scenario)
    path = str(tmp_path / "model.zip")
    save_checkpoint(make_ppo(venv, 0, view=view, n_steps=16, batch_size=16), path)
    venv.close()
    other = scenario.replace(n_robots=3)
    jobs = [
        EvaluationJob(path, scenario, (3, 4), "learned", "two"),
        EvaluationJob(("lawnmower", {}), scenario, (3, 4), "lawnmower", "two"),
        EvaluationJob(("random", {}), other, (5,), "random", "three", step_limit=7),
        EvaluationJob(path, other, (5,), "learned", "three"),
    ]
    done = []
    alone = run_jobs(jobs, 1, lambda job, n: done.append((job, n)))
    assert done == [(job, n) for n, job in enumerate(jobs, 1)]
    done.clear()
    spread = run_jobs(jobs, 2, lambda job, n: done.append((job, n)))
    assert [n for _, n in done] == [1, 2, 3, 4]  # each reported once, as it ends, counted
    assert sorted(id(job) for job, _ in done) == sorted(map(id, jobs))
    assert [len(r) for r in alone] == [2, 2, 1, 1] and [len(r) for r in spread] == [2, 2, 1, 1]
    for mine, theirs in zip(alone, spread, strict=True):
        assert all(_same(a, b) for a, b in zip(mine, theirs, strict=True))
    assert [r.policy for r in alone[0]] == ["learned", "learned"] and alone[2][0].steps == 7
    # the learned policy ran at its view of the worlds: the env built the crop at 4 m cells
    assert alone[0][0].config.obs_local_cell == view.local_cell != scenario.obs_local_cell
    assert alone[1][0].config == scenario  # a scripted controller reads the world itself
    assert _same(run_job(jobs[3])[0], alone[3][0])


def test_a_jobs_error_reaches_the_caller_from_a_worker():
    scenario = get_scenario("thesis-multi5").replace(**TINY)
    jobs = [EvaluationJob(("random", {}), scenario, (1,), "random", "tiny"),
            EvaluationJob(("no-such-controller", {}), scenario, (1,), "none", "tiny")]  # fmt: skip
    for processes in (1, 2):
        with pytest.raises(ValueError, match="no-such-controller"):
            run_jobs(jobs, processes)


def test_spare_jobs_run_while_the_caller_computes_and_return_in_order():
    from mrcov_env.evaluation.processes import Workers

    scenario = get_scenario("thesis-multi5").replace(**TINY)
    spare = [EvaluationJob(("random", {}), scenario, (seed,), "random", "tiny") for seed in range(6)]
    own = [EvaluationJob(("lawnmower", {}), scenario, (seed,), "lawnmower", "tiny")
           for seed in (1, 2)]  # fmt: skip
    alone = [run_job(job) for job in own + spare]
    for processes in (1, 2):
        with Workers(processes) as workers:
            later = workers.spare(run_job, spare)
            if processes > 1:  # one worker takes spare jobs while this process is busy
                assert len(later.futures) == 1
                later.futures[0].result()
                deadline = time.monotonic() + 60  # its callback may run a moment after
                while len(later.futures) < 2 and time.monotonic() < deadline:
                    time.sleep(0.01)
                assert len(later.futures) == 2  # the next one started as the first ended
            mine = workers.map(run_job, own)
            done = []
            got = later.results(lambda job, n, done=done: done.append(n), first=own)
        assert done == list(range(1, 9))
        assert all(_same(a[0], b[0]) for a, b in zip(got, alone, strict=True))
        assert all(_same(a[0], b[0]) for a, b in zip(mine, alone[:2], strict=True))


def test_a_dead_worker_under_spare_jobs_is_an_error_for_the_caller(caplog):
    import os
    import signal
    from concurrent.futures.process import BrokenProcessPool

    from mrcov_env.evaluation.processes import Workers

    scenario = get_scenario("thesis-multi5").replace(**dict(TINY, max_steps=2000))
    jobs = [EvaluationJob(("random", {}), scenario, (seed,), "random", "tiny") for seed in range(4)]
    with Workers(2) as workers:
        later = workers.spare(run_job, jobs)
        for pid in list(workers._pool._processes):
            os.kill(pid, signal.SIGKILL)
        with pytest.raises(BrokenProcessPool):  # the pool knows it is broken: its callbacks ran
            later.futures[0].result(timeout=120)
        with pytest.raises(BrokenProcessPool):
            later.results()
    assert "exception calling callback" not in caplog.text  # no spare job submitted into it
