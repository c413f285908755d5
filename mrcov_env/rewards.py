"""Rewards from a step record: newly explored area and mines found, minus penalties.

``individual``: each robot is paid for the cells it explored first and the mines it found, and pays
for its own collisions, obstacle stops and time. ``team``: every robot gets the mean of those, so the
reward scale does not grow with the number of robots.
"""

import numpy as np

from mrcov_env.core import StepRecord
from mrcov_env.scenario import Scenario


def step_rewards(scenario: Scenario, record: StepRecord) -> np.ndarray:
    """(N,) float64 rewards for one step."""
    s = scenario
    r = (
        s.reward_explore * record.new_cells
        + s.reward_mine * record.mines_found
        - s.penalty_collision * record.collisions
        - s.penalty_obstacle * record.blocked
        - s.penalty_time
    )
    if s.reward_mode == "team":
        r = np.full(len(r), r.mean())
    return r
