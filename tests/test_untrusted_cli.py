"""Both command lines check everything before they make a folder or start work (issue 22): every
refusal is one line ``prog: error: ...`` on stderr with exit status 2, no traceback, and nothing is
created (no run folder, no ``runs/``). No case here trains or evaluates: each is refused first."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

import mrcov_env
import mrcov_env.scenario
from agents.learning import training
from mrcov_cli import args as cli_args
from mrcov_cli import evaluate, run_folder, train
from mrcov_env.untrusted import new_folder_path

ROOT = Path(__file__).resolve().parents[1]
TINY = {"width": 40, "height": 40, "n_robots": 2, "n_mines": 5, "obs_local_size": 16,
        "obs_global_size": 8, "max_steps": 20}  # fmt: skip
TINY_SET = [x for k, v in TINY.items() for x in ("--set", f"{k}={v}")]


class Started(Exception):
    """Raised where the work would start, after the run folder is made."""


def _dummy_policy(name, **params):
    if name not in ("turn", "seek"):
        raise ValueError(f"unknown policy {name!r}")
    return object()


def _no_policy(name, **params):
    raise AssertionError("a policy was built before the command line was checked")


@pytest.fixture
def cwd(tmp_path, monkeypatch):
    """Runs in an empty tmp_path, where the default run folder (runs/...) would be made."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(training, "train", _no_training)
    return tmp_path


def _no_training(*args, **kwargs):
    raise AssertionError("training started before the command line was checked")


def _refused(capsys, main, argv, message, **kwargs) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv, **kwargs)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert ": error: " in err and message in err, (message, err)
    return err


def _nothing_made(folder: Path, keep: tuple[str, ...] = ()) -> None:
    assert sorted(p.name for p in folder.iterdir()) == sorted(keep)


# ---------------------------------------------------------------------- seeds


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--seeds", str(10**12)], "--seeds 1000000000000 is invalid"),
     (["--seeds", "0"], "[1, 10_000]"), (["--seeds", "-3"], "[1, 10_000]"),
     (["--seed-list", "-5"], "--seed-list -5 is invalid"),
     (["--seed-list", "3", str(2**32)], "[0, 2**32 - 1]"),
     (["--seed-list", *map(str, range(10_001))], "--seed-list (its length) 10001"),
     (["--thesis", "--seeds", str(10**12)], "--seeds 1000000000000"),
     (["--thesis", "--seed-list", "1", "-1"], "--seed-list -1")],
)  # fmt: skip
def test_evaluate_refuses_bad_seeds_before_building_them(cwd, capsys, argv, message):
    _refused(capsys, evaluate.main, [*argv, "--policies", "turn"], message,
             make_policy=_no_policy)  # fmt: skip
    _nothing_made(cwd)


def _limited(limit: int):
    def preexec():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return preexec


@pytest.mark.parametrize("extra", [[], ["--thesis"]])
def test_a_trillion_seeds_exit_2_at_once_in_2_gb(tmp_path, extra):
    t = time.perf_counter()
    out = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), *extra, "--seeds", str(10**12),
         "--policies", "random", "--quiet"],
        cwd=tmp_path, capture_output=True, text=True, timeout=60, preexec_fn=_limited(2 << 30),
        env={**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"},
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines() == [
        "evaluate.py: error: --seeds 1000000000000 is invalid: expected an integer in [1, 10_000]"
    ]
    assert time.perf_counter() - t < 30
    _nothing_made(tmp_path)


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--seed", "-1"], "seed = -1 is invalid"), (["--seed", str(2**32)], "[0, 2**32 - 1]"),
     (["--seed", str(2**32 - 1), "--dagger-rounds", "0", "--n-envs", "2"],
      "seed + k up to 4294967296"),
     (["--seed", str(2**32 - 3), "--n-envs", "1", "--dagger-rounds", "3"], "seed + k"),
     (["--dagger-rounds", "9", "--dagger-episodes", "600"], "below the final table's 10000"),
     (["--seed", str(2**31 - 1)], "meet the held-out evaluation seeds"),
     (["--seed", str(2**31 + 9999), "--n-envs", "1"], "expected seed <= 2147483647 or seed")],
)  # fmt: skip
def test_train_refuses_seeds_numpy_or_the_seed_ranges_cannot_take(cwd, capsys, argv, message):
    _refused(capsys, train.main, argv, message)
    _nothing_made(cwd)


def test_the_two_command_lines_share_the_seed_range():
    assert cli_args.MAX_SEED == training.MAX_SEED == 2**32 - 1
    assert training.TrainConfig(scenario="thesis-multi5", seed=2**32 - 2, n_envs=2,
                                dagger_rounds=1).validate()  # fmt: skip
    # the env copies' seeds keep clear of the held-out evaluation seeds, right up to their edges
    n = training.TrainConfig().copies
    assert training.TrainConfig(seed=2**31 - n).validate()
    assert training.TrainConfig(seed=2**31 + 10_000).validate()


# ---------------------------------------------------------------------- numbers


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--fps", "nan", "--video"], "--fps nan is invalid"), (["--fps", "inf"], "--fps inf"),
     (["--fps", "0"], "(0, 120]"), (["--fps", "-1", "--video"], "--fps -1.0"),
     (["--fps", "1e9"], "(0, 120]"), (["--video-every", "0"], "--video-every 0"),
     (["--video-every", str(2**31)], "[1, 2147483647]"),
     (["--thesis", "--fps", "nan"], "--fps nan"),
     (["--start-jitter", "nan"], "start_jitter = nan"),
     (["--start-jitter", "-1"], "start_jitter = -1.0")],
)  # fmt: skip
def test_evaluate_refuses_numbers_out_of_range(cwd, capsys, argv, message):
    _refused(capsys, evaluate.main, [*argv, "--policies", "turn", *TINY_SET], message,
             make_policy=_no_policy)  # fmt: skip
    _nothing_made(cwd)


def test_evaluate_refuses_videos_that_cannot_fit_in_memory(cwd, capsys):
    argv = ["--policies", "turn", "--video", "--video-every", "1", *TINY_SET,
            "--set", f"max_steps={2**31 - 1}"]  # fmt: skip
    _refused(capsys, evaluate.main, argv, "GiB of frames in memory", make_policy=_dummy_policy)
    _nothing_made(cwd)


def _bad_values(name: str) -> list[str]:
    lo, hi = training.LIMITS[name]
    if isinstance(lo, int):
        return [str(lo - 1), str(hi + 1)]
    return [str(lo), str(hi * 2), "nan", "inf"]


@pytest.mark.parametrize(
    ("flag", "value"),
    [(f"--{name.replace('_', '-')}", v) for name in training.LIMITS for v in _bad_values(name)]
    + [("--imitation-coef", "nan"), ("--imitation-coef", "-1"), ("--imitation-coef", "1e7")],
)
def test_train_refuses_every_number_out_of_its_range(cwd, capsys, flag, value):
    name = flag[2:].replace("-", "_")
    _refused(capsys, train.main, [flag, value], f"{name} = ")
    _nothing_made(cwd)


def test_train_refuses_a_billion_env_copies_and_runs_too_big_for_memory(cwd, capsys, monkeypatch):
    _refused(capsys, train.main, ["--n-envs", "1000000000"], "n_envs = 1000000000 is invalid")
    monkeypatch.setattr(training, "physical_memory", lambda: 2**30)  # a 1 GiB machine
    _refused(capsys, train.main, ["--n-envs", "64"], "GiB for PPO's rollout buffer")
    _refused(capsys, train.main, ["--dagger-episodes", "400"], "DAgger's labels")
    _nothing_made(cwd)
    config = training.TrainConfig(scenario="thesis-multi5", n_envs=4, teacher="none",
                                  processes=1)  # fmt: skip
    [part] = config.validate()
    assert config.memory_estimate(part.scenario) < 2**30  # without a teacher: the buffer only


def test_train_counts_its_worker_processes_memory(cwd, capsys, monkeypatch):
    """Each --processes worker holds an interpreter, torch, an env and a policy (about 0.5 GB):
    64 of them do not fit a 24 GiB machine, which the default two do."""
    monkeypatch.setattr(training, "physical_memory", lambda: 24 * 2**30)
    _refused(capsys, train.main, ["--processes", "64"], "processes = 64 workers")
    _nothing_made(cwd)
    training.TrainConfig(processes=2).validate()
    monkeypatch.setattr(training, "physical_memory", lambda: 2**30)
    training.TrainConfig(scenario="thesis-multi5", n_envs=1, teacher="none",
                         processes=1).validate()  # fmt: skip
    with pytest.raises(ValueError, match="processes = 2 workers"):
        training.TrainConfig(scenario="thesis-multi5", n_envs=1, teacher="none",
                             processes=2).validate()  # fmt: skip


def test_the_scenarios_memory_check_is_asked_before_any_folder(cwd, capsys):
    """K worlds that would not fit (mrcov_env.scenario.check_memory) are refused naming
    n_envs; one world that would not fit is refused by the scenario's own validation."""
    big = ["--set", "width=1000", "--set", "height=1000"]
    one = ["--scenario", "thesis-multi5"]
    _refused(capsys, train.main, [*one, "--n-envs", "1000", *big], "n_envs = 1000 is invalid")
    _refused(capsys, train.main, ["--n-envs", "1000", *big], "n_envs = 1000 is invalid for "
             "mixture: its parts' worlds")  # fmt: skip
    huge = ["--set", "n_robots=1024", "--set", "width=4096", "--set", "height=4096",
            "--set", "comm_range=75"]  # fmt: skip
    _refused(capsys, evaluate.main, ["--policies", "random", *huge], "GiB of memory per world")
    _nothing_made(cwd)


def test_train_refuses_bad_types_and_names_from_python():
    for kwargs, message in (({"n_envs": True}, "n_envs = True"), ({"seed": 1.0}, "seed = 1.0"),
                            ({"finetune_lr": True}, "finetune_lr"),
                            ({"progress": "no"}, "progress must be True or False"),
                            ({"exp_name": "x" * 101}, "at most 100 characters"),
                            ({"baselines": "random"}, "baselines must be"),
                            ({"out": "a\x00b"}, "out = ")):  # fmt: skip
        with pytest.raises((ValueError, TypeError), match=message):
            training.TrainConfig(**kwargs).validate()


def test_help_states_the_new_bounds():
    train_help = " ".join(train.build_parser().format_help().split())
    assert "an integer in [1, 1_024]" in train_help and "[0, 2**32 - 1]" in train_help
    eval_help = " ".join(evaluate.build_parser().format_help().split())
    assert "N in [1, 10000]" in eval_help and "(0, 120]" in eval_help
    assert "[0, 2**32 - 1]" in eval_help


def test_argument_errors_are_one_line_too(cwd, capsys):
    _refused(capsys, evaluate.main, ["--seeds", "abc"], "invalid int value: 'abc'")
    _refused(capsys, train.main, ["--n-envs", "two"], "invalid int value: 'two'")
    deep = "width=" + "-" * 100_000 + "1"  # the parser's stack overflows: a MemoryError
    _refused(capsys, evaluate.main, ["--set", deep], "nests too deeply", make_policy=_no_policy)
    _refused(capsys, train.main, ["--set", deep], "nests too deeply")
    _nothing_made(cwd)


# ---------------------------------------------------------------------- folders


def test_out_creates_only_the_folder_it_names(tmp_path):
    assert new_folder_path(tmp_path / "a" / ".." / "b") == tmp_path / "b"
    assert run_folder.check_writable(f"{tmp_path}/a/../b") == tmp_path / "b"
    (tmp_path / "real").mkdir()
    # after an existing folder the OS resolves ".." (through a symbolic link as the shell would)
    assert new_folder_path(tmp_path / "real" / ".." / "c") == tmp_path / "real" / ".." / "c"
    assert new_folder_path("a/../../x") == Path("../x")
    _nothing_made(tmp_path, ("real",))
    (tmp_path / "real").rmdir()
    with pytest.raises(ValueError, match="longer than 255 bytes"):
        run_folder.check_writable(tmp_path / ("x" * 256))
    os.symlink(tmp_path / "nowhere", tmp_path / "dangling")
    with pytest.raises(ValueError, match="broken symbolic link"):
        run_folder.check_writable(tmp_path / "dangling" / "run")


def test_evaluate_out_with_dotdot_makes_only_the_named_folder(tmp_path, capsys, monkeypatch):
    import mrcov_env.evaluation

    def started(*args, **kwargs):
        raise Started

    monkeypatch.setattr(mrcov_env.evaluation, "evaluate", started)
    with pytest.raises(Started):
        evaluate.main(["--policies", "turn", *TINY_SET, "--seeds", "1", "--quiet",
                       "--out", f"{tmp_path}/a/../b"], make_policy=_dummy_policy)  # fmt: skip
    _nothing_made(tmp_path, ("b",))


def test_thesis_out_and_report_with_dotdot(tmp_path, capsys, monkeypatch):
    from experiments import thesis

    def started(*args, **kwargs):
        raise Started

    monkeypatch.setattr(thesis, "run_experiments", started)
    argv = ["--thesis", "--seeds", "1", "--out", f"{tmp_path}/a/../b",
            "--report", f"{tmp_path}/c/../r.md"]  # fmt: skip
    plan = evaluate.prepare_thesis(evaluate.build_parser().parse_args(argv))
    assert plan["out"] == tmp_path / "b" and plan["report"] == tmp_path / "r.md"
    with pytest.raises(Started):
        evaluate.main(argv)
    _nothing_made(tmp_path, ("b",))
    for report in (f"{tmp_path}/c/..", f"{tmp_path}/d/", str(tmp_path)):
        _refused(capsys, evaluate.main, [*argv[:-1], report], "expected a file path")
    _nothing_made(tmp_path, ("b",))


def test_train_out_with_dotdot_makes_only_the_named_folder(tmp_path, monkeypatch):
    def started(*args, **kwargs):
        raise Started

    monkeypatch.setattr(training, "make_vec_env", started)  # the first step after mkdir
    argv = ["--scenario", "thesis-multi5", "--set", *(f"{k}={v}" for k, v in TINY.items()),
            "--out", f"{tmp_path}/a/../b", "--no-progress"]  # fmt: skip
    with pytest.raises(Started):
        train.main(argv)
    _nothing_made(tmp_path, ("b",))


def test_a_run_folder_name_too_long_for_the_file_system_is_refused(cwd, capsys):
    path = cwd / ("s" * 200 + ".toml")
    mrcov_env.Scenario(**TINY).to_toml(path)
    _refused(capsys, train.main, ["--scenario", path.name, "--exp-name", "e" * 80],
             "longer than 255 bytes")  # fmt: skip
    _refused(capsys, evaluate.main, ["--scenario", path.name, path.name.replace("s", "t", 1),
                                     "--policies", "turn"], "not found")  # fmt: skip
    other = cwd / ("t" + "s" * 199 + ".toml")
    mrcov_env.Scenario(**TINY).to_toml(other)
    _refused(capsys, evaluate.main, ["--scenario", path.name, other.name, "--policies", "turn"],
             "longer than 255 bytes", make_policy=_dummy_policy)  # fmt: skip
    _nothing_made(cwd, (path.name, other.name))


# ---------------------------------------------------------------------- files


def _bad_scenarios(folder: Path) -> list[tuple[str, str]]:
    (folder / "dir.toml").mkdir()
    os.mkfifo(folder / "fifo.toml")
    (folder / "broken.toml").write_text("width = = 3\n")
    (folder / "binary.toml").write_bytes(b"\xff\xfe\x00width")
    (folder / "nomap.toml").write_text('map_file = "nowhere.png"\n')
    (folder / "garbage.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    (folder / "badmap.toml").write_text('map_file = "garbage.png"\n')
    (folder / "field.toml").write_text("n_robots = 0\n")
    return [("missing.toml", "not found"), ("dir.toml", "is a directory"),
            ("fifo.toml", "FIFO"), ("broken.toml", "not valid TOML"),
            ("binary.toml", "not UTF-8"), ("nomap.toml", "nowhere.png"),
            ("badmap.toml", "garbage.png"), ("field.toml", "n_robots")]  # fmt: skip


def test_bad_scenario_files_are_refused_in_one_line(cwd, capsys):
    cases = _bad_scenarios(cwd)
    before = sorted(p.name for p in cwd.iterdir())
    for name, message in cases:
        _refused(capsys, evaluate.main, ["--scenario", name, "--policies", "turn"], message,
                 make_policy=_no_policy)  # fmt: skip
        _refused(capsys, train.main, ["--scenario", name], message)
    _nothing_made(cwd, tuple(before))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, one_torch_thread):
    """A tiny untrained checkpoint for TINY (obs_local_size 16, obs_global_size 8)."""
    from agents.envs.vec_env import make_vec_env
    from agents.learning.checkpoint import save_checkpoint
    from agents.learning.ppo import make_ppo

    path = tmp_path_factory.mktemp("ckpt") / "model.zip"
    venv = make_vec_env("thesis-multi5", 1, 0, TINY, critic=True)
    save_checkpoint(make_ppo(venv, 0, n_steps=16, batch_size=16), path)
    venv.close()
    return str(path)


def test_checkpoints_are_loaded_and_fitted_to_every_scenario_first(cwd, capsys, checkpoint):
    fits = cwd / "fits.toml"
    mrcov_env.Scenario(**TINY).to_toml(fits)
    wider = cwd / "wider.toml"
    mrcov_env.Scenario(**{**TINY, "obs_local_size": 32}).to_toml(wider)
    (cwd / "bad.zip").write_bytes(os.urandom(300))
    (cwd / "dir.zip").mkdir()
    start = ("fits.toml", "wider.toml", "bad.zip", "dir.zip")
    base = ["--seeds", "1", "--quiet"]
    _refused(capsys, evaluate.main, [*base, "--policies", checkpoint, "--scenario", "fits.toml",
                                     "wider.toml"], "does not fit scenario 'wider'")  # fmt: skip
    _refused(capsys, evaluate.main, [*base, "--policies", "turn", checkpoint, "--paired",
                                     checkpoint, *TINY_SET, "--set", "obs_global_size=16"],
             "does not fit scenario 'thesis-multi5'", make_policy=_dummy_policy)  # fmt: skip
    _refused(capsys, evaluate.main, [*base, "--policies", "bad.zip"], "bad.zip")
    _refused(capsys, evaluate.main, [*base, "--policies", "dir.zip"], "is a directory")
    _refused(capsys, evaluate.main, [*base, "--policies", "nowhere.zip"], "not found")
    _nothing_made(cwd, start)
    plan = evaluate.prepare(
        evaluate.build_parser().parse_args([*base, "--policies", checkpoint, "--scenario",
                                            "fits.toml", "--out", "out"]), _dummy_policy,
    )  # fmt: skip
    assert [r[2] for r in plan["runs"]] == [checkpoint]  # the fitting one passes
    _nothing_made(cwd, start)
