"""Line-of-sight sensing (``Scenario.line_of_sight``, mrcov_env/core/line_of_sight.py) against the
exact reference (``core.reference.segment_blocked_runs``: rational arithmetic, no grid walk) on
many random maps, and what follows from it: the planes, the frontier, the mines and each robot's
own knowledge hold only what was in sight."""

import math

import numpy as np
import pytest
import test_knowledge
from one_world import OneWorld

from mrcov_env.core import kernels as K
from mrcov_env.core import line_of_sight as L
from mrcov_env.core import reference as R
from mrcov_env.core.geometry import sector_quality_at
from mrcov_env.scenario import Scenario


def padded(blocked: np.ndarray, pad: int) -> np.ndarray:
    """The obstacle plane the kernels read: 255 where blocked, outside the map too."""
    w, h = blocked.shape
    plane = np.full((w + 2 * pad, h + 2 * pad), 255, np.uint8)
    plane[pad : pad + w, pad : pad + h] = np.where(blocked, 255, 0)
    return plane


def random_walls(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    """Straight walls (1-3 cells thick, with gaps), some rooms' worth of them, and a sprinkle."""
    blocked = np.zeros((w, h), bool)
    for _ in range(int(rng.integers(0, 6))):
        thick = int(rng.integers(1, 4))
        if rng.random() < 0.5:
            x = int(rng.integers(0, w))
            y0, y1 = sorted(int(v) for v in rng.integers(0, h, 2))
            blocked[x : x + thick, y0 : y1 + 1] = True
        else:
            y = int(rng.integers(0, h))
            x0, x1 = sorted(int(v) for v in rng.integers(0, w, 2))
            blocked[x0 : x1 + 1, y : y + thick] = True
    blocked |= rng.random((w, h)) < rng.choice([0.0, 0.03, 0.15, 0.4])
    return blocked


def random_point(rng, w, h, lattice: bool) -> np.ndarray:
    if lattice:  # on the quarter-metre grid: vertices, lines and centres, ties exactly
        return np.array([rng.integers(0, 4 * w + 1) / 4, rng.integers(0, 4 * h + 1) / 4])
    return rng.uniform(0, 1, 2) * (w, h)


# ---------------------------------------------------------------------- the rule itself
@pytest.mark.parametrize("seed", range(20))
def test_the_kernels_agree_with_the_exact_reference(seed):
    """walls_crossed (both ways), sees (with and without a memo from the same position) and
    sees_cells against the rational reference: random points and points on the quarter-metre
    grid (vertices, grid lines, centres), segments along grid lines included."""
    rng = np.random.default_rng(seed)
    w, h = (int(v) for v in rng.integers(3, 30, 2))
    blocked = random_walls(rng, w, h)
    pad = int(rng.integers(0, 3))
    plane = padded(blocked, pad)
    free = np.argwhere(~blocked)
    for _ in range(40):
        lattice = rng.random() < 0.5
        p, q = random_point(rng, w, h, lattice), random_point(rng, w, h, lattice)
        if rng.random() < 0.25:
            k = int(rng.integers(2))
            q[k] = p[k]  # an axis-parallel segment: along a grid line, often
        ref = R.segment_blocked_runs(blocked, p, q)
        assert L.walls_crossed(plane, pad, *p, *q, 1 << 40) == ref, (p, q)
        assert L.walls_crossed(plane, pad, *q, *p, 1 << 40) == ref, (q, p)
        assert L.walls_crossed(plane, pad, *p, *q, 1) == min(ref, 1)
        if len(free) == 0:
            continue
        memo = L.new_memo()
        for tx, ty in free[rng.integers(len(free), size=8)]:
            want = R.sees(blocked, p, (tx, ty))
            assert L.sees(plane, pad, *p, tx, ty, memo) == want, (p, (tx, ty))
            assert L.sees(plane, pad, *p, tx, ty, L.new_memo()) == want
            assert (L.walls_crossed(plane, pad, *p, tx + 0.5, ty + 0.5, 1) == 0) == want
        cells = free[rng.integers(len(free), size=6)]
        robots = np.sort(rng.integers(0, 2, 6))
        positions = np.array([p, q])
        got = L.sees_cells(plane, pad, positions, robots, cells)
        want = [R.sees(blocked, positions[r], c) for r, c in zip(robots, cells, strict=True)]
        assert got.tolist() == want


def test_the_rule_on_hand_made_cases():
    b = np.zeros((9, 9), bool)
    b[4, :] = True  # a wall along x = 4..5
    plane = padded(b, 2)
    assert not L.sees(plane, 2, 1.5, 1.5, 7, 1, L.new_memo())  # through the wall
    assert L.sees(plane, 2, 1.5, 1.5, 3, 8, L.new_memo())  # along it, on this side
    assert L.sees(plane, 2, 4.0, 4.5, 3, 4, L.new_memo())  # on its face, looking away
    assert not L.sees(plane, 2, 3.999, 4.5, 6, 4, L.new_memo())  # just off it, looking through
    thick = np.zeros((12, 5), bool)
    thick[3:6, :] = True  # three cells thick: one wall
    thick[8, :] = True  # a second one
    plane = padded(thick, 0)
    assert L.walls_crossed(plane, 0, 0.5, 2.5, 11.5, 2.5, 99) == 2
    assert L.walls_crossed(plane, 0, 0.5, 2.5, 7.5, 2.5, 99) == 1
    # a diagonal (8-connected) wall is opaque at its corners, and a segment that only grazes a
    # corner counts one wall
    diag = np.zeros((6, 6), bool)
    diag[[1, 2, 3, 4], [4, 3, 2, 1]] = True
    plane = padded(diag, 1)
    assert L.walls_crossed(plane, 1, 1.0, 1.0, 5.0, 5.0, 99) == 1  # through the vertices (3, 3)...
    assert not L.sees(plane, 1, 0.5, 0.5, 5, 5, L.new_memo())
    corner = np.zeros((4, 4), bool)
    corner[1, 2] = True
    assert L.walls_crossed(padded(corner, 0), 0, 0.0, 1.0, 4.0, 5.0, 99) == 1  # grazes (1, 2)
    assert R.segment_blocked_runs(corner, (0.0, 1.0), (4.0, 5.0)) == 1


def test_the_own_cell_never_blocks():
    b = np.zeros((5, 5), bool)
    b[2, 2] = True  # the robot stands in a blocked cell (a circular obstacle's, say)
    plane = padded(b, 1)
    assert L.sees(plane, 1, 2.9, 2.5, 4, 2, L.new_memo())
    assert L.walls_crossed(plane, 1, 2.9, 2.5, 0.5, 2.5, 9) == 0
    assert L.walls_crossed(plane, 1, 0.5, 2.5, 2.9, 2.5, 9) == 0


# ---------------------------------------------------------------------- sensing in the world
def map_scenario(tmp_path, rng, **kw) -> Scenario:
    w, h = (int(v) for v in rng.integers(16, 40, 2))
    blocked = random_walls(rng, w, h)
    blocked[rng.integers(w), rng.integers(h)] = False
    path = tmp_path / f"map{rng.integers(1 << 30)}.npy"
    np.save(path, blocked)
    obstacles = tuple(
        (float(rng.uniform(0, w)), float(rng.uniform(0, h)), float(rng.uniform(1, 3)))
        for _ in range(int(rng.integers(0, 3)))
    )
    free = (~blocked).sum() - len(obstacles) * 30
    base = dict(map_file=str(path), n_robots=int(rng.integers(1, 6)), start_positions="random",
                n_mines=int(rng.integers(0, max(1, min(30, free)))), obstacles=obstacles,
                vision_radius=float(rng.uniform(2.0, 9.0)), speed=float(rng.uniform(0.5, 4.0)),
                sensor=str(rng.choice(["disk", "sector"])), line_of_sight=True,
                sensor_half_angle=float(rng.uniform(0.3, np.pi)), obs_local_size=8,
                obs_global_size=8, max_steps=100)  # fmt: skip
    try:
        return Scenario(**{**base, **kw})
    except ValueError:  # the obstacles left too little room: without them
        return Scenario(**{**base, "obstacles": (), "n_mines": 0, **kw})


def controls(s: Scenario, rng) -> np.ndarray:
    n = s.n_robots
    return np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(0, s.speed, n)])


def visible(world, i) -> np.ndarray:
    """Free cells within the radius whose centre robot i sees (the reference)."""
    s = world.scenario
    return R.visible_disk(world.positions[i], s.vision_radius, ~world.free)


@pytest.mark.parametrize("seed", range(16))
def test_sensing_marks_exactly_what_was_in_sight(tmp_path, seed):
    rng = np.random.default_rng(seed)
    s = map_scenario(tmp_path, rng)
    world = OneWorld(s, pad=4, global_size=8)
    world.reset(np.random.default_rng(seed))
    free = world.free
    explored = np.zeros_like(free)
    sighted = np.zeros_like(free)  # in sight of a robot (with a positive quality) at some step
    quality = np.zeros(free.shape)
    for t in range(int(rng.integers(2, 9))):
        if t:
            world.step(controls(s, rng))
        for i in range(s.n_robots):
            vis = visible(world, i)
            if s.sensor == "disk":
                explored |= vis
                sighted |= vis
                continue
            x, y = world.positions[i]
            ch, sh = math.cos(world.headings[i]), math.sin(world.headings[i])
            for ix, iy in np.argwhere(vis):
                p = sector_quality_at(ix + 0.5 - x, iy + 0.5 - y, ch, sh, s.vision_radius,
                                      s.sensor_half_angle)  # fmt: skip
                sighted[ix, iy] |= p > 0.0
                if p > 0.0 and not explored[ix, iy]:
                    quality[ix, iy] = 1.0 - (1.0 - quality[ix, iy]) * (1.0 - p)
                    explored[ix, iy] |= quality[ix, iy] >= s.sector_coverage_threshold
        got = world.interior(K.EXPLORED) != 0
        assert np.array_equal(got, explored), (t, np.argwhere(got != explored)[:5])
        assert np.array_equal(world.interior(K.FRONTIER) != 0, R.frontier(explored, free))
        assert world.explored_count == explored.sum()
        found = world.mine_finder >= 0
        cells = world.mine_cells
        assert sighted[cells[found, 0], cells[found, 1]].all()  # no mine found out of sight
        if s.sensor == "disk":  # ... and every mine in sight is found
            assert (found == explored[cells[:, 0], cells[:, 1]]).all()


@pytest.mark.parametrize("seed", range(6))
def test_an_open_map_senses_as_without_line_of_sight(seed):
    """Nothing to hide behind: with and without line of sight every plane and count agree to the
    bit (the full scan with line of sight, the incremental one without)."""
    rng = np.random.default_rng(seed)
    s = Scenario(width=50, height=40, n_robots=4, n_mines=40, vision_radius=8.0,
                 sensor=["disk", "sector"][seed % 2], obs_local_size=8, obs_global_size=8)  # fmt: skip
    worlds = [OneWorld(s.replace(line_of_sight=los), pad=4, global_size=8) for los in (False, True)]
    for w in worlds:
        w.reset(np.random.default_rng(seed))
    for _ in range(25):
        c = controls(s, rng)
        records = [w.step(c) for w in worlds]
        a, b = (w.world for w in worlds)
        assert np.array_equal(a.planes, b.planes) and np.array_equal(a.gplanes, b.gplanes)
        assert np.array_equal(a.mine_finder, b.mine_finder)
        assert (records[0].new_cells == records[1].new_cells).all()


def sealed_room_map(tmp_path):
    blocked = np.zeros((60, 40), bool)
    blocked[35:50, 10:30] = True
    blocked[37:48, 12:28] = False  # a room 11 x 16 inside walls two cells thick, no door
    path = tmp_path / "sealed.npy"
    np.save(path, blocked)
    room = np.zeros_like(blocked)
    room[37:48, 12:28] = True
    return path, room


@pytest.mark.parametrize("sensor", ["disk", "sector"])
def test_a_sealed_room_is_never_seen(tmp_path, sensor):
    """Robots circling a sealed room within sensing range of all of it: with line of sight no cell
    of it is explored, no mine in it found, no frontier and no gain rises in it, and no robot's
    own map holds any of it; without, they all do."""
    path, room = sealed_room_map(tmp_path)
    n = int((~np.load(path)).sum())  # a mine on every free cell, the room's too
    for los in (True, False):
        s = Scenario(map_file=str(path), n_robots=3, start_positions=((20, 20), (55, 5), (55, 35)),
                     n_mines=n, vision_radius=25.0, sensor=sensor, line_of_sight=los,
                     sensor_half_angle=math.pi, comm_range=100.0, vig_mode="unit",
                     obs_local_size=8, obs_global_size=8)  # fmt: skip
        world = OneWorld(s, pad=4, global_size=8)
        world.reset(np.random.default_rng(0))
        w = world.world
        in_room = room[w.mine_cells[:, 0], w.mine_cells[:, 1]]
        rng = np.random.default_rng(1)
        for _ in range(60):
            world.step(np.column_stack([rng.uniform(-1, 1, 3), np.full(3, 2.0)]))
        inside = (world.interior(K.EXPLORED) != 0)[room]
        if los:
            assert not inside.any()
            assert not (world.interior(K.FRONTIER) != 0)[room].any()
            assert not (w.mine_finder[in_room] >= 0).any()
            assert not (world.interior(K.MINES) != 0)[room].any()
            # the gain rises only around mines found (unit mode: a Gaussian at each), none inside
            gaussians = np.array(w.gain.gaussians).reshape(-1, 4)
            assert not room[gaussians[:, 0].astype(int), gaussians[:, 1].astype(int)].any()
            for i in range(3):
                assert not (w.knowledge.interior(i, K.EXPLORED) != 0)[room].any()
                assert (w.knowledge.mines[i][in_room] < 0).all()
        else:
            assert inside.mean() > 0.5 and (w.mine_finder[in_room] >= 0).any()


def test_the_env_observes_only_what_was_seen(tmp_path):
    """Through the PettingZoo env: the explored channel of a robot's crop holds nothing of a
    sealed room in it with line of sight, and most of it without."""
    import mrcov_env
    from mrcov_env.observations import CHANNELS

    path, room = sealed_room_map(tmp_path)
    size = 64
    for los in (True, False):
        env = mrcov_env.parallel_env("thesis-multi5", map_file=str(path), n_robots=2,
                                     start_positions=((20, 20), (55, 20)), n_mines=0,
                                     vision_radius=25.0, line_of_sight=los, obs_local_size=size,
                                     obs_global_size=8, max_steps=30)  # fmt: skip
        obs, _ = env.reset(seed=0)
        for _ in range(5):
            obs, *_ = env.step({a: np.zeros(1, np.float32) for a in env.agents})
        assert env.world.explored[room].any() != los
        local = obs[env.possible_agents[0]]["local"][CHANNELS.index("explored")]
        x0, y0 = np.floor(env.world.positions[0]).astype(int) - size // 2
        cells = np.argwhere(room) - (x0, y0)
        seen = local[cells[:, 0], cells[:, 1]] != 0  # the room lies inside this crop
        assert (seen.mean() > 0.5) != los


@pytest.mark.parametrize("episode", range(8))
def test_each_robots_map_holds_what_it_saw_or_was_told(tmp_path, monkeypatch, episode):
    """Limited communication with line of sight: tests/test_knowledge.py's history of meetings
    on random floor plans, a robot's own footprint being what it had in sight."""
    plain = test_knowledge.footprint

    def in_sight(world, i):
        blocked = ~world.free
        return {c for c in plain(world, i) if R.sees(blocked, world.positions[i], c)}

    def scenario(rng):
        return map_scenario(tmp_path, rng, n_robots=int(rng.integers(2, 6)),
                            comm_range=float(rng.uniform(3.0, 25.0)),
                            comm_every=int(rng.integers(1, 4)),
                            comm_hops=[None, 1, 2][int(rng.integers(3))])  # fmt: skip

    monkeypatch.setattr(test_knowledge, "footprint", in_sight)
    monkeypatch.setattr(test_knowledge, "random_scenario", scenario)
    test_knowledge.test_knowledge_matches_the_history_of_meetings(episode)


@pytest.mark.parametrize(
    "overrides",
    [{}, {"sensor": "sector"}, {"comm_range": 60.0, "radio": "multiwall"},
     {"comm_range": 60.0, "radio": "line_of_sight", "sensor": "sector", "comm_hops": 1}],
    ids=lambda ov: ",".join(f"{k}={v}" for k, v in ov.items()) or "disk",
)  # fmt: skip
def test_the_batched_env_matches_single_envs(overrides):
    """Line of sight and the radio models in the engine's K worlds (on numba's threads: K = 4) as
    in K single envs, to the bit."""
    from test_batched import assert_matches_single_envs

    assert_matches_single_envs("office-5", k=4, steps=10, max_steps=6, line_of_sight=True,
                               **overrides)  # fmt: skip
