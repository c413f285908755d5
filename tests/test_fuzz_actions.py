"""Property-based fuzzing of actions, per robot and joint: each is refused with a clear error that
changes nothing, or means exactly its clipped value."""

from __future__ import annotations

import copy
import math

import numpy as np
from fuzzing import BAD, FUZZ
from gymnasium import spaces
from hypothesis import event, given
from hypothesis import strategies as st

import mrcov_env
from mrcov_env.wrappers.centralised import CentralisedCoverageEnv

TINY = dict(width=40, height=40, n_mines=5, max_steps=20, obs_local_size=16, obs_global_size=8)

ACTION_CASES = {
    "unicycle": dict(n_robots=3),
    "speed_control": dict(n_robots=2, speed_control=True),
    "holonomic": dict(n_robots=2, kinematics="holonomic"),
    "discrete": dict(n_robots=2, discrete_turns=5),
}
_ENVS: dict = {}


def _env(kind, warm_up: int = 0):
    """The cached env of this kind, reset and stepped ``warm_up`` times (so every example starts
    from a state that depends on the example only)."""
    if kind not in _ENVS:
        _ENVS[kind] = mrcov_env.parallel_env("thesis-multi5", **{**TINY, **ACTION_CASES[kind]})
    env = _ENVS[kind]
    env.reset(seed=0)
    for _ in range(warm_up):
        env.step({a: env.action_space(a).sample() * 0 + 1 for a in env.agents})
    return env


def _snapshot(world) -> tuple:
    return (
        world.positions,
        world.headings,
        world.explored,
        world.mines_found,
        world.distance,
        world.step_count,
    )


def _same(a: tuple, b: tuple) -> bool:
    return all(
        np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
        for x, y in zip(a, b, strict=True)
    )


def _cast(a: np.ndarray, dtype) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):  # NaN / 1e300 into ints: any value
        return a.astype(dtype, casting="unsafe")


FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
ACTION_VALUE = st.one_of(
    BAD,
    st.integers(-10, 10),
    FLOATS,
    st.lists(FLOATS | st.integers(-3, 3), max_size=4),
    st.lists(st.lists(FLOATS, max_size=3), max_size=3),
    st.builds(
        lambda shape, dtype, fill: _cast(np.full(shape, fill), dtype),
        st.sampled_from([(), (1,), (2,), (3,), (1, 1), (0,), (2, 1)]),
        st.sampled_from(
            [np.float32, np.float64, np.int64, np.int8, np.uint8, bool, complex, object]
        ),
        st.sampled_from([0.0, 0.5, -1.0, 1.0, 2.0, 1e300, -1e300, math.nan, math.inf, 3.0]),
    ),
    st.sampled_from(["0.5", np.array(["a"]), {"x": 1}]),
)


def valid_actions(space):
    """Actions the env must accept: right shape, finite (far outside [-1, 1] included)."""
    if hasattr(space, "n"):
        k = int(space.n)
        ints = st.integers(0, k - 1)
        return ints | ints.map(np.int64) | ints.map(lambda i: np.array(i, np.int8))
    d = space.shape[0]
    small = st.lists(st.floats(-3.0, 3.0, width=32), min_size=d, max_size=d)
    wide = st.lists(st.floats(-1e300, 1e300), min_size=d, max_size=d)
    ints = st.lists(st.integers(-5, 5), min_size=d, max_size=d)
    return st.one_of(
        small.map(lambda v: np.array(v, np.float32)),
        wide.map(lambda v: np.array(v, np.float64)),
        ints.map(np.array),
        small.map(tuple),
        ints,
    )


@st.composite
def action_dicts(draw, agents, space):
    """A dict (usually) of actions, sometimes missing robots or naming unknown ones."""
    shape = draw(st.sampled_from(["valid", "valid", "all", "missing", "unknown", "not_a_dict"]))
    if shape == "valid":
        return {a: draw(valid_actions(space)) for a in agents}
    if shape == "not_a_dict":
        return draw(BAD | st.lists(ACTION_VALUE, max_size=3))
    if shape == "empty":
        return {}
    keys = list(agents)
    if shape == "missing":
        keys = keys[: draw(st.integers(0, len(keys) - 1))]
    if shape == "unknown":
        keys = keys + [draw(st.sampled_from(["robot_99", "robot_-1", "", 0, None, "ROBOT_0"]))]
    return {k: draw(valid_actions(space) | ACTION_VALUE) for k in keys}


def _clipped(kind, actions: dict) -> dict:
    """What an accepted action must mean: finite values clipped to [-1, 1]."""
    if kind == "discrete":
        return {a: int(v) for a, v in actions.items()}
    return {a: np.clip(np.asarray(v, np.float64), -1.0, 1.0) for a, v in actions.items()}


@FUZZ
@given(data=st.data(), kind=st.sampled_from(sorted(ACTION_CASES)))
def test_fuzz_actions_rejected_cleanly_or_mean_the_clipped_action(data, kind):
    env = _env(kind, warm_up=data.draw(st.integers(0, 3)))
    actions = data.draw(action_dicts(env.agents, env.action_space(env.agents[0])))
    before = _snapshot(env.unwrapped.world)
    twin = copy.deepcopy(env)
    try:
        env.step(actions)
    except (ValueError, TypeError, KeyError) as e:
        event(f"rejected: {type(e).__name__}")
        assert str(e)
        assert _same(before, _snapshot(env.unwrapped.world)), "a rejected step changed the world"
        return
    event("accepted")
    twin.step(_clipped(kind, actions))
    assert _same(_snapshot(twin.world), _snapshot(env.world))


@FUZZ
@given(
    action=valid_actions(spaces.Box(-1, 1, (3,)))
    | ACTION_VALUE
    | st.builds(lambda v: np.full(3, v), FLOATS)
)
def test_fuzz_joint_actions_of_the_gymnasium_env(action):
    env = _gym_env()
    env.reset(seed=0)
    before = _snapshot(env.world)
    twin = copy.deepcopy(env)
    try:
        out = env.step(action)
    except (ValueError, TypeError) as e:
        event(f"rejected: {type(e).__name__}")
        assert str(e)
        assert _same(before, _snapshot(env.world))
        return
    event("accepted")
    assert env.observation_space.contains(out[0])
    twin.step(np.clip(np.asarray(action, np.float64), -1.0, 1.0))
    assert _same(_snapshot(twin.world), _snapshot(env.world))


_GYM: list = []


def _gym_env() -> CentralisedCoverageEnv:
    if not _GYM:
        _GYM.append(CentralisedCoverageEnv(n_robots=3, **TINY))
    return _GYM[0]


def test_huge_finite_actions_are_clipped_not_overflowed():
    env = _env("holonomic", warm_up=2)
    twin = copy.deepcopy(env)
    env.step({a: np.array([1e300, -1e300, 1e300]) for a in env.agents})
    twin.step({a: np.array([1.0, -1.0, 1.0]) for a in twin.agents})
    assert np.array_equal(env.world.positions, twin.world.positions)
    assert np.isfinite(env.world.positions).all()
