"""train.py end to end on a tiny map: BC, PPO, the learning curve and the final table."""

import csv
import json

import pytest

import train

TINY = ["width=40", "height=40", "n_robots=2", "n_mines=5", "obs_local_size=16",
        "obs_global_size=8", "max_steps=30"]  # fmt: skip


def test_train_end_to_end(tmp_path):
    out = tmp_path / "run"
    argv = ["--set", *TINY, "--total-timesteps", "256", "--n-envs", "1", "--bc-episodes", "1",
            "--bc-epochs", "1", "--eval-episodes", "2", "--curve-episodes", "1", "--eval-every",
            "256", "--baselines", "random", "lawnmower", "--out", str(out), "--no-progress"]  # fmt: skip
    assert train.main(argv) == 0
    for name in ("model.zip", "results.md", "results.csv", "learning_curve.csv",
                 "learning_curve.png", "report.json"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    with open(out / "results.csv") as f:
        policies = [row["policy"] for row in csv.DictReader(f)]
    assert policies == ["learned (PPO)", "random", "lawnmower"]
    report = json.loads((out / "report.json").read_text())
    assert report["bc"]["samples"] > 0 and report["throughput"]["samples_per_s"] > 0
    assert 0.0 < report["throughput"]["env_share"] < 1.0
    curve = (out / "learning_curve.csv").read_text().splitlines()
    assert curve[0].startswith("timesteps") and len(curve) >= 3  # start, during, end


def test_bad_options_exit_with_a_message(capsys):
    with pytest.raises(SystemExit) as exc:
        train.main(["--set", "n_robot=3"])
    assert exc.value.code == 2
    assert "n_robots" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.main(["--bc-from", "no-such-controller"])
    assert "discoverage" in capsys.readouterr().err
