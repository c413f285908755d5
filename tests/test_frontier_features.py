"""agents/frontier_features.py: the nearest frontier cells, against a plain numpy search on the
observations of random rollouts, and the key's path through the pooled view and the policy."""

import math

import numpy as np
import pytest

import mrcov_env
from agents.frontier_features import FRONTIER_KEY, FRONTIER_SPACE, frontier_features, geometry
from agents.obs_pool import PooledObservationVecEnv, pool_observations, pooled_space
from agents.vec_env import make_vec_env

SMALL = dict(width=60, height=60, n_robots=3, obs_local_size=16, obs_global_size=8, max_steps=40)
WORLDS = {
    "square": SMALL,
    "wide": dict(SMALL, width=90, height=40),  # blocks of ceil(90 / 8) = 12 m, not the width / 8
    "tall": dict(SMALL, width=30, height=70, obs_local_size=20),
    "limited-comm": dict(SMALL, comm_range=15.0),  # each robot's own knowledge
}


def reference(local, glob, state, geom):
    """The same search written plainly: every cell's centre in metres, masked, argmin."""
    width, height, block = geom
    size = local.shape[2]
    out = np.zeros((len(state), 8))
    for k in range(len(state)):
        p = np.array([state[k, 0] * np.float64(width), state[k, 1] * np.float64(height)])
        corner = np.clip(np.floor(p), 0, (width - 1, height - 1)) - size // 2
        a, b = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
        crop_centres = np.stack([corner[0] + a + 0.5, corner[1] + b + 0.5], -1)
        g = glob.shape[2]
        a, b = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
        map_centres = np.stack([(a + 0.5) * block, (b + 0.5) * block], -1)
        for t, own in enumerate((True, False)):
            for image, centres in ((local[k], crop_centres), (glob[k], map_centres)):
                mask = (image[1] > 0) & ((image[6] > 0) if own else True)
                if mask.any():
                    off = centres[mask] - p
                    d = np.hypot(off[:, 0], off[:, 1])
                    j = int(np.argmin(d))
                    out[k, 4 * t : 4 * t + 4] = (
                        *(off[j] / d[j]),
                        min(d[j] / math.hypot(width, height), 1),
                        1,
                    )
                    break
    return out


@pytest.mark.parametrize("world", list(WORLDS))
@pytest.mark.parametrize("seed", range(3))
def test_nearest_frontier_equals_the_plain_search_on_random_rollouts(world, seed):
    overrides = WORLDS[world]
    env = mrcov_env.parallel_env("thesis-multi5", **overrides)
    geom = geometry(env.scenario)
    assert geom[2] == math.ceil(max(overrides["width"], overrides["height"]) / 8)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    from_map = 0  # own-cell targets found on the whole-map image, none being in the crop
    while env.agents:
        batch = {k: np.stack([obs[a][k] for a in obs]) for k in ("local", "global", "state")}
        got = frontier_features(batch["local"], batch["global"], batch["state"], geom)
        assert got.dtype == np.float32 and got.shape == (len(obs), 8)
        assert FRONTIER_SPACE.contains(got[0])
        np.testing.assert_allclose(got, reference(**{"local": batch["local"], "glob": batch["global"],
                                                     "state": batch["state"]}, geom=geom), atol=1e-6)  # fmt: skip
        present = got[:, 3::4] == 1
        assert np.allclose(np.hypot(got[:, 0::4], got[:, 1::4])[present], 1, atol=1e-5)
        assert not got[:, 0:4][~present[:, 0]].any()  # nothing found: all four zero
        in_crop = ((batch["local"][:, 1] > 0) & (batch["local"][:, 6] > 0)).any(axis=(1, 2))
        from_map += int((present[:, 0] & ~in_crop).sum())
        actions = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(actions)
    assert from_map > 0  # the fallback to the map was exercised


def test_the_crop_is_searched_first_and_the_map_only_where_the_crop_has_none():
    geom = (60.0, 60.0, 8.0)
    local = np.zeros((1, 7, 16, 16), np.uint8)
    glob = np.zeros((1, 7, 8, 8), np.uint8)
    state = np.array([[30.5 / 60, 30.5 / 60, 1, 0, 0, 1, 0]], np.float32)  # the crop's corner: 22
    glob[0, 1, 7, 3] = glob[0, 6, 7, 3] = 255  # far east, own cell: block centre (60, 28)
    f = frontier_features(local, glob, state, geom)[0]
    np.testing.assert_allclose(f[:4], [29.5 / math.hypot(29.5, 2.5), -2.5 / math.hypot(29.5, 2.5),
                                       math.hypot(29.5, 2.5) / math.hypot(60, 60), 1], rtol=1e-6)  # fmt: skip
    np.testing.assert_allclose(f[4:], f[:4])
    local[0, 1, 8, 12] = 255  # a frontier cell 4 m north in the crop, not in the own cell
    f = frontier_features(local, glob, state, geom)[0]
    np.testing.assert_allclose(f[4:], [0, 1, 4 / math.hypot(60, 60), 1], atol=1e-6)
    np.testing.assert_allclose(
        f[:2], [29.5 / math.hypot(29.5, 2.5), -2.5 / math.hypot(29.5, 2.5)], rtol=1e-6
    )
    glob[:] = 0
    local[0, 1] = 0
    assert not frontier_features(local, glob, state, geom).any()  # no frontier anywhere


def test_the_pooled_view_adds_the_key_and_the_vec_env_keeps_it_in_terminal_observations():
    inner = make_vec_env("thesis-multi5", 1, 0, dict(SMALL, max_steps=4))
    geom = geometry(mrcov_env.get_scenario("thesis-multi5", **SMALL))
    venv = PooledObservationVecEnv(inner, {"local": 2}, geom)
    assert venv.frontier_features and venv.observation_space[FRONTIER_KEY] == FRONTIER_SPACE
    assert venv.observation_space == pooled_space(inner.observation_space, {"local": 2}, True)
    raw = inner.reset()
    obs = venv.reset()
    np.testing.assert_array_equal(
        obs[FRONTIER_KEY], frontier_features(raw["local"], raw["global"], raw["state"], geom)
    )
    for _ in range(4):
        venv.step_async(np.zeros((venv.num_envs, 1), np.float32))
        obs, _, dones, infos = venv.step_wait()
        assert obs[FRONTIER_KEY].shape == (venv.num_envs, 8)
    assert dones.all() and all(FRONTIER_KEY in i["terminal_observation"] for i in infos)
    plain = pool_observations(raw, {"local": 2})
    assert FRONTIER_KEY not in plain
    venv.close()
