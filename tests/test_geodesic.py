"""The geodesic distance field, partition and waypoint (baselines/geodesic.py) and the
obstacle-aware controllers (docs/controllers.md §4a)."""

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

import mrcov_env
from baselines import geodesic as geo
from baselines import make_policy
from mrcov_cli.args import parse_policy_spec
from mrcov_env.core import kernels as K
from mrcov_env.scenario import Scenario, blocked_cells


def random_map(rng, w=None, h=None):
    """A random grid: blocked cells, short walls and circular obstacles; robots in free cells."""
    w = w or int(rng.integers(8, 40))
    h = h or int(rng.integers(8, 40))
    blocked = rng.random((w, h)) < rng.uniform(0.0, 0.25)
    for _ in range(rng.integers(0, 4)):  # walls
        x, y = rng.integers(0, w), rng.integers(0, h)
        if rng.random() < 0.5:
            blocked[x, y : y + rng.integers(3, h + 1)] = True
        else:
            blocked[x : x + rng.integers(3, w + 1), y] = True
    circles = tuple(
        (float(rng.uniform(0, w)), float(rng.uniform(0, h)), float(rng.uniform(0.5, 4)))
        for _ in range(rng.integers(0, 3))
    )
    free = ~(blocked | blocked_cells(w, h, circles))
    cells = np.argwhere(free)
    n = int(rng.integers(1, 5))
    if len(cells) < n:
        return None
    pick = cells[rng.choice(len(cells), n, replace=False)]
    P = pick + rng.uniform(0.05, 0.95, pick.shape)
    return free, circles, P


def reference_field(field, P):
    """scipy Dijkstra on the free-cell graph of ``field.codes`` (octile steps, no corner cutting,
    wall_cost into NEAR cells) with one extra node per robot joined to the cells it sees."""
    codes = field.codes
    wp, hp = codes.shape
    nc = codes.size
    rows, cols, wts = [], [], []
    for x in range(1, wp - 1):
        for y in range(1, hp - 1):
            if codes[x, y] == geo.BLOCKED:
                continue
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    nx, ny = x + dx, y + dy
                    if (dx, dy) == (0, 0) or codes[nx, ny] == geo.BLOCKED:
                        continue
                    if dx and dy and geo.BLOCKED in (codes[nx, y], codes[x, ny]):
                        continue
                    step = math.sqrt(2.0) if dx and dy else 1.0
                    rows.append(x * hp + y)
                    cols.append(nx * hp + ny)
                    wts.append(step * (field.wall_cost if codes[nx, ny] == geo.NEAR else 1.0))
    n = len(P)
    for i, p in enumerate(P):
        mark = np.zeros(nc, np.int64)
        seen = np.empty(nc, np.int64)
        k = geo._visible(codes, hp, p[0], p[1], mark, 2, np.empty(nc, np.int64), seen)
        for c in seen[:k]:
            x, y = divmod(int(c), hp)
            rows.append(nc + i)
            cols.append(c)
            wts.append(math.hypot(x - 0.5 - p[0], y - 0.5 - p[1]))
    graph = coo_matrix((wts, (rows, cols)), shape=(nc + n, nc + n)).tocsr()
    d = dijkstra(graph, directed=True, indices=np.arange(nc, nc + n))[:, :nc]  # (N, cells)
    return d.reshape(n, wp, hp)[:, 1:-1, 1:-1]


def test_field_matches_scipy_dijkstra_on_random_maps():
    rng = np.random.default_rng(0)
    checked = 0
    while checked < 60:
        case = random_map(rng)
        if case is None:
            continue
        free, circles, P = case
        field = geo.GeodesicField(free, circles)
        field.compute(P)
        dist, owner = field.grids()
        ref = reference_field(field, P)
        best = ref.min(axis=0)
        np.testing.assert_allclose(dist, best, rtol=1e-12, atol=1e-12)
        reached = np.isfinite(best)
        assert ((owner >= 0) == reached).all()
        # the owner is the nearest robot, ties to the lower index
        second = np.sort(ref, axis=0)[1] if len(P) > 1 else np.full_like(best, np.inf)
        with np.errstate(invalid="ignore"):  # inf - inf where unreached
            clear_win = reached & (second - best > 1e-9)
        assert (owner[clear_win] == ref.argmin(axis=0)[clear_win]).all()
        checked += 1


def test_seen_cells_are_in_line_of_sight():
    """Seeds take the straight-line distance, so every seen cell's segment must avoid blocked
    cells (dense sampling)."""
    rng = np.random.default_rng(1)
    for _ in range(40):
        case = random_map(rng)
        if case is None:
            continue
        free, circles, P = case
        field = geo.GeodesicField(free, circles)
        nc = field.codes.size
        for p in P:
            seen = np.empty(nc, np.int64)
            k = geo._visible(field.codes, field.hp, p[0], p[1], np.zeros(nc, np.int64), 2,
                             np.empty(nc, np.int64), seen)  # fmt: skip
            for c in seen[1:k]:
                x, y = divmod(int(c), field.hp)
                assert segment_free(free, p, (x - 0.5, y - 0.5), start_cell_ok=True)


def segment_free(free, a, b, start_cell_ok=False, samples=4001):
    t = np.linspace(0.0, 1.0, samples)[:, None]
    pts = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    ij = np.floor(pts).astype(int)
    if start_cell_ok:
        ij = ij[(ij != np.floor(a).astype(int)).any(axis=1)]
    inside = (ij >= 0).all(axis=1) & (ij[:, 0] < free.shape[0]) & (ij[:, 1] < free.shape[1])
    return bool(inside.all() and free[ij[:, 0], ij[:, 1]].all())


def test_empty_map_field_is_euclidean_and_partition_is_voronoi():
    rng = np.random.default_rng(2)
    for _ in range(20):
        w, h = rng.integers(10, 80, 2)
        P = rng.uniform(0, 1, (int(rng.integers(1, 8)), 2)) * (w, h)
        field = geo.GeodesicField(np.ones((w, h), bool))
        field.compute(P)
        dist, owner = field.grids()
        centres = np.stack(np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5, indexing="ij"), -1)
        d = np.sqrt(((centres[None] - P[:, None, None, :]) ** 2).sum(-1))
        np.testing.assert_allclose(dist, d.min(axis=0), rtol=0, atol=1e-12)
        voronoi = K.voronoi_labels(P, int(w), int(h), 1.0)
        srt = np.sort(d, axis=0)
        tie = srt[1] - srt[0] <= 1e-9 if len(P) > 1 else np.zeros((w, h), bool)
        assert (owner[~tie] == voronoi[~tie]).all()


def test_targets_stop_early_with_the_same_values():
    rng = np.random.default_rng(3)
    case = None
    while case is None:
        case = random_map(rng, 40, 40)
    free, circles, P = case
    field = geo.GeodesicField(free, circles)
    field.compute(P)
    full_d, full_o = field.grids()
    cells = np.argwhere(free)[::7]
    field.compute(P, targets=cells)
    np.testing.assert_array_equal(field.distance(cells), full_d[cells[:, 0], cells[:, 1]])
    np.testing.assert_array_equal(field.owner(cells), full_o[cells[:, 0], cells[:, 1]])


def test_a_repeated_compute_keeps_the_field_and_any_change_recomputes(monkeypatch):
    """``compute`` skips the kernel only when positions, sources and targets all equal the last
    call's; after every call of a random sequence the field equals a fresh field's."""
    rng = np.random.default_rng(4)
    case = None
    while case is None:
        case = random_map(rng, 40, 40)
    free, circles, P = case
    field = geo.GeodesicField(free, circles)
    runs = []
    kernel = geo.field_kernel
    monkeypatch.setattr(geo, "field_kernel", lambda *a: runs.append(1) or kernel(*a))
    cells = np.argwhere(free)
    calls = []
    for _ in range(30):
        if calls and rng.random() < 0.5:
            p, src, tg = calls[-1]  # the same inputs again, as fresh arrays
            p, src, tg = (p.copy(), None if src is None else src.copy(),
                          None if tg is None else tg.copy())  # fmt: skip
        else:
            p = P + rng.integers(-1, 2, P.shape) * (rng.random() < 0.5)
            src = None if rng.random() < 0.5 else rng.random(len(P)) < 0.7
            src = None if src is not None and src.all() else src  # None: every robot
            tg = None if rng.random() < 0.3 else cells[rng.random(len(cells)) < 0.2]
        before = len(runs)
        field.compute(p, sources=src, targets=tg)
        repeat = bool(calls) and all(
            (a is None) == (b is None) and (a is None or np.array_equal(a, b))
            for a, b in zip(calls[-1], (p, src, tg), strict=True)
        )
        assert len(runs) - before == (0 if repeat else 1)
        calls.append((p, src, tg))
        fresh = geo.GeodesicField(free, circles)
        fresh.compute(p, sources=src, targets=tg)
        probe = cells if tg is None else tg
        np.testing.assert_array_equal(field.distance(probe), fresh.distance(probe))
        np.testing.assert_array_equal(field.owner(probe), fresh.owner(probe))
        reached = probe[fresh.owner(probe) >= 0]  # an unreached cell's bearing is undefined
        np.testing.assert_array_equal(field.bearings(reached), fresh.bearings(reached))


def test_waypoint_is_free_and_in_line_of_sight():
    rng = np.random.default_rng(4)
    n_checked = 0
    while n_checked < 400:
        case = random_map(rng)
        if case is None:
            continue
        free, circles, P = case
        field = geo.GeodesicField(free, circles)
        field.compute(P)
        _, owner = field.grids()
        for i, p in enumerate(P):
            region = np.argwhere(owner == i)
            for cell in region[rng.choice(len(region), min(5, len(region)), replace=False)]:
                wp = field.waypoint(i, cell)
                assert wp is not None
                ix, iy = np.floor(wp).astype(int)
                assert free[ix, iy] or (ix, iy) == tuple(np.floor(p).astype(int))
                assert segment_free(free, p, wp, start_cell_ok=True)
                for ox, oy, r in circles:
                    if math.hypot(p[0] - ox, p[1] - oy) > r:
                        assert geo_segment_distance(p, wp, (ox, oy)) >= r - 1e-9
                n_checked += 1


def geo_segment_distance(a, b, o):
    a, b, o = map(np.asarray, (a, b, o))
    ab = b - a
    t = np.clip(np.dot(o - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(a + t * ab - o))


def test_clear_fraction_against_sampling():
    rng = np.random.default_rng(5)
    for _ in range(300):
        case = random_map(rng)
        if case is None:
            continue
        free, _, P = case
        a = P[0]
        b = rng.uniform(0, 1, 2) * free.shape
        t = geo.clear_fraction(free, np.zeros((0, 3)), a[0], a[1], b[0], b[1])
        end = a + t * (b - a)
        if t == 1.0:
            assert segment_free(free, a, b, start_cell_ok=True)
        else:  # the clear prefix is free, and a little farther is not
            assert segment_free(free, a, a + (t - 1e-6) * (b - a), start_cell_ok=True)
            beyond = a + min(1.0, t + 1e-3) * (b - a)
            assert not segment_free(free, a, beyond, start_cell_ok=True) or t == 0.0, end


# ---------------------------------------------------------------------------- controllers
def wall_with_gap() -> Scenario:
    """A 90 x 40 m map split by a wall of touching circular obstacles at x = 45, with one 6 m gap
    near the top; three robots start left of it, sensing 8 m."""
    wall = tuple((45.0, float(y), 2.0) for y in np.arange(1.0, 30.0, 3.0))
    wall += ((45.0, 39.0, 2.0),)
    return Scenario(width=90, height=40, n_robots=3, start_positions=((10.0, 8.0), (10.0, 20.0),
                    (10.0, 32.0)), start_jitter=0.0, vision_radius=8.0, speed=2.0, n_mines=5,
                    obstacles=wall, speed_control=True, max_steps=600)  # fmt: skip


def run(policy, scenario, seed=0):
    env = mrcov_env.parallel_env(scenario)
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    blocked_steps = steps = 0
    while env.agents:
        obs, *_ = env.step(policy.act(obs, env.world))
        blocked_steps += int(env.unwrapped._world._blocked.sum())
        steps += 1
    return env.world.coverage, steps, blocked_steps


@pytest.mark.parametrize("name", ["discoverage", "vig", "nearest-frontier"])
def test_geodesic_robots_pass_the_gap_and_never_press_a_wall(name):
    cov, steps, blocked = run(make_policy(name, geodesic=True), wall_with_gap())
    assert cov == 1.0 and steps < 600
    assert blocked == 0


def test_euclidean_discoverage_gets_stuck_behind_the_wall():
    """The case the geodesic variant fixes: the robot whose Voronoi frontier lies behind the wall
    heads at it in a straight line; obstacle avoidance (B4) stops it short, and it stays there."""
    cov, steps, _ = run(make_policy("discoverage"), wall_with_gap())
    assert cov < 1.0 and steps == 600


@pytest.mark.parametrize("idle_mode", ["stop", "lloyd", "global"])
def test_geodesic_idle_modes_cover_and_are_deterministic(idle_mode):
    a = run(make_policy("discoverage", geodesic=True, idle_mode=idle_mode), wall_with_gap(), 3)
    b = run(make_policy("discoverage", geodesic=True, idle_mode=idle_mode), wall_with_gap(), 3)
    assert a == b and a[0] == 1.0


def test_geodesic_fast_and_exact_choose_the_same():
    s = wall_with_gap()
    env = mrcov_env.parallel_env(s)
    obs, _ = env.reset(seed=1)
    fast = make_policy("discoverage", geodesic=True)
    exact = make_policy("discoverage", geodesic=True, evaluation="exact")
    for p in (fast, exact):
        p.reset(env, 1)
    while env.agents:
        a, b = fast.act(obs, env.world), exact.act(obs, env.world)
        assert all(np.array_equal(a[k], b[k]) for k in a)
        obs, *_ = env.step(a)


def test_geodesic_on_an_open_map_covers_like_euclidean():
    """No obstacles: same field as the Euclidean one, so the same coverage (headings differ only
    by the waypoint's continuous bearing against the 72 candidates)."""
    s = wall_with_gap().replace(obstacles=())
    assert run(make_policy("discoverage", geodesic=True), s)[0] == 1.0


def test_geodesic_parameter_checks_and_cli_spec():
    assert make_policy("discoverage", geodesic=True).geodesic is True
    assert make_policy("vig", geodesic=True).geodesic is True
    assert make_policy("nearest-frontier", geodesic=True).geodesic is True
    assert make_policy("discoverage").geodesic is False
    assert parse_policy_spec("discoverage:geodesic=true") == ("discoverage", {"geodesic": True})
    for name in ("discoverage", "vig", "nearest-frontier"):
        with pytest.raises(TypeError, match="geodesic"):
            make_policy(name, geodesic="yes")
    for name in ("discoverage", "vig", "nearest-frontier"):  # §4b: supported since issue 24
        assert make_policy(name, geodesic=True, collision_avoidance=True).collision_avoidance
    with pytest.raises(TypeError, match="collision_avoidance"):
        make_policy("nearest-frontier", collision_avoidance="yes")
    with pytest.raises(ValueError, match="collision_radius"):
        make_policy("nearest-frontier", collision_avoidance=True, collision_radius=0.0)


def test_maps_experiment_counts_pressing_and_replaces_only_its_section(tmp_path):
    from experiments.maps import HEADING, PressCounter, write_section

    straight = PressCounter(make_policy("nearest-frontier"))
    run(straight, wall_with_gap())
    geodesic = PressCounter(make_policy("nearest-frontier", geodesic=True))
    run(geodesic, wall_with_gap())
    assert straight.pressed[0] > 100 and geodesic.pressed == [0]

    report = tmp_path / "report.md"
    report.write_text("# Title\n\n## Other\n\ntext\n")
    write_section(report, f"{HEADING}\n\nfirst\n")
    write_section(report, f"{HEADING}\n\nsecond\n")
    assert report.read_text() == f"# Title\n\n## Other\n\ntext\n\n{HEADING}\n\nsecond\n"
    report.write_text(f"# T\n\n{HEADING}\n\nold\n\n## Next\n\nkept\n")
    write_section(report, f"{HEADING}\n\nnew\n")
    assert report.read_text() == f"# T\n\n{HEADING}\n\nnew\n\n## Next\n\nkept\n"


def zigzag_corridor(tmp_path) -> Scenario:
    """A 60 x 40 m map-file (.npy) corridor, 4 m wide, folding back twice; two robots start at
    its west end, sensing 6 m (the folds are 20 m apart, so nothing is seen through a wall)."""
    walls = np.ones((60, 40), bool)
    walls[2:56, 4:8] = False  # south leg, west to east
    walls[52:56, 4:36] = False  # east leg, north
    walls[4:56, 32:36] = False  # north leg, back west
    walls[4:8, 16:36] = False  # a dead end south from the north leg's west end
    path = tmp_path / "zigzag.npy"
    np.save(path, walls)
    return Scenario(map_file=str(path), n_robots=2, start_positions=((4.0, 6.0), (8.0, 6.0)),
                    start_jitter=0.0, vision_radius=6.0, speed=2.0, n_mines=3,
                    speed_control=True, max_steps=400)  # fmt: skip


@pytest.mark.parametrize("name", ["discoverage", "vig", "nearest-frontier"])
def test_geodesic_robots_never_press_a_wall_in_a_corridor(name, tmp_path):
    s = zigzag_corridor(tmp_path)
    cov, steps, blocked = run(make_policy(name, geodesic=True), s)
    assert cov == 1.0 and steps < 400
    assert blocked == 0
    cov, steps, blocked = run(make_policy(name), s)  # the straight-line controller presses
    assert cov < 1.0 and blocked > 100
