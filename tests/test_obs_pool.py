"""The learned policy's pooled view of the observation (agents.observation.obs_pool)."""

import numpy as np
import pytest

import mrcov_env
from agents.envs.vec_env import make_vec_env
from agents.observation.obs_pool import (
    PooledObservationVecEnv,
    fit_pools,
    pool_observations,
    pooled_space,
)

SMALL = dict(width=60, height=60, n_robots=2, obs_local_size=16, obs_global_size=8, max_steps=6)


def reference_pool(x, p):
    k, c, h, w = x.shape
    out = np.zeros((k, c, h // p, w // p), x.dtype)
    for i in range(h // p):
        for j in range(w // p):
            out[:, :, i, j] = x[:, :, i * p : (i + 1) * p, j * p : (j + 1) * p].max(axis=(2, 3))
    return out


@pytest.mark.parametrize("seed", range(20))
def test_block_max_equals_the_reference_on_random_images(seed):
    rng = np.random.default_rng(seed)
    p = int(rng.choice([1, 2, 3, 4, 8]))
    h, w = p * int(rng.integers(1, 9)), p * int(rng.integers(1, 9))
    sparse = rng.random((int(rng.integers(1, 6)), 7, h, w)) < 0.05  # single cells must survive
    x = (sparse * rng.integers(1, 256, sparse.shape)).astype(np.uint8)
    state = rng.random((len(x), 7)).astype(np.float32)
    out = pool_observations({"local": x, "state": state}, {"local": p})
    assert out["local"].dtype == np.uint8
    assert np.array_equal(out["local"], reference_pool(x, p))
    assert out["state"] is state


def test_spaces_and_fitted_pools():
    space = mrcov_env.parallel_env("thesis-multi5").observation_space("robot_0")
    pooled = pooled_space(space, {"local": 4, "global": 2})
    assert pooled["local"].shape == (7, 16, 16) and pooled["global"].shape == (7, 18, 18)
    assert pooled["state"] == space["state"]
    assert fit_pools(space) == {"local": 4, "global": 2}
    small = mrcov_env.parallel_env("thesis-multi5", **SMALL).observation_space("robot_0")
    assert fit_pools(small) == {"local": 2, "global": 1}  # sides stay >= 8
    odd = mrcov_env.parallel_env("thesis-multi5", obs_local_size=20).observation_space("robot_0")
    assert fit_pools(odd)["local"] == 2  # the largest pool up to 4 that divides 20 and keeps 8
    with pytest.raises(ValueError, match="divides"):
        pooled_space(space, {"local": 3})
    with pytest.raises(ValueError, match="not an image key"):
        pooled_space(space, {"state": 2})


def test_vec_env_pools_observations_and_terminal_observations():
    inner = make_vec_env("thesis-multi5", 1, 0, SMALL)
    twin = make_vec_env("thesis-multi5", 1, 0, SMALL)
    venv = PooledObservationVecEnv(inner, {"local": 2})
    assert venv.observation_space["local"].shape == (7, 8, 8)
    obs, raw = venv.reset(), twin.reset()
    assert np.array_equal(obs["local"], reference_pool(raw["local"], 2))
    for _ in range(SMALL["max_steps"]):
        action = np.zeros((2, 1), np.float32)
        obs, _, dones, infos = venv.step(action)
        raw, _, _, raw_infos = twin.step(action)
        assert np.array_equal(obs["local"], reference_pool(raw["local"], 2))
        assert venv.observation_space.contains({k: v[0] for k, v in obs.items()})
    assert dones.all()
    last = infos[0]["terminal_observation"]["local"]
    assert np.array_equal(
        last, reference_pool(raw_infos[0]["terminal_observation"]["local"][None], 2)[0]
    )
    venv.close()
    twin.close()
