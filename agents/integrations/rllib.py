"""RLlib (Ray, the ``rllib`` extra): the parallel env registered and a shared-policy PPO config in
one call, on RLlib's new API stack.

    from agents.integrations.rllib import ppo_config
    algo = ppo_config("thesis-multi5", n_robots=3).training(train_batch_size=4000).build_algo()
    print(algo.train()["env_runners"]["team_coverage"])

Why a helper: the env is multi-agent, so a plain ``PPOConfig().environment(...)`` fails on its
``Dict`` of per-robot spaces (RLlib builds one module for one agent space unless
``.multi_agent(...)`` maps the robots to policies); here every robot maps to one policy,
``"shared"`` (parameter sharing). The observation defaults to ``obs_mode="flat"``, the 1-D ``Box``
that RLlib's default encoder takes; ``examples/rllib_ppo.py`` trains a CNN on the dict observation.
"""

from __future__ import annotations

import math
from typing import Any

from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

import mrcov_env

__all__ = [
    "ENV_NAME",
    "POLICY_ID",
    "MrcovCallback",
    "env_creator",
    "policy_mapping_fn",
    "ppo_config",
]

ENV_NAME = "mrcov"
POLICY_ID = "shared"


def env_creator(env_config: dict) -> ParallelPettingZooEnv:
    """RLlib's env factory: ``{"scenario": name, "overrides": {...}}`` -> its MultiAgentEnv."""
    cfg = dict(env_config)
    env = mrcov_env.parallel_env(cfg.get("scenario", "thesis-multi5"), **cfg.get("overrides", {}))
    return ParallelPettingZooEnv(env)


def policy_mapping_fn(agent_id, episode=None, **kwargs) -> str:
    """Every robot acts with (and trains) the same policy."""
    return POLICY_ID


class MrcovCallback(RLlibCallback):
    """Logs the env's metrics at each episode's end, from its infos: ``team_coverage``,
    ``mines_found``, ``distance`` and ``collisions`` (summed over the robots), smoothed over the
    same window of episodes as RLlib's ``episode_return_mean``."""

    def on_episode_end(self, *, episode, env_runner=None, metrics_logger=None, **kwargs):
        infos = [v for v in episode.get_infos(-1).values() if isinstance(v, dict) and v]
        if metrics_logger is None or not infos or "coverage" not in infos[0]:
            return
        window = 100
        if env_runner is not None:  # RLlib splits its window across the env runners
            cfg = env_runner.config
            window = max(
                1, math.ceil(cfg.metrics_num_episodes_for_smoothing / (cfg.num_env_runners or 1))
            )
        values = {
            "team_coverage": infos[0]["coverage"],
            "mines_found": infos[0]["mines_found"],
            "distance": sum(i["distance"] for i in infos),
            "collisions": sum(i["collisions"] for i in infos),
        }
        for key, value in values.items():
            metrics_logger.log_value(key, float(value), reduce="mean", window=window)


def ppo_config(
    scenario: str = "thesis-multi5", *, seed: int | None = None, **overrides: Any
) -> PPOConfig:
    """Register the env (as :data:`ENV_NAME`) and return RLlib's ``PPOConfig`` for it: one policy,
    ``"shared"``, for every robot, RLlib's default module and PPO settings, :class:`MrcovCallback`.

    ``overrides``: Scenario fields, as for ``mrcov_env.parallel_env`` (``obs_mode`` defaults to
    ``"flat"``); chain RLlib's own methods (``.training``, ``.env_runners``, ...) onto the result.
    """
    overrides.setdefault("obs_mode", "flat")
    mrcov_env.parallel_env(scenario, **overrides).close()  # a bad name fails here, not in a worker
    register_env(ENV_NAME, env_creator)
    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": scenario, "overrides": overrides})
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=policy_mapping_fn)
        .callbacks(MrcovCallback)
    )
    return config if seed is None else config.debugging(seed=seed)
