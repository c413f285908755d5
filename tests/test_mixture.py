"""agents/envs/mixture.py: batches of different scenarios as one VecEnv -- each part steps as it
would alone, the critic's key is one layout for every team size, seeds never repeat, and PPO
trains on it."""

import numpy as np
import pytest

from agents.envs.batched_vec_env import BatchedVecEnv
from agents.envs.critic_obs import CRITIC_KEY
from agents.envs.mixture import MixtureVecEnv, make_mixture_vec_env

SMALL = dict(width=60, height=60, n_mines=10, obs_local_size=16, obs_global_size=8, max_steps=12)
PARTS = [
    ("thesis-multi5", 2, {**SMALL, "n_robots": 3}),
    ("obstacles-5", 1, {**SMALL, "obstacles": [[45.0, 15.0, 5.0]]}),
    ("comm-5", 2, {**SMALL, "n_robots": 4, "comm_range": 30.0}),
]


def _actions(venv, rng):
    return rng.uniform(-1, 1, (venv.num_envs, *venv.action_space.shape)).astype(np.float32)


def test_each_part_steps_as_its_batch_alone_with_its_seeds():
    mix = make_mixture_vec_env(PARTS, seed=7)
    alone, worlds = [], 0
    for scenario, k, overrides in PARTS:
        b = BatchedVecEnv(scenario, k, overrides)
        b.seed(7 + worlds)
        worlds += k
        alone.append(b)
    assert mix.num_envs == 2 * 3 + 5 + 2 * 4
    rng = np.random.default_rng(0)
    obs = mix.reset()
    ref = [b.reset() for b in alone]
    ended = False
    for _ in range(14):  # past max_steps: the parts' auto-resets happen inside
        for key in obs:
            np.testing.assert_array_equal(obs[key], np.concatenate([r[key] for r in ref]))
        a = _actions(mix, rng)
        obs, rew, done, infos = mix.step(a)
        cuts = np.cumsum([0] + [b.num_envs for b in alone])
        out = [b.step(a[lo:hi]) for b, lo, hi in zip(alone, cuts[:-1], cuts[1:], strict=True)]
        ref = [o[0] for o in out]
        np.testing.assert_array_equal(rew, np.concatenate([o[1] for o in out]))
        np.testing.assert_array_equal(done, np.concatenate([o[2] for o in out]))
        assert [i["coverage"] for i in infos] == [i["coverage"] for o in out for i in o[3]]
        ended |= done.any()
    assert ended  # the episodes ended on the way
    seeds = mix.seed(100)
    assert seeds == [100 + s // 3 for s in range(6)] + [102] * 5 + [103 + s // 4 for s in range(8)]


def test_the_critic_key_is_laid_out_for_the_largest_team():
    mix = make_mixture_vec_env(PARTS, seed=0, critic=True)
    obs = mix.reset()
    state_3 = mix.parts[0]._slots.env.state()  # 5 G^2 + 4 x 3
    state_5 = mix.parts[1]._slots.env.state()
    width = state_5.shape[1] + 5
    assert mix.observation_space[CRITIC_KEY].shape == (width,)
    critic = obs[CRITIC_KEY]
    for slot in range(6):  # world slot // 3 of the 3-robot part, robot slot % 3
        want = np.zeros(width, np.float32)
        want[: state_3.shape[1]] = state_3[slot // 3]
        want[state_3.shape[1] + 8 + slot % 3] = 1.0  # two robots' poses missing, then one-hot of 5
        np.testing.assert_array_equal(critic[slot], want)
    for i in range(5):  # the largest team: state() and the one-hot index, as without a mixture
        np.testing.assert_array_equal(critic[6 + i], np.concatenate([state_5[0], np.eye(5)[i]]))
    obs, *_ = mix.step(_actions(mix, np.random.default_rng(1)))
    assert obs[CRITIC_KEY].shape == (mix.num_envs, width)


def test_parts_of_different_spaces_are_refused_naming_the_part():
    a = BatchedVecEnv("thesis-multi5", 1, SMALL)
    b = BatchedVecEnv("thesis-multi5", 1, {**SMALL, "obs_global_size": 12})
    with pytest.raises(ValueError, match=r"part 1 .*observation_space"):
        MixtureVecEnv([a, b])
    with pytest.raises(ValueError, match="at least one part"):
        MixtureVecEnv([])
    with pytest.raises(ValueError, match="critic_robots = 2: expected an integer >= the team "
                       "size 5"):  # fmt: skip
        BatchedVecEnv("thesis-multi5", 1, SMALL, critic=True, critic_robots=2)
    mix = MixtureVecEnv([a])
    with pytest.raises(ValueError, match="3 actions, expected one per slot"):
        mix.step_async(np.zeros((3, 2), np.float32))


def test_per_slot_access_reaches_the_right_part():
    mix = make_mixture_vec_env(PARTS, seed=0)
    mix.reset()
    assert [s.n_robots for s in mix.get_attr("scenario", [0, 6, 11])] == [3, 5, 4]
    assert mix.get_attr("scenario", [11])[0].comm_range == 30.0
    mix.set_attr("tag", "x", [6])
    assert mix.get_attr("tag", [6, 7]) == ["x", "x"]  # set per world: its five robots
    states = mix.env_method("state", indices=[0, 6])
    assert [len(s) for s in states] == [5 * 8 * 8 + 12, 5 * 8 * 8 + 20]


def test_ppo_trains_one_policy_on_the_mixture():
    import torch as th

    from agents.learning.ppo import make_ppo

    th.manual_seed(0)
    mix = make_mixture_vec_env(PARTS, seed=0, critic=True)
    model = make_ppo(mix, seed=0, n_steps=16, batch_size=76, n_epochs=1)
    model.learn(16 * mix.num_envs)
    assert model.num_timesteps == 16 * mix.num_envs
    action, _ = model.predict(mix.reset(), deterministic=True)
    assert action.shape == (mix.num_envs, *mix.action_space.shape)
