"""The import paths the README and docs/architecture.md show: moving a module must not break them
(each name resolves, and is the object its owning module defines)."""

import importlib

import pytest

# (public path, the module that owns the object)
PUBLIC = [
    ("mrcov_env.parallel_env", "mrcov_env.mrcov_v0"),
    ("mrcov_env.env", "mrcov_env.mrcov_v0"),
    ("mrcov_env.raw_env", "mrcov_env.mrcov_v0"),
    ("mrcov_env.Scenario", "mrcov_env.scenario"),
    ("mrcov_env.SCENARIOS", "mrcov_env.presets"),
    ("mrcov_env.get_scenario", "mrcov_env.presets"),
    ("mrcov_env.WorldView", "mrcov_env.core.view"),
    ("mrcov_env.batched_env", "mrcov_env.batched"),
    ("mrcov_env.BatchedEnv", "mrcov_env.batched"),
    ("mrcov_env.CentralisedCoverageEnv", "mrcov_env.wrappers.centralised"),
    ("mrcov_env.wrappers.env_factory", "mrcov_env.wrappers.centralised"),
    ("mrcov_env.actions.ActionCodec", "mrcov_env.actions"),
    ("mrcov_env.evaluation.evaluate", "mrcov_env.evaluation.rollout"),
    ("mrcov_env.evaluation.Policy", "mrcov_env.evaluation.policy"),
    ("mrcov_env.evaluation.summarise", "mrcov_env.evaluation.metrics"),
    ("mrcov_env.evaluation.paired_differences", "mrcov_env.evaluation.metrics"),
    ("mrcov_env.evaluation.to_markdown", "mrcov_env.evaluation.tables"),
    ("mrcov_env.evaluation.to_csv", "mrcov_env.evaluation.tables"),
    ("mrcov_env.evaluation.plots.save_figures", "mrcov_env.evaluation.plots"),
    ("baselines.make_policy", "baselines"),
    ("agents.load_policy", "agents.learning.policy"),
    ("agents.make_vec_env", "agents.envs.vec_env"),
    ("agents.LearnerView", "agents.observation.view"),
    ("agents.WorldSlots", "agents.envs.slots"),
    ("agents.BatchedVecEnv", "agents.envs.batched_vec_env"),
    ("agents.learning.training.train", "agents.learning.training"),
    ("agents.learning.training.TrainConfig", "agents.learning.training"),
    ("experiments.thesis.run_experiments", "experiments.thesis"),
    ("mrcov_cli.train.main", "mrcov_cli.train"),
    ("mrcov_cli.evaluate.main", "mrcov_cli.evaluate"),
]


def _resolve(path: str):
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize(("path", "owner"), PUBLIC)
def test_public_path_resolves_to_its_owner(path, owner):
    obj = _resolve(path)
    name = path.rpartition(".")[2]
    assert obj is getattr(importlib.import_module(owner), name)


def test_entry_points_are_the_cli_mains():
    from importlib.metadata import entry_points

    scripts = {e.name: e.value for e in entry_points(group="console_scripts")}
    assert scripts["mrcov-train"] == "mrcov_cli.train:main"
    assert scripts["mrcov-evaluate"] == "mrcov_cli.evaluate:main"
