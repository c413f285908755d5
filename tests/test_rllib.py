"""RLlib (the `rllib` extra): examples/rllib_ppo.py and ``agents.integrations.rllib``, multi-agent
PPO with one shared policy.

The training tests are slow (each starts a local Ray instance, ~20-40 s on 2 cores):
``pytest -m slow tests/test_rllib.py``. Everything that needs Ray is skipped where it is not
installed; CI runs the whole file, slow tests included, in its second venv (.ci/run), since the
extra pins another gymnasium than ``all``.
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


# ---------------------------------------------------------------------------------------------
# agents.integrations.rllib: the env registered and a shared-policy PPOConfig in one call

HELPER_SMALL = dict(
    n_robots=3, width=60, height=60, n_mines=20, max_steps=50, obs_local_size=16, obs_global_size=8
)


def test_helper_config_maps_every_robot_to_one_policy():
    pytest.importorskip("ray.rllib")
    from ray.tune.registry import ENV_CREATOR, _global_registry

    from agents.integrations import rllib

    config = rllib.ppo_config("thesis-multi5", seed=3, **HELPER_SMALL)
    assert config.is_multi_agent and set(config.policies) == {rllib.POLICY_ID}
    assert {config.policy_mapping_fn(f"robot_{i}", None) for i in range(3)} == {rllib.POLICY_ID}
    assert config.env == rllib.ENV_NAME and config.seed == 3
    assert config.env_config["overrides"]["obs_mode"] == "flat"  # RLlib's default encoder's Box
    assert _global_registry.contains(ENV_CREATOR, rllib.ENV_NAME)
    env = rllib.env_creator(config.env_config)
    assert set(env.get_agent_ids()) == {"robot_0", "robot_1", "robot_2"}
    with pytest.raises(TypeError, match="n_robot"):  # before any worker starts
        rllib.ppo_config("thesis-multi5", n_robotz=3)


@pytest.mark.slow
def test_helper_config_trains_and_logs_the_env_metrics():
    pytest.importorskip("ray.rllib")
    import ray
    import torch

    from agents.integrations import rllib

    torch.set_num_threads(1)
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        config = rllib.ppo_config("thesis-multi5", seed=0, **HELPER_SMALL)
        algo = config.training(train_batch_size=300, minibatch_size=150, num_epochs=2).build_algo()
        runners = algo.train()["env_runners"]
        algo.stop()
    finally:
        ray.shutdown()
    assert runners["num_episodes"] >= 1
    assert 0.0 < runners["team_coverage"] <= 1.0
    assert runners["distance"] > 0.0 and runners["mines_found"] >= 0.0
    assert math.isfinite(runners["episode_return_mean"])
