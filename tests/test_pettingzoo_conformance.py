"""What PettingZoo's ``ParallelEnv`` declares and wrappers read (skrl's reads nothing else): the
``observation_spaces`` and ``action_spaces`` dicts on the parallel and the AEC env, the same
objects the space functions return, in every observation and action mode, through pickling, and
with PettingZoo's own checkers passing on them."""

import pickle
import warnings

import pytest
from pettingzoo.test import api_test, parallel_api_test

import mrcov_env
from mrcov_env import mrcov_v0

SMALL = dict(n_robots=3, width=50, height=50, n_mines=10, max_steps=30)
MODES = [
    dict(),
    dict(obs_mode="flat", obs_local_size=16, obs_global_size=8),
    dict(obs_mode="image", discrete_turns=5),
    dict(kinematics="holonomic", speed_control=True),
]
IDS = ["dict", "flat", "image-discrete", "holonomic"]


def _assert_dicts(env, raw):
    """``env``'s dicts: one entry per possible robot, each ``raw``'s shared space object."""
    assert list(env.observation_spaces) == env.possible_agents
    assert list(env.action_spaces) == env.possible_agents
    for a in env.possible_agents:
        assert env.observation_spaces[a] is raw.observation_space(a)
        assert env.action_spaces[a] is raw.action_space(a)


@pytest.mark.parametrize("kw", MODES, ids=IDS)
def test_parallel_env_has_the_space_dicts(kw):
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL, **kw)
    _assert_dicts(env, env)
    assert isinstance(env.observation_spaces, dict) and isinstance(env.action_spaces, dict)
    obs, _ = env.reset(seed=0)
    for a in env.agents:  # the dicts describe what the env gives and takes
        assert env.observation_spaces[a].contains(obs[a])
        assert env.action_spaces[a].contains(env.action_spaces[a].sample())
    parallel_api_test(env, num_cycles=30)


@pytest.mark.parametrize("kw", MODES[:2], ids=IDS[:2])
def test_aec_env_has_the_space_dicts(kw):
    env = mrcov_v0.env("thesis-multi5", **SMALL, **kw)
    with warnings.catch_warnings():
        # PettingZoo's AEC conversion serves the dicts itself, with a deprecation note
        warnings.simplefilter("ignore")
        _assert_dicts(env, env.unwrapped)
    api_test(env, num_cycles=30)


def test_the_dicts_survive_pickling():
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL)
    copy = pickle.loads(pickle.dumps(env))
    _assert_dicts(copy, copy)
    assert copy.observation_spaces["robot_0"] == env.observation_spaces["robot_0"]
