"""Real clients on mrcov: TorchRL's PettingZoo wrapper (and its stock MLP on ``obs_mode="flat"``),
Gymnasium's registry and checker, and Stable-Baselines3 (checker and a few PPO updates) on the
centralised Gymnasium env, and SB3's stock ``MultiInputPolicy`` on the default sizes by every
route (``tests/test_obs_modes.py`` has the other modes' wrappers and networks)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env

import mrcov_env
from mrcov_env.wrappers import centralised
from mrcov_env.wrappers.centralised import ENV_ID, CentralisedCoverageEnv

TINY = dict(n_mines=10, max_steps=15, obs_local_size=16, obs_global_size=8)

# ---------------------------------------------------------------------- TorchRL


@pytest.fixture(scope="module")
def torchrl_envs():
    pytest.importorskip("torchrl")
    from torchrl.envs import PettingZooWrapper

    def make(**kw):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "PettingZoo in TorchRL is tested", UserWarning)
            env = mrcov_env.parallel_env("thesis-multi5", width=60, height=60, **{**TINY, **kw})
            return PettingZooWrapper(env=env, return_state=True, use_mask=False, group_map=None)

    return make


@pytest.mark.parametrize(
    "kw",
    [
        dict(n_robots=3),
        dict(n_robots=2, kinematics="holonomic"),
        dict(n_robots=2, discrete_turns=5),
    ],
    ids=["unicycle", "holonomic", "discrete"],
)
def test_torchrl_pettingzoo_wrapper_specs_and_rollout(torchrl_envs, kw):
    from torchrl.envs.utils import check_env_specs

    env = torchrl_envs(**kw)
    n = kw["n_robots"]
    check_env_specs(env, seed=0)
    # 20 steps across a 15-step episode: TorchRL resets the finished episode itself.
    td = env.rollout(20, break_when_any_done=False)
    assert td.batch_size == (20,)
    robot = td["robot"]
    assert robot["observation", "local"].shape == (20, n, 7, 16, 16)
    assert robot["observation", "global"].shape == (20, n, 7, 8, 8)
    assert td["next", "robot", "reward"].shape == (20, n, 1)
    assert td["state"].shape[-1] == 5 * 8 * 8 + 4 * n
    assert int(td["next", "done"].sum()) == 1  # the episode ends once, at step 15
    assert bool(td["next", "truncated"][14]) and not bool(td["next", "terminated"][14])
    assert env.full_action_spec["robot", "action"].is_in(robot["action"][0])
    env.close()


def test_torchrl_stock_multi_agent_mlp_on_flat(torchrl_envs):
    from tensordict.nn import TensorDictModule
    from torchrl.envs.utils import check_env_specs
    from torchrl.modules import MLP, MultiAgentMLP

    env = torchrl_envs(n_robots=3, obs_mode="flat")
    check_env_specs(env, seed=0)
    n_obs = env.observation_spec["robot", "observation"].shape[-1]
    assert n_obs == 7 * 16 * 16 + 7 * 8 * 8 + 7
    critic = TensorDictModule(
        MultiAgentMLP(n_obs, 1, 3, centralized=True, share_params=True, depth=1, num_cells=16),
        in_keys=[("robot", "observation")],
        out_keys=[("robot", "value")],
    )
    td = critic(env.rollout(4))
    assert td["robot", "value"].shape == (4, 3, 1)
    mlp = MLP(in_features=n_obs, out_features=2, depth=1)
    assert mlp(td["robot", "observation"]).shape == (4, 3, 2)
    env.close()


def test_torchrl_aec_env_with_use_mask():
    pytest.importorskip("torchrl")
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "PettingZoo in TorchRL is tested", UserWarning)
        env = PettingZooWrapper(
            env=mrcov_env.env("thesis-multi5", n_robots=2, width=60, height=60, **TINY),
            use_mask=True,
        )
    check_env_specs(env, seed=0)
    env.close()


def test_torchrl_rollout_is_seeded(torchrl_envs):
    import torch

    env = torchrl_envs(n_robots=2)
    runs = []
    for _ in range(2):
        env.set_seed(7)
        torch.manual_seed(0)  # TorchRL's random actions
        runs.append(env.rollout(5)["next", "robot", "observation", "local"])
    assert (runs[0] == runs[1]).all()


# ---------------------------------------------------------------------- Gymnasium

GYM_KW = dict(n_robots=2, width=60, height=60, n_mines=10, max_steps=30)


def test_register_is_idempotent_and_the_id_is_known():
    assert ENV_ID == "mrcov/Coverage-v0"
    assert centralised.register() is False  # importing the module registered it already
    assert centralised.register() is False
    assert gym.spec(ENV_ID).entry_point == "mrcov_env.wrappers.centralised:CentralisedCoverageEnv"


@pytest.mark.parametrize(
    "kw", [{}, dict(kinematics="holonomic"), dict(speed_control=True)], ids=["1d", "holo", "speed"]
)
def test_gymnasium_make_passes_gymnasium_check_env(kw):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, **GYM_KW, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning either
        check_env(env.unwrapped)  # with a spec: both render modes are made and rendered too
    env.close()


def test_gymnasium_make_passes_sb3_check_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default image sizes draw no warning
        check_env(gym.make(ENV_ID, **GYM_KW), warn=True)
    check_env(CentralisedCoverageEnv(**{**GYM_KW, **TINY}), warn=False)  # small images: valid


def test_sb3_ppo_multi_input_policy_learns_a_few_updates():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs=GYM_KW)  # default image sizes
    model = PPO("MultiInputPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, device="cpu")
    model.learn(32)
    extractor = model.policy.features_extractor
    assert set(extractor.extractors) == {"local", "global", "state"}
    assert type(extractor.extractors["local"]).__name__ == "NatureCNN"  # read as images
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2, 2)
    venv.close()


def test_gymnasium_sync_vector_env():
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", **GYM_KW)
    obs, infos = venv.reset(seed=0)
    assert obs["local"].shape == (2, 14, 64, 64) and obs["global"].shape == (2, 9, 36, 36)
    for _ in range(3):
        obs, rew, term, trunc, infos = venv.step(venv.action_space.sample())
    assert rew.shape == (2,) and np.isfinite(rew).all() and "coverage" in infos
    venv.close()


def test_centralised_env_is_the_parallel_env_stacked():
    kw = dict(n_robots=3, speed_control=True, reward_mode="individual", **TINY)
    genv = CentralisedCoverageEnv(**kw)
    penv = mrcov_env.parallel_env("thesis-multi5", **kw)
    gobs, ginfo = genv.reset(seed=4)
    pobs, pinfos = penv.reset(seed=4)
    rng = np.random.default_rng(0)
    robots = penv.possible_agents
    assert genv.action_space.shape == (6,)
    for _ in range(15):
        _assert_stacked(genv, gobs, pobs, robots)
        action = rng.uniform(-1, 1, 6).astype(np.float32)
        gobs, r, term, trunc, ginfo = genv.step(action)
        pobs, prew, pterm, ptrunc, pinfos = penv.step(
            {a: action[2 * i : 2 * i + 2] for i, a in enumerate(robots)}
        )
        assert r == pytest.approx(np.mean([prew[a] for a in robots]))
        assert (term, trunc) == (pterm["robot_0"], ptrunc["robot_0"])
        assert ginfo["coverage"] == pinfos["robot_0"]["coverage"]
        assert ginfo["distance"] == pytest.approx(sum(pinfos[a]["distance"] for a in robots))
    assert trunc  # max_steps = 15
    with pytest.raises(RuntimeError, match="reset"):
        genv.step(action)


def _assert_stacked(genv, gobs, pobs, robots):
    assert genv.observation_space.contains(gobs)
    assert set(gobs) == set(pobs[robots[0]])  # no key of the robots' observation dropped
    for i, a in enumerate(robots):
        np.testing.assert_array_equal(gobs["local"][7 * i : 7 * i + 7], pobs[a]["local"])
        np.testing.assert_array_equal(gobs["state"][7 * i : 7 * i + 7], pobs[a]["state"])
        for key in set(gobs) - {"local", "global", "state"}:  # the 1-D keys, F values a robot
            f = pobs[a][key].size
            np.testing.assert_array_equal(gobs[key][f * i : f * (i + 1)], pobs[a][key])
        np.testing.assert_array_equal(gobs["global"][:5], pobs[a]["global"][:5])
        np.testing.assert_array_equal(gobs["global"][5 + 2 * i : 7 + 2 * i], pobs[a]["global"][5:])
    assert len(genv.global_channels) == gobs["global"].shape[0]


@pytest.mark.parametrize(
    "world",
    [
        dict(obs_frontier=True, obs_contact=True, obs_frontier_path=True),
        dict(map_generator="rooms", width=60, height=40, line_of_sight=True, obs_frontier=True,
             obs_frontier_path=True, obs_contact=True),
    ],
    ids=["open", "floor plan"],
)
def test_the_centralised_envs_stack_the_1d_keys(world):
    """The frontier, frontier_path and contact keys of every robot, in robot order, in the
    single and the vector centralised env alike (Gymnasium's checker on the single one)."""
    kw = dict(n_robots=3, **TINY, **world)
    genv = CentralisedCoverageEnv(**kw)
    penv = mrcov_env.parallel_env("thesis-multi5", **kw)
    venv = gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="vector_entry_point", **kw)
    assert {"frontier", "frontier_path", "contact"} <= set(genv.observation_space.spaces)
    assert genv.observation_space["contact"].shape == (3,)
    gobs, _ = genv.reset(seed=5)
    pobs, _ = penv.reset(seed=5)
    vobs, _ = venv.reset(seed=5)
    rng = np.random.default_rng(1)
    robots = penv.possible_agents
    for _ in range(12):
        _assert_stacked(genv, gobs, pobs, robots)
        assert all(np.array_equal(vobs[key][0], gobs[key]) for key in gobs)
        action = rng.uniform(-1, 1, 3).astype(np.float32)
        gobs, *_ = genv.step(action)
        pobs, *_ = penv.step({a: action[i : i + 1] for i, a in enumerate(robots)})
        vobs, *_ = venv.step(action[None])
    venv.close()
    gymnasium_check_env(CentralisedCoverageEnv(**kw), skip_render_check=True)


def test_seeding_matches_the_parallel_env_and_np_random_is_the_worlds():
    genv = CentralisedCoverageEnv(n_robots=2, start_positions="random", **TINY)
    penv = mrcov_env.parallel_env(n_robots=2, start_positions="random", **TINY)
    genv.reset(seed=11)
    penv.reset(seed=11)
    np.testing.assert_array_equal(genv.world.positions, penv.world.positions)
    genv.reset()  # continues the same generator, as the parallel env does
    penv.reset()
    np.testing.assert_array_equal(genv.world.positions, penv.world.positions)


def test_discrete_scenario_refused_and_render():
    with pytest.raises(ValueError, match="discrete_turns"):
        CentralisedCoverageEnv(discrete_turns=5, **TINY)
    env = gym.make(ENV_ID, render_mode="rgb_array", **GYM_KW)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert CentralisedCoverageEnv(**GYM_KW).render() is None
    env.close()
    env.close()


@pytest.mark.parametrize("route", ["supersuit", "make_vec_env"])
def test_sb3_multi_input_policy_on_the_default_sizes(route):
    """SB3's NatureCNN needs 36 x 36 images: the default obs_global_size (36) is the smallest."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    kw = dict(n_robots=2, width=60, height=60, n_mines=10, max_steps=20)
    if route == "supersuit":
        ss = pytest.importorskip("supersuit")
        venv = ss.concat_vec_envs_v1(
            ss.pettingzoo_env_to_vec_env_v1(mrcov_env.parallel_env("thesis-multi5", **kw)),
            1,
            num_cpus=0,
            base_class="stable_baselines3",
        )
    else:
        from agents import make_vec_env

        venv = make_vec_env("thesis-multi5", 1, 0, kw)
    model = PPO("MultiInputPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, device="cpu")
    model.learn(32)
    assert type(model.policy.features_extractor.extractors["global"]).__name__ == "NatureCNN"
    venv.close()
