"""Observations built at the resolution the learner reads (``obs_local_cell``,
``obs_global_cell``) and the frontier keys the env computes (``obs_frontier``,
``obs_mine_frontier``): bit-identical to pooling the 1 m observation with ``agents.observation.obs_pool`` and
searching it with ``agents.observation.frontier_features``, on many random worlds."""

import math

import numpy as np
import pytest

from agents.observation.frontier_features import frontier_features, mine_features
from agents.observation.obs_pool import pool_observations
from mrcov_env import Scenario
from mrcov_env.batched import BatchedEnv
from mrcov_env.core import kernels as K
from mrcov_env.observations import (
    FRONTIER,
    FRONTIER_KEY,
    MINE_KEY,
    _frontier_world,
    _write_frontier,
    frontier_geometry,
    observed_sizes,
    scenario_encoder,
)

N_WORLDS = 24


def _divisors(n: int) -> list[int]:
    return [d for d in range(1, n + 1) if n % d == 0]


def random_fields(rng: np.random.Generator, case: int) -> dict:
    """A random small scenario: odd sides, obstacles, the sector sensor, limited communication,
    clustered mines, robots started at the map's corners and edges, coincident robots."""
    width, height = (int(v) for v in rng.integers(15, 80, size=2))
    size = 2 * int(rng.integers(4, 24))
    g = int(rng.integers(4, 24))
    n = int(rng.integers(1, 8))
    fields = dict(
        width=width, height=height, n_robots=n, n_mines=int(rng.integers(0, 60)),
        vision_radius=float(rng.uniform(2.0, 15.0)), speed=float(rng.uniform(0.5, 6.0)),
        obs_local_size=size, obs_global_size=g, max_steps=int(rng.integers(10, 40)),
        collision_distance=float(rng.uniform(0, 3)),
        obs_local_cell=int(rng.choice(_divisors(size))),
        obs_global_cell=int(rng.choice(_divisors(g))),
        obs_frontier=True, obs_mine_frontier=True, start_positions="random",
        obstacles=tuple((float(rng.uniform(0, width)), float(rng.uniform(0, height)),
                         float(rng.uniform(2, 6))) for _ in range(int(rng.integers(0, 4)))),
    )  # fmt: skip
    if case % 4 == 1:
        fields["sensor"] = "sector"
    if case % 4 == 2:
        fields["comm_range"] = float(rng.uniform(5, 40))
    if case % 3 == 0:
        fields.update(mine_layout="clustered", mine_cluster_sigma=5.0)
    if case % 5 == 0:  # at the corners and edges, two of them on the same spot
        edges = [(0.2, 0.3), (width - 0.1, height - 0.4), (0.5, height - 0.01), (width - 0.5, 3.0)]
        points = [edges[i % len(edges)] for i in range(n)]
        if n > 1:
            points[1] = points[0]
        fields.update(start_positions=tuple(points), obstacles=())
    return fields


def fine_twin(fields: dict) -> dict:
    return dict(fields, obs_local_cell=1, obs_global_cell=1, obs_frontier=False,
                obs_mine_frontier=False)  # fmt: skip


def assert_pooled(coarse: dict, fine: dict, scenario: Scenario, where: str) -> None:
    pools = {"local": scenario.obs_local_cell, "global": scenario.obs_global_cell}
    geom = frontier_geometry(scenario)
    expected = pool_observations(fine, pools, geom, geom)
    assert set(coarse) == set(expected), where
    for key, value in expected.items():
        assert coarse[key].dtype == value.dtype and coarse[key].shape == value.shape, (where, key)
        assert np.array_equal(coarse[key], value), (where, key)


@pytest.mark.parametrize("case", range(N_WORLDS))
def test_coarse_observations_are_the_pooled_1m_ones_and_the_keys_the_searched_ones(case):
    rng = np.random.default_rng(case)
    fields = random_fields(rng, case)
    k = int(rng.choice([1, 2, 5]))  # 5 worlds: the parallel kernels too
    coarse = BatchedEnv("thesis-multi5", k, **fields)
    fine = BatchedEnv("thesis-multi5", k, **fine_twin(fields))
    s = coarse.scenario
    assert coarse.single_observation_space == scenario_encoder(s).space
    assert coarse.single_observation_space["local"].shape[1:] == (observed_sizes(s)[0],) * 2
    obs_c, _ = coarse.reset(seed=case)
    obs_f, _ = fine.reset(seed=case)
    assert_pooled(obs_c, obs_f, s, "reset")
    present = np.zeros(3, int)  # own-cell frontier on the crop, on the map only, mine key
    for t in range(s.max_steps + 3):  # past an episode's end: the auto-reset's observation
        actions = rng.uniform(-1, 1, (coarse.num_slots, 1)).astype(np.float32)
        obs_c, rew_c, term_c, trunc_c, info_c = coarse.step(actions)
        obs_f, rew_f, *_, info_f = fine.step(actions)
        assert np.array_equal(rew_c, rew_f)
        assert_pooled(obs_c, obs_f, s, f"step {t}")
        if info_c["final"].any():
            assert_pooled(info_c["final_obs"], info_f["final_obs"], s, f"final obs {t}")
        assert coarse.single_observation_space.contains({key: v[0] for key, v in obs_c.items()})
        f = obs_c[FRONTIER_KEY]
        present += [int((f[:, 3] == 1).sum()), int(((f[:, 3] == 1) & (f[:, 7] == 1)).sum()),
                    int((obs_c[MINE_KEY][:, 3] == 1).sum())]  # fmt: skip
    assert np.array_equal(coarse.state(), fine.state())  # the critic's state keeps the G x G map
    assert present[0] > 0


def test_the_rollouts_exercise_the_keys_map_search_and_mines():
    """Across the random worlds, every branch of the keys is met: an own-cell frontier found on
    the map image only (none on the crop), and a frontier beside a find."""
    on_map = beside = 0
    for case in range(8):
        rng = np.random.default_rng(100 + case)
        fields = dict(random_fields(rng, case), n_mines=60, mine_layout="clustered",
                      mine_cluster_sigma=4.0, obs_local_size=8, vision_radius=3.0)  # fmt: skip
        fields["obs_local_cell"] = int(rng.choice([1, 2, 4, 8]))
        env = BatchedEnv("thesis-multi5", 2, **fields)
        fine = BatchedEnv("thesis-multi5", 2, **fine_twin(fields))
        env.reset(seed=case)
        fine.reset(seed=case)
        for _ in range(env.scenario.max_steps):
            actions = rng.uniform(-1, 1, (env.num_slots, 1)).astype(np.float32)
            obs, *_ = env.step(actions)
            raw, *_ = fine.step(actions)
            assert_pooled(obs, raw, env.scenario, f"case {case}")
            geom = frontier_geometry(env.scenario)
            in_crop = frontier_features(raw["local"], raw["global"] * 0, raw["state"], geom)
            on_map += int(((obs[FRONTIER_KEY][:, 3] == 1) & (in_crop[:, 3] == 0)).sum())
            beside += int((obs[MINE_KEY][:, 3] == 1).sum())
            np.testing.assert_array_equal(
                obs[MINE_KEY], mine_features(raw["local"], raw["state"], geom)
            )
    assert on_map > 0 and beside > 0


@pytest.mark.parametrize("seed", range(40))
def test_own_cell_intervals_are_the_own_cell_crop(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 9))
    positions = rng.uniform(-10, 60, (n, 2))
    if n > 2:
        positions[1] = positions[0]  # coincident robots: ties to the lower index
        positions[2, 0] = positions[0, 0]  # on a common vertical: a zero slope
    if seed % 3 == 0:
        positions = np.round(positions)  # on cell corners: bisectors through cell centres
    sx, sy = (int(v) for v in rng.integers(1, 40, 2))
    sx = sy  # own_cell_crop's crops are square
    x0, y0 = (int(v) for v in rng.integers(-15, 50, 2))
    lo, hi = np.empty(sx, np.int64), np.empty(sx, np.int64)
    for i in range(n):
        out = np.zeros((sx, sy), np.uint8)
        K.own_cell_crop(positions, i, x0, y0, out)
        K.own_intervals(positions, i, x0, y0, sx, sy, lo, hi)
        b = np.arange(sy)
        mine = np.where((lo[:, None] <= b) & (b <= hi[:, None]), 255, 0)
        assert np.array_equal(mine, out), f"robot {i}"


def test_cells_and_keys_are_validated():
    with pytest.raises(ValueError, match=r"obs_local_cell = 3 is invalid with obs_local_size = 64"):
        Scenario(obs_local_cell=3)
    with pytest.raises(ValueError, match=r"obs_global_cell = 5 is invalid"):
        Scenario(obs_global_cell=5)
    with pytest.raises(ValueError, match="obs_local_cell"):
        Scenario(obs_local_cell=0)
    with pytest.raises(TypeError, match="obs_frontier"):
        Scenario(obs_frontier="yes")
    with pytest.raises(ValueError, match="obs_frontier = True is invalid with obs_mode='flat'"):
        Scenario(obs_frontier=True, obs_mode="flat")
    with pytest.raises(ValueError, match="obs_global_size = 36 is invalid with obs_mode='image'"):
        Scenario(obs_mode="image", obs_local_cell=4)  # 16 x 16 crop, 36 x 36 map
    s = Scenario(obs_mode="image", obs_local_cell=2, obs_global_cell=2)  # 32, 18
    assert scenario_encoder(s).space.shape == (21, 32, 32)
    assert Scenario().obs_local_cell == Scenario().obs_global_cell == 1


@pytest.mark.parametrize("mode", ["flat", "image"])
def test_the_box_modes_lay_out_the_coarse_parts(mode):
    fields = dict(width=50, height=40, n_robots=3, obs_local_size=16, obs_global_size=8,
                  obs_local_cell=2, obs_global_cell=2)  # fmt: skip
    boxed = BatchedEnv("thesis-multi5", 2, obs_mode=mode, **fields)
    parts = BatchedEnv("thesis-multi5", 2, **fields)
    got, _ = boxed.reset(seed=4)
    obs, _ = parts.reset(seed=4)
    want = scenario_encoder(boxed.scenario).encode(obs["local"], obs["global"], obs["state"])
    assert np.array_equal(got, want) and boxed.single_observation_space.contains(got[0])


def test_parallel_env_at_coarse_cells_passes_the_pettingzoo_api_test():
    from pettingzoo.test import parallel_api_test

    import mrcov_env

    env = mrcov_env.parallel_env("thesis-multi5", width=40, height=30, n_robots=3, max_steps=20,
                                 obs_local_size=16, obs_global_size=8, obs_local_cell=4,
                                 obs_global_cell=2, obs_frontier=True,
                                 obs_mine_frontier=True)  # fmt: skip
    space = env.observation_space("robot_0")
    assert space["local"].shape == (7, 4, 4) and space["global"].shape == (7, 4, 4)
    assert space[FRONTIER_KEY].shape == (8,) and space[MINE_KEY].shape == (5,)
    parallel_api_test(env, num_cycles=30)


def scanned_frontier(plane, gplanes, labels, i, x0, y0, size, lo, hi, state, width, height,
                     block):  # fmt: skip
    """The env's frontier key written plainly: every cell of the crop, then (where the crop has
    no own-cell frontier) of the map, in increasing (a, b), a strictly nearer cell replacing."""
    px, py = float(state[0]) * width, float(state[1]) * height
    cx0 = min(max(math.floor(px), 0.0), width - 1.0) - size // 2
    cy0 = min(max(math.floor(py), 0.0), height - 1.0) - size // 2
    crop, on_map = np.full((2, 3), np.inf), np.full((2, 3), np.inf)
    for a in range(size):
        for b in range(size):
            if plane[FRONTIER, x0 + a, y0 + b]:
                dx, dy = cx0 + (a + 0.5) * 1.0 - px, cy0 + (b + 0.5) * 1.0 - py
                for t, ok in ((0, lo[a] <= b <= hi[a]), (1, True)):
                    if ok and dx * dx + dy * dy < crop[t, 0]:
                        crop[t] = dx * dx + dy * dy, dx, dy
    if crop[0, 0] == np.inf:
        g = gplanes.shape[1]
        for a in range(g):
            for b in range(g):
                if gplanes[FRONTIER, a, b]:
                    dx, dy = 0.0 + (a + 0.5) * block - px, 0.0 + (b + 0.5) * block - py
                    for t, ok in ((0, labels[a, b] == i), (1, True)):
                        if ok and dx * dx + dy * dy < on_map[t, 0]:
                            on_map[t] = dx * dx + dy * dy, dx, dy
    out = np.zeros(8, np.float32)
    _write_frontier(crop, on_map, math.hypot(width, height), out)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_the_env_frontier_search_finds_what_a_plain_scan_of_every_cell_finds(seed):
    """``_frontier_world`` (the env's ``frontier`` key, from the world's planes, the own cell's
    intervals and the map's labels) against the plain scan, on random planes, sparse to dense,
    with robots on cell corners and centres (equal distances on both sides), random own-cell
    intervals (some empty) and labels."""
    rng = np.random.default_rng(seed)
    ties = 0
    for _ in range(60):
        width, height = (int(v) for v in rng.integers(6, 50, 2))
        size = 2 * int(rng.integers(2, 14))
        pad = size // 2
        density = float(rng.choice([0.005, 0.05, 0.3, 0.9]))
        plane = np.zeros((5, width + 2 * pad, height + 2 * pad), np.uint8)
        plane[FRONTIER, pad:-pad, pad:-pad] = (rng.random((width, height)) < density) * 255
        g = int(rng.integers(3, 12))
        gplanes = np.zeros((5, g, g), np.uint8)
        gplanes[FRONTIER] = (rng.random((g, g)) < density) * 255
        n = int(rng.integers(1, 6))
        labels = rng.integers(0, n, (g, g)).astype(np.int32)
        i = int(rng.integers(0, n))
        block = float(math.ceil(max(width, height) / g))
        pos = rng.uniform(0, (width, height)) * np.array([1.0, 1.0])
        kind = rng.integers(0, 3)  # anywhere, on a cell corner, on a cell centre
        if kind:
            pos = np.floor(pos) + (0.5 if kind == 2 else 0.0)
        state = np.zeros(7, np.float32)
        state[:2] = pos / (width, height)
        px, py = float(state[0]) * width, float(state[1]) * height
        x0 = int(min(max(math.floor(px), 0), width - 1)) - size // 2 + pad
        y0 = int(min(max(math.floor(py), 0), height - 1)) - size // 2 + pad
        lo = rng.integers(0, size, size)
        hi = np.minimum(lo + rng.integers(-3, size, size), size - 1)
        got = np.zeros(8, np.float32)
        _frontier_world(plane, gplanes, labels, i, x0, y0, size, lo, hi, state, float(width),
                        float(height), block, got)  # fmt: skip
        want = scanned_frontier(plane, gplanes, labels, i, x0, y0, size, lo, hi, state,
                                float(width), float(height), block)  # fmt: skip
        assert np.array_equal(got, want), (seed, width, height, size, pos)
        ties += int(kind > 0 and want[3] == 1)
    assert ties > 0
