"""DisCoverage through the env reproduces the independent prototype's trajectories move by move
(``tests/data/discoverage-trajectories.json``, docs/controllers.md §8b).

The JSON records, for a single robot at the centre and for five robots on the line x = 130..170,
the robots' positions and headings after every move t (t = 0: the start) and the explored-cell
count after every move, plus summary figures for the whole run.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import mrcov_env
from baselines import make_policy

DATA = Path(__file__).parent / "data" / "discoverage-trajectories.json"
REFERENCE = json.loads(DATA.read_text())
RUNS = {run["name"]: run for run in REFERENCE["runs"]}


def make_env(run):
    """The prototype's setup (its "about" field): v = 4.5, instant turns, no mines, start heading
    0, idle robots stand still (speed_control gives the stop action)."""
    starts = tuple(tuple(p) for p in run["starts"])
    return mrcov_env.parallel_env(
        "thesis-multi5",
        n_robots=len(starts),
        start_positions=starts,
        start_headings=0.0,
        n_mines=0,
        speed=4.5,
        max_turn_rate=np.pi,
        speed_control=True,
        max_steps=3000,
    )


@pytest.mark.parametrize("evaluation", ["fast", "exact"])
@pytest.mark.parametrize("name", sorted(RUNS))
def test_trajectory_matches_move_by_move(name, evaluation):
    run = RUNS[name]
    positions = np.array(run["positions"])
    headings = np.array(run["headings_rad"])
    explored = run["explored_cells"]
    env = make_env(run)
    obs, _ = env.reset(seed=0)
    policy = make_policy("discoverage", evaluation=evaluation)
    policy.reset(env, 0)
    world = env.world
    assert np.allclose(world.positions, positions[0])
    for t in range(1, len(positions)):
        obs, *_ = env.step(policy.act(obs, world))
        assert np.abs(world.positions - positions[t]).max() < 1e-3, t
        dh = np.angle(np.exp(1j * (world.headings - headings[t])))  # -pi and pi are the same
        assert np.abs(dh).max() < 1e-4, t
        assert int(world.explored.sum()) == explored[t - 1], t


@pytest.mark.parametrize("name", sorted(RUNS))
def test_whole_run_summary(name):
    run = RUNS[name]
    env = make_env(run)
    obs, _ = env.reset(seed=0)
    policy = make_policy("discoverage")
    policy.reset(env, 0)
    world = env.world
    t, reached = 0, {}
    while env.agents:
        obs, *_ = env.step(policy.act(obs, world))
        t += 1
        for frac in (0.90, 0.99):
            if frac not in reached and world.coverage >= frac:
                reached[frac] = t
    assert world.coverage == 1.0
    assert t == run["iterations_to_full_coverage"]
    assert reached[0.90] == run["steps_to_90"]
    assert reached[0.99] == run["steps_to_99"]
    assert world.distance.sum() == pytest.approx(run["total_distance_m"], abs=0.05)
