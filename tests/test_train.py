"""train.py end to end on a tiny map: BC, PPO, the learning curve and the final table."""

import csv
import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

from agents.learning.training import selection_key
from mrcov_cli import train
from mrcov_env.presets import DEFAULT_START_JITTER

TINY = ["width=40", "height=40", "n_robots=2", "n_mines=5", "obs_local_size=16",
        "obs_global_size=8", "max_steps=30"]  # fmt: skip


def test_train_end_to_end(tmp_path, capsys, monkeypatch):
    from mrcov_env.scenario import Scenario

    replaced = []  # every (preset, overrides) -> Scenario resolution goes through replace
    original = Scenario.replace
    monkeypatch.setattr(
        Scenario, "replace", lambda s, **kw: replaced.append(kw) or original(s, **kw)
    )
    out = tmp_path / "run"
    argv = ["--scenario", "thesis-multi5", "--set", *TINY[:3], "--set", *TINY[3:],
            "--total-timesteps", "1024", "--n-envs", "1",
            "--dagger-rounds", "1", "--dagger-episodes", "1", "--dagger-epochs", "1",
            "--eval-episodes", "2", "--curve-episodes", "2", "--eval-every", "128",
            "--baselines", "random", "lawnmower", "--out", str(out), "--no-progress"]  # fmt: skip
    assert train.main(argv) == 0
    closing = capsys.readouterr().out.strip().splitlines()[-1]
    names = ("model.zip", "last_model.zip", "dagger_model.zip", "results.md", "results.csv",
             "paired.csv", "learning_curve.csv", "learning_curve.png", "report.json")  # fmt: skip
    for name in names:
        assert (out / name).stat().st_size > 0, name
        assert str(out / name) in closing  # the closing line lists every file written
    assert closing.startswith(f"run folder {out}: wrote ")
    # resolved once, at the edge: the envs, DAgger, the curve and the table got that Scenario
    # (the learned policy's at its view: the same world, observed at the resolution it reads)
    assert len(replaced) == 1 and replaced[0]["start_jitter"] == 5.0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    report = json.loads((out / "report.json").read_text())
    chosen, last = report["selected"]["timesteps"], report["curve"][-1]["timesteps"]
    # the selected policy: the curve's lowest mean T90, then highest coverage (the first of equals)
    assert chosen == min(report["curve"], key=selection_key)["timesteps"]
    extra = [] if chosen == last else [f"learned (PPO last, step {last})"]
    teacher = "discoverage:idle_mode=global,sigma_theta=1.0 (teacher)"
    assert [row["policy"] for row in rows] == ["learned", *extra, teacher, "random", "lawnmower"]
    assert all("n_robots=2" in row["scenario"] and "width=40" in row["scenario"] for row in rows)
    with open(out / "paired.csv") as f:
        paired = list(csv.DictReader(f))
    assert [(p["against"]) for p in paired] == [*extra, teacher, "random", "lawnmower"]
    assert "Paired differences" in (out / "results.md").read_text()
    rounds = report["dagger"]["rounds"]
    assert [r["beta"] for r in rounds] == [1.0, 0.0] and rounds[1]["total_labels"] > 0
    assert report["dagger"]["teacher"] == "discoverage:idle_mode=global,sigma_theta=1.0"
    assert report["throughput"]["samples_per_s"] > 0
    assert 0.0 < report["throughput"]["env_share"] < 1.0
    curve = (out / "learning_curve.csv").read_text().splitlines()
    assert curve[0].startswith("timesteps,coverage_200,coverage_200_se")
    assert len(curve) == 4  # after DAgger, after the first update, the end
    assert curve[0].endswith(",vs_start_T90,vs_start_T90_se")
    # within the critic's warm-up the actor does not move: PPO's points equal its start, paired
    zero = {"coverage_200": None, "coverage_200_se": None, "T90": 0.0, "T90_se": 0.0}
    assert "vs_start" not in report["curve"][0]
    assert all(p["vs_start"] == zero for p in report["curve"][1:])
    assert "minus its start, the post-DAgger policy, paired over the curve's 2 episodes: T90 " \
        "+0.0 ± 0.0 steps." in (out / "results.md").read_text()  # 30-step episodes: no @200
    # the same on more curve episodes, from the run folder (benchmarks/ppo_vs_start.py)
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "ppo_vs_start.py"
    spec = importlib.util.spec_from_file_location("ppo_vs_start", script)
    ppo_vs_start = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ppo_vs_start)
    assert ppo_vs_start.main([str(out), "--episodes", "3"]) == 0
    row = capsys.readouterr().out.splitlines()[2]
    assert row.startswith("| run | 3 | – → – |") and row.endswith(
        "| – | +0.00 ± 0.00 | missed (within 2 SE) |")
    from agents.learning.policy import load_policy
    from agents.observation.view import LearnerView

    model = load_policy(str(out / "model.zip")).model
    assert "frontier" in model.observation_space.spaces
    # the policy DAgger made, which PPO started from: 1024 steps are inside the critic's warm-up,
    # in which the actor does not move
    from agents.learning.ppo import actor_parameters

    start, last = (load_policy(str(out / f)).model.policy for f in ("dagger_model.zip",
                                                                    "last_model.zip"))
    pairs = zip(actor_parameters(start), actor_parameters(last), strict=True)
    assert all(a.equal(b) for a, b in pairs)
    # the learner's view, saved whole: the envs gave 8 x 8 crops (16 m at 2 m) and the 8 x 8
    # map, with the frontier key, and the policy acted with direction vectors
    view = LearnerView(2, 1, frontier=True, critic=True, heading_vector=True)
    assert model.policy.view == view and report["view"] == view.to_json()
    assert model.observation_space["local"].shape == (7, 8, 8)


def test_ppo_alone_gives_the_same_table_on_one_process_and_on_two(tmp_path):
    # the scripted rows in the workers' spare time, without DAgger: PPO's whole run
    tables = []
    for processes in ("1", "2"):
        out = tmp_path / processes
        argv = ["--scenario", "thesis-multi5", "--set", *TINY, "--teacher", "none",
                "--total-timesteps", "256", "--n-envs", "1", "--eval-episodes", "3",
                "--curve-episodes", "1", "--baselines", "random", "lawnmower",
                "--processes", processes, "--out", str(out), "--no-progress"]  # fmt: skip
        assert train.main(argv) == 0
        tables.append((out / "results.csv").read_text())
    assert tables[0] == tables[1]
    rows = list(csv.DictReader(tables[0].splitlines()))
    assert [row["policy"] for row in rows][-2:] == ["random", "lawnmower"]
    assert all(row["seeds"] == "3" for row in rows)


def test_without_the_frontier_key_the_policy_reads_the_images_and_state_only(tmp_path):
    from agents.learning.policy import load_policy

    out = tmp_path / "run"
    argv = ["--scenario", "thesis-multi5", "--set", *TINY, "--total-timesteps", "256",
            "--n-envs", "1", "--dagger-rounds", "0",
            "--dagger-episodes", "1", "--dagger-epochs", "1", "--eval-episodes", "1",
            "--curve-episodes", "1", "--baselines", "random", "--no-frontier-features",
            "--out", str(out), "--no-progress"]  # fmt: skip
    assert train.main(argv) == 0
    model = load_policy(str(out / "model.zip")).model
    assert set(model.observation_space.spaces) == {"local", "global", "state", "critic"}
    assert not model.policy.frontier_features


def test_the_mine_key_follows_a_teacher_that_weighs_finds_unless_told():
    from agents.learning.training import TrainConfig

    assert TrainConfig(scenario="clustered-5").reads_mines()  # its default teacher has mine_gain
    assert not TrainConfig(scenario="clustered-5", mine_features=False).reads_mines()
    assert not TrainConfig(scenario="clustered-5", teacher="vig").reads_mines()
    assert not TrainConfig().reads_mines()
    assert TrainConfig(mine_features=True).reads_mines()
    assert TrainConfig(teacher_param={"mine_gain": 5}).reads_mines()
    assert not TrainConfig(scenario="clustered-5", teacher="none").reads_mines()
    args = vars(train.build_parser().parse_args(["--no-mine-features"]))
    assert args["mine_features"] is False
    assert vars(train.build_parser().parse_args([]))["mine_features"] is None
    with pytest.raises(TypeError, match="mine_features must be True, False or None.*'yes'"):
        TrainConfig(mine_features="yes").validate()


def test_bad_options_exit_with_a_message(capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--set", "n_robot=3"])
    assert exc.value.code == 2
    assert "n_robots" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--teacher", "discoverag"])
    assert "did you mean 'discoverage'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--bc-from", "lawnmowr"])  # the old name of --teacher
    assert "did you mean 'lawnmower'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--teacher-param", "idle_mode=sleep"])
    assert "idle_mode" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--scenario", "missing.toml"])
    assert "missing.toml" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--select-by", "mines"])
    assert "mines_100" in capsys.readouterr().err  # argparse lists the choices
    from agents.learning.training import TrainConfig

    with pytest.raises(ValueError, match="select_by = 'mines' is invalid.*mines_100"):
        TrainConfig(select_by="mines").validate()
    TrainConfig(imitation_anneal=2.0).validate()  # PPO ends with half the imitation weight
    for anneal in (0.0, 101.0):
        with pytest.raises(ValueError, match=rf"imitation_anneal = {anneal} is invalid"):
            TrainConfig(imitation_anneal=anneal).validate()


def test_a_directory_named_like_a_scenario_file_is_named_as_such(tmp_path, capsys):
    folder = tmp_path / "x.toml"
    folder.mkdir()
    with pytest.raises(SystemExit) as exc:
        train.main(["--scenario", str(folder)])
    assert exc.value.code == 2
    assert "is a directory" in capsys.readouterr().err


def test_repeated_set_accumulates_and_toml_scenarios_load(tmp_path):
    import mrcov_env

    args = vars(train.build_parser().parse_args(["--set", "n_robots=3", "--set", "width=100"]))
    assert args["overrides"] == ["n_robots=3", "width=100"]
    path = tmp_path / "mine.toml"
    mrcov_env.Scenario(n_robots=3, width=80, height=80).to_toml(path)
    config = train.TrainConfig(scenario=str(path), overrides={"n_mines": 7})
    [part] = config.validate()
    scenario = part.scenario
    assert (scenario.n_robots, scenario.width, scenario.n_mines) == (3, 80, 7)
    assert scenario.start_jitter == DEFAULT_START_JITTER  # the evaluation protocol's ±5 m
    assert config.scenario_name == "mine"


def test_config_from_python_resolves_to_one_scenario():
    from agents.learning.training import TrainConfig
    from mrcov_env.presets import SCENARIOS

    [part] = TrainConfig(scenario="clustered-5").validate()
    assert part.scenario == SCENARIOS["clustered-5"].replace(start_jitter=DEFAULT_START_JITTER)
    mine = SCENARIOS["thesis-vig4"].replace(n_mines=10)
    config = TrainConfig(scenario=mine, start_jitter=0.0, overrides={"n_robots": 3})
    assert config.validate()[0].scenario == mine.replace(n_robots=3)
    assert (
        config.scenario_name == "custom" and config.label() == "custom[start_jitter=0.0,n_robots=3]"
    )
    assert TrainConfig(scenario=SCENARIOS["clustered-5"]).teacher_spec() == (
        "discoverage",
        {"idle_mode": "global", "sigma_theta": 1.0, "mine_gain": 1000.0},
    )
    with pytest.raises(TypeError, match="overrides must be a dict"):
        TrainConfig(overrides=["n_robots=3"]).validate()
    with pytest.raises(TypeError, match="Scenario.n_robots"):
        TrainConfig(overrides={"n_robots": "3"}).validate()
    with pytest.raises(TypeError, match="scenario must be"):
        TrainConfig(scenario=3).validate()


@pytest.mark.parametrize("threads", [False, True])
def test_ppo_steps_its_in_process_worlds_on_numbas_threads_only_when_asked(threads):
    from agents.learning.training import TrainConfig, _training_env

    small = dict(kv.split("=") for kv in TINY)
    config = TrainConfig(scenario="thesis-multi5", n_envs=4, env_threads=threads,
                         overrides={k: int(v) for k, v in small.items()})  # fmt: skip
    parts = config.validate()
    view = config.view(parts[0].scenario, parts)
    venv = _training_env(config, view, parts, [view.env_scenario(p.scenario) for p in parts])
    inner = venv.venv if hasattr(venv, "venv") else venv  # under the heading-vector wrapper
    assert inner._slots.env._batch.threads(4) == threads
    venv.close()


def test_env_threads_are_refused_with_worker_processes():
    from agents.learning.training import TrainConfig

    with pytest.raises(ValueError, match="env_threads = True is invalid with n_workers = 2"):
        TrainConfig(scenario="thesis-multi5", env_threads=True, n_workers=2).validate()
    with pytest.raises(TypeError, match="env_threads must be True or False, got 1"):
        TrainConfig(scenario="thesis-multi5", env_threads=1).validate()


def test_run_folders_are_fresh_and_never_silently_overwritten(tmp_path, capsys):
    from agents.learning.training import TrainConfig

    folder = TrainConfig(scenario="clustered-5", exp_name="probe", seed=3).fresh_run_folder()
    assert re.fullmatch(r"clustered-5__probe__3__\d+", folder.name) and folder.parent.name == "runs"
    previous = tmp_path / "old"
    previous.mkdir()
    (previous / "report.json").write_text("{}")
    with pytest.raises(SystemExit) as exc:
        train.main(["--out", str(previous)])
    assert exc.value.code == 2
    assert "previous run (report.json)" in capsys.readouterr().err
    TrainConfig(out=str(previous), overwrite=True).validate()
    TrainConfig(out=str(tmp_path / "empty")).validate()


def test_critic_warmup_freezes_the_actor_then_releases_it():
    from agents.envs.vec_env import make_vec_env
    from agents.learning.ppo import make_ppo
    from agents.learning.training import _CriticWarmup
    from mrcov_cli.args import parse_assignment

    venv = make_vec_env("thesis-multi5", 1, 0, dict(parse_assignment(a) for a in TINY))
    model = make_ppo(venv, 0, n_steps=32, batch_size=32, n_epochs=1)
    warm = _CriticWarmup(64)  # two rollouts of 32 steps x 2 robots
    actor = lambda: [p.detach().clone() for p in warm._actor_parameters()]  # noqa: E731
    critic = lambda: [p.detach().clone() for p in model.policy.value_net.parameters()]  # noqa: E731
    warm.init_callback(model)
    a0, c0 = actor(), critic()
    model.learn(64, callback=warm)  # the first update: actor frozen, critic learns
    a1, c1 = actor(), critic()
    assert all((x == y).all() for x, y in zip(a0, a1, strict=True))
    assert any((x != y).any() for x, y in zip(c0, c1, strict=True))
    model.learn(64, callback=warm, reset_num_timesteps=False)  # past the warm-up
    assert any((x != y).any() for x, y in zip(a1, actor(), strict=True))
    venv.close()


def test_heading_vector_round_trip_and_wrapper_drive_the_same_world():
    import math

    import numpy as np

    import mrcov_env
    from agents.envs import heading_vector as hv
    from agents.envs.vec_env import make_vec_env
    from mrcov_cli.args import parse_assignment
    from mrcov_env.actions import turn_to_vector, vector_to_turn

    rng = np.random.default_rng(0)
    heading = rng.uniform(-np.pi, np.pi, 50)
    state = np.zeros((50, 7), np.float32)
    state[:, 2], state[:, 3] = np.cos(heading), np.sin(heading)
    turns = rng.uniform(-1, 1, (50, 1)).astype(np.float32)
    back = vector_to_turn(turn_to_vector(turns, state, math.pi), state, math.pi)
    assert np.allclose(back, turns, atol=1e-5)

    overrides = dict(parse_assignment(a) for a in TINY)
    wrapped = hv.HeadingVectorVecEnv(make_vec_env("thesis-multi5", 1, 3, overrides), math.pi)
    assert wrapped.action_space == hv.VECTOR_SPACE
    twin = mrcov_env.parallel_env("thesis-multi5", **overrides)
    obs = wrapped.reset()
    twin.reset(seed=3)
    for _ in range(5):
        vectors = rng.normal(size=(2, 2)).astype(np.float32)
        turns = vector_to_turn(vectors, obs["state"], math.pi)
        obs, *_ = wrapped.step(vectors)
        seen, *_ = twin.step({f"robot_{i}": turns[i] for i in range(2)})
        assert np.array_equal(obs["local"], np.stack([seen[a]["local"] for a in twin.agents]))
    wrapped.close()


def test_ppo_vs_start_refuses_a_huge_report_before_reading_it(tmp_path):
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "ppo_vs_start.py"
    spec = importlib.util.spec_from_file_location("ppo_vs_start", script)
    ppo_vs_start = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ppo_vs_start)
    with open(tmp_path / "report.json", "wb") as fh:  # sparse: a declared size, nothing to read
        fh.truncate(ppo_vs_start.MAX_REPORT_BYTES + 1)
    with pytest.raises(ValueError, match=r"run report .*report.json. is 67,108,865 bytes, "
                                         r"expected at most 67,108,864"):  # fmt: skip
        ppo_vs_start.run_config(tmp_path, 40)


def test_a_curve_point_is_paired_with_the_start_episode_by_episode():
    from agents.learning.training import paired_with_start

    start = {"coverage_200": np.array([0.9, 0.8, 0.7]), "T90": np.array([150.0, 160.0, 600.0])}
    later = {"coverage_200": np.array([0.95, 0.8, 0.75]), "T90": np.array([140.0, 150.0, 300.0])}
    vs = paired_with_start(later, start)
    assert vs["T90"] == pytest.approx(-320 / 3) and vs["coverage_200"] == pytest.approx(0.1 / 3)
    diffs = np.array([-10.0, -10.0, -300.0])  # the SE of the differences, not of the levels
    assert vs["T90_se"] == pytest.approx(diffs.std(ddof=1) / np.sqrt(3))


def test_curve_points_are_ranked_by_t90_then_coverage():
    fast = {"T90": 124.0, "coverage_200": 0.994}
    slow = {"T90": 131.0, "coverage_200": 0.997}  # more coverage after 200 steps, later to 90 %
    tie = {"T90": 124.0, "coverage_200": 0.996}
    never = {"T90": None, "coverage_200": 0.999}  # no episodes reached the curve
    assert sorted([slow, never, fast, tie], key=selection_key) == [tie, fast, slow, never]


def test_curve_points_can_be_ranked_by_mines_or_coverage_then_t90():
    many = {"T90": 150.0, "coverage_200": 0.98, "mines_100": 121.0}
    fewer = {"T90": 140.0, "coverage_200": 0.99, "mines_100": 118.0}
    tie = {"T90": 145.0, "coverage_200": 0.97, "mines_100": 121.0}
    never = {"T90": None, "coverage_200": 0.99, "mines_100": 121.0}
    points = [fewer, never, many, tie]
    assert sorted(points, key=lambda p: selection_key(p, "mines_100")) == [tie, many, never, fewer]
    by_coverage = sorted(points, key=lambda p: selection_key(p, "coverage_200"))
    assert by_coverage == [fewer, never, many, tie]
    with pytest.raises(ValueError, match="metric = 'T100'"):
        selection_key(many, "T100")


@pytest.mark.parametrize("anneal", [True, False])
def test_anneal_lr_takes_ppo_learning_rate_linearly_to_zero(anneal):
    from agents.envs.vec_env import make_vec_env
    from agents.learning.ppo import make_ppo
    from agents.learning.training import TrainConfig, _learning_rate_schedule
    from mrcov_cli.args import parse_assignment

    venv = make_vec_env("thesis-multi5", 1, 0, dict(parse_assignment(a) for a in TINY))
    model = make_ppo(venv, 0, n_steps=32, batch_size=32, n_epochs=1, learning_rate=1e-3)
    _learning_rate_schedule(model, TrainConfig(anneal_lr=anneal))
    rates = []
    lr = lambda *_: rates.append(model.policy.optimizer.param_groups[0]["lr"]) or True  # noqa: E731
    model.learn(128, callback=lr)  # a callback that returns True goes on
    # two rollouts of 32 steps x 2 robots; SB3 updates with half, then none of them remaining
    if anneal:
        assert rates[0] == 1e-3 and rates[-1] == pytest.approx(5e-4)  # set by the first update
        assert model.policy.optimizer.param_groups[0]["lr"] == 0.0
    else:
        assert set(rates) == {1e-3} and model.policy.optimizer.param_groups[0]["lr"] == 1e-3
    venv.close()
