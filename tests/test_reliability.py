"""Reliability under bad input and load: cross-process determinism, property-based fuzzing of
scenarios and actions, and the centralised Gymnasium env in SB3's ``SubprocVecEnv`` workers.

The long versions live in ``benchmarks/``: ``bench_subproc.py`` (8 workers, 100k steps) and
``soak.py`` (a million steps with renders, memory growth). Run this file as a script with
``--digest`` to print the determinism digest (the subprocess half of the determinism test).
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

import mrcov_env
from mrcov_env.scenario import (
    KINEMATICS,
    MINE_LAYOUTS,
    REWARD_MODES,
    SENSORS,
    VIG_MODES,
)
from mrcov_env.wrappers.centralised import CentralisedCoverageEnv, env_factory

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(width=40, height=40, n_mines=5, max_steps=20, obs_local_size=16, obs_global_size=8)

# ---------------------------------------------------------------------- cross-process determinism

DIGEST_CASES = [
    dict(
        n_robots=3,
        width=64,
        height=48,
        start_positions="random",
        start_jitter=2.0,
        n_mines=30,
        mine_layout="clustered",
        sensor="sector",
        reward_mode="individual",
        obstacles=((20.0, 20.0, 5.0), (50.0, 30.0, 4.0)),
        collision_distance=6.0,
        max_steps=40,
        obs_local_size=16,
        obs_global_size=16,
    ),
    dict(n_robots=2, kinematics="holonomic", **TINY),
    dict(n_robots=2, speed_control=True, goal_coverage=0.3, **TINY),
]


def rollout_digest() -> str:
    """sha256 of everything seeded rollouts produce: observations (bytes), rewards (repr), flags,
    infos and a rendered frame, for the ParallelEnv on a few scenarios and the Gymnasium env."""
    h = hashlib.sha256()
    for kw in DIGEST_CASES:
        env = mrcov_env.parallel_env("thesis-multi5", render_mode="rgb_array", **kw)
        rng = np.random.default_rng(1234)
        for episode in range(2):
            # The second episode continues the generator: reset() without a seed is covered too.
            obs, infos = env.reset(seed=7) if episode == 0 else env.reset()
            _feed(h, obs, infos)
            for _ in range(60):
                if not env.agents:
                    break
                acts = {
                    a: rng.uniform(-1.2, 1.2, env.action_space(a).shape).astype(np.float32)
                    for a in env.agents
                }
                obs, rew, term, trunc, infos = env.step(acts)
                _feed(h, obs, infos)
                h.update(repr(sorted(rew.items())).encode())
                h.update(repr((sorted(term.items()), sorted(trunc.items()))).encode())
        h.update(env.render().tobytes())
        h.update(env.state().tobytes())
        env.close()
    genv = CentralisedCoverageEnv(n_robots=3, **TINY)
    genv.action_space.seed(5)
    obs, info = genv.reset(seed=3)
    for _ in range(30):
        obs, r, term, trunc, info = genv.step(genv.action_space.sample())
        h.update(b"".join(obs[k].tobytes() for k in sorted(obs)))
        h.update(repr((r, term, trunc, sorted(info.items()))).encode())
        if term or trunc:
            obs, info = genv.reset()
    return h.hexdigest()


def _feed(h, obs: dict, infos: dict) -> None:
    for agent in sorted(obs):
        for key in sorted(obs[agent]):
            h.update(agent.encode() + key.encode() + obs[agent][key].tobytes())
    h.update(repr(sorted((a, sorted(i.items())) for a, i in infos.items())).encode())


def test_rollout_identical_across_processes_and_hash_seeds():
    procs = []
    for hash_seed in ("0", "12345"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--digest"]
        procs.append(
            subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        )
    here = rollout_digest()  # while the subprocesses run
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()[-2000:]
        outs.append(out.decode().strip().splitlines()[-1])
    assert outs[0] == outs[1] == here
    assert rollout_digest() == here  # and again in this process: no hidden global state


# ---------------------------------------------------------------------- scenario fuzzing

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FUZZ_EXAMPLES = int(os.environ.get("MRCOV_FUZZ_EXAMPLES", "80"))
FUZZ = settings(
    max_examples=FUZZ_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

_OBJ = object()
# Wrong types, non-finite, signs and extremes. Valid map and crop sizes stay small so that a
# rollout takes milliseconds (Scenario bounds them: test_bad_scenarios_rejected).
BAD = st.sampled_from(
    [None, "", "abc", b"x", [], {}, (), _OBJ, True, False, 1j, [1, 2], (1.0, 2.0, 3.0)]
    + [math.nan, math.inf, -math.inf, -1, 0, -1e300, 1e300, 1e-300, 5e-324, 10**30, -(10**30)]
    + [0.5, -0.5, np.float32(2.0), np.int64(3), np.nan]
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


# ---------------------------------------------------------------------- action fuzzing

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


# ---------------------------------------------------------------------- SB3 SubprocVecEnv

VEC_KW = dict(n_robots=2, **{**TINY, "max_steps": 15})


def test_env_factory_pickles_and_env_pickles_mid_episode():
    factory = env_factory("thesis-multi5", **VEC_KW)
    clone = pickle.loads(pickle.dumps(factory))
    env = clone()
    env.reset(seed=1)
    env.step(env.action_space.sample())
    copy_ = pickle.loads(pickle.dumps(env))
    a = np.full(env.action_space.shape, 0.3, np.float32)
    o1, r1, *_ = env.step(a)
    o2, r2, *_ = copy_.step(a)
    assert r1 == r2 and all(np.array_equal(o1[k], o2[k]) for k in o1)


def test_stock_sb3_subproc_vec_env_forkserver():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([env_factory(**VEC_KW) for _ in range(2)], start_method="forkserver")
    try:
        venv.seed(3)
        venv.reset()
        finals = []
        for _ in range(20):
            obs, rew, dones, infos = venv.step(np.zeros((2, *venv.action_space.shape)))
            finals += [i["terminal_observation"] for i, d in zip(infos, dones, strict=True) if d]
        assert obs["state"].shape == (2, 14) and len(finals) == 2  # both ended at step 15
        assert all(venv.observation_space.contains(o) for o in finals)
    finally:
        t = time.monotonic()
        venv.close()
        venv.close()
        assert time.monotonic() - t < 5.0


if __name__ == "__main__" and "--digest" in sys.argv:
    print(rollout_digest())
