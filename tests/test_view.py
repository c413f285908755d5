"""agents/observation/view.py: the learner's view -- its JSON, its spaces, the envs built at it, the transform
of a finer env's batches (bit-identical to the env built at it) -- and the one-way imports of the
checkpoint's writer and loader."""

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

import mrcov_env
from agents.envs.critic_obs import CRITIC_KEY
from agents.envs.heading_vector import VECTOR_SPACE, HeadingVectorVecEnv
from agents.envs.vec_env import make_vec_env
from agents.learning.ppo import make_ppo
from agents.observation.frontier_features import FRONTIER_KEY, MINE_KEY, geometry
from agents.observation.obs_pool import (
    DEFAULT_POOLS,
    PooledObservationVecEnv,
    fit_pools,
    pool_observations,
)
from agents.observation.view import LearnerView
from mrcov_env.batched import BatchedEnv

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(width=60, height=50, n_robots=3, n_mines=20, obs_local_size=16, obs_global_size=8,
             max_steps=12, mine_layout="clustered", mine_cluster_sigma=5.0)  # fmt: skip
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_json_round_trip_and_strict_reading():
    view = LearnerView(4, 2, frontier=True, mine_frontier=False, critic=True, heading_vector=True)
    assert LearnerView.from_json(view.to_json()) == view
    assert view.to_json()["format"] == 1 and view.pools == {"local": 4, "global": 2}
    good = view.to_json()
    for bad, match in [
        ({**good, "extra": 1}, "exactly"),
        ({k: v for k, v in good.items() if k != "critic"}, "exactly"),
        ({**good, "local_cell": 2.0}, "local_cell.*integer"),
        ({**good, "global_cell": False}, "global_cell.*integer"),
        ({**good, "frontier": "yes"}, "frontier.*bool"),
        ({**good, "format": True}, "format"),
        ({**good, "local_cell": 10**9}, "local_cell = 1000000000 is invalid"),
        ([1, 2], "expected a mapping"),
    ]:
        with pytest.raises(ValueError, match=match):
            LearnerView.from_json(bad, "here")
    with pytest.raises(ValueError, match="heading_vector"):
        LearnerView(heading_vector=None)


@pytest.mark.parametrize("size, g", [(64, 36), (16, 8), (20, 12), (8, 4), (48, 9)])
def test_fit_is_the_fitted_pools_as_cells(size, g):
    s = mrcov_env.get_scenario("thesis-multi5", obs_local_size=size, obs_global_size=g)
    space = mrcov_env.parallel_env(s).observation_space("robot_0")
    view = LearnerView.fit(s, frontier=True, heading_vector=True)
    assert view.pools == fit_pools(space, DEFAULT_POOLS)
    assert view.heading_vector  # the unicycle's turn has a direction-vector form
    assert not LearnerView.fit(s.replace(discrete_turns=3), heading_vector=True).heading_vector
    coarse = s.replace(obs_local_cell=view.local_cell)  # cells on top of the scenario's own
    pools = fit_pools(mrcov_env.parallel_env(coarse).observation_space("robot_0"))
    assert LearnerView.fit(coarse).local_cell == view.local_cell * pools["local"]


def test_the_envs_built_at_the_view_give_its_spaces():
    s = mrcov_env.get_scenario("thesis-multi5", **SMALL)
    view = LearnerView.fit(s, frontier=True, mine_frontier=True, critic=True, heading_vector=True)
    assert view == LearnerView(2, 1, True, True, True, True)
    venv = view.make_vec_env(s, 2, 0)
    assert isinstance(venv, HeadingVectorVecEnv) and venv.action_space == VECTOR_SPACE
    assert venv.observation_space == view.observation_space(s)
    assert set(venv.observation_space.spaces) == {"local", "global", "state", FRONTIER_KEY,
                                                  MINE_KEY, CRITIC_KEY}  # fmt: skip
    assert venv.observation_space["local"].shape == (7, 8, 8)
    assert CRITIC_KEY not in view.actor_space(s).spaces
    model = make_ppo(venv, 0, n_steps=8, batch_size=8)  # the view read off the VecEnv's spaces
    assert model.policy.view == view
    assert model.policy_kwargs["critic_planes"] == (5, 8, 8)
    venv.close()
    # a pre-view stack (the pooling wrapper) gives the same view
    inner = make_vec_env(s, 1, 0, critic=True)
    geom = geometry(s)
    old = HeadingVectorVecEnv(PooledObservationVecEnv(inner, {"local": 2}, geom, geom),
                              s.max_turn_rate)  # fmt: skip
    assert make_ppo(old, 0, n_steps=8, batch_size=8).policy.view == view
    old.close()


@pytest.mark.parametrize("seed", range(4))
def test_transform_of_a_finer_env_is_the_env_built_at_the_view(seed):
    rng = np.random.default_rng(seed)
    fields = dict(SMALL, obs_local_size=int(rng.choice([16, 24, 32])), comm_range=(
        None, 20.0)[seed % 2])  # fmt: skip
    s = mrcov_env.get_scenario("thesis-multi5", **fields)
    view = LearnerView.fit(s, frontier=True, mine_frontier=True)
    plain = BatchedEnv(s, 2)
    half = BatchedEnv(s.replace(obs_local_cell=view.local_cell // 2 or 1), 2)  # a finer env
    coarse = BatchedEnv(view.env_scenario(s), 2)
    envs = (plain, half, coarse)
    batches = [env.reset(seed=seed)[0] for env in envs]
    for t in range(s.max_steps):
        want = batches[2]
        for env, batch in zip(envs[:2], batches[:2], strict=True):
            if env is half and view.frontier and half.scenario.obs_local_cell > 1:
                with pytest.raises(ValueError, match="frontier key"):
                    view.transform(batch, env.scenario)
                continue
            got = view.transform(batch, env.scenario)
            assert got.keys() == want.keys()
            for key in want:
                assert np.array_equal(got[key], want[key]), (t, key)
        same = view.transform(want, coarse.scenario)
        assert all(same[k] is want[k] for k in want)  # already at the view: passed as it is
        geom = geometry(s)
        ref = pool_observations(batches[0], view.pools, geom, geom)
        assert all(np.array_equal(ref[k], want[k]) for k in want)
        actions = rng.uniform(-1, 1, (plain.num_slots, 1)).astype(np.float32)
        batches = [env.step(actions)[0] for env in envs]


def test_sources_the_view_cannot_read_are_named():
    s = mrcov_env.get_scenario("thesis-multi5", **SMALL)
    view = LearnerView(4, 2, frontier=True)
    with pytest.raises(ValueError, match="obs_local_cell = 8 does not divide"):
        view.check_source(s.replace(obs_local_cell=8))
    with pytest.raises(ValueError, match="obs_frontier=True"):
        view.check_source(s.replace(obs_local_cell=2))
    view.check_source(s.replace(obs_local_cell=2, obs_frontier=True))
    with pytest.raises(ValueError, match="obs_mode='flat'"):
        view.check_source(s.replace(obs_mode="flat"))
    with pytest.raises(ValueError, match="obs_local_cell = 3 is invalid"):
        LearnerView(3).env_scenario(s)
    with pytest.raises(ValueError, match="reset"):
        view.transform(BatchedEnv(s, 1).reset(seed=0)[0])  # no scenario: no geometry
    assert isinstance(LearnerView().observation_space(s), spaces.Dict)


@pytest.mark.parametrize("key", ["frontier_path", "contact"])
def test_the_keys_only_the_env_computes_come_from_the_env(key):
    """A view that reads frontier_path or contact: the env built at it gives the key; a source
    without it is refused naming the field, and a batch without it naming the key; a view
    written before the keys existed (neither in its JSON) reads as without them; a non-bool is
    refused naming the field."""
    s = mrcov_env.get_scenario("rooms-5", **SMALL)
    view = LearnerView(2, 1, frontier=True, **{key: True})
    assert getattr(view.env_scenario(s), f"obs_{key}")
    assert key in view.observation_space(s).spaces
    assert LearnerView.from_json(view.to_json()) == view
    old = {k: v for k, v in LearnerView(2, 1, frontier=True).to_json().items()
           if k not in ("contact", "frontier_path")}  # fmt: skip
    assert LearnerView.from_json(old) == LearnerView(2, 1, frontier=True)
    with pytest.raises(ValueError, match=rf"view\['{key}'\] = 1: expected a bool"):
        LearnerView.from_json({**view.to_json(), key: 1})  # a checkpoint's JSON
    with pytest.raises(ValueError, match=f"obs_{key}=True"):
        view.check_source(s.replace(obs_frontier=True))
    batch = BatchedEnv(s.replace(obs_frontier=True), 1).reset(seed=0)[0]
    with pytest.raises(ValueError, match=f"'{key}' key"):
        view.transform(batch, s)
    given = BatchedEnv(view.env_scenario(s), 1).reset(seed=0)[0]
    assert view.transform(given, view.env_scenario(s))[key] is given[key]
    assert LearnerView.of(view.observation_space(s), spaces.Box(-1, 1, (1,)), s) == view


def test_a_model_that_reads_frontier_path_is_evaluated_in_an_env_that_gives_it():
    """``evaluate`` (and evaluate.py's fit check) build its env with obs_frontier_path: the
    world, hence every metric, is the plain scenario's; a model without the key is evaluated on
    the scenario as given."""
    from agents.learning.policy import LearnedPolicy
    from mrcov_env.evaluation import evaluate
    from mrcov_env.evaluation.policy import observed_scenario

    s = mrcov_env.get_scenario("rooms-5", **{**SMALL, "mine_layout": "uniform"})
    view = LearnerView.fit(s, frontier=True, critic=True, heading_vector=True, frontier_path=True)
    venv = view.make_vec_env(s, 1, 0)
    policy = LearnedPolicy(make_ppo(venv, 0, view=view, n_steps=8, batch_size=8))
    venv.close()
    assert observed_scenario(policy, s) == s.replace(obs_frontier_path=True)
    assert observed_scenario(policy, "rooms-5", {"max_steps": 7}).max_steps == 7
    results = evaluate(policy, s, [0, 1])
    assert [r.steps for r in results] == [s.max_steps] * 2
    plain = LearnedPolicy(make_ppo(LearnerView.fit(s, critic=True).make_vec_env(s, 1, 0), 0,
                                   n_steps=8, batch_size=8))  # fmt: skip
    assert observed_scenario(plain, s) == s
    both = LearnedPolicy(make_ppo(LearnerView.fit(s, critic=True, frontier_path=True, contact=True)
                                  .make_vec_env(s, 1, 0), 0, n_steps=8, batch_size=8))  # fmt: skip
    assert observed_scenario(both, s) == s.replace(obs_frontier_path=True, obs_contact=True)


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
    return names


def test_the_checkpoint_loader_imports_ppo_and_ppo_only_the_writer():
    """One way: the loader (agents.learning.checkpoint) imports agents.learning.ppo, which saves
    through agents.learning.checkpoint_format, which imports neither, anywhere in its code."""
    ppo = _imports(ROOT / "agents" / "learning" / "ppo.py")
    writer = _imports(ROOT / "agents" / "learning" / "checkpoint_format.py")
    assert not any(n.startswith("agents.learning.checkpoint") and n.split(".")[2] == "checkpoint"
                   for n in ppo)  # fmt: skip
    assert "agents.learning.checkpoint_format" in ppo
    assert not any(
        n.startswith(("agents.learning.ppo", "agents.learning.checkpoint")) for n in writer
    )
    assert "agents.learning.ppo" in _imports(ROOT / "agents" / "learning" / "checkpoint.py")
    code = "import sys, agents.learning.ppo; print('agents.learning.checkpoint' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True)  # fmt: skip
    assert out.stdout.strip() == "False"
