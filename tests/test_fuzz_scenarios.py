"""Property-based fuzzing of Scenario construction: every keyword combination is either refused
at construction with a clear error or runs a short rollout cleanly, observations in their spaces."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fuzzing import BAD, FUZZ, FUZZ_EXAMPLES
from hypothesis import event, given, settings
from hypothesis import strategies as st

import mrcov_env
from mrcov_env.scenario import (
    KINEMATICS,
    MINE_LAYOUTS,
    REWARD_MODES,
    SENSORS,
    VIG_MODES,
)

REAL = st.floats(-2.0, 60.0) | st.sampled_from([0.0, math.nan, math.inf, -math.inf])
POINT = st.tuples(REAL, REAL)


def _pos(lo: float, hi: float):
    return st.floats(lo, hi, exclude_min=lo == 0.0)


# Valid values (edges included), small enough for a fast rollout: (valid, near-miss) per field.
VALID = {
    "width": (st.integers(1, 48), st.integers(-2, 0) | st.just(40.0)),
    "height": (st.integers(1, 48), st.integers(-2, 0)),
    "n_robots": (st.integers(1, 5), st.just(0)),
    "start_positions": (
        st.sampled_from(("line", "spread", "random")),
        st.sampled_from(("grid", "diagonal", "LINE", "")) | st.lists(POINT, max_size=6),
    ),
    "start_headings": (st.floats(-10.0, 10.0), REAL | st.lists(REAL, max_size=6)),
    "start_jitter": (st.floats(0.0, 10.0), st.floats(-1.0, -1e-9)),
    "n_mines": (st.integers(0, 40), st.just(-1)),
    "mine_layout": (st.sampled_from(MINE_LAYOUTS), st.just("gaussian")),
    "mine_clusters": (st.integers(1, 6), st.integers(-1, 0)),
    "mine_cluster_sigma": (_pos(0.0, 30.0), st.floats(-1.0, 0.0)),
    "vision_radius": (_pos(0.0, 30.0), st.floats(-1.0, 0.0)),
    "sensor": (st.sampled_from(SENSORS), st.just("lidar")),
    "sensor_half_angle": (_pos(0.0, math.pi), st.floats(3.2, 7.0)),
    "sector_coverage_threshold": (_pos(0.0, 1.0), st.floats(1.01, 2.0)),
    "speed": (_pos(0.0, 10.0), st.floats(-1.0, 0.0)),
    "max_turn_rate": (_pos(0.0, math.pi), st.floats(3.2, 7.0)),
    "kinematics": (st.sampled_from(KINEMATICS), st.just("ackermann")),
    "speed_control": (st.booleans(), st.just(1)),
    "discrete_turns": (st.sampled_from([0, 2, 5]), st.just(1)),
    "collision_distance": (st.floats(0.0, 30.0), st.floats(-1.0, -1e-9)),
    "obstacles": (
        st.lists(st.tuples(st.floats(0, 40), st.floats(0, 40), _pos(0.0, 6.0)), max_size=3),
        st.lists(st.tuples(REAL, REAL, st.floats(-2.0, 80.0)), min_size=1, max_size=4),
    ),
    "gain_mu": (st.none() | st.tuples(st.floats(-50, 50), st.floats(-50, 50)), POINT),
    "gain_sigma": (_pos(0.0, 200.0), st.floats(-1.0, 0.0)),
    "vig_radius": (_pos(0.0, 40.0), st.floats(-1.0, 0.0)),
    "vig_max_amplitude": (_pos(0.0, 3.0), st.floats(-1.0, 0.0)),
    "vig_mode": (st.sampled_from(VIG_MODES), st.just("none")),
    "reward_explore": (st.floats(-10.0, 10.0), st.just(math.nan)),
    "reward_mine": (st.floats(-10.0, 10.0), st.just(math.inf)),
    "penalty_collision": (st.floats(-10.0, 10.0), st.just("0.5")),
    "penalty_obstacle": (st.floats(-10.0, 10.0), st.none()),
    "penalty_time": (st.floats(-10.0, 10.0), st.just([0.01])),
    "reward_mode": (st.sampled_from(REWARD_MODES), st.just("shared")),
    "goal_coverage": (_pos(0.0, 1.0), st.floats(1.01, 2.0)),
    "goal_all_mines": (st.booleans(), st.just("yes")),
    "max_steps": (st.integers(1, 30), st.integers(-1, 0)),
    "max_cycles": (st.integers(1, 30), st.integers(-1, 0)),
    "obs_local_size": (st.sampled_from([8, 10, 16, 24]), st.sampled_from([4, 6, 9, 17])),
    "obs_global_size": (st.integers(4, 24), st.integers(1, 3)),
}
UNKNOWN = ("widht", "seed", "n_robot", "render_mode")
SMALL = dict(width=32, height=32, n_mines=5, max_steps=10, obs_local_size=16, obs_global_size=8)


@st.composite
def scenario_kwargs(draw):
    """Half the draws use only valid values (they must run, or fail a cross-field check such as
    starts inside obstacles); the other half mix in near misses, wrong types, extremes and unknown
    keywords (they must be refused with ValueError/TypeError, or run)."""
    names = draw(st.lists(st.sampled_from(sorted(VALID)), max_size=6, unique=True))
    if draw(st.booleans()):
        return {**SMALL, **{n: draw(VALID[n][0]) for n in names}}
    kw = {**SMALL}
    for n in names:
        valid, near = VALID[n]
        kw[n] = draw(st.one_of(valid, near, BAD))
    if draw(st.integers(0, 9)) == 0:
        kw[draw(st.sampled_from(UNKNOWN))] = draw(BAD)
    return kw


def _assert_in_space(env, obs):
    for agent, o in obs.items():
        space = env.observation_space(agent)
        assert space.contains(o), (agent, {k: (v.dtype, v.shape) for k, v in o.items()})


def rollout_or_reject(kw: dict, scenario="thesis-multi5", steps: int = 10) -> str:
    """'rejected' when construction raises ValueError/TypeError, else 'ran' after a short rollout in
    which every observation, state and reward was checked. Anything else propagates."""
    try:
        env = mrcov_env.parallel_env(scenario, **kw)
    except (ValueError, TypeError) as e:
        assert str(e), "an error must say what is wrong"
        return "rejected"
    obs, infos = env.reset(seed=0)
    _assert_in_space(env, obs)
    rng = np.random.default_rng(0)
    k = env.scenario.discrete_turns
    for _ in range(steps):
        if not env.agents:
            break
        shape = env.action_space(env.agents[0]).shape
        acts = {
            a: int(rng.integers(k)) if k else rng.uniform(-1.5, 1.5, shape).astype(np.float32)
            for a in env.agents
        }
        obs, rew, term, trunc, infos = env.step(acts)
        _assert_in_space(env, obs)
        assert all(math.isfinite(r) for r in rew.values()), rew
        assert env.state_space.contains(env.state())
    assert np.isfinite(env.world.gain).all(), "NaN or inf in the information gain"
    return "ran"


@FUZZ
@given(kw=scenario_kwargs())
def test_fuzz_scenarios_rejected_at_construction_or_run_cleanly(kw):
    event(rollout_or_reject(kw))


@settings(FUZZ, max_examples=min(FUZZ_EXAMPLES, 30))
@given(name=st.sampled_from(sorted(mrcov_env.SCENARIOS)) | BAD | st.text(max_size=8))
def test_fuzz_scenario_names(name):
    if rollout_or_reject(SMALL, scenario=name, steps=3) == "rejected":
        assert not (isinstance(name, str) and name in mrcov_env.SCENARIOS) or name in (
            "large-10",  # its 10-robot grid does not fit SMALL's 32 x 32 map
            "office-5",  # a map preset's width and height follow its map file, not SMALL's
            "field-5",
            "cave-5",
        )


@pytest.mark.parametrize(
    "kw",
    [
        dict(obstacles=((16.0, 16.0, 3.0),), start_positions=((16.0, 16.0), (2.0, 2.0))),
        dict(obstacles=((16.0, 16.0, 40.0),)),  # covers every cell
        dict(start_positions=((-1.0, 5.0), (5.0, 5.0))),
        dict(start_positions=((math.nan, 5.0), (5.0, 5.0))),
        dict(start_positions=((1.0, 1.0),)),  # one point for two robots
        dict(start_positions=((1.0, 1.0, 1.0), (2.0, 2.0, 2.0))),
        dict(start_positions="grid", width=8, height=8),  # ±10 m square off an 8 m map
        dict(n_mines=32 * 32 + 1),
        dict(discrete_turns=3, kinematics="holonomic"),
        dict(start_headings=(0.0, 1.0, 2.0)),
        dict(widht=3),
        # Found by the fuzzers, before Scenario bounded sizes and lengths:
        dict(gain_sigma=1e300),  # gain_sigma**2 overflowed (OverflowError)
        dict(vig_radius=1e-300),  # r * r underflowed: ZeroDivisionError in a step
        dict(width=33, height=33, gain_sigma=1e-300),  # 0 / 0: NaN gain at the map centre
        dict(mine_layout="clustered", mine_clusters=10**30),  # numpy failed at reset()
        dict(mine_layout="clustered", mine_clusters=10**9),  # 16 GB of cluster centres
        dict(width=10**6, height=10**6),  # MemoryError (or, merely large, the OOM killer)
        dict(obs_local_size=10**8),
        dict(obs_global_size=10**9),
        dict(n_robots=10**7),
        dict(reward_explore=1.7e308),  # the per-step reward would overflow to inf
        dict(penalty_time=-1.7e308),
        dict(sensor_half_angle=5e-324),  # the sector quality divides by it
    ],
    ids=repr,
)
def test_bad_scenarios_rejected(kw):
    assert rollout_or_reject({**SMALL, "n_robots": 2, **kw}) == "rejected"
