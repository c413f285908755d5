"""The fast incremental kernels equal the plain numpy reference on many random worlds."""

import numpy as np
import pytest
from one_world import OneWorld

from mrcov_env.core import WorldView
from mrcov_env.core import kernels as K
from mrcov_env.core import reference as R
from mrcov_env.observations import OWN_CELL, ObservationBuilder
from mrcov_env.scenario import Scenario

N_WORLDS = 200


def random_scenario(rng: np.random.Generator) -> Scenario:
    width, height = (int(v) for v in rng.integers(20, 90, size=2))
    n_obstacles = int(rng.integers(0, 4))
    obstacles = tuple(
        (float(rng.uniform(0, width)), float(rng.uniform(0, height)), float(rng.uniform(2, 8)))
        for _ in range(n_obstacles)
    )
    return Scenario(
        width=width,
        height=height,
        n_robots=int(rng.integers(1, 8)),
        start_positions="random",
        n_mines=int(rng.integers(0, 30)),
        vision_radius=float(rng.uniform(2.0, 15.0)),
        speed=float(rng.uniform(0.5, 6.0)),
        obstacles=obstacles,
        sensor=str(rng.choice(["disk", "sector"])),
        sensor_half_angle=float(rng.uniform(0.3, np.pi)),
        obs_local_size=2 * int(rng.integers(4, 20)),
        obs_global_size=int(rng.integers(4, 16)),
        collision_distance=float(rng.uniform(0, 10)),
        max_steps=100,
    )


def random_controls(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    n = scenario.n_robots
    return np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(0, scenario.speed, n)])


@pytest.mark.parametrize("seed", range(N_WORLDS))
def test_incremental_state_matches_reference(seed):
    rng = np.random.default_rng(seed)
    s = random_scenario(rng)
    world = OneWorld(s, pad=s.obs_local_size // 2, global_size=s.obs_global_size)
    world.reset(np.random.default_rng(seed))
    view = WorldView(world)
    free = view.free
    assert np.array_equal(free, ~R.disk_footprint(np.zeros((0, 2)), 1, s.width, s.height) & free)
    explored = np.zeros((s.width, s.height), bool)
    quality = np.zeros((s.width, s.height))
    pose_history = []
    for t in range(int(rng.integers(1, 12))):
        if t:
            world.step(random_controls(s, rng))
        pose_history.append((view.positions, view.headings))
        if s.sensor == "disk":
            explored |= R.disk_footprint(view.positions, s.vision_radius, s.width, s.height) & free
        else:
            p = R.sector_quality(
                view.positions,
                view.headings,
                s.vision_radius,
                s.sensor_half_angle,
                s.width,
                s.height,
            )
            for p_i in p:
                quality = 1.0 - (1.0 - quality) * (1.0 - p_i)
                explored |= (quality >= s.sector_coverage_threshold) & free
        assert np.array_equal(view.explored, explored)
        assert np.array_equal(view.frontier, R.frontier(explored, free))
        assert world.explored_count == explored.sum()
        labels = R.voronoi_labels(view.positions, s.width, s.height)
        assert np.array_equal(view.voronoi_labels(), labels)
        cells = np.argwhere(np.ones((s.width, s.height), bool))
        assert np.array_equal(view.voronoi_labels_of(cells), labels.ravel())
    if s.sensor == "disk":  # a mine is found exactly when its cell is sensed
        assert np.array_equal(
            view.mines_found, explored[world.mine_cells[:, 0], world.mine_cells[:, 1]]
        )
    # no robot ever inside an obstacle or outside the map
    for pos, _ in pose_history:
        assert np.all((pos >= 0) & (pos <= (s.width, s.height)))
        for ox, oy, r in s.obstacles:
            assert np.all(np.hypot(pos[:, 0] - ox, pos[:, 1] - oy) >= r - 1e-9)


@pytest.mark.parametrize("seed", range(N_WORLDS))
def test_observation_crops_match_reference(seed):
    rng = np.random.default_rng(1000 + seed)
    s = random_scenario(rng)
    world = OneWorld(s, pad=s.obs_local_size // 2, global_size=s.obs_global_size)
    world.reset(np.random.default_rng(seed))
    for _ in range(int(rng.integers(0, 5))):
        world.step(random_controls(s, rng))
    local, _, _ = ObservationBuilder(world).build()
    half = s.obs_local_size // 2
    size = s.obs_local_size
    # reference own-cell crop: brute-force argmin over a window around each robot
    for i, (x, y) in enumerate(world.positions):
        cx = min(max(int(np.floor(x)), 0), s.width - 1) - half
        cy = min(max(int(np.floor(y)), 0), s.height - 1) - half
        gx, gy = np.meshgrid(
            np.arange(cx, cx + size) + 0.5, np.arange(cy, cy + size) + 0.5, indexing="ij"
        )
        d2 = (gx[None] - world.positions[:, 0, None, None]) ** 2 + (
            gy[None] - world.positions[:, 1, None, None]
        ) ** 2
        expected = np.where(np.argmin(d2, axis=0) == i, 255, 0)
        assert np.array_equal(local[i, OWN_CELL], expected), f"robot {i}"
        # the explored channel is the explored grid, outside the map reads as 0
        explored = np.pad(WorldView(world).explored, half)[
            cx + half : cx + half + size, cy + half : cy + half + size
        ]
        assert np.array_equal(local[i, 0] != 0, explored)


def test_own_cell_crop_with_coincident_robots():
    positions = np.array([[10.0, 10.0], [10.0, 10.0], [20.0, 12.0]])
    out = np.zeros((16, 16), np.uint8)
    for i in range(3):
        K.own_cell_crop(positions, i, 2, 2, out)
        gx, gy = np.meshgrid(np.arange(2, 18) + 0.5, np.arange(2, 18) + 0.5, indexing="ij")
        d2 = (gx[None] - positions[:, 0, None, None]) ** 2 + (
            gy[None] - positions[:, 1, None, None]
        ) ** 2
        assert np.array_equal(out, np.where(np.argmin(d2, axis=0) == i, 255, 0))


@pytest.mark.parametrize("seed", range(20))
def test_own_intervals_are_the_brute_force_cell_where_bisectors_cross_cell_centres(seed):
    """Robots on a quarter-metre lattice, some nudged by 1e-9 to 1e-5 m, some crops at the far
    end of the largest map: bisectors run through cell centres or just beside them and distances
    tie exactly, where the intervals' bounds need the exact test (ties to the lower index)."""
    rng = np.random.default_rng(seed)
    size = 24
    lo, hi = np.empty(size, np.int64), np.empty(size, np.int64)
    for trial in range(40):
        x0 = y0 = 4096 - size if trial % 4 == 3 else 0
        gx, gy = np.meshgrid(
            x0 + np.arange(size) + 0.5, y0 + np.arange(size) + 0.5, indexing="ij"
        )
        n = int(rng.integers(1, 9))
        positions = x0 + rng.integers(-8, 4 * size + 8, (n, 2)) / 4.0
        if trial % 2:
            positions += rng.choice([0.0, 1e-9, -1e-7, 1e-5], (n, 2))
        if n > 1 and rng.random() < 0.3:
            positions[1] = positions[0]  # coincident robots
        d2 = (gx[None] - positions[:, 0, None, None]) ** 2 + (
            gy[None] - positions[:, 1, None, None]
        ) ** 2
        owner = np.argmin(d2, axis=0)
        for i in range(n):
            K.own_intervals(positions, i, x0, y0, size, size, lo, hi)
            b = np.arange(size)
            got = (b[None, :] >= lo[:, None]) & (b[None, :] <= hi[:, None])
            assert np.array_equal(got, owner == i), f"robot {i} of {positions.tolist()}"


@pytest.mark.parametrize("seed", range(40))
def test_incremental_sensing_is_the_full_scan_bit_for_bit(seed):
    """A step's disk sensing skips the cells deep inside the last sensing's disk; on random worlds
    and moves (none, small, larger than the radius, robots on the map's edge) every plane, count
    and finder equals the full scan's."""
    rng = np.random.default_rng(seed)
    s = random_scenario(rng).replace(sensor="disk")
    world = OneWorld(s, pad=s.obs_local_size // 2, global_size=s.obs_global_size)
    world.reset(np.random.default_rng(seed))
    for _ in range(int(rng.integers(0, 4))):
        world.step(random_controls(s, rng))
    w = world.world
    scale = float(rng.choice([0.0, 0.3, 1.0, 3.0])) * s.vision_radius
    moved = w.positions + rng.uniform(-scale, scale, w.positions.shape)
    moved[rng.random(len(moved)) < 0.2] = 0.0  # some on the corner
    moved = np.clip(moved, 0.0, [s.width - 1e-9, s.height - 1e-9])
    results = []
    for incremental in (True, False):
        arrays = [a.copy() for a in (w.planes, w.quality, w.mine_grid, w.mine_finder, w.gcounts,
                                     w.gplanes)]  # fmt: skip
        planes, quality, grid, finder, gcounts, gplanes = arrays
        new = np.zeros(s.n_robots, np.int64)
        found = K.sense(moved, w.headings, K.SENSOR_DISK, s.vision_radius, s.sensor_half_angle,
                        s.sector_coverage_threshold, w.pad, planes, quality, grid, finder, new,
                        gcounts, gplanes, w.block_free_div, w.factor, w._sensed.copy(),
                        incremental)  # fmt: skip
        results.append((found, new, *arrays))
    for a, b in zip(*results, strict=True):
        assert np.array_equal(a, b)
