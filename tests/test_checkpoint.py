"""agents/learning/checkpoint.py: checkpoints load without running code from the file, a real one from
mrcov's training acts exactly as the model that was saved, and one saved before the learner's view
existed (``observation_pools`` ... in its policy kwargs) acts as it did then."""

import base64
import json
import pickle
import zipfile

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

import mrcov_env
from agents.envs.vec_env import make_vec_env
from agents.learning.checkpoint import DESCRIPTION, _decode_space, _encode_space, save_checkpoint
from agents.learning.policy import LearnedPolicy, load_policy
from agents.learning.ppo import RegularisedPPO, make_ppo
from agents.observation.frontier_features import FRONTIER_KEY, MINE_KEY
from agents.observation.view import LearnerView

DATA = __import__("pathlib").Path(__file__).parent / "data"

TINY = dict(width=40, height=40, n_robots=2, n_mines=5, obs_local_size=16, obs_global_size=8,
            max_steps=30)  # fmt: skip


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def trained(overrides=TINY, frontier=False, mines=False, vector=False, **ppo):
    """A model made as ``agents.learning.training.train`` makes it (the learner's view: the env at its
    cells, the critic key, the frontier key with ``frontier``, the mine_frontier key with
    ``mines``, direction vectors with ``vector``; normalised rewards), after two PPO updates."""
    s = mrcov_env.get_scenario("thesis-multi5", **overrides)
    view = LearnerView.fit(s, frontier=frontier, mine_frontier=mines, critic=True,
                           heading_vector=vector)  # fmt: skip
    venv = VecNormalize(view.make_vec_env(s, 1, 0), norm_obs=False, norm_reward=True, gamma=0.99)
    model = make_ppo(venv, 0, view=view, n_steps=16, batch_size=16, **ppo)
    model.learn(64)
    venv.close()
    return model


def episode(policy, overrides=TINY, seed=3, view=None):
    """The actions of one episode; with ``view``, on the env built at it (the coarse images and
    the frontier keys from the env), else on the plain one (1 m)."""
    env = mrcov_env.parallel_env("thesis-multi5", **overrides)
    if view is not None:
        env = mrcov_env.parallel_env(view.env_scenario(env.scenario))
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    trace = []
    while env.agents:
        actions = policy.act(obs, env.world)
        trace.append([np.asarray(actions[a]).tolist() for a in sorted(actions)])
        obs, *_ = env.step(actions)
    return trace


def rewrite(src, dst, data=None, description=None, drop=()):
    """A copy of the zip ``src`` with its ``data`` / description JSON edited by the callables
    ``data`` / ``description`` and the members in ``drop`` left out."""
    edit = {"data": data, DESCRIPTION: description}
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for name in a.namelist():
            if name in drop:
                continue
            content = a.read(name)
            if edit.get(name):
                obj = json.loads(content)
                edit[name](obj)
                content = json.dumps(obj)
            b.writestr(name, content)
    return dst


class CreatesFile:
    """Unpickling this opens ``path`` for writing: the file appears if the pickle runs."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def payload(marker):
    blob = base64.b64encode(pickle.dumps(CreatesFile(marker))).decode()
    return {":type:": "<class 'dict'>", ":serialized:": blob}


@pytest.mark.parametrize(
    "overrides, frontier, mines",
    [(TINY, False, False), (dict(TINY, discrete_turns=3), False, False), (TINY, True, False),
     (dict(TINY, mine_layout="clustered"), True, True)],
    ids=["box", "discrete", "frontier-key", "mine-key"],
)  # fmt: skip
def test_a_training_checkpoint_loads_and_acts_as_before(tmp_path, overrides, frontier, mines):
    model = trained(overrides, frontier, mines)
    assert (FRONTIER_KEY in model.observation_space.spaces) == frontier
    assert (MINE_KEY in model.observation_space.spaces) == mines
    path = tmp_path / "model.zip"
    save_checkpoint(model, path)
    with zipfile.ZipFile(path) as archive:
        data = json.loads(archive.read("data"))
        objects = json.loads(archive.read(DESCRIPTION))["objects"]
    pickled = {k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v}
    assert {"policy_class", "policy_kwargs", "observation_space", "action_space"} <= set(objects)
    assert pickled - set(objects) <= {"_last_obs", "_last_original_obs", "_last_episode_starts",
                                      "ep_info_buffer", "ep_success_buffer"}  # fmt: skip

    loaded = load_policy(str(path), algorithm="RegularisedPPO")
    before = RegularisedPPO.load(path, device="cpu")  # SB3's own (unpickling) load: our own file
    assert isinstance(loaded.model, RegularisedPPO)
    saved, back = model.policy.state_dict(), loaded.model.policy.state_dict()
    assert saved.keys() == back.keys() and all(th.equal(saved[k], back[k]) for k in saved)
    assert loaded.model.observation_space == model.observation_space
    assert loaded.model.action_space == model.action_space
    assert loaded.model.policy.observation_pools == model.policy.observation_pools
    assert loaded.model.policy.frontier_features == model.policy.frontier_features == frontier
    assert loaded.model.policy.mine_features == model.policy.mine_features == mines
    assert loaded.model.policy_kwargs["features_extractor_class"] is type(
        model.policy.features_extractor
    )
    for name in ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "ent_coef"):
        assert getattr(loaded.model, name) == getattr(model, name), name
    assert loaded.model.clip_range(1.0) == model.clip_range(1.0)

    assert loaded.model.policy.view == model.policy.view
    reference = episode(LearnedPolicy(model), overrides)
    assert len(reference) == TINY["max_steps"]
    assert episode(loaded, overrides) == reference == episode(LearnedPolicy(before), overrides)
    # on the env built at the model's view the same actions: the same observations
    assert episode(loaded, overrides, view=loaded.model.policy.view) == reference
    draws = [
        episode(LearnedPolicy(m, deterministic=False), overrides, 5) for m in (model, loaded.model)
    ]
    assert draws[0] == draws[1]


def test_a_checkpoint_saved_before_views_existed_acts_as_it_did():
    """tests/data/legacy-checkpoint.zip: written by mrcov before the learner's view (its policy
    kwargs: observation_pools {local: 2, global: 1}, frontier_features, mine_features; direction
    vectors; the zip's members as that version wrote them, recompressed), with the actions it
    took then (tests/data/legacy-checkpoint-actions.json): it still takes them, on the plain env
    (pooling and the frontier keys in the policy) and on the env built at its view."""
    recorded = json.loads((DATA / "legacy-checkpoint-actions.json").read_text())
    overrides = recorded["overrides"]
    with zipfile.ZipFile(DATA / "legacy-checkpoint.zip") as archive:
        kwargs = json.loads(archive.read(DESCRIPTION))["objects"]["policy_kwargs"]
    assert "view" not in kwargs and kwargs["observation_pools"] == {"local": 2, "global": 1}
    policy = load_policy(str(DATA / "legacy-checkpoint.zip"))
    view = policy.model.policy.view
    assert view == LearnerView(2, 1, frontier=True, mine_frontier=True, critic=True,
                               heading_vector=True)  # fmt: skip
    assert policy.model.policy.observation_pools == {"local": 2, "global": 1}
    assert episode(policy, overrides) == recorded["deterministic"]
    assert episode(policy, overrides, view=view) == recorded["deterministic"]
    stochastic = load_policy(str(DATA / "legacy-checkpoint.zip"), deterministic=False)
    assert episode(stochastic, overrides, 5) == recorded["stochastic"]
    assert episode(stochastic, overrides, 5, view=view) == recorded["stochastic"]


@pytest.mark.parametrize("frontier, mines", [(False, False), (True, True)])
def test_pre_view_policy_kwargs_give_the_same_view(tmp_path, frontier, mines):
    """A description with the pre-view kwargs instead of the view (what older mrcov wrote) loads
    with the view they mean and acts the same."""
    overrides = dict(TINY, mine_layout="clustered") if mines else TINY
    model = trained(overrides, frontier, mines, vector=True)
    path = tmp_path / "model.zip"
    save_checkpoint(model, path)

    def older(desc):
        kw = desc["objects"]["policy_kwargs"]
        view = kw.pop("view")
        kw.update(observation_pools={"local": view["local_cell"], "global": view["global_cell"]},
                  frontier_features=frontier, mine_features=mines)  # fmt: skip

    old = load_policy(str(rewrite(path, tmp_path / "old.zip", description=older)))
    assert old.model.policy.view == model.policy.view
    reference = episode(LearnedPolicy(model), overrides)
    assert episode(old, overrides) == reference
    assert episode(old, overrides, view=model.policy.view) == reference


def test_the_view_in_a_checkpoint_is_checked_strictly(tmp_path):
    path = tmp_path / "model.zip"
    save_checkpoint(trained(frontier=True), path)
    view = LearnerView.fit(mrcov_env.get_scenario("thesis-multi5", **TINY), frontier=True,
                           critic=True).to_json()  # fmt: skip

    def with_view(**changes):
        def edit(desc):
            desc["objects"]["policy_kwargs"]["view"] = {**view, **changes}

        return edit

    cases = [
        (with_view(local_cell=True), r"\['view'\]\['local_cell'\] = True: expected an integer"),
        (with_view(local_cell=0), r"LearnerView.local_cell = 0 is invalid"),
        (with_view(frontier=1), r"\['view'\]\['frontier'\] = 1: expected a bool"),
        (with_view(format=2), r"\['view'\]\['format'\] = 2"),
        (with_view(evil="x"), r"\['view'\] = .*expected a mapping of exactly"),
        (with_view(frontier=False), "do not build a policy.*the view LearnerView"),
        (
            lambda d: d["objects"]["policy_kwargs"].update(frontier_features=True),
            "not both",
        ),  # fmt: skip
    ]
    for i, (edit, match) in enumerate(cases):
        bad = rewrite(path, tmp_path / f"bad{i}.zip", description=edit)
        with pytest.raises(ValueError, match=match):
            load_policy(str(bad))
    # a view of other cells is a model of another scenario: refused where it would act
    other = load_policy(str(rewrite(path, tmp_path / "other.zip", description=with_view(
        local_cell=4))))  # fmt: skip
    env = mrcov_env.parallel_env("thesis-multi5", **TINY)  # 16 m at 4 m: 4 x 4, not its 8 x 8
    with pytest.raises(ValueError, match="trained on observations"):
        other.reset(env, 0)


def test_pickled_entries_never_run(tmp_path):
    model = trained()
    good = tmp_path / "good.zip"
    model.save(good)  # RegularisedPPO.save writes the description too
    reference = episode(load_policy(str(good)))
    marker = tmp_path / "created-by-the-checkpoint"

    # an injected key: refused, naming it and the file
    injected = rewrite(
        good, tmp_path / "injected.zip", data=lambda d: d.update(evil=payload(marker))
    )
    with pytest.raises(ValueError, match=r"injected\.zip': data entry 'evil' is pickled"):
        load_policy(str(injected))
    # keys SB3 needs: rebuilt from the description, their pickles ignored
    needed = rewrite(good, tmp_path / "needed.zip", data=lambda d: d.update(
        policy_kwargs=payload(marker), observation_space=payload(marker),
        policy_class=payload(marker)))  # fmt: skip
    assert episode(load_policy(str(needed))) == reference
    # the same without the description: refused
    bare = rewrite(needed, tmp_path / "bare.zip", drop=[DESCRIPTION])
    with pytest.raises(ValueError, match=rf"bare\.zip': no {DESCRIPTION}(.|\n)*save_checkpoint"):
        load_policy(str(bare))
    assert not marker.exists()

    RegularisedPPO.load(injected, device="cpu")  # SB3's own load: the payload is real
    assert marker.exists()


def test_descriptions_and_files_that_would_need_unpickling_are_refused(tmp_path):
    model = trained()
    good = tmp_path / "good.zip"
    save_checkpoint(model, good)
    sb3 = tmp_path / "sb3.zip"
    BaseAlgorithm.save(model, sb3)  # SB3's save: no description
    with pytest.raises(ValueError, match=rf"sb3\.zip': no {DESCRIPTION}.*'policy_class'"):
        load_policy(str(sb3))

    def evil_class(desc):
        desc["objects"]["policy_kwargs"]["features_extractor_class"] = {":class:": "os.system"}

    bad = rewrite(good, tmp_path / "class.zip", description=evil_class)
    with pytest.raises(
        ValueError, match=r"class\.zip': mrcov.json\['policy_kwargs'\].*'os\.system'"
    ):
        load_policy(str(bad))
    algo = rewrite(good, tmp_path / "algo.zip", description=lambda d: d.update(algorithm="SAC"))
    with pytest.raises(ValueError, match=r"algo\.zip': algorithm 'SAC'"):
        load_policy(str(algo), algorithm=None)
    with pytest.raises(ValueError, match="algorithm 'A2C'"):
        load_policy(str(good), algorithm="A2C")
    text = tmp_path / "text.zip"
    text.write_text("not a zip")
    with pytest.raises(ValueError, match="not a zip"):
        load_policy(str(text))


def test_only_describable_models_are_saved(tmp_path):
    venv = make_vec_env("thesis-multi5", 1, 0, TINY)
    relu = make_ppo(venv, 0, n_steps=16, batch_size=16, policy_kwargs={"activation_fn": th.nn.ReLU})
    relu.save(tmp_path / "relu")  # SB3's path rule: .zip added
    assert load_policy(str(tmp_path / "relu.zip")).model.policy.activation_fn is th.nn.ReLU
    odd = make_ppo(venv, 0, n_steps=16, batch_size=16, policy_kwargs={"activation_fn": th.nn.Mish})
    with pytest.raises(TypeError, match="'policy_kwargs'.*Mish"):
        odd.save(tmp_path / "odd.zip")
    assert not (tmp_path / "odd.zip").exists()
    venv.close()


def test_spaces_round_trip_exactly():
    box = spaces.Box(np.array([-1.0, -np.inf, 0.0], np.float32), np.float32(2.5), dtype=np.float32)
    space = spaces.Dict({"a": box, "b": spaces.Discrete(4, start=2),
                         "c": spaces.Box(0, 255, (3, 8, 8), np.uint8)})  # fmt: skip
    back = _decode_space(json.loads(json.dumps(_encode_space(space, "s"))), "s")
    assert back == space and back["a"].dtype == np.float32 and back["b"].start == 2
    assert np.array_equal(back["a"].low, box.low) and np.array_equal(back["a"].high, box.high)
    with pytest.raises(TypeError, match="MultiBinary"):
        _encode_space(spaces.MultiBinary(3), "s")
