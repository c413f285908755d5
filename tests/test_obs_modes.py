"""Scenario.obs_mode ("dict", "flat", "image"), the default observation sizes, and ``np_random``:
the layouts hold what the dict holds, the ecosystem's Box-only wrappers and stock networks take
them, and random frame skips draw from the env's seeded generator."""

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from pettingzoo.utils import wrappers as pz

import mrcov_env
from mrcov_env import Scenario
from mrcov_env.observations import STATE_LOW

ss = pytest.importorskip("supersuit")

TINY = dict(n_robots=2, width=40, height=40, n_mines=5, max_steps=12, obs_local_size=16,
            obs_global_size=8)  # fmt: skip
SB3_KW = dict(n_steps=16, batch_size=16, n_epochs=1, device="cpu")


def _env(mode, **kw):
    return mrcov_env.parallel_env("thesis-multi5", **{**TINY, "obs_mode": mode, **kw})


# ---------------------------------------------------------------------- the field


def test_obs_mode_is_validated_and_round_trips(tmp_path):
    assert Scenario().obs_mode == "dict"
    with pytest.raises(ValueError, match=r"obs_mode = 'flatt'.*did you mean 'flat'"):
        Scenario(obs_mode="flatt")
    with pytest.raises(TypeError, match="obs_mode"):
        Scenario(obs_mode=1)
    with pytest.raises(ValueError, match=r"obs_global_size = 40 is invalid with obs_mode='image'"):
        Scenario(obs_mode="image", obs_local_size=32, obs_global_size=40)
    s = Scenario(obs_mode="image", **{k: v for k, v in TINY.items() if k.startswith("obs")})
    s.to_toml(tmp_path / "s.toml")
    assert Scenario.from_toml(tmp_path / "s.toml") == s


def test_default_sizes_take_sb3_nature_cnn_and_the_training_pools():
    from agents.observation.obs_pool import DEFAULT_POOLS, fit_pools

    s = Scenario()
    assert (s.obs_local_size, s.obs_global_size) == (64, 36)  # NatureCNN's minimum is 36
    space = mrcov_env.parallel_env().observation_space("robot_0")
    assert fit_pools(space, DEFAULT_POOLS) == DEFAULT_POOLS  # 64 / 4 = 16, 36 / 2 = 18


# ---------------------------------------------------------------------- layouts


def test_flat_and_image_hold_what_the_dict_holds():
    envs = {m: _env(m, n_robots=3, obs_local_size=16, obs_global_size=12) for m in ("dict", "flat", "image")}  # fmt: skip
    obs = {m: e.reset(seed=3)[0] for m, e in envs.items()}
    rng = np.random.default_rng(0)
    for _ in range(12):
        for a in envs["dict"].possible_agents:
            d, f, im = obs["dict"][a], obs["flat"][a], obs["image"][a]
            for m in ("flat", "image"):
                assert envs[m].observation_space(a).contains(obs[m][a])
            n_local, n_glob = d["local"].size, d["global"].size
            np.testing.assert_array_equal(f[:n_local] * 255, d["local"].ravel())
            np.testing.assert_array_equal(f[n_local : n_local + n_glob] * 255, d["global"].ravel())
            np.testing.assert_array_equal(f[n_local + n_glob :], d["state"])
            np.testing.assert_array_equal(im[:7], d["local"])
            np.testing.assert_array_equal(im[7:14, :12, :12], d["global"])
            assert not im[7:14, 12:].any() and not im[7:14, :, 12:].any()
            planes = im[14:].astype(np.float32)
            assert (planes == planes[:, :1, :1]).all()  # constant planes
            decoded = STATE_LOW + planes[:, 0, 0] * (1 - STATE_LOW) / 255
            assert (np.abs(decoded - d["state"]) <= (1 - STATE_LOW) / 510 + 1e-6).all()
        actions = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in envs["dict"].agents}
        obs = {m: e.step(actions)[0] for m, e in envs.items()}
    flat = envs["flat"]
    assert flat.observation_space("robot_0") is flat.observation_space("robot_2")
    np.testing.assert_array_equal(flat.state(), envs["dict"].state())  # state() in every mode


@pytest.mark.parametrize("mode", ["flat", "image"])
def test_centralised_env_follows_the_mode(mode):
    from gymnasium.utils.env_checker import check_env

    kw = dict(TINY, obs_local_size=24, max_steps=5)
    genv = mrcov_env.CentralisedCoverageEnv(obs_mode=mode, **kw)
    denv = mrcov_env.CentralisedCoverageEnv(**kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gymnasium's note on the image's unusual shape
        check_env(genv, skip_render_check=True)
    got, _ = genv.reset(seed=1)
    want, _ = denv.reset(seed=1)
    enc = genv._encoder
    expected = enc.encode(want["local"][None], want["global"][None], want["state"][None])[0]
    np.testing.assert_array_equal(got, expected)
    assert genv.observation_space.contains(got)
    n = genv.n_robots
    if mode == "image":
        assert got.shape == (16 * n + 5, 24, 24)
    else:
        assert got.shape == (7 * n * 24 * 24 + (5 + 2 * n) * 8 * 8 + 7 * n,)


# ---------------------------------------------------------------------- wrappers

WRAPPERS = {
    "ss.flatten_v0": ss.flatten_v0,
    "ss.dtype_v0": lambda e: ss.dtype_v0(e, np.float32),
    "ss.normalize_obs_v0": lambda e: ss.normalize_obs_v0(ss.dtype_v0(e, np.float32)),
    "ss.frame_stack_v1": lambda e: ss.frame_stack_v1(e, 3),
    "ss.pad_observations_v0": ss.pad_observations_v0,
    "ss.agent_indicator_v0": ss.agent_indicator_v0,
    "ss.delay_observations_v0": lambda e: ss.delay_observations_v0(e, 2),
    "ss.frame_skip_v0": lambda e: ss.frame_skip_v0(e, (1, 3)),
    "pz.DtypeObservationParallelV1": lambda e: pz.DtypeObservationParallelV1(e, np.float32),
    "pz.BlackDeathParallelV4": pz.BlackDeathParallelV4,
    "pz.FrameStackV3": lambda e: pz.FrameStackV3(e, 3, stack_dim=0),
    "pz.FrameSkipParallelV1": lambda e: pz.FrameSkipParallelV1(e, (1, 3)),
}


@pytest.mark.parametrize("mode", ["flat", "image"])
@pytest.mark.parametrize("name", list(WRAPPERS))
def test_box_only_wrappers_take_flat_and_image(name, mode):
    wrap = WRAPPERS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PettingZoo's test notes on observation bounds
        parallel_api_test(wrap(_env(mode)), num_cycles=20)
    env = wrap(_env(mode))
    env.reset(seed=0)
    steps = 0
    while env.agents:
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        steps += 1
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    assert 0 < steps <= TINY["max_steps"]


@pytest.mark.parametrize("mode", ["flat", "image"])
def test_supersuit_black_death_v3_takes_the_box(mode):
    """SuperSuit 3.11's black_death_v3 accepts the Box space; it never reports the episode's end
    (it ANDs termination and truncation), so the loop watches the wrapped env's robots."""
    env = ss.black_death_v3(_env(mode))
    env.reset(seed=0)
    steps = 0
    while env.env.agents:
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
        steps += 1
    assert 0 < steps <= TINY["max_steps"] and env.agents  # still "alive" to the wrapper


# ---------------------------------------------------------------------- np_random

FRAME_SKIPS = {
    "ss.frame_skip_v0": lambda e: ss.frame_skip_v0(e, (1, 4)),
    "pz.FrameSkipParallelV1": lambda e: pz.FrameSkipParallelV1(e, (1, 4)),
}


def test_np_random_is_the_worlds_seeded_generator():
    env = _env("dict")
    env.reset(seed=5)
    assert env.np_random is env.unwrapped._world.rng  # the generator the world draws from
    draws = env.np_random.integers(1 << 30, size=3)
    env.reset(seed=5)
    np.testing.assert_array_equal(env.np_random.integers(1 << 30, size=3), draws)
    fresh = _env("dict")
    assert isinstance(fresh.np_random, np.random.Generator)  # before reset, as Gymnasium's


@pytest.mark.parametrize("name", list(FRAME_SKIPS))
def test_random_frame_skip_repeats_with_the_seed(name):
    def episode():
        env = FRAME_SKIPS[name](_env("dict", max_steps=40))
        env.reset(seed=2)
        positions, rng = [], np.random.default_rng(0)
        while env.agents:
            env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
            positions.append(env.unwrapped.world.positions.copy())
        return np.array(positions)

    first, second = episode(), episode()
    assert len(first) < 40  # some actions were held for several steps
    np.testing.assert_array_equal(first, second)


# ---------------------------------------------------------------------- stock networks


@pytest.mark.parametrize(
    "mode, policy, kw",
    [
        ("flat", "MlpPolicy", {}),
        ("image", "CnnPolicy", dict(obs_local_size=36)),  # NatureCNN's minimum side
    ],
)
@pytest.mark.parametrize("n_workers", [0, 1])
def test_sb3_stock_policies_on_make_vec_env(mode, policy, kw, n_workers):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from agents import make_vec_env

    venv = make_vec_env("thesis-multi5", 2, 0, dict(TINY, obs_mode=mode, **kw), n_workers=n_workers)
    try:
        obs = venv.reset()
        assert isinstance(obs, np.ndarray) and obs.shape == (4, *venv.observation_space.shape)
        model = PPO(policy, venv, seed=0, **SB3_KW)
        model.learn(32)
        obs, _, dones, infos = venv.step(np.zeros((4, 1), np.float32))
        assert venv.observation_space.contains(obs[0])
    finally:
        venv.close()


def test_sb3_mlp_policy_on_the_supersuit_recipe():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    venv = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(_env("flat")), 2, num_cpus=0, base_class="stable_baselines3"
    )
    PPO("MlpPolicy", venv, **SB3_KW).learn(32)
    venv.close()


def test_mrcov_agents_refuse_other_modes_by_name():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from agents import LearnedPolicy, MrcovExtractor, make_vec_env

    with pytest.raises(ValueError, match="critic=True needs obs_mode='dict'.*'flat'"):
        make_vec_env("thesis-multi5", 1, 0, dict(TINY, obs_mode="flat"), critic=True)
    flat = _env("flat")
    with pytest.raises(ValueError, match="obs_mode='dict'.*MlpPolicy"):
        MrcovExtractor(flat.observation_space("robot_0"))
    venv = make_vec_env("thesis-multi5", 1, 0, TINY)
    kwargs = dict(features_extractor_class=MrcovExtractor)
    policy = LearnedPolicy(PPO("MultiInputPolicy", venv, policy_kwargs=kwargs, device="cpu"))
    with pytest.raises(ValueError, match="obs_mode='image'"):
        policy.reset(_env("image"), 0)
    venv.close()


def test_tianshou_default_net_and_critic_on_flat():
    pytest.importorskip("tianshou")
    import gymnasium as gym
    import torch
    from tianshou.data import Batch
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic

    env = gym.make("mrcov/Coverage-v0", obs_mode="flat", **TINY)
    obs, _ = env.reset(seed=0)
    shape = env.observation_space.shape
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=shape, hidden_sizes=(32,)),
        action_shape=env.action_space.shape,
    )
    critic = ContinuousCritic(preprocess_net=Net(state_shape=shape, hidden_sizes=(32,)))
    (loc, scale), _ = actor(Batch(obs=obs[None]).obs)
    assert loc.shape == (1, 2) and (scale > 0).all()
    assert critic(torch.as_tensor(obs[None])).shape == (1, 1)
