"""The BenchMARL task YAMLs (``agents/integrations/benchmarl/conf/task/mrcov``) read without
BenchMARL: every learner of ``benchmarks/bench_algorithms.py`` must see the worlds mrcov's own
learner trains and is evaluated on, at the resolution it reads."""

import importlib.util
import pathlib

import pytest
import yaml

from agents.learning.training import TrainConfig
from mrcov_env.presets import DEFAULT_START_JITTER, SCENARIOS, get_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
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


def _bench():
    spec = importlib.util.spec_from_file_location(
        "mrcov_bench_algorithms", ROOT / "benchmarks" / "bench_algorithms.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "expected at most 67,108,864"), (b"{not json", "not JSON"), (b'{"mrcov": [1]}', "expected marl-eval"),
     (b'{"mrcov": {"t": {"p": {"seed_0": {"step_0": {}}}}}}', "expected marl-eval")],
)  # fmt: skip
def test_merge_refuses_a_bad_file_in_one_line_before_writing(tmp_path, capsys, content, message):
    """``bench_algorithms.py --merge`` reads files others may hand over: a huge one is refused
    by its size before it is read, a malformed one by its layout; exit 2, nothing written."""
    path = tmp_path / "marl_eval.json"
    if content is None:
        with open(path, "wb") as f:  # sparse: 65 MiB declared, nothing allocated
            f.truncate((64 << 20) + 1)
    else:
        path.write_bytes(content)
    with pytest.raises(SystemExit) as exit_info:
        _bench().main(["--merge", str(path), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "out").exists()
