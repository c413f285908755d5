"""agents/observation/frontier_features.py: the nearest frontier cells and the nearest one beside a find,
against plain numpy searches on the observations of random rollouts, and the keys' path through
the pooled view and the policy."""

import math

import numpy as np
import pytest

import mrcov_env
from agents.envs.vec_env import make_vec_env
from agents.observation.frontier_features import (
    FRONTIER_KEY,
    FRONTIER_SPACE,
    MINE_KEY,
    MINE_REACH,
    MINE_SPACE,
    frontier_features,
    geometry,
    mine_features,
)
from agents.observation.obs_pool import PooledObservationVecEnv, pool_observations, pooled_space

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


def mine_reference(local, state, geom):
    """The mine_frontier key written plainly: own-cell frontier cells with a found mine within
    MINE_REACH on the crop, the nearest of them (the first in row-major order among equals)."""
    width, height, _ = geom
    size = local.shape[2]
    out = np.zeros((len(state), 5))
    a, b = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    for k in range(len(state)):
        p = np.array([state[k, 0] * np.float64(width), state[k, 1] * np.float64(height)])
        corner = np.clip(np.floor(p), 0, (width - 1, height - 1)) - size // 2
        centres = np.stack([corner[0] + a + 0.5, corner[1] + b + 0.5], -1)
        mines = centres[local[k, 4] > 0]
        cand = centres[(local[k, 1] > 0) & (local[k, 6] > 0)]
        if not len(mines) or not len(cand):
            continue
        near = (((cand[:, None] - mines[None]) ** 2).sum(-1) <= MINE_REACH**2).sum(1)
        cand, near = cand[near > 0], near[near > 0]
        if not len(cand):
            continue
        off = cand - p
        d = np.hypot(off[:, 0], off[:, 1])
        j = int(np.argmin(d))
        out[k] = (
            *(off[j] / d[j]),
            min(d[j] / math.hypot(width, height), 1),
            1,
            min(near[j] / 10, 1),
        )
    return out


@pytest.mark.parametrize("world", ["square", "wide", "limited-comm"])
@pytest.mark.parametrize("seed", range(3))
def test_mine_frontier_equals_the_plain_search_on_random_rollouts(world, seed):
    overrides = dict(WORLDS[world], obs_local_size=32, n_mines=60, mine_layout="clustered")
    env = mrcov_env.parallel_env("thesis-multi5", **overrides)
    geom = geometry(env.scenario)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    present = 0
    while env.agents:
        batch = {k: np.stack([obs[a][k] for a in obs]) for k in ("local", "state")}
        got = mine_features(batch["local"], batch["state"], geom)
        assert got.dtype == np.float32 and MINE_SPACE.contains(got[0])
        np.testing.assert_allclose(got, mine_reference(batch["local"], batch["state"], geom),
                                   atol=1e-6)  # fmt: skip
        present += int((got[:, 3] == 1).sum())
        actions = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(actions)
    assert present > 0  # some robot had a frontier beside a find


def test_mine_frontier_needs_a_find_within_reach_of_an_own_cell_frontier():
    geom = (60.0, 60.0, 8.0)
    local = np.zeros((1, 7, 64, 64), np.uint8)
    state = np.array([[30.5 / 60, 30.5 / 60, 1, 0, 0, 1, 0]], np.float32)  # crop corner: -2
    local[0, 1, 42, 32] = local[0, 6, 42, 32] = 255  # own-cell frontier, centre (40.5, 30.5)
    local[0, 1, 36, 32] = 255  # a nearer frontier cell, not the robot's own
    assert not mine_features(local, state, geom).any()  # no find yet
    local[0, 4, 42 + 21, 32] = 255  # a find 21 m east of it: beyond MINE_REACH
    assert not mine_features(local, state, geom).any()
    local[0, 4, 42 + 20, 32] = 255  # one 20 m east: within
    local[0, 4, 42, 32 - 3] = 255  # and one 3 m south of it
    f = mine_features(local, state, geom)[0]
    np.testing.assert_allclose(f, [1, 0, 10 / math.hypot(60, 60), 1, 0.2], atol=1e-6)


def test_the_pooled_view_adds_the_mine_key_where_asked():
    inner = make_vec_env("thesis-multi5", 1, 0, dict(SMALL, max_steps=4))
    geom = geometry(mrcov_env.get_scenario("thesis-multi5", **SMALL))
    venv = PooledObservationVecEnv(inner, {"local": 2}, None, geom)
    assert venv.mine_features and not venv.frontier_features
    assert venv.observation_space == pooled_space(
        inner.observation_space, {"local": 2}, False, True
    )
    assert MINE_KEY in venv.reset() and FRONTIER_KEY not in venv.reset()
    venv.close()
