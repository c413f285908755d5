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
from mrcov_env.observations import FRONTIER_PATH_KEY


def row(cells, n_robots):
    """One row of the floods' work arrays, what one frontier_paths call takes."""
    return P.scratch_row(P.path_scratch(cells, n_robots), 0)


@pytest.mark.parametrize("seed", range(40))
def test_the_floods_find_the_nearest_frontier_along_free_paths(seed):
    """Against the reference's per-robot Dijkstra: ANY's path length is the minimum over the free
    frontier cells; OWN's over those of the robot's geodesic cell (no other robot nearer by
    path; equal paths go to the lower index, so a cell within rounding of a tie may go either
    way); the first leg ends on a shortest path to the target at a cell the robot sees (or on
    the path's second cell), and the rest is the path from there."""
    rng = np.random.default_rng(seed)
    w, h = (int(v) for v in rng.integers(4, 36, 2))
    pad = int(rng.integers(1, 4))
    blocked = random_walls(rng, w, h)
    frontier = rng.random((w, h)) < rng.choice([0.002, 0.02, 0.2])
    n = int(rng.integers(1, 6))
    positions = rng.uniform(0, 1, (n, 2)) * (w, h)
    if rng.random() < 0.5:  # on the quarter-metre grid: robots sharing cells, ties exactly
        positions = np.round(positions * 4) / 4
    positions = np.minimum(positions, (w - 1e-9, h - 1e-9))
    obstacle = padded(blocked, pad)
    fplane = np.zeros_like(obstacle)
    fplane[pad : pad + w, pad : pad + h] = np.where(frontier, 255, 0)
    hp = obstacle.shape[1]
    robots = np.arange(n) if rng.random() < 0.7 else np.array([int(rng.integers(n))])
    k = len(robots)
    targets, ends = np.empty((k, 2), np.int64), np.empty((k, 2), np.int64)
    lengths, rests = np.empty((k, 2)), np.empty((k, 2))
    scratch = row(obstacle.size + int(rng.integers(3)), n)  # a larger one serves too
    P.key_cells(obstacle, fplane, pad, positions, robots, targets, lengths, ends, rests, scratch)
    starts = [tuple(min(int(v), s - 1) for v, s in zip(p, (w, h), strict=True)) for p in positions]
    ref = np.stack([R.grid_distances(blocked, s) for s in starts])  # (N, W, H)
    cand = frontier & ~blocked
    tol = 1e-9
    for j, i in enumerate(robots):
        others = np.delete(ref, i, axis=0).min(axis=0) if n > 1 else np.full((w, h), np.inf)
        surely = cand & (ref[i] < others - tol)  # i's for certain
        maybe = cand & (ref[i] <= others + tol) & np.isfinite(ref[i])
        for t, strict, loose in ((P.OWN, surely, maybe), (P.ANY, cand, cand)):
            reach = loose & np.isfinite(ref[i])
            if not reach.any():
                assert targets[j, t] == -1
                continue
            c = int(targets[j, t])
            assert c >= 0, (t, "a reachable target was missed")
            x, y = c // hp - pad, c % hp - pad
            assert loose[x, y]
            assert lengths[j, t] == pytest.approx(ref[i, x, y], abs=tol)
            if strict.any():
                assert lengths[j, t] <= ref[i][strict].min() + tol
            if t == P.ANY:
                assert lengths[j, t] == pytest.approx(ref[i][cand].min(), abs=tol)
            end = int(ends[j, t])
            ex, ey = end // hp - pad, end % hp - pad
            back = R.grid_distances(blocked, (ex, ey))
            assert ref[i, ex, ey] + back[x, y] == pytest.approx(lengths[j, t], abs=tol)
            assert rests[j, t] == pytest.approx(back[x, y], abs=tol)
            next_to_start = max(abs(ex - starts[i][0]), abs(ey - starts[i][1])) <= 1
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
    P.frontier_paths(obstacle, fplane, pad, positions, np.array([0]), out,
                     row(obstacle.size, 1))  # fmt: skip
    ux, uy, d, ok = out[0, :4]
    assert ok == 1 and out[0, 7] == 1
    assert uy > 0.6 and ux > 0  # up, towards the door, not straight at the wall (ux = 1)
    diag = math.hypot(w, h)
    assert d * diag > 10.0 + 8.0  # far longer than the 10 m straight line
    np.testing.assert_array_equal(out[0, :4], out[0, 4:])  # the one frontier cell is its own


def test_a_scratch_smaller_than_the_map_is_refused():
    obstacle = padded(np.zeros((10, 10), bool), 1)
    fplane = np.zeros_like(obstacle)
    fplane[5, 5] = 255
    out = np.zeros((1, 8), np.float32)
    with pytest.raises(ValueError, match="path scratch is smaller"):
        P.frontier_paths(obstacle, fplane, 1, np.array([[1.5, 1.5]]), np.array([0]), out,
                         row(obstacle.size - 1, 1))  # fmt: skip


def test_no_frontier_gives_zeros_and_an_own_cell_without_one_only_the_other():
    obstacle = padded(np.zeros((10, 10), bool), 1)
    fplane = np.zeros_like(obstacle)
    out = np.ones((2, 8), np.float32)
    positions = np.array([[1.5, 1.5], [8.5, 8.5]])
    scratch = row(obstacle.size, 2)
    P.frontier_paths(obstacle, fplane, 1, positions, np.arange(2), out, scratch)
    assert not out.any()
    fplane[1 + 9, 1 + 9] = 255  # robot 1's cell only
    P.frontier_paths(obstacle, fplane, 1, positions, np.arange(2), out, scratch)
    assert not out[0, :4].any() and out[0, 7] == 1 and out[1, 3] == 1 and out[1, 7] == 1


def _rows(env, k, n):
    return slice(k * n, (k + 1) * n)


@pytest.mark.parametrize("parallel", [True, False], ids=["threads", "serial"])
@pytest.mark.parametrize("name", ["rooms-5", "obstacles-5"])
def test_the_env_key_is_the_kernel_on_the_world(name, parallel):
    """BatchedEnv's frontier_path rows are frontier_paths on each world's planes, after steps, at
    the crop cells training reads: on numba's threads (a scratch row each) and in the caller's."""
    env = mrcov_env.batched_env(name, 2, obs_frontier_path=True, obs_local_cell=4,
                                obs_global_cell=2, max_steps=50, parallel=parallel)  # fmt: skip
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(12):
        obs, *_ = env.step(rng.uniform(-1, 1, (env.num_slots, 1)).astype(np.float32))
    a = env._batch.arrays
    n = env.n_robots
    for k in range(2):
        out = np.empty((n, 8), np.float32)
        P.frontier_paths(a["planes"][k, K.OBSTACLE], a["planes"][k, K.FRONTIER],
                         env.scenario.obs_local_size // 2, a["positions"][k], np.arange(n), out,
                         row(a["planes"][k, K.OBSTACLE].size, n))  # fmt: skip
        np.testing.assert_array_equal(obs[FRONTIER_PATH_KEY][_rows(env, k, n)], out)
    assert obs[FRONTIER_PATH_KEY][:, 3].any() and obs[FRONTIER_PATH_KEY][:, 7].all()  # early on


def test_without_walls_the_key_is_the_frontier_key():
    env = mrcov_env.batched_env("thesis-multi5", 2, obs_frontier=True, obs_frontier_path=True,
                                obs_local_cell=4, obs_global_cell=2)  # fmt: skip
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(8):
        obs, *_ = env.step(rng.uniform(-1, 1, (env.num_slots, 1)).astype(np.float32))
    np.testing.assert_array_equal(obs[FRONTIER_PATH_KEY], obs["frontier"])


def test_without_walls_under_limited_communication_the_key_is_the_frontier_key():
    env = mrcov_env.parallel_env("comm-5", obs_frontier=True, obs_frontier_path=True,
                                 max_steps=20)  # fmt: skip
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(3)
    for _ in range(6):
        obs, *_ = env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
    for agent in env.agents:
        np.testing.assert_array_equal(obs[agent][FRONTIER_PATH_KEY], obs[agent]["frontier"])
    alone = mrcov_env.parallel_env("comm-5", obs_frontier_path=True, max_steps=20)
    first, _ = alone.reset(seed=2)
    again = mrcov_env.parallel_env("comm-5", obs_frontier=True, obs_frontier_path=True,
                                   max_steps=20).reset(seed=2)[0]  # fmt: skip
    for agent in alone.possible_agents:  # computed without the frontier key, the same values
        np.testing.assert_array_equal(first[agent][FRONTIER_PATH_KEY],
                                      again[agent][FRONTIER_PATH_KEY])  # fmt: skip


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
                         know.positions[i], np.array([i]), out,
                         row(world.planes[K.OBSTACLE].size, len(know.positions[i])))  # fmt: skip
        np.testing.assert_array_equal(obs[agent][FRONTIER_PATH_KEY], out[0])
    shared = mrcov_env.parallel_env("office-5", **kw)
    wide = mrcov_env.parallel_env("office-5", comm_range=1e4, **kw)
    a, _ = shared.reset(seed=1)
    b, _ = wide.reset(seed=1)
    for agent in shared.possible_agents:
        np.testing.assert_array_equal(a[agent][FRONTIER_PATH_KEY], b[agent][FRONTIER_PATH_KEY])
