"""mrcov's BenchMARL tasks (``agents.integrations.benchmarl``, the ``benchmarl`` extra): every
YAML a task of a preset, one seed per world, and tiny MAPPO runs from Python (the example) and from
BenchMARL's command line whose logs hold the env's metrics. BenchMARL needs torchrl < 0.12, so CI
runs this file in its second venv (.ci/run); it is skipped where benchmarl is not installed."""

import csv
import importlib.util
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("benchmarl")

import mrcov_env  # noqa: E402
from agents.integrations import benchmarl as mb  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "benchmarl_train.py"
FAMILIES = ("thesis-multi5", "clustered-5", "obstacles-5", "office-5", "comm-5")
METRICS = ("coverage", "mines_found", "distance", "collisions")


def _example():
    spec = importlib.util.spec_from_file_location("mrcov_example_benchmarl", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _scalars(save_folder: pathlib.Path) -> dict[str, list[float]]:
    """BenchMARL's CSV logs of the one experiment under ``save_folder``: key -> values."""
    (folder,) = [p for p in save_folder.glob("*/*/scalars")]
    out = {}
    for path in folder.glob("*.csv"):
        with path.open() as f:
            out[path.stem] = [float(row[1]) for row in csv.reader(f)]
    return out


def _check_metrics(scalars: dict[str, list[float]]) -> None:
    for prefix in ("collection", "eval"):
        for key in METRICS:
            assert f"{prefix}_mrcov_{key}" in scalars, f"{prefix}/mrcov/{key} not logged"
        assert all(0.0 < c <= 1.0 for c in scalars[f"{prefix}_mrcov_coverage"])
        assert all(d > 0.0 for d in scalars[f"{prefix}_mrcov_distance"])
    assert "collection_info_coverage" in scalars  # BenchMARL's own mean over every step
    assert "collection_agents_info_distance" in scalars


def test_every_yaml_is_a_registered_task_of_a_preset():
    from benchmarl.environments import task_config_registry

    names = {t.name.lower() for t in mb.MrcovTask}
    assert {f.replace("-", "_") for f in FAMILIES} <= names
    for member in mb.MrcovTask:
        task = member.get_from_yaml()
        assert task.config["scenario"] in mrcov_env.SCENARIOS
        assert task_config_registry[f"mrcov/{member.name.lower()}"] is member
        assert mb.task(task.config["scenario"]) is member
    with pytest.raises(KeyError, match="no mrcov task"):
        mb.task("thesis-multi6")
    with pytest.raises(TypeError):
        mb.MrcovTask.THESIS_MULTI5.get_task({"scenario": "thesis-multi5", "n_robotz": 3})


def test_the_copies_are_distinct_worlds_seeded_seed_plus_k():
    task = mb.MrcovTask.CLUSTERED_5.get_task(
        {"scenario": "clustered-5", "overrides": dict(width=60, height=60, obs_mode="flat")}
    )
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=7, device="cpu")()
    first = env.reset()["agents", "observation"].numpy()
    for k in range(3):
        single = mrcov_env.parallel_env("clustered-5", width=60, height=60, obs_mode="flat")
        obs, _ = single.reset(seed=7 + k)
        np.testing.assert_array_equal(first[k], np.stack([obs[a] for a in single.agents]))
    assert not np.array_equal(first[0], first[1])
    assert task.max_steps(env) == env.scenario.max_steps
    assert set(task.observation_spec(env).keys(True, True)) == {("agents", "observation")}
    assert set(task.info_spec(env)["agents", "info"].keys()) == {"distance", "collisions"}


def test_discrete_algorithms_get_the_turn_bins():
    task = mb.MrcovTask.THESIS_MULTI5.get_from_yaml()
    env = task.get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")()
    assert task.action_spec(env)["agents", "action"].space.n == task.config["discrete_turns"]


def test_mappo_from_python_logs_the_env_metrics(tmp_path):
    example = _example()
    experiment = example.main(["--small", "--algorithm", "mappo", "--out", str(tmp_path)])
    assert experiment.total_frames == 2 * example.SMALL_EXPERIMENT["evaluation_interval"]
    _check_metrics(_scalars(tmp_path))
    (report,) = tmp_path.glob("*/*.json")  # BenchMARL's marl-eval file
    assert "mrcov" in report.read_text()


def test_mappo_from_benchmarls_command_line(tmp_path):
    example = _example()
    args = [f"+task.overrides.{k}={v}" for k, v in example.SMALL_OVERRIDES.items()]
    args += [f"experiment.{k}={v}" for k, v in example.SMALL_EXPERIMENT.items()]
    args += ["experiment.max_n_frames=240", f"experiment.save_folder={tmp_path}"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "agents.integrations.benchmarl", "algorithm=mappo"]
        + ["task=mrcov/comm_5", "hydra.run.dir=" + str(tmp_path / "hydra"), *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Task: mrcov/comm_5" in proc.stdout
    _check_metrics(_scalars(tmp_path))


def test_the_algorithm_table_trains_every_learner_and_merges_per_task_runs(tmp_path, capsys):
    """``benchmarks/bench_algorithms.py --small``: BenchMARL's three algorithms and mrcov's DAgger +
    PPO trained, every policy evaluated on the same held-out seeds, the marl-eval JSON's layout,
    and ``--merge`` of it rebuilding the same table."""
    spec = importlib.util.spec_from_file_location(
        "mrcov_bench_algorithms", ROOT / "benchmarks" / "bench_algorithms.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    report = bench.main(["--small", "--out", str(tmp_path / "a")])
    (task,) = report[mb.ENV_NAME].values()
    assert list(task) == ["discoverage", "lawnmower", "mappo", "ippo", "masac", "dagger+ppo"]
    for name, runs in task.items():
        (run,) = runs.values()
        assert run["step_0"]["step_count"] == (0 if name in ("discoverage", "lawnmower") else 400)
        assert {len(v) for v in run["absolute_metrics"].values()} <= {2}  # two held-out episodes
        assert len(run["absolute_metrics"]["coverage_200"]) == 2
    bench.main(["--small", "--merge", str(tmp_path / "a" / "marl_eval.json"),
                "--out", str(tmp_path / "b")])  # fmt: skip
    assert (tmp_path / "a" / "table.md").read_text() == (tmp_path / "b" / "table.md").read_text()
    with pytest.raises(SystemExit) as exit_info:
        bench.main(["--merge", *[str(tmp_path / "a" / "marl_eval.json")] * 2,
                    "--out", str(tmp_path / "c")])  # fmt: skip
    assert exit_info.value.code == 2
    assert "is in an earlier file too" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
