"""DAgger, the centralised critic, the imitation-regularised PPO and the adapter's time limit."""

import numpy as np
import pytest
import torch as th
from pettingzoo.test import parallel_api_test
from test_agents import TurnPolicy as Turn  # a fixed turn for every robot

import mrcov_env
from agents.envs.critic_obs import CRITIC_KEY, CriticObservation
from agents.envs.vec_env import make_vec_env
from agents.learning.dagger import betas, dagger, default_teacher
from agents.learning.features import CriticExtractor, MrcovExtractor
from agents.learning.imitation import collect_labelled
from agents.learning.policy import LearnedPolicy
from agents.learning.ppo import actor_mean, actor_parameters, make_ppo
from mrcov_env.evaluation.processes import Workers

SMALL = dict(width=60, height=60, n_robots=2, obs_local_size=16, obs_global_size=8, max_steps=50)
TINY = dict(SMALL, n_mines=10, max_steps=8)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def headings(demos):
    s = demos.observations["state"]
    return np.arctan2(s[:, 3], s[:, 2])


def test_betas_fall_from_one_to_zero():
    assert betas(3) == pytest.approx([1.0, 2 / 3, 1 / 3, 0.0])
    assert betas(1) == [1.0, 0.0] and betas(0) == [1.0]


def test_labels_are_the_teachers_while_the_learner_drives():
    teacher, learner = Turn(0.0), Turn(0.5)
    kw = dict(TINY, max_turn_rate=0.5)
    driven = collect_labelled(teacher, "thesis-multi5", (3,), kw, learner=learner, beta=0.0)
    assert np.all(driven.actions == 0.0)  # every label is the teacher's: go straight
    h = headings(driven).reshape(-1, 2)  # (steps, robots)
    assert np.allclose(np.diff(np.unwrap(h, axis=0), axis=0), 0.25)  # executed: the learner's
    alone = collect_labelled(teacher, "thesis-multi5", (3,), kw)
    assert np.allclose(np.diff(headings(alone).reshape(-1, 2), axis=0), 0.0)
    assert teacher.seeds == [3, 3] and learner.seeds == [3]
    mixed = collect_labelled(teacher, "thesis-multi5", (3,), kw, learner=learner, beta=0.5,
                             rng_seed=1)  # fmt: skip
    turns = np.diff(np.unwrap(headings(mixed).reshape(-1, 2), axis=0), axis=0)
    assert np.isclose(turns, 0.0).any() and np.isclose(turns, 0.25).any()
    again = collect_labelled(teacher, "thesis-multi5", (3,), kw, learner=learner, beta=0.5,
                             rng_seed=1)  # fmt: skip
    assert np.array_equal(headings(again), headings(mixed))
    short = collect_labelled(teacher, "thesis-multi5", (3,), kw, max_steps=3)
    assert len(short) == 3 * 2 and short.episodes[0]["steps"] == 3
    with pytest.raises(ValueError, match="beta"):
        collect_labelled(teacher, "thesis-multi5", (3,), kw, beta=0.5)  # no learner
    with pytest.raises(ValueError, match="beta"):
        collect_labelled(teacher, "thesis-multi5", (3,), kw, learner=learner, beta=1.5)


def test_dagger_aggregates_every_round_and_fits_the_teacher():
    venv = make_vec_env("thesis-multi5", 1, 0, TINY, critic=True)
    model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
    data, rounds = dagger(model, [(Turn(0.3), "thesis-multi5", TINY, 2)], rounds=2, epochs=30,
                          seed_base=100)  # fmt: skip
    assert [r.beta for r in rounds] == [1.0, 0.5, 0.0]
    assert [r.labels for r in rounds] == [2 * 8 * 2] * 3
    assert [r.total_labels for r in rounds] == [32, 64, 96] == [32, 64, len(data)]
    assert sorted({e["seed"] for e in data.episodes}) == list(range(100, 106))
    assert CRITIC_KEY not in data.observations  # the env's own observation, no critic input
    assert rounds[-1].loss < rounds[0].loss
    obs = {k: th.as_tensor(v) for k, v in data.observations.items()}
    with th.no_grad():
        mean = actor_mean(model.policy, model.policy.obs_to_tensor(data.observations)[0])
    assert obs and abs(float(mean.mean()) - 0.3) < 0.1
    venv.close()


def test_dagger_runs_every_task_each_round_on_seeds_of_its_own():
    """A mixture's parts: each task its teacher, scenario and episodes; the seeds count on from
    one task to the next and one round to the next; the labels are each teacher's."""
    venv = make_vec_env("thesis-multi5", 1, 0, TINY, critic=True)
    model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
    three = dict(TINY, n_robots=3)
    tasks = [(Turn(0.3), "thesis-multi5", TINY, 2), (Turn(-0.4), "thesis-multi5", three, 1)]
    data, rounds = dagger(model, tasks, rounds=1, epochs=1, seed_base=100)
    assert [r.labels for r in rounds] == [2 * 8 * 2 + 8 * 3] * 2  # 8 steps of 2 and 3 robots
    seeds = [e["seed"] for e in data.episodes]
    assert seeds == [100, 101, 102, 103, 104, 105]
    first = data.actions[: 2 * 8 * 2]
    second = data.actions[2 * 8 * 2 : 2 * 8 * 2 + 8 * 3]
    assert np.allclose(first, 0.3) and np.allclose(second, -0.4)
    venv.close()


def test_dagger_on_worker_processes_gathers_the_same_data_and_fits_the_same_actor():
    """Each round's tasks on two spawned workers, the learner handed over as a checkpoint and the
    teachers by name: the labels, observations, episodes and the refit actor are those of one
    process, bit for bit."""
    three = dict(TINY, n_robots=3)
    tasks = [(("discoverage", {"idle_mode": "global"}), "thesis-multi5", TINY, 2),
             (("lawnmower", {}), "thesis-multi5", three, 1)]  # fmt: skip
    runs = []
    for processes in (1, 2):
        venv = make_vec_env("thesis-multi5", 1, 0, TINY, critic=True)
        model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
        with Workers(processes) as workers:
            data, rounds = dagger(model, tasks, rounds=2, epochs=2, seed_base=100,
                                  workers=workers)  # fmt: skip
            if processes == 2:  # a Policy object cannot go to a worker
                with pytest.raises(ValueError, match="spec"):
                    dagger(model, [(Turn(0.3), "thesis-multi5", TINY, 1)], rounds=1, epochs=1,
                           seed_base=100, workers=workers)  # fmt: skip
        runs.append((data, [r.loss for r in rounds], model.policy.state_dict()))
        venv.close()
    (one, losses_one, weights_one), (two, losses_two, weights_two) = runs
    assert one.episodes == two.episodes and [e["seed"] for e in one.episodes] == list(
        range(100, 109))
    assert np.array_equal(one.actions, two.actions) and np.array_equal(one.episode, two.episode)
    for key, value in one.observations.items():
        assert np.array_equal(value, two.observations[key]), key
    assert losses_one == losses_two
    assert all(weights_one[k].equal(weights_two[k]) for k in weights_one)


def test_dagger_records_the_frontier_key_of_a_model_that_reads_it():
    from agents.observation.frontier_features import FRONTIER_KEY
    from agents.observation.view import LearnerView

    s = mrcov_env.get_scenario("thesis-multi5", **TINY)
    view = LearnerView.fit(s, frontier=True, critic=True)  # 16 m -> 8 x 8, as training's
    inner = view.make_vec_env(s, 1, 0)
    model = make_ppo(inner, 0, view=view, n_steps=16, batch_size=16)
    assert model.policy.frontier_features and model.policy.view == view
    plain = make_vec_env(s, 1, 0)  # a 1 m env: the key is computed from its crop
    with pytest.raises(ValueError, match="reset"):  # which needs the env's geometry
        LearnedPolicy(model).view({k: v[:1] for k, v in plain.reset().items()})
    start = {k: v.clone() for k, v in model.policy.state_dict().items()}
    for scenario in (s, view.env_scenario(s)):  # the plain env, and the one at the view
        model.policy.load_state_dict(start)  # each run refits the actor
        data, _ = dagger(model, [(Turn(0.3), scenario, None, 1)], rounds=1, epochs=1,
                         seed_base=100)  # fmt: skip
        got = data.observations[FRONTIER_KEY]
        assert got.shape == (len(data), 8) and got[:, 7].all()  # the map has a frontier early on
        assert data.observations["local"].shape[1:] == (7, 8, 8)  # recorded as the model reads
        if scenario is s:
            first = data.observations
        else:  # the same labels either way
            assert first.keys() == data.observations.keys()
            for key, value in first.items():
                assert np.array_equal(value, data.observations[key]), key
    inner.close()
    plain.close()


def test_default_teachers_idle_on_observable_targets():
    name, params = default_teacher("thesis-multi5")
    wanted = {"idle_mode": "global", "sigma_theta": 1.0}
    assert name == "discoverage" and params == wanted
    assert default_teacher("clustered-5") == (
        "discoverage",
        {"idle_mode": "global", "sigma_theta": 1.0, "mine_gain": 1000.0},
    )
    params["idle_mode"] = "stop"  # a copy: the table is not changed through it
    assert default_teacher("thesis-multi5")[1] == wanted


def test_teachers_are_chosen_on_seeds_no_training_or_evaluation_uses():
    from agents.learning import training
    from agents.learning.dagger import TEACHER_SELECTION_SEEDS

    bases = (training.DAGGER_SEED_BASE, training.EVAL_SEED_BASE, training.CURVE_SEED_BASE)
    # each range holds far fewer than 10,000 seeds in any run of train.py's defaults
    assert all(not b <= TEACHER_SELECTION_SEEDS[0] < b + 10_000 for b in bases)


# ---------------------------------------------------------------------- critic


def test_critic_observation_is_state_plus_identity_and_passes_the_api_test():
    env = CriticObservation(mrcov_env.parallel_env("thesis-multi5", **TINY))
    parallel_api_test(env, num_cycles=10)
    obs, _ = env.reset(seed=0)
    state = env.state()
    for i, a in enumerate(env.possible_agents):
        c = obs[a][CRITIC_KEY]
        assert env.observation_space(a).contains(obs[a])
        assert np.array_equal(c[: len(state)], state)
        assert c[len(state) :].tolist() == [float(j == i) for j in range(2)]
    assert env.observation_space("robot_0") is env.observation_space("robot_0")


def test_actor_and_critic_have_separate_features_and_the_value_loss_spares_the_actor():
    venv = make_vec_env("thesis-multi5", 1, 0, TINY, critic=True)
    model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
    p = model.policy
    assert isinstance(p.pi_features_extractor, MrcovExtractor)
    assert isinstance(p.vf_features_extractor, CriticExtractor)
    assert CRITIC_KEY not in p.pi_features_extractor.branches
    obs = p.obs_to_tensor(venv.reset())[0]
    p.predict_values(obs).sum().backward()
    assert all(q.grad is None for q in actor_parameters(p))
    assert any(q.grad is not None for q in p.vf_features_extractor.parameters())
    # the actor does not read the critic key: the plain env's observation is enough to act
    env = mrcov_env.parallel_env("thesis-multi5", **TINY)
    o, _ = env.reset(seed=0)
    policy = LearnedPolicy(model)
    policy.reset(env, 0)
    assert set(policy.act(o, env.world)) == set(env.agents)
    venv.close()


def test_imitation_term_anneals_and_pulls_the_actor_towards_the_targets():
    from agents.learning.imitation import collect_demonstrations

    demos = collect_demonstrations(Turn(0.6), "thesis-multi5", (0, 1), TINY)
    runs = {}
    for coef in (0.0, 50.0):
        venv = make_vec_env("thesis-multi5", 1, 0, TINY, critic=True)
        model = make_ppo(venv, seed=0, n_steps=32, batch_size=32, n_epochs=4, learning_rate=1e-3)
        model.set_imitation(demos.observations, demos.actions, coef, anneal=10_000)
        assert model.current_bc_coef() == coef
        model.learn(128)
        obs = model.policy.obs_to_tensor(demos.observations)[0]
        with th.no_grad():
            runs[coef] = float(((actor_mean(model.policy, obs) - 0.6) ** 2).mean())
        venv.close()
    assert runs[50.0] < 0.1 * runs[0.0]
    model.num_timesteps = 5_000
    assert model.current_bc_coef() == pytest.approx(25.0)
    model.num_timesteps = 20_000
    assert model.current_bc_coef() == 0.0


def test_saved_model_leaves_the_imitation_data_out(tmp_path):
    from agents.learning.imitation import collect_demonstrations

    demos = collect_demonstrations(Turn(0.6), "thesis-multi5", (0,), TINY)
    venv = make_vec_env("thesis-multi5", 1, 0, TINY, critic=True)
    model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
    bare = tmp_path / "bare.zip"
    model.save(bare)
    big = {k: np.repeat(v, 50, axis=0) for k, v in demos.observations.items()}
    model.set_imitation(big, np.repeat(demos.actions, 50, axis=0), 1.0, 100)
    model.save(tmp_path / "with.zip")
    assert (tmp_path / "with.zip").stat().st_size < 1.1 * bare.stat().st_size
    venv.close()


# ---------------------------------------------------------------------- time limit


def test_adapter_time_limit_truncates_and_bootstraps():
    venv = make_vec_env("thesis-multi5", 1, 0, dict(SMALL, max_steps=50), max_episode_steps=7)
    venv.reset()
    for t in range(1, 8):
        _, _, dones, infos = venv.step(np.zeros((2, 1), np.float32))
        assert dones.all() == (t == 7)
    assert all(i["TimeLimit.truncated"] and "terminal_observation" in i for i in infos)
    # the robots still see the env's own clock: time_left counts down to max_steps=50
    assert infos[0]["terminal_observation"]["state"][5] == pytest.approx(1 - 7 / 50)
    venv.close()
    with pytest.raises(ValueError, match="max_episode_steps"):
        make_vec_env("thesis-multi5", 1, 0, SMALL, max_episode_steps=0)


def test_labels_of_the_wrong_shape_are_refused():
    from agents.envs.heading_vector import HeadingVectorVecEnv
    from agents.learning.imitation import collect_demonstrations, pretrain_bc

    demos = collect_demonstrations(Turn(0.3), "thesis-multi5", (0,), TINY)  # (M, 1) turns
    venv = HeadingVectorVecEnv(make_vec_env("thesis-multi5", 1, 0, TINY), np.pi)
    model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)  # acts with (cos, sin)
    with pytest.raises(ValueError, match="shape"):
        pretrain_bc(model, demos, epochs=1)
    venv.close()


def test_fit_learning_rate_anneals_to_final_lr():
    from agents.learning.imitation import collect_demonstrations, pretrain_bc

    demos = collect_demonstrations(Turn(0.3), "thesis-multi5", (0,), TINY)
    fits = {}
    for final in (None, 1e-3, 0.0):
        venv = make_vec_env("thesis-multi5", 1, 0, TINY)
        model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
        pretrain_bc(model, demos, epochs=3, batch_size=4, lr=1e-3, final_lr=final)
        fits[final] = [p.detach().clone() for p in actor_parameters(model.policy)]
        venv.close()
    same = lambda a, b: all(th.equal(x, y) for x, y in zip(a, b, strict=True))  # noqa: E731
    assert same(fits[None], fits[1e-3])  # annealing from 1e-3 to 1e-3 changes nothing
    assert not same(fits[None], fits[0.0])


def test_labels_come_from_the_evaluation_rollout():
    from mrcov_env.evaluation import evaluate

    kw = dict(SMALL, n_mines=10)
    alone = collect_labelled(Turn(0.2), "thesis-multi5", (4, 5), kw, max_steps=30)
    runs = evaluate(Turn(0.2), "thesis-multi5", (4, 5), overrides=kw, step_limit=30)
    assert alone.episodes == [
        {"seed": r.seed, "steps": r.steps, "coverage": r.final_coverage,
         "coverage_200": r.coverage_at_200, "mines_found": r.mines_found}
        for r in runs
    ]  # fmt: skip
    assert [r.steps for r in runs] == [30, 30] and not any(r.terminated for r in runs)
    assert np.bincount(alone.episode).tolist() == [30 * 2, 30 * 2]  # steps x robots per episode


def test_the_critic_averages_its_map_planes_over_blocks():
    venv = make_vec_env("thesis-multi5", 1, 0, dict(SMALL, obs_global_size=16), critic=True)
    obs_space = venv.observation_space
    venv.close()
    planes = (5, 16, 16)
    critic = CriticExtractor(obs_space, planes, 64, pool=2)
    assert critic.pool == 2
    x = th.rand(3, obs_space[CRITIC_KEY].shape[0])
    n = 5 * 16 * 16
    # the reference: each 2x2 block of every plane (channel, row, column) averaged by hand
    img = x[:, :n].reshape(3, 5, 8, 2, 8, 2).mean(dim=(3, 5))
    inner = critic.cnn[1]  # the CNN after the pooling, on 8x8 planes
    expected = th.cat([inner(img), critic.mlp(x[:, n:])], dim=1)
    assert th.allclose(critic({CRITIC_KEY: x}), expected, atol=1e-6)
    assert CriticExtractor(obs_space, planes, 64, pool=8).pool == 4  # never below 4x4
    for bad in (0, 1.5, "2"):
        with pytest.raises(ValueError, match="critic pool"):
            CriticExtractor(obs_space, planes, 64, pool=bad)


def test_ppo_builds_a_pooled_critic_and_checkpoints_keep_its_pool(tmp_path):
    from agents.learning.checkpoint import load_checkpoint, save_checkpoint

    venv = make_vec_env("thesis-multi5", 1, 0, dict(SMALL, obs_global_size=16), critic=True)
    model = make_ppo(venv, seed=0, n_steps=16, batch_size=16)
    assert model.policy.vf_features_extractor.pool == 2  # the training default
    save_checkpoint(model, tmp_path / "m.zip")
    back = load_checkpoint(tmp_path / "m.zip", device="cpu")
    assert back.policy.vf_features_extractor.pool == 2
    older = make_ppo(venv, seed=0, n_steps=16, batch_size=16, policy_kwargs={"critic_pool": 1})
    assert older.policy.vf_features_extractor.pool == 1
    venv.close()
