"""The ``frontier_path`` key (``Scenario.obs_frontier_path``, mrcov_env/core/paths.py): its searches
against the plain Dijkstra of ``core.reference.grid_distances`` and the exact line of sight of
``core.reference.sees`` on many random maps, then the env's key against the kernel on the world's
planes (a shared map, each robot's own knowledge, a map without walls)."""

import math

import numpy as np
import pytest
from test_line_of_sight import padded, random_walls

import mrcov_env
from mrcov_env.core import kernels as K
from mrcov_env.core import paths as P
from mrcov_env.core import reference as R
from mrcov_env.core.line_of_sight import MEMO
from mrcov_env.observations import FRONTIER_PATH_KEY


def _workspace(plane):
    size = plane.size
    return (np.zeros(size, np.int32), np.empty(size), np.empty(size, np.int64),
            np.empty(8 * size + 1), np.empty(8 * size + 1, np.int64))  # fmt: skip


@pytest.mark.parametrize("seed", range(40))
def test_search_finds_the_nearest_frontier_along_free_paths(seed):
    """Both targets' path lengths are the reference's minima (over the free frontier cells of
    the robot's Voronoi cell, and over all), the target cells are such cells, and the first leg
    ends on a shortest path to the target at a cell the robot sees (or the path's next cell)."""
    rng = np.random.default_rng(seed)
    w, h = (int(v) for v in rng.integers(4, 36, 2))
    pad = int(rng.integers(1, 4))
    blocked = random_walls(rng, w, h)
    frontier = rng.random((w, h)) < rng.choice([0.002, 0.02, 0.2])
    n = int(rng.integers(1, 6))
    positions = rng.uniform(0, 1, (n, 2)) * (w, h)
    if rng.random() < 0.5:  # on the quarter-metre grid: ties between cells, exactly
        positions = np.round(positions * 4) / 4
    positions = np.minimum(positions, (w - 1e-9, h - 1e-9))
    obstacle = padded(blocked, pad)
    fplane = np.zeros_like(obstacle)
    fplane[pad : pad + w, pad : pad + h] = np.where(frontier, 255, 0)
    labels = R.voronoi_labels(positions, w, h)
    targets, lengths = np.empty(2, np.int64), np.empty(2)
    path, memo = np.empty(obstacle.size, np.int64), np.empty((MEMO, 4), np.int64)
    mark, dist, parent, keys, cells = _workspace(obstacle)
    hp = obstacle.shape[1]
    for i in range(n):
        start = tuple(min(int(v), s - 1) for v, s in zip(positions[i], (w, h), strict=True))
        ref = R.grid_distances(blocked, start)
        cand = frontier & ~blocked
        own_cells = cand & (labels == i)
        P.search(obstacle, fplane, pad, positions, i, int(own_cells.sum()), mark, 2 * i + 1,
                 dist, parent, keys, cells, targets, lengths)  # fmt: skip
        for t, allowed in ((P.OWN, own_cells), (P.ANY, cand)):
            best = ref[allowed].min() if allowed.any() else np.inf
            if not np.isfinite(best):
                assert targets[t] == -1
                continue
            c = int(targets[t])
            x, y = c // hp - pad, c % hp - pad
            assert allowed[x, y]
            assert lengths[t] == pytest.approx(best, abs=1e-9)
            assert ref[x, y] == pytest.approx(best, abs=1e-9)
            end = int(P.waypoint(obstacle, pad, parent, c, *positions[i], path, memo))
            ex, ey = end // hp - pad, end % hp - pad
            back = R.grid_distances(blocked, (ex, ey))
            assert ref[ex, ey] + back[x, y] == pytest.approx(best, abs=1e-9)  # on a shortest path
            assert dist[end] == pytest.approx(ref[ex, ey], abs=1e-9)
            next_to_start = max(abs(ex - start[0]), abs(ey - start[1])) <= 1
            assert R.sees(blocked, positions[i], (ex, ey)) or next_to_start


def test_the_key_goes_round_a_wall_where_the_frontier_key_goes_through_it():
    """A wall across a 30 x 20 map with a door at its top: the frontier behind it is reached by
    the door, and the key says so (leg towards the door, length over the straight line)."""
    w, h, pad = 30, 20, 2
    blocked = np.zeros((w, h), bool)
    blocked[15, :16] = True  # the door: y in [16, 20)
    obstacle = padded(blocked, pad)
    fplane = np.zeros_like(obstacle)
    fplane[pad + 20, pad + 5] = 255  # a frontier cell behind the wall
    positions = np.array([[10.5, 5.5]])
    out = np.zeros((1, 8), np.float32)
    P.frontier_paths(obstacle, fplane, pad, positions, np.array([0]), out)
    ux, uy, d, ok = out[0, :4]
    assert ok == 1 and out[0, 7] == 1
    assert uy > 0.6 and ux > 0  # up, towards the door, not straight at the wall (ux = 1)
    diag = math.hypot(w, h)
    assert d * diag > 10.0 + 8.0  # far longer than the 10 m straight line
    np.testing.assert_array_equal(out[0, :4], out[0, 4:])  # the one frontier cell is its own


def test_no_frontier_gives_zeros_and_an_own_cell_without_one_only_the_other():
    obstacle = padded(np.zeros((10, 10), bool), 1)
    fplane = np.zeros_like(obstacle)
    out = np.ones((2, 8), np.float32)
    positions = np.array([[1.5, 1.5], [8.5, 8.5]])
    P.frontier_paths(obstacle, fplane, 1, positions, np.arange(2), out)
    assert not out.any()
    fplane[1 + 9, 1 + 9] = 255  # robot 1's cell only
    P.frontier_paths(obstacle, fplane, 1, positions, np.arange(2), out)
    assert not out[0, :4].any() and out[0, 7] == 1 and out[1, 3] == 1 and out[1, 7] == 1


def _rows(env, k, n):
    return slice(k * n, (k + 1) * n)


@pytest.mark.parametrize("name", ["rooms-5", "obstacles-5"])
def test_the_env_key_is_the_kernel_on_the_world(name):
    """BatchedEnv's frontier_path rows are frontier_paths on each world's planes, after steps, at
    the crop cells training reads."""
    env = mrcov_env.batched_env(name, 2, obs_frontier_path=True, obs_local_cell=4,
                                obs_global_cell=2, max_steps=50)  # fmt: skip
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(12):
        obs, *_ = env.step(rng.uniform(-1, 1, (env.num_slots, 1)).astype(np.float32))
    a = env._batch.arrays
    n = env.n_robots
    for k in range(2):
        out = np.empty((n, 8), np.float32)
        P.frontier_paths(a["planes"][k, K.OBSTACLE], a["planes"][k, K.FRONTIER],
                         env.scenario.obs_local_size // 2, a["positions"][k], np.arange(n), out)
        np.testing.assert_array_equal(obs[FRONTIER_PATH_KEY][_rows(env, k, n)], out)
    assert obs[FRONTIER_PATH_KEY][:, 3].all()  # early on, every robot has a frontier of its own


def test_without_walls_the_key_is_the_frontier_key():
    env = mrcov_env.batched_env("thesis-multi5", 2, obs_frontier=True, obs_frontier_path=True,
                                obs_local_cell=4, obs_global_cell=2)  # fmt: skip
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(8):
        obs, *_ = env.step(rng.uniform(-1, 1, (env.num_slots, 1)).astype(np.float32))
    np.testing.assert_array_equal(obs[FRONTIER_PATH_KEY], obs["frontier"])


def test_under_limited_communication_each_robot_uses_its_own_knowledge():
    """With a radio range the key of robot i is the kernel on its own frontier plane and the
    positions it knows; with everyone in range, the shared map's key."""
    kw = dict(obs_frontier_path=True, max_steps=40)
    env = mrcov_env.parallel_env("office-5", comm_range=30.0, **kw)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(2)
    for _ in range(15):
        obs, *_ = env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
    world = env.unwrapped._engine._batch.worlds[0]
    know = world.knowledge
    for i, agent in enumerate(env.possible_agents):
        out = np.empty((1, 8), np.float32)
        P.frontier_paths(world.planes[K.OBSTACLE], know.planes[i, K.FRONTIER], world.pad,
                         know.positions[i], np.array([i]), out)  # fmt: skip
        np.testing.assert_array_equal(obs[agent][FRONTIER_PATH_KEY], out[0])
    shared = mrcov_env.parallel_env("office-5", **kw)
    wide = mrcov_env.parallel_env("office-5", comm_range=1e4, **kw)
    a, _ = shared.reset(seed=1)
    b, _ = wide.reset(seed=1)
    for agent in shared.possible_agents:
        np.testing.assert_array_equal(a[agent][FRONTIER_PATH_KEY], b[agent][FRONTIER_PATH_KEY])
