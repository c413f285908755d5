"""The BenchMARL task YAMLs (``agents/integrations/benchmarl/conf/task/mrcov``) read without
BenchMARL: every learner of ``benchmarks/bench_algorithms.py`` must see the worlds mrcov's own
learner trains and is evaluated on, at the resolution it reads."""

import pathlib

import pytest
import yaml

from agents.learning.training import TrainConfig
from mrcov_env.presets import DEFAULT_START_JITTER, SCENARIOS, get_scenario

TASKS = sorted(
    (
        pathlib.Path(__file__).resolve().parents[1]
        / "agents/integrations/benchmarl/conf/task/mrcov"
    ).glob("*.yaml")
)


def test_there_is_a_task_per_benchmark_family():
    names = {yaml.safe_load(p.read_text())["scenario"] for p in TASKS}
    assert {"thesis-multi5", "clustered-5", "obstacles-5", "office-5", "comm-5"} <= names
    assert names <= set(SCENARIOS)


@pytest.mark.parametrize("path", TASKS, ids=lambda p: p.stem)
def test_a_task_reads_the_learners_resolution_with_the_evaluation_jitter(path):
    task = yaml.safe_load(path.read_text())
    overrides = task["overrides"]
    assert overrides["obs_mode"] == "flat"  # BenchMARL's MLPs take one vector
    assert overrides["start_jitter"] == DEFAULT_START_JITTER == TrainConfig().start_jitter
    view = TrainConfig().view(get_scenario(task["scenario"]))
    assert (overrides["obs_local_cell"], overrides["obs_global_cell"]) == (
        view.local_cell,
        view.global_cell,
    )
