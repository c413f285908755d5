"""mrcov: multi-robot coverage and mine clearance as a PettingZoo environment."""

from mrcov_env.core import WorldView
from mrcov_env.mrcov_v0 import env, parallel_env, raw_env
from mrcov_env.scenario import SCENARIOS, Scenario, get_scenario

__all__ = ["SCENARIOS", "Scenario", "WorldView", "env", "get_scenario", "parallel_env", "raw_env"]
