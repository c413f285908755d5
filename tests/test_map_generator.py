"""Scenario.map_generator: floor plans drawn per episode (mrcov_env.maps.generate and
core.generation.episode_map): the same seed gives the same map in any process and a new seed a
new map; every free cell is reachable from the starts; starts and mines are on free cells; each
world of a batch has its own map; every front end resets and steps on one; bad input is refused
in one line naming the field or the seed."""

from __future__ import annotations

import hashlib
import os
import pickle
import subprocess
import sys
import tracemalloc
from collections import deque
from pathlib import Path

import numpy as np
import pytest

import mrcov_env
from mrcov_env.batched import BatchedEnv
from mrcov_env.core import kernels as K
from mrcov_env.core.generation import MapGenerationError, episode_map, generator_params
from mrcov_env.maps.generate import (
    DEFAULTS,
    GENERATORS,
    HELD_OUT_SEEDS,
    PARAMETERS,
    RANGES,
    TRAIN_SEEDS,
    generate,
    is_held_out,
)
from mrcov_env.presets import GENERATED_PRESETS, SCENARIOS, get_scenario
from mrcov_env.scenario import Scenario, memory_estimate

ROOT = Path(__file__).resolve().parents[1]
# Small maps of each kind, quick to build and step (the presets' own sizes are checked below).
SMALL = {
    "rooms": dict(map_generator="rooms", width=90, height=60, n_mines=10, max_steps=50),
    "cave": dict(map_generator="cave", width=80, height=80, n_mines=10, max_steps=50),
    "field": dict(map_generator="field", width=80, height=70, n_mines=10, max_steps=50),
}


def small(kind: str, **kw) -> Scenario:
    return Scenario(**{**SMALL[kind], "obs_local_size": 16, "obs_global_size": 8, **kw})


def digest(free: np.ndarray) -> str:
    return hashlib.sha256(np.packbits(free).tobytes() + repr(free.shape).encode()).hexdigest()


def one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text and 0 < len(text) <= 600, text
    return text


def reachable(free: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Plain BFS over free cells from ``cells`` (4-neighbours: robots cannot slip between two
    blocked cells that share a corner)."""
    w, h = free.shape
    seen = np.zeros_like(free)
    queue = deque()
    for ix, iy in cells:
        if free[ix, iy] and not seen[ix, iy]:
            seen[ix, iy] = True
            queue.append((ix, iy))
    while queue:
        x, y = queue.popleft()
        for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if 0 <= nx < w and 0 <= ny < h and free[nx, ny] and not seen[nx, ny]:
                seen[nx, ny] = True
                queue.append((nx, ny))
    return seen


def start_cells(positions: np.ndarray, shape) -> np.ndarray:
    return np.clip(np.floor(positions).astype(np.int64), 0, np.array(shape) - 1)


# ---------------------------------------------------------------------- the generators


@pytest.mark.parametrize("kind", GENERATORS)
def test_generate_is_a_pure_function_of_the_rng(kind):
    a = generate(kind, 120, 90, None, np.random.default_rng(7))
    b = generate(kind, 120, 90, {}, np.random.default_rng(7))
    assert a.shape == (120, 90) and a.dtype == np.bool_ and a.flags.writeable
    np.testing.assert_array_equal(a, b)
    assert 0.2 < a.mean() < 0.99, a.mean()  # neither solid nor empty
    others = {digest(generate(kind, 120, 90, None, np.random.default_rng(s))) for s in range(8)}
    assert len(others) == 8


@pytest.mark.parametrize("kind", GENERATORS)
def test_generate_takes_any_size_and_its_parameters(kind):
    rng = np.random.default_rng(0)
    for w, h in ((1, 1), (2, 7), (5, 3), (13, 40), (41, 9)):
        free = generate(kind, w, h, None, rng)
        assert free.shape == (w, h)
    for key in PARAMETERS[kind]:
        lo, hi, _ = RANGES[key]
        for value in (lo, hi):
            assert generate(kind, 60, 50, {key: value}, rng).shape == (60, 50)


def test_the_parameters_change_the_maps():
    def mean_free(kind, **p):
        return np.mean([generate(kind, 150, 150, p, np.random.default_rng(s)).mean()
                        for s in range(4)])  # fmt: skip

    assert mean_free("field", density=0.05) > mean_free("field", density=0.3) + 0.15
    assert mean_free("cave", density=0.40) > mean_free("cave", density=0.55) + 0.1
    walls = [1 - mean_free("rooms", room_size=s) for s in (10.0, 40.0)]
    assert walls[0] > 1.5 * walls[1]  # smaller rooms: more walls


def test_scenario_defaults_are_the_generators():
    s = Scenario()
    for key in PARAMETERS["rooms"]:
        assert getattr(s, f"map_{key}") == DEFAULTS["rooms"][key]
    assert s.map_density is None and s.map_feature_size is None  # the kind's default
    assert generator_params(s) == {"room_size": 24.0, "corridor_width": 6.0, "door_width": 3.0,
                                   "density": None, "feature_size": None}  # fmt: skip


# ---------------------------------------------------------------------- one episode's map


@pytest.mark.parametrize("kind", GENERATORS)
@pytest.mark.parametrize(
    "starts",
    ["line", "grid", "spread", "random", ((5.5, 5.5), (60.0, 30.0), (70.0, 55.0))],
    ids=["line", "grid", "spread", "random", "points"],
)
def test_every_free_cell_is_reachable_from_the_starts(kind, starts):
    n = 3 if isinstance(starts, tuple) else 4
    s = small(kind, start_positions=starts, n_robots=n, start_jitter=3.0)
    for seed in range(3):
        m = episode_map(s, np.random.default_rng(seed))
        assert m.free.shape == (s.width, s.height) and m.free.any()
        np.testing.assert_array_equal(m.walls, ~m.free)  # no circular obstacles here
        env = mrcov_env.parallel_env(s)
        env.reset(seed=seed)
        world = env.unwrapped.world
        np.testing.assert_array_equal(world.free, m.free)  # the env's map is episode_map's
        cells = start_cells(world.positions, m.free.shape)
        assert m.free[cells[:, 0], cells[:, 1]].all(), "a start off the free space"
        np.testing.assert_array_equal(reachable(m.free, cells), m.free)
        mines = world.mines.astype(np.int64)  # cell centres
        assert len(mines) == s.n_mines and m.free[mines[:, 0], mines[:, 1]].all()
        assert len(np.unique(mines, axis=0)) == s.n_mines


def test_circular_obstacles_add_on_top_of_a_generated_map():
    s = small("field", obstacles=((20.0, 20.0, 6.0), (60.0, 50.0, 4.0)), n_mines=30)
    m = episode_map(s, np.random.default_rng(3))
    circle = np.hypot(np.arange(80)[:, None] + 0.5 - 20.0, np.arange(70)[None, :] + 0.5 - 20.0)
    assert not m.free[circle <= 6.0].any() and not m.walls[circle <= 6.0].any()
    env = mrcov_env.parallel_env(s)
    env.reset(seed=3)
    cells = start_cells(env.unwrapped.world.positions, m.free.shape)
    np.testing.assert_array_equal(reachable(m.free, cells), m.free)


def test_starts_in_walls_are_cleared_and_joined_to_the_map():
    # a robot at the bottom-left corner of a cave (rock there) and one in a rooms' wall line
    for kind, points in (
        ("cave", ((1.0, 1.0), (40.0, 40.0))),
        ("rooms", ((0.5, 30.0), (45.0, 1.2))),
    ):
        s = small(kind, start_positions=points, n_robots=2)
        for seed in range(4):
            m = episode_map(s, np.random.default_rng(seed))
            cells = start_cells(np.array(points), m.free.shape)
            assert m.free[cells[:, 0], cells[:, 1]].all()
            np.testing.assert_array_equal(reachable(m.free, cells[:1]), m.free)


def test_the_map_is_the_first_draw_and_nothing_else_moves():
    """One draw of the episode's generator seeds the map (so a generator that draws more or less
    never shifts the rest); without a generator nothing is drawn for the map."""
    s = small("rooms", start_positions="random", n_robots=3, start_jitter=2.0)
    rng = np.random.default_rng(11)
    m = episode_map(s, rng)
    assert m.seed == np.random.default_rng(11).integers(0, 2**63)
    raw = generate("rooms", 90, 60, generator_params(s), np.random.default_rng(m.seed))
    assert not (m.free & ~raw).any()  # random starts clear nothing: the raw map's largest region
    assert m.free.sum() > 0.8 * raw.sum()
    env = mrcov_env.parallel_env(s)
    env.reset(seed=11)
    assert env.unwrapped.world.map_seed == m.seed
    assert mrcov_env.parallel_env("thesis-multi5").unwrapped.world.map_seed is None


# ---------------------------------------------------------------------- seeds and processes


def _map_digests(kind: str, seeds) -> list[str]:
    """The maps that a world of ``small(kind)`` draws at ``reset(seed)`` for each seed, without
    stepping (no kernel to compile in a fresh process)."""
    from mrcov_env.core import World

    world = World(small(kind))
    out = []
    for seed in seeds:
        world.begin_episode(np.random.default_rng(seed), clear=False)
        out.append(digest(world.free))
    return out


def test_the_same_seed_gives_the_same_map_in_another_process_and_a_new_seed_a_new_map():
    seeds = [0, 1, 2, 2**31 + 5]
    here = {kind: _map_digests(kind, seeds) for kind in GENERATORS}
    for kind, got in here.items():
        assert len(set(got)) == len(seeds), kind  # a new map for every seed
        env = mrcov_env.parallel_env(small(kind))  # the env's reset(seed) is the world's
        for seed, expected in zip(seeds, got, strict=True):
            env.reset(seed=seed)
            assert digest(env.unwrapped.world.free) == expected, (kind, seed)
    code = (
        "import json, sys; sys.path.insert(0, 'tests'); "
        "from test_map_generator import _map_digests; "
        "from mrcov_env.maps.generate import GENERATORS; "
        f"print(json.dumps({{k: _map_digests(k, {seeds}) for k in GENERATORS}}))"
    )
    env = dict(os.environ, PYTHONHASHSEED="123", OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=300, check=True)  # fmt: skip
    import json

    assert json.loads(out.stdout.strip().splitlines()[-1]) == here


def test_held_out_seeds_are_apart_from_training_seeds():
    assert TRAIN_SEEDS.stop <= HELD_OUT_SEEDS.start and len(HELD_OUT_SEEDS) == 10_000
    assert not is_held_out(0) and not is_held_out(2**31 - 1)
    assert is_held_out(2**31) and is_held_out(2**31 + 9999) and not is_held_out(2**31 + 10_000)
    assert is_held_out(np.int64(2**31 + 1))
    with pytest.raises(TypeError):
        is_held_out(2.0**31)
    # the seeds the CLIs accept reach them
    from mrcov_env.untrusted import MAX_SEED

    assert HELD_OUT_SEEDS.stop - 1 <= MAX_SEED


# ---------------------------------------------------------------------- the batched engine


def test_each_world_of_a_batch_has_its_own_map_equal_to_its_single_env():
    s = small("cave", n_robots=3)
    env = BatchedEnv(s, 3, parallel=False, max_episode_steps=4)
    obs, info = env.reset(seed=20)
    digests = []
    for k in range(3):
        view, world = env.world(k), env.worlds[k]
        single = mrcov_env.parallel_env(s)
        single.reset(seed=20 + k)
        np.testing.assert_array_equal(view.free, single.unwrapped.world.free)
        assert view.map_seed == single.unwrapped.world.map_seed
        digests.append(digest(view.free))
        # the map-derived state is the world's own: obstacle planes, walls, counts
        assert world.n_free == int(view.free.sum())
        np.testing.assert_array_equal(world.interior(K.OBSTACLE) != 0, ~view.free)
        np.testing.assert_array_equal(world.walls, ~view.free)
        np.testing.assert_array_equal(world.block_free_div, np.maximum(world.block_free, 1))
    assert len(set(digests)) == 3
    n_free = np.array([w.n_free for w in env.worlds])
    np.testing.assert_array_equal(info["coverage"], env._batch.arrays["counts"][:, 0] / n_free)
    rng = np.random.default_rng(0)
    for _ in range(4):  # max_episode_steps=4: every world ends and draws its next map
        act = rng.uniform(-1, 1, (env.num_slots, *env.single_action_space.shape))
        obs, rew, term, trunc, info = env.step(act.astype(np.float32))
        for k, world in enumerate(env.worlds):  # no robot ever stands in a wall of its map
            cells = start_cells(world.positions, world.free.shape)
            assert world.free[cells[:, 0], cells[:, 1]].all(), k
    assert info["final"].all()
    after = [digest(env.world(k).free) for k in range(3)]
    assert not set(after) & set(digests)
    states = np.asarray(obs["state"])[:, 4].reshape(3, 3)  # coverage in each robot's state
    np.testing.assert_allclose(states[:, 0], info["coverage"], rtol=1e-6)


def test_a_batch_steps_exactly_as_its_single_envs():
    s = small("rooms", n_robots=2, start_jitter=4.0)
    batch = BatchedEnv(s, 2, parallel=False)
    bobs, _ = batch.reset(seed=5)
    singles = [mrcov_env.parallel_env(s) for _ in range(2)]
    for k, e in enumerate(singles):
        e.reset(seed=5 + k)
    rng = np.random.default_rng(1)
    for _ in range(12):
        act = rng.uniform(-1, 1, (2, 2, 1)).astype(np.float32)
        bobs, brew, *_ = batch.step(act.reshape(4, 1))
        for k, e in enumerate(singles):
            obs, rew, *_ = e.step({f"robot_{i}": act[k, i] for i in range(2)})
            for i in range(2):
                for key in ("local", "global", "state"):
                    np.testing.assert_array_equal(obs[f"robot_{i}"][key], bobs[key][2 * k + i])
            np.testing.assert_array_equal(batch.worlds[k].positions, e.unwrapped.world.positions)


@pytest.mark.parametrize(
    "kw",
    [dict(comm_range=30.0), dict(kinematics="diffdrive"), dict(sensor="sector"),
     dict(mine_layout="clustered", mine_clusters=2)],
    ids=["comm", "diffdrive", "sector", "clustered"],
)  # fmt: skip
def test_generated_maps_with_the_other_mechanics(kw):
    s = small("cave", n_robots=3, **kw)
    env = BatchedEnv(s, 2, parallel=False)
    env.reset(seed=30)
    rng = np.random.default_rng(2)
    for _ in range(8):
        act = rng.uniform(-1, 1, (env.num_slots, *env.single_action_space.shape))
        *_, info = env.step(act.astype(np.float32))
        for world in env.worlds:
            cells = start_cells(world.positions, world.free.shape)
            assert world.free[cells[:, 0], cells[:, 1]].all()
            mines = world.mine_cells
            assert world.free[mines[:, 0], mines[:, 1]].all()
    if "comm_range" in kw:
        for k, world in enumerate(env.worlds):  # each robot's own planes hold its world's map
            for i in range(3):
                plane = world.knowledge.interior(i, K.OBSTACLE) != 0
                np.testing.assert_array_equal(plane, ~world.free, err_msg=f"{k}, {i}")
        assert (info["known_coverage"] <= 1.0).all()


def test_pickled_env_keeps_its_map():
    env = mrcov_env.parallel_env(small("field"))
    env.reset(seed=4)
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.unwrapped.world.free, env.unwrapped.world.free)
    assert clone.unwrapped.world.map_seed == env.unwrapped.world.map_seed
    act = {a: np.array([0.3], np.float32) for a in env.agents}
    for _ in range(5):
        a, b = env.step(act), clone.step(act)
        assert a[1] == b[1]
    np.testing.assert_array_equal(clone.unwrapped.world.positions, env.unwrapped.world.positions)


# ---------------------------------------------------------------------- front ends and presets


def test_generated_presets():
    assert set(GENERATED_PRESETS) == {"rooms-5", "caves-5", "fields-5"}
    for name in GENERATED_PRESETS:
        s = SCENARIOS[name]
        assert s.map_generator in GENERATORS and s.map_file is None and s.n_robots == 5
        assert memory_estimate(s) < 64 * 2**20
        env = mrcov_env.parallel_env(name)
        env.reset(seed=HELD_OUT_SEEDS[0])
        world = env.unwrapped.world
        assert 0.3 < world.free.mean() < 0.99
        cells = start_cells(world.positions, world.free.shape)
        np.testing.assert_array_equal(reachable(world.free, cells), world.free)
        for _ in range(3):
            env.step({a: env.action_space(a).sample() for a in env.agents})
        path = Path(os.environ.get("TMPDIR", "/tmp")) / f"mrcov-{os.getpid()}-{name}.toml"
        try:
            s.to_toml(path)
            assert Scenario.from_toml(path) == s
        finally:
            path.unlink(missing_ok=True)


def test_every_front_end_resets_and_steps_on_a_generated_map():
    import gymnasium

    over = dict(width=80, height=60, n_mines=8, max_steps=30, obs_local_size=16,
                obs_global_size=8)  # fmt: skip
    aec = mrcov_env.env("rooms-5", **over)
    aec.reset(seed=1)
    for agent in aec.agent_iter(max_iter=10):
        _, _, term, trunc, _ = aec.last()
        aec.step(None if term or trunc else aec.action_space(agent).sample())
    assert aec.unwrapped.world.map_seed is not None

    genv = gymnasium.make("mrcov/Coverage-v0", scenario="caves-5", **over)
    obs, _ = genv.reset(seed=2)
    for _ in range(3):
        obs, *_ = genv.step(genv.action_space.sample())
    genv.close()
    vec = gymnasium.make_vec("mrcov/Coverage-v0", num_envs=2, scenario="rooms-5",
                             vectorization_mode="vector_entry_point", **over)  # fmt: skip
    vec.reset(seed=4)
    for _ in range(3):
        vec.step(vec.action_space.sample())
    vec.close()

    from agents import make_vec_env

    venv = make_vec_env("fields-5", n_envs=2, seed=3, overrides=over)
    venv.reset()
    for _ in range(3):
        venv.step(np.stack([venv.action_space.sample() for _ in range(venv.num_envs)]))
    venv.close()


def test_the_view_and_the_render_follow_each_episodes_map():
    env = mrcov_env.parallel_env(small("rooms"), render_mode="rgb_array")
    seeds, frees = [], []
    for seed in (0, 1):
        env.reset(seed=seed)
        view = env.unwrapped.world
        seeds.append(view.map_seed)
        frees.append(view.free)
        assert env.render() is not None
        np.testing.assert_array_equal(env._renderer._obstacles, ~view.free)  # this map's walls
    assert seeds[0] != seeds[1] and (frees[0] != frees[1]).any()
    view.free[:] = False  # a copy: the world's own map is read-only
    assert env.unwrapped.world.free.any()


def test_memory_estimate_bounds_a_generated_batch():
    kw = dict(map_generator="cave", width=203, height=197, n_mines=40, start_positions="line")
    s = Scenario(**kw)
    warm = BatchedEnv(Scenario(**dict(kw, width=60, height=50, n_mines=5)), 2, parallel=False)
    warm.reset(seed=0)
    tracemalloc.start()
    try:
        env = BatchedEnv(s, 2, parallel=False)
        env.reset(seed=0)
        env.step(np.stack([env.single_action_space.sample() for _ in range(env.num_slots)]))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    estimate = memory_estimate(s, 2)
    assert peak <= estimate <= 3.0 * peak, (estimate / 2**20, peak / 2**20)
    assert estimate > env.nbytes
    assert memory_estimate(s) > memory_estimate(s.replace(map_generator=None))


# ---------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kw, error, words",
    [
        (
            dict(map_generator="room"),
            ValueError,
            ["Scenario.map_generator", "did you mean 'rooms'"],
        ),
        (dict(map_generator="caves"), ValueError, ["did you mean 'cave'"]),
        (dict(map_generator="maze"), ValueError, ["'rooms', 'cave', 'field'"]),
        (dict(map_generator=1), TypeError, ["Scenario.map_generator must be None or a string"]),
        (
            dict(map_generator="rooms", map_room_size=2.0),
            ValueError,
            ["Scenario.map_room_size = 2"],
        ),
        (dict(map_generator="rooms", map_door_width=0.0), ValueError, ["Scenario.map_door_width"]),
        (dict(map_generator="cave", map_density=0.95), ValueError, ["Scenario.map_density = 0.95"]),
        (dict(map_generator="cave", map_density=float("nan")), ValueError, ["map_density"]),
        (dict(map_generator="field", map_feature_size=0.5), ValueError, ["map_feature_size"]),
        (dict(map_generator="field", map_corridor_width="6"), TypeError, ["map_corridor_width"]),
        (dict(map_density=0.3), ValueError, ["map_density = 0.3", "map_generator=None"]),
        (dict(map_room_size=30.0), ValueError, ["map_room_size", "map_generator=None"]),
    ],
)
def test_bad_generator_fields_are_refused_naming_the_field(kw, error, words):
    with pytest.raises(error) as exc:
        Scenario(**kw)
    text = one_line(exc)
    for word in words:
        assert word in text, text


def test_map_file_and_map_generator_are_exclusive():
    with pytest.raises(ValueError) as exc:
        get_scenario("office-5", map_generator="rooms")
    text = one_line(exc)
    assert "map_generator = 'rooms'" in text and "map_file" in text and "one of them" in text
    with pytest.raises(ValueError, match="map_file"):
        get_scenario("rooms-5", map_file=str(ROOT / "mrcov_env/maps/office-5.yaml"))


def test_a_map_without_room_is_refused_naming_the_seed():
    s = small("cave", map_density=0.8, n_mines=2000, start_positions="line")
    env = mrcov_env.parallel_env(s)
    with pytest.raises(MapGenerationError) as exc:
        env.reset(seed=9)
    text = one_line(exc)
    assert isinstance(exc.value, ValueError)
    for word in ("map_generator = 'cave'", "map seed", "seeded with 9", "n_mines = 2000"):
        assert word in text, text
    seed = int(text.split("map seed ")[1].split(",")[0].split(")")[0])
    assert seed == np.random.default_rng(9).integers(0, 2**63)
    # random starts on a solid map: no free cell at all
    solid = small("field", map_density=0.8, map_feature_size=200.0, start_positions="random")
    with pytest.raises(MapGenerationError, match="no free cell"):
        episode_map(solid, np.random.default_rng(0))


def test_generate_refuses_bad_arguments_in_one_line():
    rng = np.random.default_rng(0)
    for args, error, word in (
        (("mazes", 10, 10, None, rng), ValueError, "unknown"),
        (("rooms", 0, 10, None, rng), ValueError, "width"),
        (("rooms", 10, 2.5, None, rng), TypeError, "height"),
        (("rooms", 10, 10, {"room_size": 1.0}, rng), ValueError, "room_size"),
        (("cave", 10, 10, {"colour": 1.0}, rng), ValueError, "colour"),
        (("field", 10, 10, None, 3), TypeError, "Generator"),
    ):
        with pytest.raises(error) as exc:
            generate(*args)
        assert word in one_line(exc)


def test_episode_results_keep_a_generated_map_and_the_trajectory_plot_draws_it(tmp_path):
    pytest.importorskip("matplotlib")
    from baselines import make_policy
    from mrcov_env.evaluation import evaluate, plots

    small = dict(width=60, height=40, n_mines=5, max_steps=5)
    a, b = evaluate(make_policy("random"), "rooms-5", [1, 2], overrides=small)
    assert a.free is not None and a.free.shape == (60, 40) and not a.free.all()
    assert (a.free != b.free).any()  # a map of its own per episode
    assert "free" not in a.scalars()
    (fixed,) = evaluate(make_policy("random"), "thesis-multi5", [1], overrides=small)
    assert fixed.free is None
    assert plots.plot_trajectories(a, tmp_path / "t.png").stat().st_size > 0
