"""The centralised Gymnasium env in process pools: its factory and a mid-episode env pickle, and
SB3's stock ``SubprocVecEnv`` runs it under forkserver. The long version is
``benchmarks/bench_subproc.py`` (8 workers, 100k steps); ``benchmarks/soak.py`` runs a million
steps with renders and tracks memory."""

from __future__ import annotations

import pickle
import time

import numpy as np

from mrcov_env.wrappers.centralised import env_factory

TINY = dict(width=40, height=40, n_mines=5, max_steps=20, obs_local_size=16, obs_global_size=8)

VEC_KW = dict(n_robots=2, **{**TINY, "max_steps": 15})


def test_env_factory_pickles_and_env_pickles_mid_episode():
    factory = env_factory("thesis-multi5", **VEC_KW)
    clone = pickle.loads(pickle.dumps(factory))
    env = clone()
    env.reset(seed=1)
    env.step(env.action_space.sample())
    copy_ = pickle.loads(pickle.dumps(env))
    a = np.full(env.action_space.shape, 0.3, np.float32)
    o1, r1, *_ = env.step(a)
    o2, r2, *_ = copy_.step(a)
    assert r1 == r2 and all(np.array_equal(o1[k], o2[k]) for k in o1)


def test_stock_sb3_subproc_vec_env_forkserver():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([env_factory(**VEC_KW) for _ in range(2)], start_method="forkserver")
    try:
        venv.seed(3)
        venv.reset()
        finals = []
        for _ in range(20):
            obs, rew, dones, infos = venv.step(np.zeros((2, *venv.action_space.shape)))
            finals += [i["terminal_observation"] for i, d in zip(infos, dones, strict=True) if d]
        assert obs["state"].shape == (2, 14) and len(finals) == 2  # both ended at step 15
        assert all(venv.observation_space.contains(o) for o in finals)
    finally:
        t = time.monotonic()
        venv.close()
        venv.close()
        assert time.monotonic() - t < 5.0
