"""The batched env (``mrcov_env.batched``) against K single envs: world k of a batch seeded s is
``parallel_env`` reset with s + k, step by step and to the bit (observations, rewards, flags,
infos, state), through episode ends and auto-resets, on many random scenarios; and its errors."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import mrcov_env
from mrcov_env.batched import BatchedEnv, batched_env
from mrcov_env.scenario import KINEMATICS, MINE_LAYOUTS, OBS_MODES, SENSORS


def _random_overrides(seed: int) -> dict:
    """A small random scenario: obstacles, sensors, kinematics, actions, observations, rewards."""
    rng = np.random.default_rng([seed, 13])
    w, h = int(rng.integers(24, 70)), int(rng.integers(24, 70))
    kin = str(rng.choice(KINEMATICS))
    ov = {
        "width": w,
        "height": h,
        "n_robots": int(rng.integers(1, 6)),
        "n_mines": int(rng.integers(0, 30)),
        "mine_layout": str(rng.choice(MINE_LAYOUTS)),
        "sensor": str(rng.choice(SENSORS)),
        "kinematics": kin,
        "vision_radius": float(rng.uniform(2.0, 12.0)),
        "speed": float(rng.uniform(0.5, 3.0)),
        "obs_local_size": int(rng.choice([8, 16, 24])),
        "obs_global_size": int(rng.choice([4, 8])),
        "obs_mode": str(rng.choice(OBS_MODES)),
        "reward_mode": str(rng.choice(["individual", "team"])),
        "goal_coverage": float(rng.choice([1.0, 0.3, 0.6])),
        "goal_all_mines": bool(rng.random() < 0.2),
        "max_steps": int(rng.integers(10, 40)),
        "start_positions": str(rng.choice(["line", "spread", "random"])),
        "start_jitter": float(rng.choice([0.0, 3.0])),
        "vig_mode": str(rng.choice(["density", "unit"])),
        "vig_radius": float(rng.uniform(2.0, 8.0)),
        "collision_distance": float(rng.uniform(0.5, 6.0)),
    }
    if rng.random() < 0.5:
        ov["obstacles"] = tuple(
            (float(rng.uniform(0, w)), float(rng.uniform(0, h)), float(rng.uniform(1, 5)))
            for _ in range(int(rng.integers(1, 4)))
        )
        ov["start_positions"] = "random"
    if kin == "unicycle" and rng.random() < 0.3:
        ov["discrete_turns"] = int(rng.choice([3, 5]))
    elif kin == "unicycle" and rng.random() < 0.4:
        ov["speed_control"] = True
    if kin == "diffdrive" and rng.random() < 0.5:
        ov["action_mode"] = "torque"
    return ov


def _actions(space, count: int, rng: np.random.Generator) -> np.ndarray:
    if hasattr(space, "n"):
        return rng.integers(0, space.n, size=count)
    return rng.uniform(-1.3, 1.3, size=(count, *space.shape)).astype(np.float32)


def _row(obs, r: int):
    return {k: v[r] for k, v in obs.items()} if isinstance(obs, dict) else obs[r]


def _assert_obs_equal(single, batch_row, where: str) -> None:
    if isinstance(single, dict):
        for key in single:
            assert np.array_equal(single[key], batch_row[key]), f"{where}: {key}"
    else:
        assert np.array_equal(single, batch_row), where


def assert_matches_single_envs(scenario="thesis-multi5", k=3, steps=40, seed=5, **overrides):
    """Step a batch and k single envs with the same actions; everything must agree exactly."""
    batch = BatchedEnv(scenario, n_envs=k, **overrides)
    singles = [mrcov_env.parallel_env(scenario, **overrides) for _ in range(k)]
    n = batch.n_robots
    obs, info = batch.reset(seed=seed)
    first = [env.reset(seed=seed + j) for j, env in enumerate(singles)]
    for j, (o, inf) in enumerate(first):
        for i, a in enumerate(singles[j].possible_agents):
            _assert_obs_equal(o[a], _row(obs, j * n + i), f"reset, world {j}, {a}")
            assert inf[a]["coverage"] == info["coverage"][j]
    rng = np.random.default_rng(seed)
    ends = 0
    for t in range(steps):
        acts = _actions(batch.single_action_space, k * n, rng)
        obs, rewards, terminated, truncated, info = batch.step(acts)
        ended = list(np.flatnonzero(info["final"]))
        for j, env in enumerate(singles):
            agents = env.possible_agents
            o, r, te, tr, inf = env.step({a: acts[j * n + i] for i, a in enumerate(agents)})
            where = f"step {t}, world {j}"
            assert te[agents[0]] == terminated[j] and tr[agents[0]] == truncated[j], where
            if j in ended:
                ends += 1
                e = ended.index(j)
                for i, a in enumerate(agents):
                    _assert_obs_equal(o[a], _row(info["final_obs"], e * n + i), where + " final")
                    assert inf[a]["coverage"] == info["final_info"]["coverage"][e], where
                    assert inf[a]["distance"] == info["final_info"]["distance"][e, i], where
                assert np.array_equal(env.state(), info["final_state"][e]), where
                o, inf = env.reset()
            for i, a in enumerate(agents):
                assert r[a] == rewards[j * n + i], f"{where}, {a} reward"
                _assert_obs_equal(o[a], _row(obs, j * n + i), f"{where}, {a}")
                assert inf[a]["coverage"] == info["coverage"][j], where
                assert inf[a]["mines_found"] == info["mines_found"][j], where
                assert inf[a]["distance"] == info["distance"][j, i], where
                assert inf[a]["collisions"] == info["collisions"][j, i], where
                if "known_coverage" in inf[a]:  # limited communication
                    assert inf[a]["known_coverage"] == info["known_coverage"][j, i], where
                    assert inf[a]["known_mines"] == info["known_mines"][j, i], where
                    links = np.flatnonzero(info["links"][j, i])
                    assert inf[a]["neighbours"] == [agents[m] for m in links], where
            assert np.array_equal(env.state(), batch.state()[j]), where
            np.testing.assert_array_equal(
                env.world.gain, batch.world(j).gain, err_msg=where + " gain"
            )
    return ends


@pytest.mark.parametrize("case", range(80))
def test_random_scenarios_match_single_envs(case):
    ends = assert_matches_single_envs(k=3, steps=45, seed=case, **_random_overrides(case))
    assert ends > 0  # max_steps <= 40 < steps: every world ended at least once


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"obs_mode": "flat"},
        {"obs_mode": "image", "obs_global_size": 36},
        {"sensor": "sector"},
        {"kinematics": "holonomic"},
        {"speed_control": True},
        {"kinematics": "diffdrive"},
        {"comm_range": 60.0, "comm_loss": 0.2},
    ],
    ids=lambda ov: ",".join(f"{k}={v}" for k, v in ov.items()) or "default",
)
def test_presets_match_single_envs(overrides):
    assert_matches_single_envs("thesis-multi5", k=2, steps=12, max_steps=8, **overrides)


def test_map_file_preset_matches_single_envs():
    assert_matches_single_envs("office-5", k=2, steps=10, max_steps=6)


def test_max_episode_steps_truncates_sooner_and_keeps_time_left():
    batch = BatchedEnv("thesis-multi5", n_envs=2, max_episode_steps=3, max_steps=50)
    batch.reset(seed=0)
    acts = np.zeros((10, 1), np.float32)
    for _ in range(2):
        _, _, term, trunc, info = batch.step(acts)
        assert not trunc.any() and not info["final"].any()
    obs, _, term, trunc, info = batch.step(acts)
    assert trunc.all() and not term.any() and info["final"].all()
    assert np.allclose(info["final_obs"]["state"][:, 5], 1 - 3 / 50)  # time_left of max_steps
    assert (info["episode_step"] == 0).all() and np.allclose(obs["state"][:, 5], 1.0)


def test_the_episode_end_rule_equals_its_numpy_expression_on_random_states():
    """The step's episode-end kernel against the numpy expression it replaced, on random counts
    (goals met, missed and exactly met), mine finds, goals and limits."""
    from mrcov_env.batched import _episode_ends

    rng = np.random.default_rng(3)
    for _ in range(200):
        k, m = int(rng.integers(1, 9)), int(rng.integers(0, 6))
        n_free = rng.integers(1, 400, k)
        counts = np.stack([rng.integers(0, 401, k), rng.integers(0, 30, k)], axis=1)
        counts[rng.random(k) < 0.3, 0] = n_free[0]  # some exactly at the free cells
        found = rng.integers(0, m + 1, k)
        goal, all_mines, limit = float(rng.choice([0.5, 0.9, 1.0])), bool(rng.random() < 0.5), 17
        terminated = counts[:, 0] >= goal * n_free
        if all_mines:
            terminated |= found == m
        truncated = ~terminated & (counts[:, 1] >= limit)
        ends = _episode_ends(counts, found, n_free, goal, all_mines, m, limit)
        for got, want in zip(ends, (terminated, truncated, terminated | truncated), strict=True):
            assert got.dtype == np.bool_ and np.array_equal(got, want)


@pytest.mark.parametrize("mode", ["dict", "flat", "image"])
def test_observations_are_two_buffers_valid_until_the_step_after_next(mode):
    batch = BatchedEnv("thesis-multi5", n_envs=2, obs_mode=mode, obs_global_size=36)

    def parts(obs):
        return obs if isinstance(obs, dict) else {None: obs}

    first = parts(batch.reset(seed=1)[0])
    kept = {k: v.copy() for k, v in first.items()}
    acts = np.ones((10, 1), np.float32)
    second = parts(batch.step(acts)[0])
    for key in kept:
        assert np.array_equal(first[key], kept[key])  # not overwritten by the next step
        assert not np.shares_memory(second[key], first[key])
    third = parts(batch.step(acts)[0])
    assert all(np.shares_memory(third[k], first[k]) for k in kept)  # the buffers in turn


def test_seed_sequences_and_continuing_generators():
    a = BatchedEnv("thesis-multi5", n_envs=3)
    b = BatchedEnv("thesis-multi5", n_envs=3)
    oa, _ = a.reset(seed=[7, 8, 9])
    ob, _ = b.reset(seed=7)
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    oa, _ = a.reset()  # no seed: each world's generator goes on
    ob, _ = b.reset()
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)


def test_resetting_some_worlds_leaves_the_others_running():
    batch = BatchedEnv("thesis-multi5", n_envs=3)
    other = BatchedEnv("thesis-multi5", n_envs=3)
    batch.reset(seed=0)
    other.reset(seed=0)
    acts = np.full((15, 1), 0.2, np.float32)
    for _ in range(4):
        batch.step(acts)
        other.step(acts)
    obs, info = batch.reset(seed=[40], worlds=np.array([False, True, False]))
    assert list(info["episode_step"]) == [4, 0, 4]
    fresh, _ = BatchedEnv("thesis-multi5", n_envs=1).reset(seed=40)
    assert all(np.array_equal(obs[k][5:10], fresh[k]) for k in obs)
    kept = other.observe()
    assert all(np.array_equal(obs[k][:5], kept[k][:5]) for k in obs)
    with pytest.raises(ValueError, match="distinct indices"):
        batch.reset(worlds=[0, 3])
    with pytest.raises(TypeError, match="sequence of 2"):
        batch.reset(seed=[1], worlds=[0, 2])
    assert [batch.world(k).step_count for k in range(3)] == [4, 0, 4]  # unchanged


@pytest.mark.parametrize(
    ("preset", "overrides"),
    [
        ("thesis-multi5", {"sensor": "sector"}),
        ("thesis-multi5", {"comm_range": 50.0, "comm_loss": 0.3}),
        ("rooms-5", {}),  # a new generated map (and free-cell count) at every reset
    ],
)
def test_pickled_batch_continues_identically(preset, overrides):
    batch = batched_env(preset, n_envs=2, max_episode_steps=4, **overrides)
    batch.reset(seed=3)
    acts = np.full((10, 1), 0.3, np.float32)
    batch.step(acts)
    clone = pickle.loads(pickle.dumps(batch))
    for _ in range(10):  # through two resets
        o1, r1, term1, trunc1, info1 = batch.step(acts)
        o2, r2, term2, trunc2, info2 = clone.step(acts)
        assert np.array_equal(r1, r2) and all(np.array_equal(o1[k], o2[k]) for k in o1)
        assert np.array_equal(term1, term2) and np.array_equal(trunc1, trunc2)
        assert np.array_equal(info1["coverage"], info2["coverage"])


@pytest.mark.parametrize(
    ("overrides", "actions", "error", "match"),
    [
        ({}, np.zeros((9, 1)), ValueError, r"shape \(9, 1\)"),
        ({}, np.zeros((10, 2)), ValueError, "expected"),
        ({}, np.array([[0.0]] * 7 + [[np.nan]] + [[0.0]] * 2), ValueError, "world 1, robot_2"),
        ({}, np.array([["a"]] * 10), TypeError, "numeric"),
        ({}, np.zeros((10, 1), bool), TypeError, "numeric"),
        ({"discrete_turns": 3}, np.array([0] * 6 + [5] + [0] * 3), ValueError, "world 1, robot_1"),
        ({"discrete_turns": 3}, np.zeros(10), TypeError, "integers"),
        ({"kinematics": "holonomic"}, np.full((2, 5, 3), np.inf), ValueError, "world 0, robot_0"),
    ],
)
def test_bad_actions_name_the_world_and_robot_and_change_nothing(overrides, actions, error, match):
    batch = BatchedEnv("thesis-multi5", n_envs=2, **overrides)
    batch.reset(seed=0)
    before = batch.state().copy()
    with pytest.raises(error, match=match):
        batch.step(actions)
    assert np.array_equal(batch.state(), before)
    assert (batch.world(0).step_count, batch.world(1).step_count) == (0, 0)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"n_envs": 0}, ValueError, "n_envs = 0"),
        ({"n_envs": 2.0}, ValueError, "n_envs = 2.0"),
        ({"n_envs": True}, ValueError, "n_envs = True"),
        ({"max_episode_steps": 0}, ValueError, "max_episode_steps = 0"),
        ({"width": -3}, ValueError, "width"),
    ],
)
def test_bad_configuration_is_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        BatchedEnv("thesis-multi5", **{"n_envs": 2, **kwargs})


@pytest.mark.parametrize(
    ("seed", "error"),
    [(-1, ValueError), (1.5, TypeError), ([1, 2, 3], TypeError), ("x", TypeError)],
)
def test_bad_seeds_are_refused(seed, error):
    with pytest.raises(error, match="seed"):
        BatchedEnv("thesis-multi5", n_envs=2).reset(seed=seed)


def test_calls_out_of_order():
    batch = BatchedEnv("thesis-multi5", n_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        batch.step(np.zeros((10, 1)))
    with pytest.raises(RuntimeError, match="reset"):
        batch.state()
    with pytest.raises(IndexError, match="world index 2"):
        batch.world(2)


def test_spaces_and_sizes_match_the_single_env():
    batch = BatchedEnv("thesis-multi5", n_envs=4)
    env = mrcov_env.parallel_env("thesis-multi5")
    assert batch.single_observation_space == env.observation_space("robot_0")
    assert batch.single_action_space == env.action_space("robot_0")
    assert batch.state_space == env.state_space
    assert batch.num_slots == 20 and batch.possible_agents == env.possible_agents
    obs, _ = batch.reset(seed=0)
    assert all(obs[k].shape == (20, *batch.single_observation_space[k].shape) for k in obs)
    assert batch.nbytes > sum(a.nbytes for a in obs.values())


ONE_COMPILATION = """
import numpy as np
from mrcov_env.batched import BatchedEnv, _step_and_observe_serial
from mrcov_env.core import batch
small = dict(width=40, height=40, n_robots=3, n_mines=8, max_steps=6, obs_local_size=16,
             obs_global_size=8)
cases = [("thesis-multi5", {}), ("office-5", {"obs_frontier_path": True}), ("rooms-5", {}),
         ("thesis-multi5", {"kinematics": "diffdrive"}), ("office-5", {"kinematics": "diffdrive"}),
         ("sector-5", {}), ("comm-5", {})]
for name, extra in cases:
    over = {**small, **extra} if name in ("thesis-multi5", "sector-5", "comm-5") else extra
    env = BatchedEnv(name, n_envs=2, parallel=False, max_episode_steps=3, **over)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(4):  # through an auto-reset
        a = rng.uniform(env.single_action_space.low, env.single_action_space.high,
                        (env.num_slots, *env.single_action_space.shape))
        env.step(a.astype(np.float32))
for fn in (batch.run_worlds_serial, _step_and_observe_serial):
    print(fn.py_func.__qualname__, len(fn.signatures))
"""


def test_each_engine_kernel_compiles_once_whatever_the_scenario():
    """Open and walled maps, unicycles and diff drives, resets and steps, the sector sensor and
    limited communication give the engine's two entry kernels the same argument types, so numba
    compiles (or loads) each once: a None here and an array there is a compilation more, some
    15 s for the fused step. In a fresh process: a test before it may have called them
    otherwise. (The kernels they call are compiled into them, and loaded from the cache with
    them: their signatures are not counted here.)"""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", ONE_COMPILATION], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    counts = dict(line.split() for line in run.stdout.splitlines())
    assert counts == {"_run_worlds_serial": "1", "_step_and_observe_impl_serial": "1"}
