"""The batched env's front ends: SB3's ``VecEnv`` (``agents.envs.batched_vec_env``, what
``make_vec_env`` gives by default), Gymnasium's ``VectorEnv`` (``mrcov_env.wrappers.vector``) and
TorchRL's ``EnvBase`` (``agents.envs.torchrl_env``), each checked by its library's tools and against the
single env it batches, step by step."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers.vector import RecordEpisodeStatistics
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import RandomPolicy, check_env_specs

from agents.envs._worker import EnvCopies
from agents.envs.batched_vec_env import BatchedVecEnv
from agents.envs.critic_obs import CriticObservation
from agents.envs.torchrl_env import MrcovTorchRLEnv
from agents.envs.vec_env import EnvFactory, MultiAgentVecEnv, make_vec_env
from agents.learning.callbacks import TeamMetricsCallback
from agents.learning.ppo import make_ppo
from mrcov_env.batched import BatchedEnv
from mrcov_env.core.batch import PARALLEL_WORLDS
from mrcov_env.wrappers.centralised import ENV_ID, CentralisedCoverageEnv
from mrcov_env.wrappers.vector import CoverageVectorEnv

SAME_STEP = {"autoreset_mode": AutoresetMode.SAME_STEP}
SMALL = dict(width=40, height=40, n_robots=2, obs_local_size=12, obs_global_size=8, n_mines=8)

# Small worlds whose episodes end often, by time limit and by covering the map, over every
# kinematics, sensor, action and observation mode the batched env has.
SB3_CASES = {
    "truncation": ("thesis-multi5", dict(SMALL, max_steps=9), {}),
    "termination": ("thesis-multi5", dict(SMALL, vision_radius=12.0, goal_coverage=0.5), {}),
    "obstacles-holonomic-flat": (
        "obstacles-5",
        dict(SMALL, n_robots=3, kinematics="holonomic", obs_mode="flat", max_steps=12),
        {},
    ),
    "sector-discrete-image": (
        "sector-5",
        dict(SMALL, discrete_turns=5, obs_mode="image", obs_global_size=12, max_steps=11),
        {},
    ),
    "speed-critic-time-limit": (
        "thesis-multi5",
        dict(SMALL, speed_control=True, max_steps=40),
        dict(critic=True, max_episode_steps=7),
    ),
}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def random_actions(space, rng, n):
    if isinstance(space, spaces.Discrete):
        return rng.integers(0, space.n, n)
    return rng.uniform(-1.0, 1.0, (n, *space.shape)).astype(np.float32)


def copied(obs):
    return {k: v.copy() for k, v in obs.items()} if isinstance(obs, dict) else obs.copy()


def same_obs(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    return np.array_equal(a, b)


def same_infos(got, want):
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        a, b = dict(a), dict(b)
        if "terminal_observation" in b:
            assert same_obs(a.pop("terminal_observation"), b.pop("terminal_observation"))
        if "episode" in b:
            a["episode"], b["episode"] = dict(a["episode"]), dict(b["episode"])
            assert a["episode"].pop("t") >= 0 and b["episode"].pop("t") >= 0
        assert a == b


# ---------------------------------------------------------------------- SB3


@pytest.mark.parametrize("case", list(SB3_CASES))
def test_sb3_batched_equals_multi_agent_vec_env(case):
    check_against_copies(*SB3_CASES[case], n_envs=3)


@pytest.mark.parametrize("case", ["truncation", "speed-critic-time-limit"])
def test_sb3_batched_on_numbas_threads_equals_multi_agent_vec_env(case):
    """``train.py --env-threads`` steps its worlds on numba's threads (``parallel=True``): the same numbers."""
    scenario, overrides, kw = SB3_CASES[case]
    check_against_copies(scenario, overrides, dict(kw, parallel=True), n_envs=PARALLEL_WORLDS)


def check_against_copies(scenario, overrides, kw, n_envs):
    seed = 5
    batched = make_vec_env(scenario, n_envs, seed, overrides, **kw)
    assert isinstance(batched, BatchedVecEnv)
    assert batched._slots.env._batch.threads(n_envs) == kw.get("parallel", False)
    factory = EnvFactory(scenario, overrides, critic=kw.get("critic", False))
    # not an EnvFactory: copies of parallel_env stepped one by one (EnvCopies), the reference
    ref = MultiAgentVecEnv(
        [lambda: factory()] * n_envs, max_episode_steps=kw.get("max_episode_steps")
    )
    assert isinstance(ref._local, EnvCopies)
    ref.seed(seed)
    assert batched.observation_space == ref.observation_space
    assert batched.action_space == ref.action_space
    assert batched.num_envs == ref.num_envs and batched.n_copies == n_envs
    assert same_obs(batched.reset(), ref.reset())
    assert batched.reset_infos == ref.reset_infos
    rng = np.random.default_rng(1)
    ends, last = 0, None
    for _ in range(150):
        act = random_actions(ref.action_space, rng, ref.num_envs)
        got, want = batched.step(act), ref.step(act)
        assert same_obs(got[0], want[0])
        assert got[1].dtype == want[1].dtype and np.array_equal(got[1], want[1])
        assert np.array_equal(got[2], want[2])
        same_infos(got[3], want[3])
        assert batched.reset_infos == ref.reset_infos
        if last is not None:
            same_infos(*last)  # terminal observations are copies: later steps leave them be
        last = got[3], want[3]
        ends += int(want[2].sum())
    assert ends >= 2 * ref.num_envs  # every case ends episodes
    batched.close()
    ref.close()


def test_sb3_ppo_trains_on_it_with_sb3s_checks():
    # SB3 has no VecEnv checker (DLR-RM/stable-baselines3#1251): its NaN check and its PPO, on
    # stock and on mrcov's policy (train.py's env: critic key, adapter time limit)
    flat = VecCheckNan(make_vec_env("thesis-multi5", 4, None, dict(SMALL, obs_mode="flat")))
    PPO("MlpPolicy", flat, n_steps=16, batch_size=64, n_epochs=1, seed=0).learn(128)
    flat.close()
    venv = make_vec_env("thesis-multi5", 4, None, SMALL, critic=True, max_episode_steps=16)
    callback = TeamMetricsCallback()
    model = make_ppo(VecCheckNan(venv), seed=0, n_steps=32, batch_size=128, n_epochs=1)
    model.learn(256, callback=callback)
    assert model.num_timesteps == 256
    assert len(model.ep_info_buffer) > 0 and callback.n_episodes == 4 * 2  # 32 steps, 2 episodes
    venv.close()
    monitored = VecMonitor(make_vec_env("thesis-multi5", 2, 0, SMALL, monitor=False))
    monitored.reset()
    monitored.step(random_actions(monitored.action_space, np.random.default_rng(0), 4))
    monitored.close()


def test_sb3_attributes_methods_and_errors():
    venv = make_vec_env("thesis-multi5", 2, 0, SMALL, critic=True)
    ref = MultiAgentVecEnv([EnvFactory("thesis-multi5", SMALL, critic=True)] * 2)
    ref.seed(0)
    assert "2 worlds x 2 robots" in repr(venv)
    venv.reset(), ref.reset()
    assert venv.get_attr("render_mode") == [None] * 4 and venv.render() is None
    assert venv.get_attr("scenario", indices=[3]) == ref.get_attr("scenario", indices=[3])
    assert venv.get_attr("world", indices=[2])[0].coverage == ref.get_attr("world", [2])[0].coverage
    a, b = venv.env_method("state", indices=[0, 3]), ref.env_method("state", indices=[0, 3])
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    venv.set_attr("tag", "x", indices=[2])
    assert venv.get_attr("tag", indices=[2, 3]) == ["x", "x"]
    with pytest.raises(AttributeError):
        venv.get_attr("tag", indices=[0])
    assert venv.env_is_wrapped(CriticObservation) == ref.env_is_wrapped(CriticObservation)
    assert venv.env_is_wrapped(VecMonitor) == [False] * 4
    with pytest.raises(ValueError, match=r"expected \(4, 1\)"):
        venv.step(np.zeros((3, 1), np.float32))
    with pytest.raises(RuntimeError, match="without step_async"):
        venv.step_wait()
    venv.step(np.zeros(4, np.float32))  # (num_envs,) is taken as (num_envs, 1)
    venv.close()
    venv.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        venv.step(np.zeros((4, 1), np.float32))
    ref.close()
    with pytest.raises(ValueError, match="critic=True needs obs_mode='dict'"):
        make_vec_env("thesis-multi5", 1, 0, dict(SMALL, obs_mode="flat"), critic=True)


def test_make_vec_env_batches_in_process_and_shards_over_workers():
    assert isinstance(make_vec_env("thesis-multi5", 1, 0, SMALL), BatchedVecEnv)
    comm = make_vec_env("comm-5", 2, 0, SMALL)  # the robots' own knowledge in the infos
    assert isinstance(comm, BatchedVecEnv)
    comm.reset()
    assert "neighbours" in comm.reset_infos[0] and "known_coverage" in comm.reset_infos[1]
    comm.close()
    for kw in (dict(n_workers=1), dict(render_mode="rgb_array")):
        venv = make_vec_env("thesis-multi5", 1, 0, SMALL, **kw)
        assert isinstance(venv, MultiAgentVecEnv)
        venv.close()
        with pytest.raises(ValueError, match="parallel=True threads the in-process batch"):
            make_vec_env("thesis-multi5", 1, 0, SMALL, parallel=True, **kw)
    with pytest.raises(ValueError, match="parallel = 1: expected True or False"):
        make_vec_env("thesis-multi5", 1, 0, SMALL, parallel=1)


@pytest.mark.parametrize("scenario", ["thesis-multi5", "comm-5"])
def test_worker_shards_equal_the_in_process_batch(scenario):
    """Two workers, each stepping its copies as one batch of the engine (WorldSlots), give
    what one in-process batch gives, step by step."""
    kw = dict(SMALL, max_steps=12)
    batched = make_vec_env(scenario, 3, 7, kw, critic=scenario == "thesis-multi5")
    sharded = make_vec_env(scenario, 3, 7, kw, critic=scenario == "thesis-multi5", n_workers=2)
    assert same_obs(copied(batched.reset()), sharded.reset())
    assert batched.reset_infos == sharded.reset_infos
    rng = np.random.default_rng(3)
    for _ in range(30):
        act = random_actions(batched.action_space, rng, batched.num_envs)
        got, want = sharded.step(act), batched.step(act)
        assert same_obs(got[0], want[0]) and np.array_equal(got[1], want[1])
        assert np.array_equal(got[2], want[2])
        same_infos(got[3], want[3])
        assert batched.reset_infos == sharded.reset_infos
    batched.close()
    sharded.close()


# ---------------------------------------------------------------------- Gymnasium

GYM_CASES = {
    "dict-truncation": dict(SMALL, max_steps=9),
    "flat-termination": dict(SMALL, obs_mode="flat", vision_radius=12.0, goal_coverage=0.5),
    "image-holonomic": dict(
        SMALL, n_robots=3, obs_mode="image", obs_local_size=40, kinematics="holonomic", max_steps=8
    ),
    "speed-sector": dict(SMALL, speed_control=True, sensor="sector", max_steps=10),
}


@pytest.mark.parametrize("case", list(GYM_CASES))
def test_gymnasium_vector_env_equals_sync_vector_env(case):
    kw, n_envs = GYM_CASES[case], 3
    vec = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(vec, CoverageVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    ref = gym.make_vec(ENV_ID, n_envs, vectorization_mode="sync", vector_kwargs=SAME_STEP, **kw)
    assert vec.single_observation_space == ref.single_observation_space
    assert vec.single_action_space == ref.single_action_space
    assert vec.observation_space == ref.observation_space
    assert vec.action_space == ref.action_space
    got, want = vec.reset(seed=3), ref.reset(seed=3)
    assert data_equivalence(got, want, exact=True)
    assert vec.observation_space.contains(got[0])
    vec.action_space.seed(0)
    ends = 0
    for _ in range(60):
        act = vec.action_space.sample()
        got, want = vec.step(act), ref.step(act)
        assert data_equivalence(got, want, exact=True)
        ends += int(np.sum(want[2] | want[3]))
    assert ends >= 2 * n_envs
    vec.close()
    ref.close()


def test_gymnasium_vector_wrappers_seeds_and_errors():
    kw = dict(SMALL, max_steps=6)
    vec = RecordEpisodeStatistics(gym.make_vec(ENV_ID, 2, "vector_entry_point", **kw))
    obs, _ = vec.reset(seed=[4, 9])
    single = CentralisedCoverageEnv(**kw)
    assert data_equivalence({k: v[1] for k, v in obs.items()}, single.reset(seed=9)[0], exact=True)
    total = np.zeros(2)
    for _ in range(6):
        _, reward, _, truncated, info = vec.step(np.zeros((2, 2), np.float32))
        total += reward
    assert truncated.all() and np.allclose(info["episode"]["r"], total)
    with pytest.raises(ValueError, match=r"expected \(2, 2\)"):
        vec.step(np.zeros((2, 3), np.float32))
    with pytest.raises(TypeError, match="numeric"):
        vec.step(np.array([["a", "b"], ["c", "d"]]))
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"reset_mask": np.array([True, False])})
    vec.close()
    with pytest.raises(ValueError, match="does not render"):
        CoverageVectorEnv(2, render_mode="rgb_array", **kw)
    with pytest.raises(ValueError, match="discrete_turns"):
        CoverageVectorEnv(2, discrete_turns=3, **kw)


# ---------------------------------------------------------------------- TorchRL

TORCHRL_CASES = {
    "flat": dict(SMALL, obs_mode="flat", max_steps=5),
    "dict-termination": dict(SMALL, vision_radius=15.0, goal_coverage=0.4, max_steps=30),
    "image-discrete": dict(
        SMALL, obs_mode="image", obs_global_size=12, discrete_turns=4, max_steps=12
    ),
}


def _rows(obs, k, n):
    """The batched env's rows as TorchRL's (K, N, ...) tensors."""
    if isinstance(obs, dict):
        return {key: th.as_tensor(v).reshape(k, n, *v.shape[1:]) for key, v in obs.items()}
    return th.as_tensor(obs).reshape(k, n, *obs.shape[1:])


def _same(td_obs, want) -> bool:
    if isinstance(want, dict):
        return all(th.equal(td_obs[key], v) for key, v in want.items())
    return th.equal(td_obs, want)


@pytest.mark.parametrize("case", list(TORCHRL_CASES))
def test_torchrl_env_passes_check_env_specs_and_equals_the_batched_env(case):
    kw, k = TORCHRL_CASES[case], 3
    th.manual_seed(0)  # the specs' random actions
    env = MrcovTorchRLEnv("thesis-multi5", k, **kw)
    check_env_specs(env, break_when_any_done="both", seed=0)
    ref = BatchedEnv("thesis-multi5", k, **kw)
    n, g = ref.n_robots, "agents"
    env.set_seed(7)
    td = env.reset()
    obs, info = ref.reset(seed=7)
    assert _same(td[g, "observation"], _rows(obs, k, n))
    ends = 0
    for _ in range(40):
        td.set((g, "action"), env.full_action_spec[g, "action"].rand())
        action = td[g, "action"].numpy()
        stepped, td = env.step_and_maybe_reset(td)
        obs, reward, terminated, truncated, info = ref.step(action)
        nxt = stepped["next"]
        final = info["final"]
        want = _rows(obs, k, n)
        if final.any():
            ends += int(final.sum())
            want_final = _rows(info["final_obs"], int(final.sum()), n)
            rows = th.as_tensor(final)
            assert _same(nxt[g, "observation"][rows], want_final)
            assert np.array_equal(
                nxt["info", "coverage"][rows].squeeze(-1).numpy(), info["final_info"]["coverage"]
            )
        assert _same(td[g, "observation"], want)  # after the reset: the next episode's first
        assert th.equal(nxt[g, "reward"].squeeze(-1), th.as_tensor(reward.reshape(k, n)).float())
        assert th.equal(nxt["terminated"].squeeze(-1), th.as_tensor(terminated))
        assert th.equal(nxt["truncated"].squeeze(-1), th.as_tensor(truncated))
        assert th.equal(nxt[g, "done"].squeeze(-1).all(-1), th.as_tensor(terminated | truncated))
        running = th.as_tensor(~final)
        assert np.array_equal(
            nxt[g, "info", "distance"][running].squeeze(-1).numpy(), info["distance"][~final]
        )
    assert ends >= k


def test_torchrl_random_rollout_collector_and_partial_reset():
    env = MrcovTorchRLEnv("thesis-multi5", 4, **dict(SMALL, max_steps=6))
    td = env.rollout(13, break_when_any_done=False)
    assert td.shape == (4, 13) and td["next", "done"].sum() == 4 * 2
    collector = Collector(
        env, RandomPolicy(env.full_action_spec), frames_per_batch=40, total_frames=80
    )
    batches = [b for b in collector]
    assert [b.numel() for b in batches] == [40, 40]
    collector.shutdown()
    env.set_seed(3)
    before = env.reset()
    env.rand_step(before.clone())
    env.set_seed(3)  # world 1 alone back to its seeded start (seed 3 + 1), the others go on
    after = env.reset(TensorDict({"_reset": th.tensor([[False], [True], [False], [False]])}, [4]))
    obs, was = after["agents", "observation", "state"], before["agents", "observation", "state"]
    assert th.equal(obs[1], was[1]) and not th.equal(obs[0], was[0])


def test_the_centralised_envs_take_coarse_cells():
    """With obs_local_cell / obs_global_cell the joint images have the coarse sides, and the
    vector env equals the single one."""
    kw = dict(SMALL, obs_local_size=16, obs_local_cell=4, obs_global_size=8, obs_global_cell=2)
    single = gym.make("mrcov/Coverage-v0", **kw)
    obs, _ = single.reset(seed=2)
    n = single.unwrapped.n_robots
    assert obs["local"].shape == (7 * n, 4, 4) and obs["global"].shape[1:] == (4, 4)
    assert single.observation_space.contains(obs)
    envs = gym.make_vec("mrcov/Coverage-v0", num_envs=1, vectorization_mode="vector_entry_point",
                        **kw)  # fmt: skip
    vobs, _ = envs.reset(seed=2)
    assert all(np.array_equal(vobs[k][0], obs[k]) for k in obs)
    envs.close()
