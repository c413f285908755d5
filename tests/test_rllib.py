"""examples/rllib_ppo.py: multi-agent PPO with one shared policy on RLlib (the `rllib` extra).

Slow (starts a local Ray instance, ~20-40 s on 2 cores): ``pytest -m slow tests/test_rllib.py``.
Skipped where Ray RLlib is not installed (``pip install -e ".[rllib]"``).
"""

import importlib.util
import math
import pathlib
import sys

import pytest

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo.py"


def _load_example():
    name = "mrcov_example_rllib_ppo"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # so Ray can pickle its functions by value
    spec.loader.exec_module(module)
    return module


def test_help_needs_no_ray(capsys):
    """--help documents every option and works without Ray installed."""
    example = _load_example()
    with pytest.raises(SystemExit) as exc:
        example.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for flag in (
        "--scenario",
        "--set",
        "--small",
        "--iterations",
        "--num-env-runners",
        "--address",
        "--out",
    ):
        assert flag in out


def test_bad_override_fails_before_ray_starts(capsys):
    example = _load_example()
    with pytest.raises(SystemExit) as exc:
        example.main(["--small", "--set", "n_robotz=3"])
    assert exc.value.code == 2
    assert "n_robot" in capsys.readouterr().err


@pytest.mark.slow
def test_shared_policy_ppo_trains_and_checkpoints(tmp_path):
    pytest.importorskip("ray.rllib")
    import numpy as np
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    import mrcov_env

    example = _load_example()
    out = tmp_path / "ckpt"
    result = example.main(
        ["--small", "--iterations", "2", "--num-cpus", "2", "--seed", "1", "--out", str(out)]
    )

    rows = result["rows"]
    assert [r["iteration"] for r in rows] == [1, 2]
    batch = example.SMALL_TRAINING["train_batch_size"]
    assert rows[0]["env_steps"] >= batch
    assert rows[1]["env_steps"] >= rows[0]["env_steps"] + batch
    assert rows[1]["episodes"] >= 1
    assert math.isfinite(rows[1]["episode_return_mean"])
    assert 0.0 < rows[1]["team_coverage"] <= 1.0  # logged from the env's infos by the callback
    assert rows[1]["mines_found"] >= 0.0

    # The checkpoint holds one module, "shared", that every robot uses; it loads without Ray.
    ckpt = pathlib.Path(result["checkpoint"])
    assert ckpt == out.resolve() and (ckpt / "rllib_checkpoint.json").is_file()
    modules = ckpt / "learner_group" / "learner" / "rl_module"
    assert sorted(p.name for p in modules.iterdir() if p.is_dir()) == ["shared"]
    module = RLModule.from_checkpoint(modules / "shared")

    env = mrcov_env.parallel_env("thesis-multi5", **example.SMALL_OVERRIDES)
    obs, _ = env.reset(seed=0)
    batch_obs = {
        k: torch.from_numpy(np.stack([obs[a][k] for a in env.agents])) for k in obs["robot_0"]
    }
    with torch.no_grad():
        out_ = module.forward_inference({Columns.OBS: batch_obs})
    dist_inputs = out_[Columns.ACTION_DIST_INPUTS]
    n_actions = env.action_space("robot_0").shape[0]
    assert dist_inputs.shape == (len(env.agents), 2 * n_actions)  # Gaussian mean and log-std
    assert torch.isfinite(dist_inputs).all()
