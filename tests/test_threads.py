"""Threads: the numba kernels release the GIL, envs stepped in threads stay deterministic, and the
benchmarks that measure it (bench_threads.py, bench_env.py's peers) run."""

from __future__ import annotations

import importlib
import threading

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

import mrcov_env

KERNEL_MODULES = ("mrcov_env.core.kernels", "mrcov_env.observations", "baselines.discoverage")


@pytest.mark.parametrize("name", KERNEL_MODULES)
def test_kernels_release_the_gil(name):
    module = importlib.import_module(name)
    kernels = {k: f for k, f in vars(module).items()
               if isinstance(f, CPUDispatcher) and f.__module__ == name}  # fmt: skip
    assert kernels
    assert [k for k, f in kernels.items() if not f.targetoptions.get("nogil")] == []


def _episode(seed: int, steps: int = 60) -> list[bytes]:
    env = mrcov_env.parallel_env("thesis-multi5", n_robots=3, width=80, height=80)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(steps):
        actions = {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32)
                   for a in env.agents}  # fmt: skip
        obs, rewards, *_ = env.step(actions)
        frames.append(b"".join(o["local"].tobytes() + o["state"].tobytes() for o in obs.values()))
        frames.append(np.array(list(rewards.values())).tobytes())
    return frames


def test_envs_stepped_in_threads_match_sequential_runs():
    expected = [_episode(s) for s in (0, 1, 2)]
    got: dict[int, list[bytes]] = {}
    threads = [threading.Thread(target=lambda s=s: got.__setitem__(s, _episode(s)))
               for s in (0, 1, 2)]  # fmt: skip
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [got[s] for s in (0, 1, 2)] == expected


def test_bench_threads_runs(bench_script, capsys):
    bench_script("bench_threads").main(["--steps", "20", "--repeats", "1", "--profile"])
    out = capsys.readouterr().out
    assert "2 threads x 1 env" in out and "ratio" in out and "nogil kernels" in out


def test_bench_env_finds_its_peers(bench_script, capsys):
    labels = [label for label, _, _ in bench_script("bench_env").make_envs(5)]
    assert labels == ["mrcov_v0 thesis-multi5", "mpe2 mpe/simple_spread-v4 N=5",
                      "pettingzoo sisl/pursuit-v6 (8 pursuers)"]  # fmt: skip
    assert capsys.readouterr().out == ""  # nothing skipped
