"""train.py on a mixture of worlds (agents/learning/worlds.py): parts resolved and checked before
anything runs, copies and episodes dealt in proportion, DAgger from each part's teacher, and the
final table with a row group per part."""

import csv
import json

import pytest

from agents.learning.dagger import GEODESIC_TEACHER
from agents.learning.training import TrainConfig
from agents.learning.worlds import DEFAULT_MIXTURE, allot, is_mixture, mixture_spec
from mrcov_cli import train

TINY = {"width": 40, "height": 40, "n_mines": 5, "obs_local_size": 16, "obs_global_size": 8,
        "max_steps": 30}  # fmt: skip


def _mixture(path, parts: list[str]) -> str:
    path.write_text("\n".join(parts))
    return str(path)


def _part(scenario: str, worlds: int, extra: str = "", **settings) -> str:
    table = ", ".join(f"{k} = {v}" for k, v in {**TINY, **settings}.items())
    return f'[[part]]\nscenario = "{scenario}"\nworlds = {worlds}\nset = {{ {table} }}\n{extra}'


@pytest.mark.parametrize("total", [8, 9, 16, 18, 33, 100])
def test_allot_deals_in_proportion_and_at_least_one_each(total):
    weights = [w["worlds"] for w in DEFAULT_MIXTURE]
    counts = allot(total, weights, "n_envs")
    assert sum(counts) == total and min(counts) >= 1
    # one each, then the rest in proportion (largest remainders): within 1 of the exact share
    spare = [(total - len(weights)) * w / sum(weights) for w in weights]
    assert all(abs(c - 1 - s) < 1 for c, s in zip(counts, spare, strict=True))
    assert allot(sum(weights), weights, "n_envs") == weights  # the default: the parts' own worlds
    with pytest.raises(ValueError, match="n_envs = 3 is too few for the mixture's 8 parts"):
        allot(3, weights, "n_envs")


def test_the_default_job_trains_on_the_default_mixture():
    config = TrainConfig()
    assert config.scenario == "mixture" and config.is_mixture()
    parts = config.validate()
    assert [p.worlds for p in parts] == [p["worlds"] for p in DEFAULT_MIXTURE]
    teams = sorted({p.scenario.n_robots for p in parts})
    assert teams[0] == 3 and teams[-1] == 10
    maps = [p for p in parts if p.scenario.map_generator is not None]
    assert maps and all(p.scenario.line_of_sight for p in maps)
    assert all(p.teacher == GEODESIC_TEACHER for p in maps)  # geodesic on maps with walls
    assert any(p.scenario.comm_range is not None for p in parts)
    assert parts[0].label == "thesis-multi5[start_jitter=5.0]"  # comparable with the runs before
    assert len({p.label for p in parts}) == len(parts)
    assert config.reads_paths() and config.view(parts[0].scenario).frontier_path  # walls in it


def test_path_features_default_to_worlds_with_walls():
    assert not TrainConfig(scenario="thesis-multi5").reads_paths()  # as before the key existed
    assert TrainConfig(scenario="obstacles-5").reads_paths()
    assert TrainConfig(scenario="office-5").reads_paths()
    assert not TrainConfig(path_features=False).reads_paths()
    assert TrainConfig(scenario="thesis-multi5", path_features=True).reads_paths()
    with pytest.raises(TypeError, match="path_features must be True, False or None"):
        TrainConfig(path_features="yes").validate()


def test_contact_features_default_to_where_the_paths_are_read():
    assert not TrainConfig(scenario="thesis-multi5").reads_contact()  # as before the key existed
    assert TrainConfig().reads_contact() and TrainConfig(scenario="rooms-5").reads_contact()
    assert not TrainConfig(scenario="rooms-5", contact_features=False).reads_contact()
    assert TrainConfig(scenario="rooms-5", path_features=False).reads_contact() is False
    assert TrainConfig(scenario="thesis-multi5", contact_features=True).reads_contact()
    parts = TrainConfig().parts()
    assert TrainConfig().view(parts[0].scenario, parts).contact
    with pytest.raises(TypeError, match="contact_features must be True, False or None"):
        TrainConfig(contact_features=1).validate()


def test_mixture_files_are_checked_naming_the_file_part_and_field(tmp_path, capsys):
    cases = [
        ('[[part]]\nscenario = "thesis-multi5"\nworld = 2\n', "part 0: unknown key 'world'"),
        ('[[part]]\nscenario = "thesis-multi5"\nworlds = 0\n', "worlds = 0: expected an integer"),
        ('[[part]]\nscenario = 5\n', "scenario = 5: expected a preset name"),
        ('[[part]]\nscenario = "thesis-multi5"\nset = 3\n', "set = 3: expected a table"),
        ('note = 1\n[[part]]\nscenario = "thesis-multi5"\n', "unknown top-level key 'note'"),
        ('[[part]]\nscenario = "thesis-multi5"\nset = { n_robot = 2 }\n', "part 0 (thesis-multi5)"),
    ]
    for i, (text, message) in enumerate(cases):
        path = tmp_path / f"mix{i}.toml"
        path.write_text(text)
        assert is_mixture(str(path))
        with pytest.raises(SystemExit) as exc:
            train.main(["--scenario", str(path), "--out", str(tmp_path / "run")])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
        assert str(path.name) in err or "mix" in err
    assert not (tmp_path / "run").exists()  # nothing made
    assert mixture_spec("mixture")[0]["scenario"] == "thesis-multi5"
    plain = tmp_path / "plain.toml"
    plain.write_text("n_robots = 3\n")
    assert not is_mixture(str(plain)) and not is_mixture("thesis-multi5")


def test_parts_that_one_policy_cannot_read_together_are_refused(tmp_path, capsys):
    path = _mixture(tmp_path / "mix.toml", [_part("thesis-multi5", 1),
                                            _part("thesis-multi5", 1, obs_global_size=12)])
    with pytest.raises(SystemExit):
        train.main(["--scenario", path, "--n-envs", "2"])
    assert "observation space" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--scenario", path, "--n-envs", "2", "--n-workers", "2"])
    assert "n_workers = 2 is invalid with a mixture" in capsys.readouterr().err
    for option in ("--curve-episodes", "--dagger-episodes"):  # each part needs one
        with pytest.raises(SystemExit):
            train.main(["--curve-episodes", "20", option, "3"])
        assert f"{option[2:].replace('-', '_')} = 3 is too few for the mixture's 8 parts" in (
            capsys.readouterr().err)
    train.TrainConfig(teacher="none", dagger_episodes=1).validate()  # no DAgger: not dealt


def test_train_on_a_mixture_end_to_end(tmp_path, capsys):
    path = _mixture(tmp_path / "mix.toml", [
        _part("thesis-multi5", 2, n_robots=2),
        _part("obstacles-5", 1, 'teacher = "lawnmower"\n', n_robots=3),
    ])  # fmt: skip
    out = tmp_path / "run"
    argv = ["--scenario", path, "--n-envs", "3", "--total-timesteps", "512",
            "--dagger-rounds", "1", "--dagger-episodes", "3", "--dagger-epochs", "1",
            "--eval-episodes", "2", "--curve-episodes", "3", "--eval-every", "256",
            "--baselines", "random", "--out", str(out), "--no-progress"]  # fmt: skip
    assert train.main(argv) == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    labels = list(dict.fromkeys(r["scenario"] for r in rows))
    assert len(labels) == 2 and labels[0].startswith("thesis-multi5[") and "n_robots=2" in labels[0]
    assert labels[1].startswith("obstacles-5[") and "n_robots=3" in labels[1]
    by_part = {label: [r["policy"] for r in rows if r["scenario"] == label] for label in labels}
    assert by_part[labels[0]][-2:] == ["discoverage:idle_mode=global,sigma_theta=1.0 (teacher)",
                                       "random"]  # fmt: skip
    assert by_part[labels[1]][-2:] == ["lawnmower (teacher)", "random"]
    assert all(r["seeds"] == "2" for r in rows)
    with open(out / "paired.csv") as f:
        paired = list(csv.DictReader(f))
    assert {p["scenario"] for p in paired} == set(labels)
    report = json.loads((out / "report.json").read_text())
    assert report["dagger"]["teacher"] == ["discoverage:idle_mode=global,sigma_theta=1.0",
                                           "lawnmower"]  # fmt: skip
    assert all(r["labels"] > 0 for r in report["dagger"]["rounds"])
    assert report["curve"][0]["timesteps"] == 0
    for point in report["curve"]:  # each part's curve, its episodes those the mean is over
        parts = point["parts"]
        assert list(parts) == labels and [p["episodes"] for p in parts.values()] == [2, 1]
        t90 = [p["T90"] for p in parts.values()]
        assert point["T90"] == pytest.approx((2 * t90[0] + t90[1]) / 3)
    again = tmp_path / "again"  # same seed, same run: every table byte for byte
    assert train.main([*argv[:-2], str(again), "--no-progress"]) == 0
    for name in ("results.csv", "paired.csv", "learning_curve.csv"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_the_copies_are_the_mixtures_worlds_unless_n_envs_says_otherwise(tmp_path, capsys):
    path = _mixture(tmp_path / "mix.toml", [_part("thesis-multi5", 3), _part("obstacles-5", 1)])
    assert [p.worlds for p in TrainConfig(scenario=str(path)).parts()] == [3, 1]
    assert [p.worlds for p in TrainConfig(scenario=str(path), n_envs=8).parts()] == [6, 2]
    default = sum(p["worlds"] for p in DEFAULT_MIXTURE)
    assert TrainConfig().copies == default == sum(p.worlds for p in TrainConfig().parts())
    assert TrainConfig(scenario="thesis-multi5").copies == 16  # one scenario
    with pytest.raises(SystemExit):
        train.main(["--scenario", str(path), "--n-envs", "1"])
    assert "n_envs = 1 is too few for the mixture's 2 parts" in capsys.readouterr().err


def test_crop_cell_sets_the_cells_of_the_crop_the_policy_reads():
    from mrcov_env.presets import get_scenario

    s = get_scenario("rooms-5")
    assert TrainConfig().view(s).local_cell == 4  # 64 m in 16 x 16
    small = s.replace(obs_local_size=32)
    view = TrainConfig(crop_cell=2).view(small)
    assert view.local_cell == 2 and view.actor_space(small)["local"].shape == (7, 16, 16)
    with pytest.raises(SystemExit):
        train.main(["--crop-cell", "0"])


def test_a_huge_or_overlong_mixture_file_is_refused_in_one_line(tmp_path, capsys):
    from mrcov_env.scenario import MAX_TOML_BYTES

    huge = tmp_path / "huge.toml"
    with open(huge, "wb") as fh:  # sparse: a declared size, nothing to read
        fh.truncate(MAX_TOML_BYTES + 1)
    many = tmp_path / "many.toml"
    many.write_text('[[part]]\nscenario = "thesis-multi5"\n' * 65)
    for path, message in ((huge, f"is {MAX_TOML_BYTES + 1:,} bytes, expected at most"),
                          (many, "1 to 64 [[part]] tables")):  # fmt: skip
        with pytest.raises(SystemExit) as exc:
            train.main(["--scenario", str(path), "--out", str(tmp_path / "run")])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and len(err.strip().splitlines()) == 1
        assert message in err, err
    assert not (tmp_path / "run").exists()


def test_a_mixture_file_is_read_once_per_config(tmp_path):
    path = tmp_path / "mix.toml"
    path.write_text(_part("thesis-multi5", 1, 'teacher = "lawnmower"\n'))
    config = TrainConfig(scenario=str(path), n_envs=1)
    assert [p.teacher[0] for p in config.parts()] == ["lawnmower"]
    path.write_text(_part("thesis-multi5", 1, 'teacher = "vig"\n'))  # changed behind its back
    assert config.teachers() == [("lawnmower", {})]  # the parts it resolved, not a second read
    assert TrainConfig(scenario=str(path)).teachers() == [("vig", {})]
