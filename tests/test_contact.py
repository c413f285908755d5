"""The ``contact`` key: 1 exactly where the robot's last move was cut short (the world's
``blocked``), on every path the engine observes by."""

import numpy as np
import pytest
from gymnasium.spaces import Box

import mrcov_env
from mrcov_env.batched import BatchedEnv
from mrcov_env.observations import CONTACT_SPACE

SMALL = dict(width=60, height=50, n_robots=3, n_mines=10, obs_local_size=16, obs_global_size=8,
             max_steps=40)  # fmt: skip


@pytest.mark.parametrize("fields", [{}, {"comm_range": 20.0}, {"sensor": "sector"}],
                         ids=["fused step", "limited communication", "sector sensor"])  # fmt: skip
def test_contact_is_the_worlds_blocked_flag(fields):
    s = mrcov_env.get_scenario("rooms-5", **SMALL, **fields, obs_contact=True)
    env = BatchedEnv(s, 3)
    obs, _ = env.reset(seed=4)
    assert not obs["contact"].any()  # nothing cut yet
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(2 * s.max_steps):  # through the auto-resets
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, (env.num_slots, 1)).astype(np.float32))
        blocked = np.concatenate([env._batch.worlds[k].blocked for k in range(3)])
        reset = np.repeat(info["final"], s.n_robots)
        assert np.array_equal(obs["contact"][:, 0], np.where(reset, 0.0, blocked))
        hits += int(blocked.sum())
    assert hits > 0  # random turns run into the rooms' walls


def test_parallel_env_gives_the_key_and_the_world_is_unchanged():
    s = mrcov_env.get_scenario("rooms-5", **SMALL)
    envs = [mrcov_env.parallel_env(s, obs_contact=on) for on in (False, True)]
    obs = [env.reset(seed=1)[0] for env in envs]
    assert envs[1].observation_space("robot_0")["contact"] == CONTACT_SPACE
    assert CONTACT_SPACE == Box(0.0, 1.0, (1,), np.float32)
    rng = np.random.default_rng(1)
    for _ in range(s.max_steps):
        actions = {a: rng.uniform(-1, 1, (1,)).astype(np.float32) for a in envs[0].agents}
        obs = [env.step(actions)[0] for env in envs]
        assert set(obs[1]["robot_0"]) == set(envs[1].observation_space("robot_0").spaces)
        for a in obs[0]:
            assert all(np.array_equal(obs[0][a][k], obs[1][a][k]) for k in obs[0][a])
        blocked = envs[1].unwrapped.world.blocked  # what a scripted controller reads: a copy
        assert np.array_equal(blocked, envs[1].unwrapped.world._world.blocked)
        assert [obs[1][a]["contact"][0] for a in obs[1]] == blocked.astype(np.float32).tolist()
    with pytest.raises(ValueError, match="obs_contact = True is invalid with obs_mode='flat'"):
        s.replace(obs_contact=True, obs_mode="flat")
    with pytest.raises(ValueError, match="read-only"):
        envs[1].unwrapped.world._world.blocked[0] = True
