"""experiments/held_out.py: the best scripted controller per family is picked on the same seeds,
the learned policy compared with it paired, the goal's verdicts follow the standard errors, and
a bad checkpoint is refused before any work."""

import pytest

from experiments import held_out


def _row(family, policy, cov, t90):
    return {"family": family, "policy": policy, "coverage_200": cov, "T90": t90}


def test_the_best_is_the_lowest_t90_and_the_verdicts_follow_the_errors():
    rows = [
        _row("a", "learned", [90.0, 92.0, 91.0], [100.0, 104.0, 102.0]),
        _row("a", "slow", [99.0, 99.0, 99.0], [150.0, 150.0, 152.0]),
        _row("a", "fast", [95.0, 96.0, 94.0], [110.0, 112.0, 111.0]),
        _row("b", "learned", [50.0, 52.0, 51.0], [300.0, 310.0, 305.0]),
        _row("b", "fast", [99.0, 98.0, 99.0], [100.0, 101.0, 99.0]),
    ]
    a, b = held_out.compare(rows)
    assert (a["best"], b["best"]) == ("fast", "fast")
    assert a["T90_diff"] == pytest.approx(-9.0) and a["t90_better"]
    assert not a["within"]  # 4 points less coverage, SE 0.6: outside 2 SE
    assert not b["within"] and not b["t90_better"]
    text = held_out.table(rows)
    assert "| a | fast | 3 |" in text and "T90 better by > 2 SE" in text and "missed" in text


def test_a_bad_checkpoint_is_refused_in_one_line(tmp_path, capsys):
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as exc:
        held_out.main([str(bad), "--seeds", "2"])
    assert exc.value.code == 2
    assert "model.zip" in capsys.readouterr().err


def test_a_learned_policy_runs_on_every_family_asked(tmp_path, one_torch_thread):
    from agents.envs.vec_env import make_vec_env
    from agents.learning.checkpoint import save_checkpoint
    from agents.learning.ppo import make_ppo
    from agents.learning.training import TrainConfig
    from mrcov_env.presets import get_scenario

    scenario = get_scenario("thesis-multi5")
    view = TrainConfig().view(scenario)  # what train.py's default policy reads
    venv = view.wrap(make_vec_env(view.env_scenario(scenario), 1, 0, critic=True), scenario)
    path = tmp_path / "model.zip"
    save_checkpoint(make_ppo(venv, 0, view=view, n_steps=16, batch_size=16), path)
    venv.close()
    out = tmp_path / "held_out.md"
    assert held_out.main([str(path), "--seeds", "2", "--families", "office-5",
                          "--step-limit", "200", "--processes", "1", "--out", str(out)]) == 0
    text = out.read_text()
    names = [c[0] for c in held_out.CANDIDATES]
    for family in ("office-5",):
        line = next(x for x in text.splitlines() if x.startswith(f"| {family} | "))
        assert line.split(" | ")[1] in names


def test_against_the_start_compares_with_that_policy_not_the_best():
    rows = [
        _row("a", "learned", [95.0, 96.0, 95.0], [100.0, 104.0, 101.0]),
        _row("a", "start", [95.0, 95.0, 94.0], [120.0, 123.0, 122.0]),
        _row("a", "fast", [99.0, 99.0, 99.0], [90.0, 91.0, 92.0]),
    ]
    (best,) = held_out.compare(rows)
    (start,) = held_out.compare(rows, held_out.START)
    assert best["best"] == "fast" and start["best"] == "start"  # the start is never "scripted"
    assert start["T90_diff"] == pytest.approx(-20.0) and start["t90_better"]
    text = held_out.table(rows, held_out.START)
    assert "| family | against |" in text and "learned / start" in text and "| a | start |" in text


def test_the_start_checkpoint_and_no_scripted(tmp_path, capsys, one_torch_thread):
    from agents.envs.vec_env import make_vec_env
    from agents.learning.checkpoint import save_checkpoint
    from agents.learning.ppo import make_ppo
    from agents.learning.training import TrainConfig
    from mrcov_env.presets import get_scenario

    scenario = get_scenario("thesis-multi5")
    view = TrainConfig(scenario="thesis-multi5").view(scenario)
    venv = view.wrap(make_vec_env(view.env_scenario(scenario), 1, 0, critic=True), scenario)
    path = tmp_path / "model.zip"
    save_checkpoint(make_ppo(venv, 0, view=view, n_steps=16, batch_size=16), path)
    venv.close()
    with pytest.raises(SystemExit) as exc:
        held_out.main([str(path), "--no-scripted"])
    assert exc.value.code == 2 and "give --start" in capsys.readouterr().err
    bad = tmp_path / "start.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as exc:
        held_out.main([str(path), "--start", str(bad)])
    assert exc.value.code == 2 and "--start" in capsys.readouterr().err
    out = tmp_path / "gain.md"
    assert held_out.main([str(path), "--start", str(path), "--no-scripted", "--seeds", "2",
                          "--families", "thesis-multi5", "--step-limit", "200",
                          "--processes", "1", "--out", str(out)]) == 0  # fmt: skip
    text = out.read_text()
    line = next(x for x in text.splitlines() if x.startswith("| thesis-multi5 | start |"))
    assert "+0.0 ± 0.0" in line and "within 2 SE" in line  # the same policy: no difference
    assert not any(c[0] in text for c in held_out.CANDIDATES)
