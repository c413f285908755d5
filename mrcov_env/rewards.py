"""Rewards from a step of the engine (``core.batch.BatchRecord``): newly explored area and mines found, minus penalties.

``individual``: each robot is paid for the cells it explored first and the mines it found, and pays
for its own collisions, obstacle stops and time. ``team``: every robot gets the mean of those, so the
reward scale does not grow with the number of robots.
"""

from numba import njit

from mrcov_env.scenario import Scenario


def reward_weights(scenario: Scenario) -> tuple:
    """The arguments of :func:`fill_rewards` that come from the scenario."""
    s = scenario
    return (
        float(s.reward_explore),
        float(s.reward_mine),
        float(s.penalty_collision),
        float(s.penalty_obstacle),
        float(s.penalty_time),
        s.reward_mode == "team",
    )


@njit(cache=True, nogil=True)
def fill_rewards(explore, mine, collision, obstacle, time, team, new, found, coll, blocked, out):
    """One world's rewards into ``out`` (N,) (the team mean is a plain sum, in robot order)."""
    n = out.shape[0]
    total = 0.0
    for i in range(n):
        out[i] = explore * new[i] + mine * found[i] - collision * coll[i] - obstacle * blocked[i]
        out[i] -= time
        total += out[i]
    if team:
        out[:] = total / n


@njit(cache=True, nogil=True)
def fill_batch_rewards(
    explore, mine, collision, obstacle, time, team, new, found, coll, blocked, out
):
    """:func:`fill_rewards` for each world of a batch: (K, N) arrays."""
    for k in range(out.shape[0]):
        fill_rewards(
            explore, mine, collision, obstacle, time, team, new[k], found[k], coll[k], blocked[k],
            out[k],
        )  # fmt: skip
