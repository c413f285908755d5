"""Tests of the rollout metrics, tables, figures and the evaluate.py CLI (mrcov_env.evaluation,
mrcov_env.evaluation.plots, evaluate.py), with tiny local policies so they do not depend on
``baselines``."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mrcov_env
from mrcov_env.evaluation import (
    MARKDOWN_COLUMNS,
    SEPARATION_STEPS,
    EpisodeResult,
    Policy,
    evaluate,
    summarise,
    to_csv,
    to_markdown,
)
from mrcov_env.evaluation.metrics import _idle_robots
from mrcov_env.presets import DEFAULT_START_JITTER

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# A 40 x 40 map that a frontier-seeking holonomic team covers completely in ~70 steps.
SMALL = dict(
    width=40,
    height=40,
    n_robots=2,
    n_mines=8,
    vision_radius=6.0,
    kinematics="holonomic",
    speed=2.0,
    max_steps=400,
    start_jitter=3.0,
)


class Seek:
    """Holonomic: every robot heads for its nearest frontier cell (covers the map fully)."""

    name = "seek"

    def reset(self, env, seed):
        self.agents = env.possible_agents

    def act(self, obs, world):
        cells = world.frontier_cells() + 0.5
        pos = world.positions
        out = {}
        for i, a in enumerate(self.agents):
            if a not in obs:
                continue
            if len(cells) == 0:
                out[a] = np.zeros(3, np.float32)
                continue
            d = cells - pos[i]
            j = int(np.argmin((d**2).sum(axis=1)))
            v = d[j] / max(float(np.hypot(*d[j])), 1e-9)
            out[a] = np.array([v[0], v[1], 0.0], np.float32)
        return out


class Turn:
    """Unicycle: a constant turn rate (a per-robot circle); never covers a big map."""

    def __init__(self, rate=0.2, name="turn"):
        self.rate, self.name = rate, name

    def reset(self, env, seed):
        pass

    def act(self, obs, world):
        return {a: np.array([self.rate], np.float32) for a in obs}


class Stop:
    """speed_control: turn 0, speed action -1, i.e. speed 0: nobody ever moves."""

    name = "stop"

    def reset(self, env, seed):
        pass

    def act(self, obs, world):
        return {a: np.array([0.0, -1.0], np.float32) for a in obs}


@pytest.fixture(scope="module")
def seek_results():
    return evaluate(Seek(), "thesis-multi5", [0, 1, 2], overrides=SMALL, scenario_name="small")


@pytest.fixture(scope="module")
def mixed_results(seek_results):
    turn = evaluate(
        Turn(),
        "thesis-multi5",
        [0, 1],
        overrides=dict(width=60, height=60, n_robots=3, n_mines=12, max_steps=60),
        scenario_name="turn60",
    )
    return list(seek_results) + turn


def _load_cli():
    from mrcov_cli import evaluate as cli

    return cli


# ---------------------------------------------------------------------- metrics


def test_policies_implement_the_protocol():
    assert isinstance(Seek(), Policy) and isinstance(Stop(), Policy)


def test_curves_and_levels(seek_results):
    for r in seek_results:
        assert isinstance(r, EpisodeResult)
        assert r.policy == "seek" and r.scenario == "small"
        assert r.terminated and r.final_coverage == 1.0
        assert len(r.coverage) == len(r.mines_found_curve) == len(r.idle) == r.steps + 1
        assert r.positions.shape == (r.steps + 1, 2, 2)
        assert np.all(np.diff(r.coverage) >= 0)
        assert 0.0 < r.coverage[0] and r.coverage[-1] <= 1.0
        assert np.all(np.diff(r.mines_found_curve) >= 0)
        assert r.mines_found == r.mines_found_curve[-1] == r.n_mines == 8
        levels = [r.t50, r.t90, r.t99, r.t100]
        assert all(t is not None for t in levels) and levels == sorted(levels)
        assert r.t100 == r.steps  # the episode ends on the step that completes coverage
        for t, lv in zip(levels, (0.5, 0.9, 0.99, 1.0), strict=True):
            assert r.coverage[t] >= lv and (t == 0 or r.coverage[t - 1] < lv)
        assert r.coverage_at_200 == 1.0  # ended earlier, covered
        assert np.all((r.idle >= 0) & (r.idle <= 2)) and r.idle[-1] == 2  # no frontier left
        found = r.mine_found_step
        assert np.all((found >= 0) & (found <= r.steps))
        assert not r.coverage.flags.writeable and not r.positions.flags.writeable
    assert len({r.positions[0].tobytes() for r in seek_results}) == 3  # start jitter per seed


def test_distance_spacing_and_env_agree(seek_results):
    """Re-run seed 1 by hand through the env: same steps, distances, coverage, positions."""
    r = seek_results[1]
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL)
    obs, _ = env.reset(seed=1)
    pol = Seek()
    pol.reset(env, 1)
    steps, spacing = 0, []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs, env.unwrapped.world))
        steps += 1
        p = env.unwrapped.world.positions
        spacing.append(float(np.hypot(*(p[0] - p[1]))))
    assert steps == r.steps
    env_dist = np.array([infos[f"robot_{i}"]["distance"] for i in range(2)])
    np.testing.assert_allclose(r.distance, env_dist)
    assert r.total_distance == pytest.approx(r.distance.sum())
    assert r.total_distance == pytest.approx(
        np.hypot(*np.diff(r.positions, axis=0).transpose(2, 0, 1)).sum()
    )
    assert r.collisions == sum(infos[f"robot_{i}"]["collisions"] for i in range(2))
    np.testing.assert_allclose(r.positions[-1], env.unwrapped.world.positions)
    assert r.min_spacing == pytest.approx(min(float(r.spacing[0]), min(spacing)))
    assert r.min_spacing_after == pytest.approx(min(spacing[SEPARATION_STEPS - 1 :]))


def test_robots_that_never_move():
    rs = evaluate(
        Stop(),
        "thesis-multi5",
        [4],
        overrides=dict(width=60, height=60, n_robots=3, speed_control=True, max_steps=20),
    )
    r = rs[0]
    assert r.steps == 20 and not r.terminated
    assert r.total_distance == 0.0 and np.all(r.distance == 0.0)
    assert np.all(r.coverage == r.coverage[0]) and r.coverage[0] < 1.0
    assert np.all(r.positions == r.positions[0])
    assert r.t100 is None and r.coverage_at_200 is None  # truncated before step 200
    assert r.min_spacing == r.min_spacing_after == pytest.approx(10.0)  # the line layout


def test_single_robot_and_defaults():
    r = evaluate(
        Turn(name=""), "thesis-single", [0], overrides=dict(width=50, height=50, max_steps=30)
    )[0]
    assert r.policy == "Turn"  # empty name: the class name
    assert r.scenario == "thesis-single[width=50,height=50,max_steps=30]"
    assert r.min_spacing is None and r.min_spacing_after is None
    assert np.all(np.isinf(r.spacing))


def test_idle_robots_match_the_voronoi_definition():
    env = mrcov_env.parallel_env("thesis-multi5", width=120, height=120, n_robots=4)
    env.reset(seed=3)
    world = env.unwrapped.world
    for t in range(40):
        env.step({a: np.array([0.3 if t % 10 < 5 else -0.3], np.float32) for a in env.agents})
        owners = set(world.voronoi_labels_of(world.frontier_cells()).tolist())
        assert _idle_robots(world, 4) == 4 - len(owners)


def test_video_frames_only_for_the_chosen_seed():
    rs = evaluate(
        Turn(),
        "thesis-multi5",
        [0, 1],
        record_video=[1],
        video_every=4,
        overrides=dict(width=50, height=50, n_robots=2, max_steps=10),
    )
    assert rs[0].frames is None
    assert rs[1].frame_steps == (0, 4, 8, 10)
    assert len(rs[1].frames) == 4 and rs[1].frames[0].dtype == np.uint8
    assert rs[1].frames[0].ndim == 3 and rs[1].frames[0].shape[2] == 3


def test_progress_bar_runs(capsys):
    evaluate(
        Turn(),
        "thesis-multi5",
        [0],
        progress=True,
        overrides=dict(width=40, height=40, n_robots=2, max_steps=5),
    )
    assert "turn on" in capsys.readouterr().err


# ---------------------------------------------------------------------- tables


def test_summarise_markdown_csv(mixed_results, tmp_path):
    rows = summarise(mixed_results)
    assert [(r["policy"], r["scenario"], r["seeds"]) for r in rows] == [
        ("seek", "small", 3),
        ("turn", "turn60", 2),
    ]
    seek = rows[0]
    t100 = [r.t100 for r in mixed_results[:3]]
    assert seek["T100_mean"] == pytest.approx(np.mean(t100))
    assert seek["T100_sd"] == pytest.approx(np.std(t100, ddof=1))
    assert seek["T100_n"] == 3 and seek["mines_found_mean"] == 8.0
    turn = rows[1]
    assert turn["T100_n"] == 0 and turn["T100_mean"] is None
    assert turn["coverage_200_n"] == 0  # truncated at 60 steps, not covered

    md = to_markdown(rows).strip().splitlines()
    assert len(md) == 2 + len(rows)
    assert all(line.count("|") == len(MARKDOWN_COLUMNS) + 1 for line in md)
    assert "(3/3)" in md[2] and "– (0/2)" in md[3] and "/ 8" in md[2]

    path = to_csv(rows, tmp_path / "r.csv")
    with path.open() as fh:
        back = list(csv.DictReader(fh))
    assert len(back) == 2 and back[1]["T100_mean"] == ""
    assert float(back[0]["distance_mean"]) == pytest.approx(seek["distance_mean"])
    assert {"policy", "scenario", "seeds", "T50_mean", "T50_sd", "T50_n"} <= set(back[0])


# ---------------------------------------------------------------------- figures


def test_figures_are_non_empty_pngs(mixed_results, tmp_path):
    plots = pytest.importorskip("mrcov_env.evaluation.plots")
    pytest.importorskip("matplotlib")
    paths = plots.save_figures(mixed_results, tmp_path)
    names = {p.name for p in paths}
    assert {
        "coverage.png",
        "mines.png",
        "distance.png",
        "full_coverage.png",
        "gain_2d.png",
        "gain_3d.png",
        "trajectories_seek_small.png",
        "trajectories_turn_turn60.png",
    } <= names
    for p in paths:
        assert p.stat().st_size > 5000 and p.read_bytes()[:8] == PNG_MAGIC
    env = mrcov_env.parallel_env("thesis-vig4", width=60, height=60)
    env.reset(seed=0)
    phi = plots.gain_field(env.unwrapped.world)
    np.testing.assert_allclose(plots.gain_field(phi), phi)
    assert plots.plot_gain_2d(env.unwrapped.world, tmp_path / "g.png").stat().st_size > 5000
    # rebuilt from a result: the static Gaussian plus the episode's final Phi_dynamic Gaussians
    r = mixed_results[0]
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL)
    env.reset(seed=r.seed)
    np.testing.assert_allclose(plots.gain_field(r), env.unwrapped.world.gain_static, atol=1e-12)
    assert plots.gain_field(r).shape == (40, 40)


def test_save_video(tmp_path):
    plots = pytest.importorskip("mrcov_env.evaluation.plots")
    pytest.importorskip("imageio")
    frames = [np.full((32, 48, 3), i * 40, np.uint8) for i in range(4)]
    gif = plots.save_video(frames, tmp_path / "v.gif", fps=5)
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    mp4 = plots.save_video(frames, tmp_path / "v.mp4", fps=5)
    assert mp4.stat().st_size > 0
    with pytest.raises(ValueError, match="unsupported"):
        plots.save_video(frames, tmp_path / "v.avi")
    with pytest.raises(ValueError, match="no frames"):
        plots.save_video([], tmp_path / "v.gif")


# ---------------------------------------------------------------------- CLI


def test_cli_help():
    out = subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    for option in (
        "--policies",
        "--scenario",
        "--set",
        "--seeds",
        "--seed-list",
        "--start-jitter",
        "--out",
        "--video",
        "--quiet",
    ):
        assert option in out.stdout


def test_cli_parsing_helpers():
    cli = _load_cli()
    assert cli.parse_policy_spec("random") == ("random", {})
    assert cli.parse_policy_spec(
        "discoverage:idle_mode=global,collision_avoidance=true,k=[1, 2],w=4.5"
    ) == (
        "discoverage",
        {"idle_mode": "global", "collision_avoidance": True, "k": [1, 2], "w": 4.5},
    )
    assert cli.parse_assignment("gain_mu=none") == ("gain_mu", None)
    with pytest.raises(ValueError, match="KEY=VALUE"):
        cli.parse_assignment("width")


def test_cli_start_jitter_resolution(tmp_path):
    cli = _load_cli()
    ((_, scenario, ov),) = cli._load_scenarios(["thesis-vig4"], {}, None)
    assert scenario.start_jitter == ov["start_jitter"] == DEFAULT_START_JITTER == 5.0
    ((_, scenario, ov),) = cli._load_scenarios(["thesis-vig4"], {"start_jitter": 1.0}, None)
    assert scenario.start_jitter == ov["start_jitter"] == 1.0
    path = tmp_path / "mine.toml"
    mrcov_env.Scenario(width=50, height=50, n_robots=2, start_jitter=2.0).to_toml(path)
    ((label, base, ov),) = cli._load_scenarios([str(path)], {}, None)
    assert label == "mine" and base.start_jitter == 2.0 and "start_jitter" not in ov


def _factory(name, **params):
    if name == "seek":
        return Seek(**params)
    if name == "turn":
        return Turn(**params)
    raise ValueError(f"unknown policy {name!r}")


def test_cli_tiny_run_writes_its_files(tmp_path, capsys):
    cli = _load_cli()
    argv = [
        "--policies",
        "turn",
        "turn:rate=0.5",
        "--scenario",
        "thesis-multi5",
        "--set",
        "width=40",
        "--set",
        "height=40",
        "--set",
        "n_robots=2",
        "--set",
        "max_steps=30",
        "--seeds",
        "2",
        "--out",
        str(tmp_path),
        "--quiet",
    ]
    assert cli.main(argv, make_policy=_factory) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("| policy |") and "turn:rate=0.5" in printed
    for name in (
        "results.md",
        "results.csv",
        "episodes.csv",
        "coverage.png",
        "mines.png",
        "distance.png",
        "full_coverage.png",
        "gain_2d.png",
        "gain_3d.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    md = (tmp_path / "results.md").read_text()
    assert "start_jitter=5.0" in md and printed in md
    with (tmp_path / "episodes.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 4


def test_cli_bad_input_exits_2(tmp_path, capsys):
    cli = _load_cli()
    base = ["--policies", "seek", "--out", str(tmp_path), "--quiet", "--seeds", "1"]
    for extra, message in (
        (["--set", "widht=40"], "did you mean 'width'"),
        (["--scenario", "thesis-nope"], "unknown scenario"),
        (["--policies", "nope"], "unknown policy"),
        (["--start-jitter", "1", "--set", "start_jitter=2"], "once"),
    ):
        with pytest.raises(SystemExit) as exc:
            cli.main(base + extra, make_policy=_factory)
        assert exc.value.code == 2
        assert message in capsys.readouterr().err


def test_cli_with_baselines_end_to_end(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "evaluate.py"),
            "--policies",
            "random",
            "lawnmower",
            "--scenario",
            "thesis-multi5",
            "--set",
            "width=100",
            "--set",
            "height=100",
            "--set",
            "n_robots=2",
            "--set",
            "max_steps=150",
            "--seeds",
            "2",
            "--out",
            str(tmp_path),
            "--quiet",
            "--no-plots",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "| random |" in out.stdout and "| lawnmower |" in out.stdout
    assert not math.isnan(
        float(next(csv.DictReader((tmp_path / "results.csv").open()))["distance_mean"])
    )


def test_paired_differences_pair_the_same_seeds(mixed_results):
    from mrcov_env.evaluation import paired_differences, paired_markdown

    class Drift:  # holonomic, straight along +x: never reaches 90 %
        name = "drift"

        def reset(self, env, seed):
            pass

        def act(self, obs, world):
            return {a: np.array([1.0, 0.0, 0.0], np.float32) for a in obs}

    other = evaluate(Drift(), "thesis-multi5", [0, 1, 2], overrides=dict(SMALL, max_steps=120),
                     scenario_name="small")  # fmt: skip
    rows = paired_differences(list(mixed_results) + other, "seek")
    assert [(r["against"], r["scenario"]) for r in rows] == [("drift", "small")]  # turn60: no pair
    row = rows[0]
    seek = {r.seed: r for r in mixed_results if r.policy == "seek"}
    turn = {r.seed: r for r in other}
    # the drifting robots never reach 90 %: their T90 counts as the episode's length
    d = [
        seek[s].t90 - (turn[s].t90 if turn[s].t90 is not None else turn[s].steps) for s in (0, 1, 2)
    ]
    assert row["pairs"] == 3 and row["T90_n"] == 3
    assert row["T90_diff"] == pytest.approx(np.mean(d))
    assert row["T90_se"] == pytest.approx(np.std(d, ddof=1) / math.sqrt(3))
    c = [100 * (seek[s].coverage_at_200 - turn[s].coverage_at_200) for s in (0, 1, 2)
         if seek[s].coverage_at_200 is not None and turn[s].coverage_at_200 is not None]  # fmt: skip
    assert row["coverage_200_n"] == len(c)
    assert row["T90_diff"] < 0  # seek is faster
    md = paired_markdown(rows)
    assert all(t.t90 is None for t in other)
    assert "seek − drift" in md and f"{row['T90_diff']:+.1f}" in md
    with pytest.raises(ValueError, match="no episodes"):
        paired_differences(other, "seek")


def test_cli_evaluates_a_checkpoint_like_a_controller(tmp_path, capsys):
    import torch as th

    from agents.envs.vec_env import make_vec_env
    from agents.learning.ppo import make_ppo

    tiny = dict(width=40, height=40, n_robots=2, n_mines=5, obs_local_size=16, obs_global_size=8,
                max_steps=20)  # fmt: skip
    threads = th.get_num_threads()
    venv = make_vec_env("thesis-multi5", 1, 0, tiny, critic=True)
    make_ppo(venv, 0, n_steps=16, batch_size=16).save(tmp_path / "model.zip")
    venv.close()
    cli = _load_cli()
    ckpt = str(tmp_path / "model.zip")
    sets = [x for k, v in tiny.items() for x in ("--set", f"{k}={v}")]
    argv = ["--policies", ckpt, "random", "--paired", ckpt, *sets, "--seeds", "2",
            "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]  # fmt: skip
    try:
        assert cli.main(argv) == 0
    finally:
        th.set_num_threads(threads)
    printed = capsys.readouterr().out
    assert f"| {ckpt} |" in printed and f"{ckpt} − random" in printed
    assert (tmp_path / "out" / "paired.csv").stat().st_size > 0
    for bad, message in ((["--policies", "nowhere.zip"], "not found"),
                         (["--policies", "random", "--paired", "lawnmower"], "not one of")):  # fmt: skip
        with pytest.raises(SystemExit):
            cli.main(bad + ["--out", str(tmp_path / "x"), "--quiet"])
        assert message in capsys.readouterr().err


TINY_RUN = ["--policies", "turn", "--set", "width=40", "--set", "height=40", "--set", "n_robots=2",
            "--set", "max_steps=20", "--seeds", "1", "--quiet", "--no-plots"]  # fmt: skip


def test_cli_default_out_is_a_fresh_run_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cli = _load_cli()
    assert cli.main(TINY_RUN, make_policy=_factory) == 0
    (run,) = (tmp_path / "runs").iterdir()
    label, stamp = run.name.rsplit("__", 1)
    assert label == "eval__thesis-multi5" and stamp.isdigit()
    assert (run / "results.md").is_file() and not (tmp_path / "results").exists()


def test_cli_refuses_a_non_empty_out_unless_overwrite(tmp_path, capsys):
    cli = _load_cli()
    stale = tmp_path / "coverage.png"
    stale.write_bytes(b"an earlier run's figure")
    with pytest.raises(SystemExit) as exc:
        cli.main(TINY_RUN + ["--out", str(tmp_path)], make_policy=_factory)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "--overwrite" in err and len(err.strip().splitlines()) == 1
    assert [p.name for p in tmp_path.iterdir()] == ["coverage.png"]  # nothing written
    assert cli.main(TINY_RUN + ["--out", str(tmp_path), "--overwrite"], make_policy=_factory) == 0
    assert (tmp_path / "results.md").is_file() and stale.read_bytes() == b"an earlier run's figure"


def _unwritable_outs(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return [("", "empty"), (str(a_file), "is a file"), (str(a_file / "sub"), "on the way"),
            ("/proc/mrcov-out", "cannot be written"), ("/sys/mrcov-out", "cannot be written")]  # fmt: skip


def test_cli_unwritable_out_exits_2_before_any_work(tmp_path, capsys):
    cli = _load_cli()

    def no_policy(name, **params):
        raise AssertionError("a policy was built before --out was checked")

    for out, message in _unwritable_outs(tmp_path):
        for extra in (TINY_RUN, ["--thesis", "--experiments", "single"]):
            with pytest.raises(SystemExit) as exc:
                cli.main(extra + ["--out", out], make_policy=no_policy)
            err = capsys.readouterr().err
            assert exc.value.code == 2 and message in err, (out, err)
            assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_thesis_report_goes_inside_out_unless_report(tmp_path, monkeypatch, capsys):
    from experiments import thesis

    tiny = dict(width=40, height=40, n_robots=2, n_mines=5, max_steps=20)
    run = thesis.Run(label="random", policy="random", scenario="thesis-multi5", overrides=tiny)
    experiment = thesis.Experiment(key="single", title="Tiny", runs=(run,),
                                   thesis="-", account="-")  # fmt: skip
    monkeypatch.setattr(thesis, "EXPERIMENTS", (experiment,))

    def figures(e, results, fig_dir):
        fig_dir.mkdir(parents=True)
        (fig_dir / "coverage.png").write_bytes(PNG_MAGIC)
        return [fig_dir / "coverage.png"]

    monkeypatch.setattr(thesis, "_figures", figures)
    monkeypatch.chdir(tmp_path)
    tracked = tmp_path / "EXPERIMENTS.md"
    tracked.write_text("the tracked report")
    cli = _load_cli()
    assert cli.main(["--thesis", "--seeds", "1", "--quiet"]) == 0
    (out,) = (tmp_path / "runs").iterdir()
    assert out.name.startswith("thesis__")
    assert "(single/coverage.png)" in (out / "EXPERIMENTS.md").read_text()
    assert tracked.read_text() == "the tracked report"
    argv = ["--thesis", "--seeds", "1", "--quiet", "--out", "figs", "--report", "EXPERIMENTS.md"]
    assert cli.main(argv) == 0
    report = tracked.read_text()
    assert report.startswith("# The thesis's experiments")
    assert "(figs/single/coverage.png)" in report
    assert f"`python evaluate.py {' '.join(argv)}`" in report
    with pytest.raises(SystemExit) as exc:  # figs/ holds the previous run now
        cli.main(argv)
    assert exc.value.code == 2 and "--overwrite" in capsys.readouterr().err


def test_cli_a_directory_named_like_a_scenario_file_is_named_as_such(tmp_path, capsys):
    folder = tmp_path / "x.toml"
    folder.mkdir()
    with pytest.raises(SystemExit) as exc:
        _load_cli().main(["--policies", "random", "--scenario", str(folder), "--quiet"])
    assert exc.value.code == 2
    assert "is a directory" in capsys.readouterr().err


def test_trajectory_figure_draws_the_map_walls(tmp_path):
    import cv2

    from mrcov_env.evaluation import plots

    darkness = {}
    for name, blocked in (("open", False), ("walled", True)):
        grid = np.zeros((40, 40), bool)
        grid[:, 20:] = blocked  # the top half a wall (True = occupied)
        grid[:, 0] = False
        np.save(tmp_path / f"{name}.npy", grid)
        overrides = dict(map_file=str(tmp_path / f"{name}.npy"), n_robots=2, n_mines=5,
                         max_steps=5, obs_local_size=16, obs_global_size=8,
                         kinematics="holonomic", start_positions="random")  # fmt: skip
        (result,) = evaluate(Seek(), "thesis-multi5", [0], overrides=overrides)
        png = plots.plot_trajectories(result, tmp_path / f"{name}.png")
        darkness[name] = (cv2.imread(str(png), cv2.IMREAD_GRAYSCALE) < 128).mean()
    assert darkness["walled"] > darkness["open"] + 0.05  # the wall: a quarter of the plot area
