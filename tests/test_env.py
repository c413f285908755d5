"""mrcov_v0 against PettingZoo's own test utilities, plus determinism, pickling, invariants and
every bad input the env must refuse."""

import copy
import os
import pickle

import numpy as np
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    render_test,
    state_test,
)
from pettingzoo.utils.conversions import parallel_to_aec

import mrcov_env
from mrcov_env import mrcov_v0

SMALL = dict(width=80, height=80, n_mines=20, max_steps=40, obs_local_size=32, obs_global_size=16)
GRID = [
    dict(n_robots=1),
    dict(n_robots=3, start_positions="random", reward_mode="individual"),
    dict(n_robots=3, sensor="sector", start_jitter=5.0),
    dict(n_robots=2, kinematics="holonomic"),
    dict(n_robots=2, speed_control=True, mine_layout="clustered"),
    dict(n_robots=3, discrete_turns=5, goal_all_mines=True),
    dict(n_robots=4, obstacles=((20.0, 20.0, 6.0), (60.0, 60.0, 8.0)), collision_distance=10.0),
]


def small_env(**kw):
    return mrcov_env.parallel_env("thesis-multi5", **{**SMALL, **kw})


def random_actions(env, rng):
    out = {}
    for a in env.agents:
        space = env.action_space(a)
        if hasattr(space, "n"):
            out[a] = int(rng.integers(space.n))
        else:
            out[a] = rng.uniform(-1.5, 1.5, space.shape).astype(np.float32)
    return out


@pytest.mark.parametrize("kw", GRID, ids=lambda kw: ",".join(kw))
def test_pettingzoo_parallel_api(kw):
    parallel_api_test(small_env(**kw), num_cycles=120)


@pytest.mark.parametrize("kw", GRID, ids=lambda kw: ",".join(kw))
def test_pettingzoo_aec_api(kw):
    api_test(parallel_to_aec(small_env(**kw)), num_cycles=120)


@pytest.mark.parametrize("kw", GRID, ids=lambda kw: ",".join(kw))
def test_observations_inside_spaces_and_typed(kw):
    env = small_env(**kw)
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=1)
    while env.agents:
        for a in env.agents:
            space = env.observation_space(a)
            assert space.contains(obs[a]), a
            for key, sub in space.spaces.items():
                assert obs[a][key].dtype == sub.dtype
        obs, rewards, terms, truncs, infos = env.step(random_actions(env, rng))
        assert all(type(r) is float for r in rewards.values())
        assert set(infos[next(iter(infos))]) >= {
            "coverage",
            "mines_found",
            "distance",
            "collisions",
        }


def test_state_api():
    state_test(mrcov_v0.env(**SMALL), mrcov_v0.parallel_env(**SMALL), num_cycles=20)


def test_max_cycles():
    max_cycles_test(mrcov_v0)


def test_render_modes(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    render_test(lambda render_mode=None: mrcov_v0.env(render_mode=render_mode, **SMALL))
    env = small_env(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()
    env.close()


def rollout(env, seed, steps):
    """Everything an episode emits, as a list of (obs, rewards, flags) per step."""
    rng = np.random.default_rng(seed)
    trace = [env.reset(seed=seed)]
    for _ in range(steps):
        if not env.agents:
            trace.append(env.reset())
        trace.append(env.step(random_actions(env, rng)))
    return trace


def assert_same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    else:
        assert a == b


@pytest.mark.parametrize("kw", [GRID[1], GRID[2], GRID[4]], ids=["random", "sector", "clustered"])
def test_two_envs_same_seed_identical_for_200_steps(kw):
    # PettingZoo 1.27's parallel_seed_test compares one step only; this compares 200, resets included.
    kw = {**kw, "max_steps": 70}
    assert_same(rollout(small_env(**kw), 7, 200), rollout(small_env(**kw), 7, 200))


def test_different_seeds_differ():
    a = rollout(small_env(**GRID[1]), 1, 5)
    b = rollout(small_env(**GRID[1]), 2, 5)
    with pytest.raises(AssertionError):
        assert_same(a, b)


@pytest.mark.parametrize(
    "clone", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))], ids=["deepcopy", "pickle"]
)
def test_clone_mid_episode_has_identical_future(clone):
    env = small_env(**{**GRID[2], "max_steps": 200})
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    for _ in range(10):
        env.step(random_actions(env, rng))
    twin = clone(env)
    state = rng.bit_generator.state
    future = [env.step(random_actions(env, rng)) for _ in range(30)]
    rng.bit_generator.state = state
    assert_same(future, [twin.step(random_actions(twin, rng)) for _ in range(30)])


def test_invariants_over_episodes():
    env = small_env(**{**GRID[6], "max_steps": 150})
    rng = np.random.default_rng(0)
    for seed in range(3):
        env.reset(seed=seed)
        world = env.unwrapped.world
        last = 0.0
        while env.agents:
            _, _, _, _, infos = env.step(random_actions(env, rng))
            cov = world.coverage
            assert last <= cov <= 1.0
            last = cov
            assert world.mines_found.sum() <= len(world.mines)
            labels = world.voronoi_labels()
            assert labels.min() >= 0 and labels.max() < world.n_robots
            # every cell has exactly one label and the label is a nearest robot
            d = np.hypot(*(np.argwhere(labels >= 0)[:, None, :] + 0.5 - world.positions[None]).T)
            assert np.allclose(d.T[np.arange(d.shape[1]), labels.ravel()], d.min(axis=0))
            assert not (world.explored & ~world.free).any()
            if infos:
                assert next(iter(infos.values()))["coverage"] == cov


def test_terminates_when_covered_and_truncates_at_max_steps():
    env = small_env(n_robots=1, width=20, height=20, n_mines=0, vision_radius=30.0)
    obs, _ = env.reset(seed=0)
    _, _, terms, truncs, _ = env.step({"robot_0": np.zeros(1, np.float32)})
    assert terms == {"robot_0": True} and truncs == {"robot_0": False} and env.agents == []
    env = small_env(n_robots=2, max_steps=5)
    env.reset(seed=0)
    for t in range(5):
        _, _, terms, truncs, _ = env.step({a: np.zeros(1, np.float32) for a in env.agents})
        assert all(truncs.values()) == (t == 4) and not any(terms.values())
    assert env.agents == []


def test_world_view_cannot_change_the_world():
    env = small_env(n_robots=2)
    env.reset(seed=0)
    w = env.unwrapped.world
    before = (w.explored.copy(), w.positions.copy(), w.gain.copy())
    for name in (
        "explored",
        "frontier",
        "positions",
        "headings",
        "gain",
        "gain_static",
        "mines",
        "mines_found",
        "free",
        "distance",
    ):
        arr = getattr(w, name)
        arr[...] = 0 if arr.dtype != bool else True
    w.voronoi_labels()[...] = 7
    assert np.array_equal(w.explored, before[0]) and np.array_equal(w.positions, before[1])
    assert np.array_equal(w.gain, before[2])
    with pytest.raises(AttributeError):
        w.positions = np.zeros((2, 2))


# ---------------------------------------------------------------- bad input gets a clear error
def snapshot(env):
    w = env.unwrapped.world
    return (w.positions, w.headings, w.explored, w.step_count, w.distance)


@pytest.mark.parametrize(
    "action, error, words",
    [
        (np.array([np.nan], np.float32), ValueError, ["robot_1", "NaN"]),
        (np.array([np.inf], np.float32), ValueError, ["robot_1", "infinite"]),
        (np.zeros(2, np.float32), ValueError, ["robot_1", "shape", "(1,)"]),
        (np.zeros((1, 1), np.float32), ValueError, ["robot_1", "shape"]),
        ("left", TypeError, ["robot_1"]),
        (None, TypeError, ["robot_1"]),
        (np.array(["a"]), TypeError, ["robot_1", "numeric"]),
        (True, TypeError, ["robot_1"]),
    ],
)
def test_bad_action_is_refused_and_changes_nothing(action, error, words):
    env = small_env(n_robots=3)
    env.reset(seed=0)
    before = snapshot(env)
    actions = {a: np.zeros(1, np.float32) for a in env.agents}
    actions["robot_1"] = action
    with pytest.raises(error) as info:
        env.step(actions)
    for w in words:
        assert w in str(info.value)
    assert_same(snapshot(env), before)
    env.step({a: np.zeros(1, np.float32) for a in env.agents})  # still usable


def test_missing_and_unknown_robots():
    env = small_env(n_robots=3)
    env.reset(seed=0)
    with pytest.raises(KeyError, match="robot_2"):
        env.step({"robot_0": np.zeros(1, np.float32), "robot_1": np.zeros(1, np.float32)})
    acts = {a: np.zeros(1, np.float32) for a in env.agents}
    with pytest.raises(KeyError, match="robot_9"):
        env.step({**acts, "robot_9": np.zeros(1, np.float32)})
    with pytest.raises(TypeError, match="dict"):
        env.step([np.zeros(1)] * 3)
    with pytest.raises(KeyError, match="robot_7"):
        env.action_space("robot_7")


def test_step_before_reset_says_reset():
    env = small_env()
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_out_of_range_equals_clipped():
    a, b = small_env(n_robots=2), small_env(n_robots=2)
    a.reset(seed=4)
    b.reset(seed=4)
    for big in (5.0, -7.0, 1e30):
        ra = a.step({x: np.array([big], np.float32) for x in a.agents})
        rb = b.step({x: np.array([np.clip(big, -1, 1)], np.float32) for x in b.agents})
        assert_same(ra, rb)


def test_discrete_actions_checked():
    env = small_env(n_robots=1, discrete_turns=3)
    env.reset(seed=0)
    for bad, err in ((3, ValueError), (-1, ValueError), (1.5, TypeError), ("1", TypeError)):
        with pytest.raises(err, match="robot_0"):
            env.step({"robot_0": bad})
    env.step({"robot_0": np.int64(2)})


def test_bad_configuration_errors():
    with pytest.raises(TypeError, match="n_robots"):
        mrcov_env.parallel_env("thesis-multi5", n_robot=3)
    with pytest.raises(ValueError, match="thesis-multi5"):
        mrcov_env.parallel_env("no-such-preset")
    with pytest.raises(ValueError, match="render_mode"):
        mrcov_env.parallel_env(render_mode="video")
    with pytest.raises(ValueError, match="speed"):
        mrcov_env.parallel_env(speed=float("nan"))


def test_spaces_are_cached_objects():
    env = small_env(n_robots=3)
    assert env.observation_space("robot_0") is env.observation_space("robot_2")
    assert env.action_space("robot_0") is env.action_space("robot_1")


def test_holonomic_and_speed_control_actions_move_as_documented():
    env = small_env(n_robots=1, kinematics="holonomic", start_positions=((40.0, 40.0),), n_mines=0)
    env.reset(seed=0)
    env.step({"robot_0": np.array([1.0, 1.0, 0.5], np.float32)})
    w = env.unwrapped.world
    s = w.scenario
    assert np.allclose(w.positions[0], 40 + s.speed / np.sqrt(2))  # norm clipped to speed
    assert np.isclose(w.headings[0], 0.5 * s.max_turn_rate)
    env = small_env(n_robots=1, speed_control=True, start_positions=((40.0, 40.0),), n_mines=0)
    env.reset(seed=0)
    env.step({"robot_0": np.array([0.0, -1.0], np.float32)})
    assert np.allclose(env.unwrapped.world.positions[0], (40.0, 40.0))
    env.step({"robot_0": np.array([0.5, 0.0], np.float32)})  # turn pi/2, half speed
    assert np.allclose(env.unwrapped.world.positions[0], (40.0, 40.0 + s.speed / 2))


def test_obstacles_block_motion():
    env = small_env(
        n_robots=1,
        start_positions=((10.0, 40.0),),
        obstacles=((30.0, 40.0, 5.0),),
        n_mines=0,
        max_steps=30,
    )
    env.reset(seed=0)
    blocked = False
    for _ in range(10):
        _, rew, _, _, _ = env.step({"robot_0": np.zeros(1, np.float32)})
    x = env.unwrapped.world.positions[0, 0]
    assert 24.9 < x <= 25.0  # stopped at the obstacle's edge, never through it
    blocked = rew["robot_0"] < 0
    assert blocked


def test_no_global_numpy_random_use():
    state = np.random.get_state()
    rollout(small_env(**GRID[2]), 0, 20)
    assert np.array_equal(np.random.get_state()[1], state[1])


def test_env_module_documented():
    assert "mrcov_v0" in mrcov_v0.__doc__ and "Version history" in mrcov_v0.__doc__
    assert os.path.basename(mrcov_v0.__file__) == "mrcov_v0.py"


def test_pettingzoo_registry():
    import pettingzoo

    par = pettingzoo.make("parallel", mrcov_env.ENV_ID, n_robots=2, **SMALL)
    assert par.possible_agents == ["robot_0", "robot_1"]
    aec = pettingzoo.make("aec", mrcov_env.ENV_ID, max_cycles=7, **{**SMALL, "max_steps": 99})
    aec.reset(seed=0)
    assert aec.unwrapped.scenario.max_steps == 7
