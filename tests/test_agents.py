"""agents/: the VecEnv adapter (time limits, seeding, workers), the features extractor, PPO,
saved models as Policies, and behaviour cloning."""

import os
import signal
import time

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import mrcov_env
from agents.envs.vec_env import MultiAgentVecEnv, make_vec_env
from agents.learning.callbacks import TeamMetricsCallback
from agents.learning.features import MrcovExtractor
from agents.learning.imitation import Demonstrations, collect_demonstrations, pretrain_bc
from agents.learning.policy import LearnedPolicy, load_policy
from agents.learning.ppo import default_ppo_kwargs, make_ppo
from mrcov_env.evaluation import Policy

SMALL = dict(width=60, height=60, n_robots=2, obs_local_size=16, obs_global_size=8, max_steps=50)
TINY = dict(SMALL, n_mines=10, max_steps=5)  # truncates every 5 steps
COVERED = dict(SMALL, width=20, height=20, vision_radius=30.0, n_mines=0)  # terminates on step 1
FAST_PPO = dict(n_steps=64, batch_size=64, n_epochs=2)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def ref_envs(kw, n, seed):
    """Plain ParallelEnvs reset like the adapter's copies: copy k with seed + k."""
    envs = [mrcov_env.parallel_env("thesis-multi5", **kw) for _ in range(n)]
    return envs, [e.reset(seed=seed + k)[0] for k, e in enumerate(envs)]


def slot_obs(obs, i):
    return {k: v[i] for k, v in obs.items()}


def same_obs(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def random_actions(rng, n):
    return rng.uniform(-1.0, 1.0, (n, 1)).astype(np.float32)


# ---------------------------------------------------------------------- adapter


def test_adapter_is_a_vecenv_with_stacked_dict_observations():
    venv = make_vec_env("thesis-multi5", n_envs=3, seed=0, overrides=SMALL)
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL)
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == 6 and venv.n_robots == 2 and venv.n_copies == 3
    assert venv.observation_space == env.observation_space("robot_0")
    assert venv.action_space == env.action_space("robot_0")
    obs = venv.reset()
    assert set(obs) == {"local", "global", "state"}
    for key, space in venv.observation_space.spaces.items():
        assert obs[key].shape == (6, *space.shape) and obs[key].dtype == space.dtype
    assert all(venv.observation_space.contains(slot_obs(obs, i)) for i in range(6))
    assert len(venv.reset_infos) == 6 and "coverage" in venv.reset_infos[0]
    o, r, d, infos = venv.step(random_actions(np.random.default_rng(0), 6))
    assert r.shape == (6,) and r.dtype == np.float32 and d.shape == (6,) and d.dtype == bool
    assert all({"coverage", "mines_found", "distance", "collisions"} <= set(i) for i in infos)
    venv.close()


def test_truncation_sets_time_limit_flag_terminal_observation_and_auto_resets():
    n, seed = 2, 7
    venv = make_vec_env("thesis-multi5", n_envs=n, seed=seed, overrides=TINY)
    refs, ref_obs = ref_envs(TINY, n, seed)
    obs = venv.reset()
    for k in range(n):
        for i, a in enumerate(refs[k].possible_agents):
            assert same_obs(slot_obs(obs, 2 * k + i), ref_obs[k][a])
    rng = np.random.default_rng(0)
    returns = np.zeros(2 * n)
    for t in range(5):
        act = random_actions(rng, 2 * n)
        obs, rew, dones, infos = venv.step(act)
        returns += rew
        steps = [
            e.step({a: act[2 * k + i] for i, a in enumerate(e.possible_agents)})
            for k, e in enumerate(refs)
        ]
        if t < 4:
            assert not dones.any()
            assert not any("terminal_observation" in i or "episode" in i for i in infos)
            continue
        assert dones.all()
        for k, (r_obs, _, term, trunc, r_inf) in enumerate(steps):
            assert all(trunc.values()) and not any(term.values())
            new_obs, new_inf = refs[k].reset()  # no seed: the copy's generator goes on
            for i, a in enumerate(refs[k].possible_agents):
                s = 2 * k + i
                assert infos[s]["TimeLimit.truncated"] is True
                assert same_obs(infos[s]["terminal_observation"], r_obs[a])
                assert same_obs(slot_obs(obs, s), new_obs[a])  # first obs of the next episode
                assert infos[s]["episode"]["l"] == 5
                assert infos[s]["episode"]["r"] == pytest.approx(returns[s], abs=1e-4)
                assert infos[s]["coverage"] == r_inf[a]["coverage"]
                assert venv.reset_infos[s] == new_inf[a]
            team = infos[2 * k]["episode_team"]
            assert "episode_team" not in infos[2 * k + 1]  # once per team episode
            assert team["steps"] == 5
            assert team["coverage"] == r_inf["robot_0"]["coverage"]
            assert team["mines_found"] == r_inf["robot_0"]["mines_found"]
            assert team["steps_to_90"] is None
    venv.close()


def test_termination_is_not_a_time_limit():
    venv = make_vec_env("thesis-multi5", n_envs=2, seed=0, overrides=COVERED)
    venv.reset()
    obs, rew, dones, infos = venv.step(np.zeros((4, 1), np.float32))
    assert dones.all()
    for i in infos:
        assert i["TimeLimit.truncated"] is False
        assert venv.observation_space.contains(i["terminal_observation"])
        assert i["episode"]["l"] == 1
    team = infos[0]["episode_team"]
    assert team == {"coverage": 1.0, "mines_found": 0, "steps": 1, "steps_to_90": 0}
    venv.close()


def test_seed_gives_copy_k_seed_plus_k_and_repeats():
    venv = make_vec_env("thesis-multi5", n_envs=2, overrides=SMALL)
    assert venv.seed(5) == [5, 5, 6, 6]
    a = venv.reset()
    _, ref = ref_envs(SMALL, 2, 5)
    assert same_obs(slot_obs(a, 3), ref[1]["robot_1"])
    venv.seed(5)
    assert same_obs(venv.reset(), a)
    venv.seed(6)
    b = venv.reset()
    assert same_obs(slot_obs(b, 0), slot_obs(a, 2)) and not same_obs(b, a)
    venv.close()


def test_vec_monitor_on_top():
    rng = np.random.default_rng(1)
    venv = VecMonitor(
        make_vec_env("thesis-multi5", n_envs=1, seed=0, overrides=TINY, monitor=False)
    )
    venv.reset()
    total = np.zeros(2)
    for _ in range(5):
        _, rew, dones, infos = venv.step(random_actions(rng, 2))
        total += rew
    assert dones.all()
    assert [i["episode"]["l"] for i in infos] == [5, 5]
    assert [i["episode"]["r"] for i in infos] == pytest.approx(total, abs=1e-4)
    assert "episode_team" in infos[0]
    venv.close()


def test_attributes_methods_render_errors_and_close():
    venv = make_vec_env("thesis-multi5", 2, 0, SMALL, render_mode="rgb_array")
    venv.reset()
    assert venv.get_attr("render_mode") == ["rgb_array"] * 4
    scen = venv.get_attr("scenario", indices=[3])[0]
    assert scen.width == 60 and scen.n_robots == 2
    venv.set_attr("tag", "x", indices=[2])
    assert venv.get_attr("tag", indices=[2, 3]) == ["x", "x"]
    with pytest.raises(AttributeError):
        venv.get_attr("tag", indices=[0])
    states = venv.env_method("state", indices=[0, 1, 2])
    assert len(states) == 3 and states[0].shape == (5 * 8 * 8 + 4 * 2,)
    assert venv.env_is_wrapped(VecMonitor) == [False] * 4
    frame = venv.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert len(venv.get_images()) == 4
    with pytest.raises(ValueError, match=r"expected \(4, 1\)"):
        venv.step(np.zeros((3, 1), np.float32))
    venv.step(np.zeros(4, np.float32))  # (num_envs,) is taken as (num_envs, 1)
    venv.close()
    venv.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        venv.step(np.zeros((4, 1), np.float32))
    plain = make_vec_env("thesis-multi5", 1, 0, SMALL)
    assert plain.render() is None
    plain.close()


def test_workers_give_the_same_episodes_as_in_process():
    n, seed = 3, 11
    local = make_vec_env("thesis-multi5", n, seed, TINY)
    # lambdas travel by cloudpickle; 3 copies over 2 workers (2 + 1)
    fns = [lambda: mrcov_env.parallel_env("thesis-multi5", **TINY) for _ in range(n)]
    remote = MultiAgentVecEnv(fns, n_workers=2)
    assert "2 workers" in repr(remote)
    remote.seed(seed)
    assert same_obs(local.reset(), remote.reset())
    assert local.reset_infos == remote.reset_infos
    rng = np.random.default_rng(3)
    for _ in range(12):  # two episode ends
        act = random_actions(rng, 2 * n)
        a, b = local.step(act), remote.step(act)
        assert same_obs(a[0], b[0])
        assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
        for ia, ib in zip(a[3], b[3], strict=True):
            ia, ib = dict(ia), dict(ib)
            if "terminal_observation" in ia:
                assert same_obs(ia.pop("terminal_observation"), ib.pop("terminal_observation"))
                assert ia.pop("episode").pop("t") >= 0 and ib.pop("episode").pop("t") >= 0
            assert ia == ib
    assert remote.get_attr("scenario") == local.get_attr("scenario")
    assert remote.env_method("state", indices=[5])[0].shape == local.env_method("state")[0].shape
    bad = random_actions(rng, 2 * n)
    bad[4] = np.nan  # copy 2, in worker 1: the env refuses NaN actions
    with pytest.raises(RuntimeError, match="worker 1 failed(.|\n)*NaN"):
        remote.step(bad)
    assert remote.get_attr("render_mode") == [None] * 6  # the pipes are still in step
    remote.close()
    remote.close()
    local.close()


def test_a_killed_worker_is_a_runtime_error_and_close_is_prompt():
    venv = make_vec_env("thesis-multi5", 2, 0, TINY, n_workers=2)
    venv.reset()
    os.kill(venv._procs[0].pid, signal.SIGKILL)
    venv._procs[0].join(5)
    with pytest.raises(RuntimeError, match="worker 0 failed(.|\n)*died"):
        venv.step(random_actions(np.random.default_rng(0), venv.num_envs))
    t = time.monotonic()
    venv.close()
    venv.close()
    assert time.monotonic() - t < 5.0
    assert not any(p.is_alive() for p in venv._procs)


# ---------------------------------------------------------------------- model


@pytest.mark.parametrize("local,glob", [(64, 32), (32, 16), (16, 8), (8, 8), (20, 12), (10, 4)])
def test_extractor_any_image_size(local, glob):
    space = mrcov_env.parallel_env(
        "thesis-multi5", obs_local_size=local, obs_global_size=glob
    ).observation_space("robot_0")
    ext = MrcovExtractor(space)
    batch = {k: th.as_tensor(np.stack([space[k].sample() for _ in range(3)])) for k in space}
    batch = {k: v.float() / 255.0 if v.dtype == th.uint8 else v for k, v in batch.items()}
    assert ext(batch).shape == (3, ext.features_dim) == (3, 256 + 128 + 64)


def test_make_ppo_uses_extractor_and_refuses_tiny_images():
    venv = make_vec_env("thesis-multi5", 1, 0, SMALL)
    model = make_ppo(venv, seed=0, n_steps=32, policy_kwargs={"net_arch": [32]})
    assert isinstance(model.policy.features_extractor, MrcovExtractor)
    assert model.n_steps == 32 and model.policy.net_arch == [32]
    assert default_ppo_kwargs()["gamma"] == 0.99
    venv.close()
    tiny = make_vec_env("thesis-multi5", 1, 0, dict(SMALL, obs_global_size=4))
    with pytest.raises(ValueError, match="channel-last"):
        make_ppo(tiny)
    tiny.close()


def _params(model):
    return [p.detach().clone() for p in model.policy.parameters()]


def test_ppo_seed_repeats_exactly():
    runs = []
    for seed in (0, 0, 1):
        venv = make_vec_env("thesis-multi5", 1, None, SMALL)  # seeded by PPO(seed=...)
        model = make_ppo(venv, seed=seed, **FAST_PPO)
        model.learn(256)
        runs.append(_params(model))
        venv.close()
    assert all(th.equal(a, b) for a, b in zip(runs[0], runs[1], strict=True))
    assert not all(th.equal(a, b) for a, b in zip(runs[0], runs[2], strict=True))


def test_ppo_smoke_save_load_and_learned_policy(tmp_path):
    venv = make_vec_env("thesis-multi5", 2, 0, SMALL)
    model = make_ppo(venv, seed=0, n_steps=128, batch_size=256, n_epochs=2)
    callback = TeamMetricsCallback()
    model.learn(2000, callback=callback)
    assert model.num_timesteps >= 2000
    assert len(model.ep_info_buffer) > 0  # episodes of 50 steps ended: ep_rew_mean is logged
    assert callback.n_episodes == 2 * (model.num_timesteps // 4) // 50  # 2 copies, 50 steps
    path = tmp_path / "ppo.zip"
    model.save(path)
    obs = venv.reset()
    venv.close()
    loaded = PPO.load(path, device="cpu")
    a, _ = model.predict(obs, deterministic=True)
    b, _ = loaded.predict(obs, deterministic=True)
    assert np.array_equal(a, b)

    policy = load_policy(str(path))
    assert isinstance(policy, Policy) and isinstance(policy, LearnedPolicy)
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL)
    traces = []
    for _ in range(2):
        obs, _ = env.reset(seed=3)
        policy.reset(env, 3)
        trace = []
        while env.agents:
            actions = policy.act(obs, env.world)
            assert set(actions) == set(env.agents)
            for act in actions.values():
                assert act.dtype == np.float32 and env.action_space("robot_0").contains(act)
            trace.append(np.concatenate(list(actions.values())))
            obs, _, term, trunc, infos = env.step(actions)
        traces.append(np.stack(trace))
    # the whole episode: to the step limit, or earlier where the robots finished the map
    assert len(traces[0]) == SMALL["max_steps"] or all(term.values())
    assert np.array_equal(traces[0], traces[1])
    # acting deterministically skips SB3's distribution: its mode, bit for bit
    obs, _ = env.reset(seed=4)
    policy.reset(env, 4)
    batch = policy.view({k: np.stack([o[k] for o in obs.values()]) for k in obs["robot_0"]})
    with th.no_grad():
        mode = policy.model.policy.get_distribution(
            {k: th.as_tensor(batch[k]) for k in policy.keys}).get_actions(deterministic=True)
    assert np.array_equal(policy._forward(batch), mode.numpy())

    stochastic = LearnedPolicy(loaded, deterministic=False)
    obs, _ = env.reset(seed=3)
    draws = []
    for _ in range(2):
        stochastic.reset(env, 5)
        draws.append([stochastic.act(obs, env.world)["robot_0"] for _ in range(3)])
    assert np.array_equal(draws[0], draws[1]) and not np.array_equal(draws[0][0], draws[0][1])
    wrong = mrcov_env.parallel_env("thesis-multi5", **dict(SMALL, obs_local_size=32))
    with pytest.raises(ValueError, match="trained on observations"):
        policy.reset(wrong, 0)


# ---------------------------------------------------------------------- imitation


class TurnPolicy:
    """A tiny scripted policy: a fixed turn rate (out of range on purpose: the env clips it)."""

    def __init__(self, turn):
        self.turn = turn
        self.seeds = []

    def reset(self, env, seed):
        self.seeds.append(seed)

    def act(self, observations, world):
        assert world is not None
        return {a: np.array([self.turn], np.float32) for a in observations}


def test_collect_demonstrations_and_behaviour_cloning(tmp_path):
    scripted = TurnPolicy(1.7)
    demos = collect_demonstrations(scripted, "thesis-multi5", seeds=(0, 1), overrides=TINY)
    assert scripted.seeds == [0, 1]
    assert len(demos) == 2 * 2 * 5 and demos.actions.shape == (20, 1)
    assert np.all(demos.actions == 1.0)  # clipped to the action space
    assert demos.observations["local"].shape == (20, 7, 16, 16)
    assert [e["steps"] for e in demos.episodes] == [5, 5] and demos.episode.tolist()[-1] == 1
    demos.save(tmp_path / "demos.npz")
    back = Demonstrations.load(tmp_path / "demos.npz")
    assert back.episodes == demos.episodes and np.array_equal(back.actions, demos.actions)
    assert same_obs(back.observations, demos.observations)
    strided = collect_demonstrations(scripted, "thesis-multi5", (0,), TINY, stride=2)
    assert len(strided) == 2 * 3

    demos = collect_demonstrations(TurnPolicy(0.5), "thesis-multi5", (0, 1), TINY)
    venv = make_vec_env("thesis-multi5", 1, 0, TINY)
    model = make_ppo(venv, seed=0, n_steps=32)
    log_std = model.policy.log_std.detach().clone()
    curve = pretrain_bc(model, demos, epochs=40, batch_size=10, lr=3e-3, loss="mse")
    assert curve[-1] < 0.1 * curve[0]
    pred, _ = model.predict(demos.observations, deterministic=True)
    assert np.abs(pred - 0.5).max() < 0.1
    assert th.equal(model.policy.log_std, log_std)  # train_std=False leaves exploration alone
    nll = pretrain_bc(model, demos, epochs=5, batch_size=10, lr=1e-3, loss="nll", train_std=True)
    assert nll[-1] < nll[0] and not th.equal(model.policy.log_std, log_std)
    with pytest.raises(ValueError, match="loss"):
        pretrain_bc(model, demos, loss="l1")
    venv.close()


def test_discrete_actions_through_adapter_and_policy():
    kw = dict(TINY, discrete_turns=5)
    venv = make_vec_env("thesis-multi5", 1, 0, kw)
    assert isinstance(venv.action_space, spaces.Discrete)
    venv.reset()
    _, _, dones, _ = venv.step(np.array([0, 4]))
    assert not dones.any()
    model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
    env = mrcov_env.parallel_env("thesis-multi5", **kw)
    obs, _ = env.reset(seed=0)
    policy = LearnedPolicy(model)
    policy.reset(env, 0)
    actions = policy.act(obs, env.world)
    assert all(isinstance(a, int) and 0 <= a < 5 for a in actions.values())
    env.step(actions)
    venv.close()
