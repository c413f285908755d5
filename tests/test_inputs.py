"""Adversarial inputs: sizes that validate run in bounded time and memory, and every refused input
raises before anything changes, naming the field, robot or file.

Covers the discrete-turn bound, sector mine detection through the cell lookup (bit for bit the
dense robots x mines formula), vectorised clustered placement (bit for bit the original loop),
obstacle / step-limit bounds, action, seed and TOML messages."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from one_world import OneWorld

import mrcov_env
from mrcov_env.actions import ActionCodec
from mrcov_env.core import World
from mrcov_env.core import world as world_module
from mrcov_env.core.geometry import sector_qualities
from mrcov_env.core.mines import place_mines
from mrcov_env.presets import get_scenario
from mrcov_env.scenario import MAX_DISCRETE_TURNS, MAX_STEPS, Scenario
from mrcov_env.wrappers.centralised import CentralisedCoverageEnv

SMALL = dict(width=40, height=40, n_mines=5, max_steps=20, obs_local_size=16, obs_global_size=8)
SMALL_OBS = dict(obs_local_size=8, obs_global_size=4)

# ---------------------------------------------------------------------- discrete turns


@pytest.mark.parametrize("k", [MAX_DISCRETE_TURNS + 1, 10**10, 2**63 - 1])
def test_discrete_turns_above_the_maximum_are_refused(k):
    with pytest.raises(ValueError, match=rf"discrete_turns = {k} .*\[2, {MAX_DISCRETE_TURNS}\]"):
        Scenario(discrete_turns=k)


def test_the_largest_discrete_turns_builds_its_space():
    codec = ActionCodec(Scenario(discrete_turns=MAX_DISCRETE_TURNS))
    assert codec.space.n == MAX_DISCRETE_TURNS and codec.turns[-1] == np.pi


# ---------------------------------------------------------------------- sector mine detection


def _dense_detect(w: World) -> int:
    """The plain formula: every robot x every unfound mine, one draw per unfound mine."""
    s = w.scenario
    idx = np.flatnonzero(w.mine_finder < 0)
    if len(idx) == 0:
        return 0
    d = w.mine_cells[idx][None, :, :] + 0.5 - w.positions[:, None, :]
    ch, sh = np.cos(w.headings)[:, None], np.sin(w.headings)[:, None]
    p = sector_qualities(d[..., 0], d[..., 1], ch, sh, s.vision_radius, s.sensor_half_angle)
    hit = w.rng.random(len(idx)) < 1.0 - np.prod(1.0 - p, axis=0)
    w.mine_finder[idx[hit]] = np.argmax(p[:, hit], axis=0)
    return int(hit.sum())


def _random_sector_world(rng: np.random.Generator) -> Scenario:
    width, height = (int(v) for v in rng.integers(4, 60, size=2))
    return Scenario(
        width=width,
        height=height,
        n_robots=int(rng.integers(1, 25)),
        start_positions="random",
        n_mines=int(rng.integers(0, min(300, width * height // 2))),
        sensor="sector",
        vision_radius=float(rng.choice([0.3, rng.uniform(1.0, 15.0), rng.uniform(20.0, 200.0)])),
        sensor_half_angle=float(rng.uniform(0.01, np.pi)),
        obstacles=((width / 2, height / 2, 1.5),) if rng.random() < 0.3 else (),
        obs_local_size=8,
        obs_global_size=4,
    )


@pytest.mark.parametrize("chunk", [world_module._PAIR_CHUNK, 5])
def test_sector_detection_is_the_dense_formula_bit_for_bit(monkeypatch, chunk):
    """Random worlds, poses (some on the map edge) and already found mines: the same finders, the
    same hits and the same generator state as the plain robots x mines formula."""
    monkeypatch.setattr(world_module, "_PAIR_CHUNK", chunk)
    rng = np.random.default_rng(2024)
    for case in range(150):
        s = _random_sector_world(rng)
        fast, plain = OneWorld(s), OneWorld(s)
        fast.reset(np.random.default_rng(case))
        plain.reset(np.random.default_rng(case))
        for _ in range(3):
            pos = rng.uniform(0.0, 1.0, (s.n_robots, 2)) * (s.width, s.height)
            pos[rng.random(s.n_robots) < 0.2] = 0.0
            heads = rng.uniform(-np.pi, np.pi, s.n_robots)
            found = rng.random(len(fast.mine_finder)) < 0.3
            for w in (fast, plain):
                w.positions[:], w.headings[:] = pos, heads
                w.mine_finder[found & (w.mine_finder < 0)] = 0
            assert fast.detect_mines_sector() == _dense_detect(plain), case
            np.testing.assert_array_equal(fast.mine_finder, plain.mine_finder)
            assert fast.rng.bit_generator.state == plain.rng.bit_generator.state


def test_sector_detection_evaluates_only_mines_in_range(monkeypatch):
    """1000 mines, robots that see a few of them: the qualities are computed for the pairs in
    range, not for robots x mines."""
    sizes = []

    def counting(dx, *args):
        sizes.append(np.size(dx))
        return sector_qualities(dx, *args)

    monkeypatch.setattr(world_module, "sector_qualities", counting)
    s = Scenario(width=200, height=200, n_robots=50, start_positions="spread", n_mines=1000,
                 sensor="sector", vision_radius=5.0, obs_local_size=8, obs_global_size=4)  # fmt: skip
    w = OneWorld(s)
    w.reset(np.random.default_rng(0))
    # at most the mines whose cells lie in a robot's 11 x 11 box
    in_box = [
        np.count_nonzero(np.abs(w.mine_cells + 0.5 - p).max(axis=1) <= 6.0) for p in w.positions
    ]
    assert 0 < sizes[-1] <= sum(in_box)


# ---------------------------------------------------------------------- clustered placement


def _loop_clustered(s: Scenario, free: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The original placement loop: 50 rounds, an insertion-ordered set, then uniform fill."""
    n = s.n_mines
    centres = rng.uniform((0.0, 0.0), (s.width, s.height), size=(s.mine_clusters, 2))
    taken: dict[int, None] = {}
    for _ in range(50):
        k = rng.integers(0, s.mine_clusters, size=2 * n)
        pts = np.floor(centres[k] + rng.normal(0.0, s.mine_cluster_sigma, size=(2 * n, 2)))
        pts = pts.astype(np.int64)
        ok = (pts[:, 0] >= 0) & (pts[:, 0] < s.width) & (pts[:, 1] >= 0) & (pts[:, 1] < s.height)
        pts = pts[ok]
        pts = pts[free[pts[:, 0], pts[:, 1]]]
        for flat in pts[:, 0] * s.height + pts[:, 1]:
            taken.setdefault(int(flat))
            if len(taken) == n:
                break
        if len(taken) == n:
            break
    chosen = np.fromiter(taken, np.int64)
    if len(chosen) < n:
        rest = np.setdiff1d(np.flatnonzero(free.ravel()), chosen, assume_unique=True)
        chosen = np.concatenate([chosen, rng.choice(rest, size=n - len(chosen), replace=False)])
    return np.stack([chosen // s.height, chosen % s.height], axis=1)


@pytest.mark.parametrize(
    "kw",
    [
        {},  # the clustered-5 preset
        dict(n_mines=1, mine_clusters=1),
        dict(width=40, height=30, n_mines=900, mine_cluster_sigma=3.0),  # rounds, then uniform
        dict(width=40, height=30, n_mines=1200, mine_cluster_sigma=2.0, mine_clusters=2),
        dict(n_mines=400, mine_cluster_sigma=30.0, obstacles=((150.0, 60.0, 40.0),)),
        dict(width=300, height=200, n_mines=20000, mine_clusters=7, mine_cluster_sigma=15.0),
    ],
)
def test_clustered_placement_is_the_original_loop_bit_for_bit(kw):
    s = get_scenario("clustered-5", **kw)
    free = World(s).free
    for seed in range(8):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        np.testing.assert_array_equal(place_mines(s, a), _loop_clustered(s, free, b))
        assert a.bit_generator.state == b.bit_generator.state


def test_a_million_clustered_mines_reset_in_seconds():
    """The original loop took 48.9 s here (1024 x 1024, 1,000,000 mines); now about 2.5 s."""
    env = mrcov_env.parallel_env("clustered-5", width=1024, height=1024, n_mines=10**6, **SMALL_OBS)
    t = time.perf_counter()
    env.reset(seed=0)
    assert time.perf_counter() - t < 20.0
    assert len(env._world.mine_cells) == 10**6


# ---------------------------------------------------------------------- obstacles, step limits


@pytest.mark.parametrize(
    "obstacle", [(1e200, 1e200, 1e200), (10.0, 10.0, 1e7), (-2e6, 10.0, 5.0), (10.0, 10.0, 0.0)]
)
def test_obstacles_outside_the_sane_range_are_refused(obstacle):
    with pytest.raises(ValueError, match=r"obstacles\[0\] .*\|x\|, \|y\| <= 1e\+06") as exc:
        Scenario(obstacles=(obstacle,))
    assert "every cell" not in str(exc.value)


def test_gain_centre_outside_the_sane_range_is_refused():
    with pytest.raises(ValueError, match="gain_mu"):
        Scenario(gain_mu=(1e200, 0.0))


def test_max_steps_is_bounded_and_the_bound_survives_toml(tmp_path):
    for value in (MAX_STEPS + 1, 2**63 - 1, 2**64):
        with pytest.raises(ValueError, match=rf"max_steps = {value} .*\[1, {MAX_STEPS}\]"):
            Scenario(max_steps=value)
    s = Scenario(max_steps=MAX_STEPS)
    s.to_toml(tmp_path / "s.toml")
    assert Scenario.from_toml(tmp_path / "s.toml") == s


# ---------------------------------------------------------------------- actions


def _poses(env):
    return env.world.positions.copy(), env.world.headings.copy()


def test_ragged_action_names_the_robot_and_changes_nothing():
    env = mrcov_env.parallel_env("thesis-multi5", n_robots=2, speed_control=True, **SMALL)
    env.reset(seed=0)
    before = _poses(env)
    with pytest.raises(ValueError, match=r"action for robot_1 is \[\[0.5\], 0.5\]: expected"):
        env.step({"robot_0": np.zeros(2, np.float32), "robot_1": [[0.5], 0.5]})
    np.testing.assert_array_equal(_poses(env)[0], before[0])
    assert env.world.step_count == 0


@pytest.mark.parametrize("kw", [dict(speed_control=True), dict(discrete_turns=5)])
def test_masked_actions_are_refused(kw):
    env = mrcov_env.parallel_env("thesis-multi5", n_robots=2, **kw, **SMALL)
    env.reset(seed=0)
    ok = env.action_space("robot_0").sample()
    masked = np.ma.masked_array(ok, mask=True)
    with pytest.raises(TypeError, match="action for robot_1 is a masked array"):
        env.step({"robot_0": ok, "robot_1": masked})
    assert env.world.step_count == 0


def test_the_parallel_env_and_the_gymnasium_env_both_take_torch_tensors():
    kw = dict(n_robots=2, speed_control=True, **SMALL)
    par, ref = (mrcov_env.parallel_env("thesis-multi5", **kw) for _ in range(2))
    par.reset(seed=3)
    ref.reset(seed=3)
    act = [[0.3, 0.5], [-0.7, 0.1]]
    par.step({f"robot_{i}": torch.tensor(a) for i, a in enumerate(act)})
    ref.step({f"robot_{i}": np.array(a, np.float32) for i, a in enumerate(act)})
    np.testing.assert_array_equal(par.world.positions, ref.world.positions)

    disc = mrcov_env.parallel_env("thesis-multi5", n_robots=2, discrete_turns=5, **SMALL)
    disc.reset(seed=0)
    disc.step({"robot_0": torch.tensor(4), "robot_1": np.int64(0)})

    gym_env = CentralisedCoverageEnv("thesis-multi5", **kw)
    gym_env.reset(seed=3)
    gym_env.step(torch.tensor(act).reshape(-1))
    np.testing.assert_array_equal(gym_env.world.positions, ref.world.positions)
    with pytest.raises(TypeError, match="action is a masked array"):
        gym_env.step(np.ma.masked_array(np.zeros(4), mask=True))


# ---------------------------------------------------------------------- seeds and state()


@pytest.mark.parametrize(
    "seed, error", [(-1, ValueError), (5.0, TypeError), ([1, 2], TypeError), (True, TypeError)]
)
def test_bad_seeds_are_refused_naming_seed_before_anything_changes(seed, error):
    env = mrcov_env.parallel_env("thesis-multi5", n_robots=2, **SMALL)
    env.reset(seed=0)
    env.step({a: np.zeros(1, np.float32) for a in env.agents})
    before, rng = _poses(env), env.np_random.bit_generator.state
    with pytest.raises(error, match="seed"):
        env.reset(seed=seed)
    np.testing.assert_array_equal(_poses(env)[0], before[0])
    assert env.np_random.bit_generator.state == rng and env.world.step_count == 1


def test_numpy_integer_seeds_are_seeds():
    a, b = (mrcov_env.parallel_env("thesis-multi5", n_robots=2, **SMALL) for _ in range(2))
    a.reset(seed=np.int64(7))
    b.reset(seed=7)
    np.testing.assert_array_equal(a.state(), b.state())


def test_state_before_reset_raises_like_step():
    env = mrcov_env.parallel_env("thesis-multi5", n_robots=2, **SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    env.reset(seed=0)
    assert env.state().shape == env.state_space.shape


# ---------------------------------------------------------------------- TOML files


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbfn_robots = 2\n")
    assert Scenario.from_toml(path) == Scenario(n_robots=2)


@pytest.mark.parametrize(
    "content, error, text",
    [
        (b"n_robots = \xff\n", ValueError, r"is not UTF-8 text \(byte 0xff at offset 11\)"),
        (b"n_robots = = 2\n", ValueError, r"is not valid TOML: .*line 1"),
    ],
)
def test_toml_errors_name_the_file(tmp_path, content, error, text):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(error, match=rf"scenario file '.*bad\.toml' {text}"):
        Scenario.from_toml(path)


def test_a_directory_or_a_missing_file_is_named(tmp_path):
    (tmp_path / "x.toml").mkdir()
    with pytest.raises(IsADirectoryError, match=r"'.*x\.toml' is a directory"):
        Scenario.from_toml(tmp_path / "x.toml")
    with pytest.raises(FileNotFoundError, match=r"'.*y\.toml' not found"):
        Scenario.from_toml(tmp_path / "y.toml")
