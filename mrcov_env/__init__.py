"""mrcov: multi-robot coverage and mine clearance as a PettingZoo environment.

``mrcov_env.parallel_env("thesis-multi5")`` is the ParallelEnv, ``mrcov_env.env(...)`` the AEC one,
``mrcov_env.batched_env("thesis-multi5", n_envs=K)`` K worlds stepped as one (:mod:`mrcov_env.batched`);
importing the package also registers ``mrcov/mrcov-v0`` in PettingZoo's registry and
``mrcov/Coverage-v0`` (the centralised single-agent view, :mod:`mrcov_env.wrappers`) in Gymnasium's.
"""

from mrcov_env.batched import BatchedEnv, batched_env
from mrcov_env.core import WorldView
from mrcov_env.mrcov_v0 import env, parallel_env, raw_env
from mrcov_env.presets import SCENARIOS, get_scenario
from mrcov_env.registration import ENV_ID, register_pettingzoo
from mrcov_env.scenario import Scenario
from mrcov_env.wrappers import CentralisedCoverageEnv  # importing it registers mrcov/Coverage-v0

register_pettingzoo()

__all__ = [
    "BatchedEnv",
    "CentralisedCoverageEnv",
    "ENV_ID",
    "SCENARIOS",
    "Scenario",
    "WorldView",
    "batched_env",
    "env",
    "get_scenario",
    "parallel_env",
    "raw_env",
]
