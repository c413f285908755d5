"""benchmarks/bench_frontends.py and bench_training.py, run small, so that the scripts behind
BENCHMARKS.md §5.4 and §9 cannot rot (about 15 s)."""

import pytest


def test_bench_frontends_tiny_run(bench_script, tmp_path, capsys):
    out = tmp_path / "frontends.md"
    bench_script("bench_frontends").main(["--ks", "4", "--seconds", "0.05", "--repeats", "1",
                                   "--out", str(out)])  # fmt: skip
    text = out.read_text()
    assert text.strip() in capsys.readouterr().out
    for row in ("| parallel_env, default observation |",
                "| make_vec_env K=4, train.py's view, serial kernels |",
                "| make_vec_env K=4, train.py's view, numba's threads (--env-threads) |"):  # fmt: skip
        assert row in text


@pytest.mark.usefixtures("one_torch_thread")
def test_bench_training_builds_each_setup_as_described(bench_script):
    module = bench_script("bench_training")
    steps = module.issue_25_steps()
    names = list(steps)
    before, serial, today = (steps[names[i]] for i in (0, -2, -1))
    for setup, copies, threads in ((before, 2, False), (serial, 16, False), (today, 16, True)):
        model, venv = module.train_setup(setup)
        assert venv.num_envs == copies * 5
        batch = venv.venv.venv._slots.env._batch  # VecNormalize > heading vectors > BatchedVecEnv
        assert batch.threads(copies) == threads
        venv.close()


def test_bench_training_only_runs_the_setup_named(bench_script, monkeypatch, capsys):
    module = bench_script("bench_training")
    names = list(module.issue_25_steps())
    asked = []

    def measured(setups, *args):
        asked.append(list(setups))
        return {name: dict.fromkeys(("best", "median", "cpu_best", "cpu_median", "paired",
                                     "rollout", "steps_per_update"), 1.0) for name in setups}  # fmt: skip

    monkeypatch.setattr(module, "ppo_side_by_side", measured)
    for only in ("before", "serial", "threads"):
        module.main(["--only", only])
    module.main([])
    assert asked == [[names[0]], [names[-2]], [names[-1]], [names[0], names[-2], names[-1]]]
    assert "--env-threads" in names[-1] and "today's defaults" in names[-2]


def test_bench_gain_tiny_run(bench_script):
    text = bench_script("bench_gain").main(["--repeats", "1", "--calls", "1"])
    for row in ("| add a Gaussian: core.gain |", "| requantise its box: the loops before |"):
        assert row in text
    assert text.count("x faster (medians)") == 2


def test_bench_own_cell_tiny_run(bench_script):
    text = bench_script("bench_own_cell").main(["--repeats", "1", "--steps", "10", "--worlds", "1"])
    for row in ("| thesis-multi5 | 5 | own_intervals |", "| swarm-20 | 20 | per-pixel labels |"):
        assert row in text


def test_bench_compile_reports_each_function_own_time_and_compilations(bench_script):
    rec = {"wall": 3.0, "own": {"a.f": 1.5, "b.g": 0.25}, "count": {"a.f": 2, "b.g": 1}}
    text = bench_script("bench_compile").report(rec, top=1)
    assert text.splitlines()[0] == "wall 3.0 s; compile 1.8 s in 3 compilations of 2 functions"
    assert "| a.f | 2 | 1.5 |" in text and "b.g" not in text


@pytest.mark.slow
def test_bench_compile_measures_a_fresh_cache(bench_script):
    """One part's teacher from an empty cache: the engine's kernels are compiled, not loaded."""
    text = bench_script("bench_compile").main(["--parts", "1", "--top", "40"])
    assert "mrcov_env.core.kernels.sense | 1 |" in text
