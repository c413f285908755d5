"""Scripted controllers (baselines/): registry, actions, coverage, the fast DisCoverage evaluation,
collision and obstacle avoidance, gradients, lawnmower geometry, determinism."""

import math

import numpy as np
import pytest

import mrcov_env
from baselines import POLICIES, make_policy
from baselines.discoverage import (
    NO_CANDIDATE,
    NO_CELLS,
    add_mine_gain,
    candidate_headings,
    segment_distance,
)
from baselines.discoverage_reference import (
    choose_heading,
    exact_log_scores,
    score_bounds,
    select_from_log_scores,
)
from baselines.gradient import (
    disk_gradient,
    disk_objective,
    grid_sampler,
    sector_gradient,
    sector_objective,
)
from baselines.lawnmower import lane_positions, strip_waypoints
from mrcov_env.core.geometry import wrap_angles
from mrcov_env.evaluation import Policy

# A smaller world keeps the coverage runs fast (each well under a second).
SMALL = dict(
    width=150,
    height=150,
    n_robots=3,
    vision_radius=15.0,
    start_jitter=5.0,
    n_mines=30,
    max_steps=2000,
)
SEEDS = (0, 1, 2)
THETAS = candidate_headings(72)


def rollout(
    name, scenario="thesis-multi5", seed=0, params=None, until=None, record=False, **overrides
):
    """Run a policy through env.step; returns (env, steps, steps to 95 %, positions per step)."""
    env = mrcov_env.parallel_env(scenario, **overrides)
    obs, _ = env.reset(seed=seed)
    policy = make_policy(name, **(params or {}))
    policy.reset(env, seed)
    steps, t95, traj = 0, None, [env.world.positions]
    while env.agents and (until is None or steps < until):
        actions = policy.act(obs, env.world)
        obs, *_ = env.step(actions)
        steps += 1
        if t95 is None and env.world.coverage >= 0.95:
            t95 = steps
        if record:
            traj.append(env.world.positions)
    return env, steps, t95, np.array(traj)


# ---------------------------------------------------------------------------- registry
def test_registry_names():
    assert set(POLICIES) == {
        "discoverage",
        "vig",
        "gradient",
        "random",
        "lawnmower",
        "nearest-frontier",
        "boustrophedon",
    }
    for name, cls in POLICIES.items():
        policy = make_policy(name)
        assert isinstance(policy, cls) and isinstance(policy, Policy)


def test_unknown_name_lists_valid_ones():
    with pytest.raises(ValueError, match="discoverage") as info:
        make_policy("discoverge")
    assert "did you mean 'discoverage'" in str(info.value)
    assert "nearest-frontier" in str(info.value)


def test_unknown_parameter_lists_valid_ones():
    with pytest.raises(TypeError, match="idle_mode") as info:
        make_policy("discoverage", idle_mod="stop")
    assert "collision_avoidance" in str(info.value)
    with pytest.raises(TypeError, match="mode"):
        make_policy("random", speed=3)
    with pytest.raises(TypeError, match="valid parameters are geodesic"):
        make_policy("nearest-frontier", foo=1)


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("discoverage", {"idle_mode": "sleep"}),
        ("discoverage", {"gain": "dynamic"}),
        ("discoverage", {"n_headings": 0}),
        ("discoverage", {"sigma_theta": -1.0}),
        ("discoverage", {"evaluation": "approx"}),
        ("discoverage", {"mine_gain": -1.0}),
        ("discoverage", {"mine_gain": float("inf")}),
        ("vig", {"mine_gain_radius": 0.0}),
        ("vig", {"rho": float("nan")}),
        ("gradient", {"sensor": "cone"}),
        ("random", {"mode": "brownian"}),
        ("lawnmower", {"overlap": 0}),
    ],
)
def test_bad_parameter_values(name, params):
    with pytest.raises(ValueError, match=next(iter(params))):
        make_policy(name, **params)


def test_bad_parameter_types():
    with pytest.raises(TypeError, match="collision_avoidance"):
        make_policy("discoverage", collision_avoidance="yes")
    with pytest.raises(TypeError, match="n_headings"):
        make_policy("discoverage", n_headings=7.5)


# ---------------------------------------------------------------------------- actions
KINEMATICS = {
    "unicycle": {},
    "speed_control": {"speed_control": True},
    "holonomic": {"kinematics": "holonomic"},
    "discrete": {"discrete_turns": 9},
}


@pytest.mark.parametrize("kin", KINEMATICS)
@pytest.mark.parametrize("name", sorted(POLICIES))
def test_actions_in_space_for_every_live_agent(name, kin):
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL, **KINEMATICS[kin])
    obs, _ = env.reset(seed=3)
    policy = make_policy(name)
    policy.reset(env, 3)
    for _ in range(15):
        actions = policy.act(obs, env.world)
        assert set(actions) == set(env.agents)
        for agent, a in actions.items():
            space = env.action_space(agent)
            assert space.contains(a), (agent, a, space)
            if not kin == "discrete":
                assert a.dtype == np.float32
        obs, *_ = env.step(actions)


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_deterministic_given_seed(name):
    a = rollout(name, seed=7, until=40, record=True, **SMALL)[3]
    b = rollout(name, seed=7, until=40, record=True, **SMALL)[3]
    assert np.array_equal(a, b)


def test_random_depends_on_seed():
    a = rollout("random", seed=1, until=60, record=True, **SMALL)[3]
    b = rollout("random", seed=2, until=60, record=True, **SMALL)[3]
    assert not np.array_equal(a, b)


# ---------------------------------------------------------------------------- coverage
@pytest.fixture(scope="module")
def random_t95():
    return {seed: rollout("random", seed=seed, **SMALL)[2] or 10**9 for seed in SEEDS}


@pytest.mark.parametrize(
    ("name", "params", "overrides"),
    [
        ("discoverage", {}, {}),
        ("discoverage", {"idle_mode": "global"}, {}),
        ("discoverage", {"idle_mode": "lloyd"}, {}),
        ("discoverage", {"evaluation": "exact"}, {"speed_control": True}),
        ("vig", {}, {"mine_layout": "clustered"}),
        ("nearest-frontier", {}, {}),
        ("lawnmower", {}, {}),
        ("gradient", {}, {}),
        ("gradient", {}, {"kinematics": "holonomic"}),
    ],
)
def test_covers_and_beats_random(name, params, overrides, random_t95):
    for seed in SEEDS:
        env, steps, t95, _ = rollout(name, seed=seed, params=params, **SMALL, **overrides)
        assert env.world.coverage >= 0.95, (name, seed, env.world.coverage)
        assert t95 < random_t95[seed], (name, seed, t95, random_t95[seed])


def test_random_uniform_is_the_slowest():
    env, steps, t95, _ = rollout("random", params={"mode": "uniform"}, seed=0, until=300, **SMALL)
    ref = rollout("random", seed=0, until=300, **SMALL)[0]
    assert env.world.coverage < ref.world.coverage


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "params", "overrides"),
    [
        ("discoverage", {}, {}),
        ("vig", {}, {}),
        ("nearest-frontier", {}, {}),
        ("lawnmower", {}, {}),
        ("gradient", {}, {}),
        ("gradient", {}, {"kinematics": "holonomic"}),
    ],
)
def test_full_size_covers_and_beats_random(name, params, overrides):
    t_random = rollout("random", seed=0, max_steps=3000)[2]
    for seed in (0, 1):
        env, steps, t95, _ = rollout(name, seed=seed, params=params, start_jitter=5.0, **overrides)
        assert env.world.coverage >= 0.95 and t95 < t_random


@pytest.mark.slow
def test_gradient_sector_sensor_explores():
    env, steps, t95, _ = rollout(
        "gradient", seed=0, **SMALL, sensor="sector", kinematics="holonomic"
    )
    assert env.world.coverage >= 0.95


def test_prototype_figures():
    """Iterations to full coverage of docs/controllers.md §8b (thesis-multi5 line start, no jitter)."""
    assert rollout("discoverage", params={"idle_mode": "global"})[1] == 202
    assert rollout("lawnmower", speed_control=True)[1] == 179
    assert rollout("lawnmower", "thesis-single", speed_control=True)[1] == 641
    assert rollout("nearest-frontier", "thesis-single")[1] == 996


# ---------------------------------------------------------------------------- DisCoverage core
def _random_case(rng, case):
    """A robot, frontier-like cells, log Phi, current heading and allowed mask."""
    W = 300
    kind = case % 5
    if kind == 0:  # scattered cells
        p = rng.uniform(0, W, 2)
        cells = rng.integers(0, W, (int(rng.integers(1, 3000)), 2))
    elif kind in (1, 2):  # a ring: around a random centre, or centred on the robot (exact ties)
        g = np.stack(np.meshgrid(np.arange(W), np.arange(W), indexing="ij"), -1).reshape(-1, 2)
        c = rng.uniform(40, W - 40, 2) if kind == 1 else rng.integers(40, W - 40, 2) + 0.5
        r = rng.uniform(5, 40)
        d = np.hypot(*(g + 0.5 - c).T)
        cells = g[(d > r) & (d <= r + 1.5)]
        p = c + (rng.uniform(-0.7, 0.7, 2) * r if kind == 1 else 0.0)
    elif kind == 3:  # a handful of cells
        p = rng.uniform(0, W, 2)
        cells = rng.integers(0, W, (int(rng.integers(1, 6)), 2))
    else:  # far frontier: every linear weight underflows
        p = rng.uniform(0, 50, 2)
        cells = rng.integers(600, 1000, (int(rng.integers(1, 500)), 2))
    mu = rng.uniform(0, W, 2)
    logphi = -((cells + 0.5 - mu) ** 2).sum(1) / (2 * 50.0**2)
    if case % 3 == 0:
        logphi = logphi + np.log1p(rng.uniform(0, 2, len(cells)))
    if case % 7 == 0:
        logphi = np.zeros(len(cells))
    heading = THETAS[rng.integers(72)] if case % 2 else rng.uniform(-math.pi, math.pi)
    if case % 4 == 1:
        heading = heading + rng.normal(0, 1e-7)  # as after a float32 action
    allowed = np.ones(72, bool) if case % 3 else rng.random(72) < 0.6
    return p, cells, logphi, heading, allowed


def test_fast_heading_equals_exact_on_random_frontiers():
    rng = np.random.default_rng(2024)
    n_exact = []
    for case in range(400):
        p, cells, logphi, heading, allowed = _random_case(rng, case)
        k_fast, ne = choose_heading(p, heading, cells, logphi, allowed)
        k_exact, _ = choose_heading(p, heading, cells, logphi, allowed, evaluation="exact")
        k_ref = select_from_log_scores(
            exact_log_scores(p, cells, logphi, THETAS), allowed, THETAS, heading
        )
        assert k_fast == k_exact == k_ref, case
        n_exact.append(ne)
    assert np.mean(n_exact) < 4  # the refinement is rare: the bounds are tight


def test_fast_bounds_hold():
    rng = np.random.default_rng(5)
    for case in range(200):
        p, cells, logphi, _, _ = _random_case(rng, case)
        A, E, S = score_bounds(p, cells, logphi)
        assert np.all(np.abs(S - A) <= E)
        assert np.all(E <= 1e-2 * S.max())  # tight where it matters: near the best candidate


@pytest.mark.parametrize(
    ("name", "scenario", "params"),
    [
        ("discoverage", "thesis-collision6", {"collision_avoidance": True}),
        ("discoverage", "obstacles-5", {}),
        ("discoverage", "thesis-multi5", {"idle_mode": "global"}),
        ("vig", "clustered-5", {}),
    ],
)
def test_fast_and_exact_policies_act_alike_along_whole_runs(name, scenario, params):
    env = mrcov_env.parallel_env(scenario)
    obs, _ = env.reset(seed=1)
    fast = make_policy(name, **params)
    exact = make_policy(name, evaluation="exact", **params)
    fast.reset(env, 1)
    exact.reset(env, 1)
    while env.agents:
        a, b = fast.act(obs, env.world), exact.act(obs, env.world)
        assert all(np.array_equal(a[k], b[k]) for k in a), env.world.step_count
        obs, *_ = env.step(a)
    assert env.world.coverage == 1.0


def test_far_frontier_does_not_underflow():
    # 800 m away: exp(-d^2 / 2 rho^2) underflows to 0 for every cell, log weights do not.
    cells = np.array([[805, 5], [806, 5], [805, 6]])
    logphi = np.zeros(3)
    assert np.all(np.exp(-((cells + 0.5 - [5.0, 5.0]) ** 2).sum(1) / 200.0) == 0.0)
    k, _ = choose_heading([5.0, 5.0], math.pi / 2, cells, logphi)
    assert THETAS[k] == pytest.approx(0.0, abs=1e-12)
    assert np.isfinite(exact_log_scores([5.0, 5.0], cells, logphi, THETAS)).all()


def test_tie_breaks_to_current_heading_then_lowest_index():
    # four cells at +-45 and +-135 degrees around the robot: four exactly equal maxima
    cells = np.array([[110, 110], [89, 110], [110, 89], [89, 89]])
    p = np.array([100.0, 100.0])
    k, _ = choose_heading(p, 0.0, cells, np.zeros(4))
    assert math.degrees(THETAS[k]) == pytest.approx(-45.0)  # -45 and +45 equally close: lower k
    k, _ = choose_heading(p, 2.5, cells, np.zeros(4))
    assert math.degrees(THETAS[k]) == pytest.approx(135.0)


def test_decision_codes():
    assert choose_heading([1.0, 1.0], 0.0, np.zeros((0, 2), np.int64), np.zeros(0))[0] == NO_CELLS
    none = np.zeros(72, bool)
    assert choose_heading([1.0, 1.0], 0.0, [[5, 5]], [0.0], none)[0] == NO_CANDIDATE


def test_vig_reads_the_dynamic_gain():
    kw = dict(seed=0, until=150, record=True, **{**SMALL, "n_mines": 200}, mine_layout="clustered")
    env, _, _, a = rollout("vig", **kw)
    assert len(env.world.gain_gaussians) > 0
    b = rollout("discoverage", **kw)[3]
    assert not np.array_equal(a, b)
    no_mines = {**kw, "n_mines": 0}
    assert np.array_equal(rollout("vig", **no_mines)[3], rollout("discoverage", **no_mines)[3])


def test_mine_gain_matches_the_direct_sum_on_random_frontiers():
    """log(Phi + A sum exp(-d^2 / 2 s^2)) computed directly (no log-sum-exp) where it does not
    underflow; -inf (Phi = 0) stays -inf only where no found mine is near."""
    rng = np.random.default_rng(7)
    for _ in range(50):
        cells = rng.integers(0, 100, size=(rng.integers(1, 40), 2))
        found = rng.uniform(0, 100, size=(rng.integers(0, 10), 2))
        phi = rng.uniform(0.0, 1.0, len(cells)) * (rng.uniform(size=len(cells)) > 0.2)
        a, s = rng.uniform(1, 1000), rng.uniform(3, 30)
        with np.errstate(divide="ignore"):
            got = add_mine_gain(np.log(phi), cells, found, a, 1.0 / (2 * s * s))
        d2 = (((cells[:, None] + 0.5) - found[None]) ** 2).sum(-1)
        with np.errstate(divide="ignore"):
            want = np.log(phi + a * np.exp(-d2 / (2 * s * s)).sum(1))
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12, equal_nan=False)
    # Phi = e^-10000 and the term e^-40.5 * 1000: the term, though a direct sum would round
    far = add_mine_gain(np.array([-1e4]), np.array([[0, 0]]), np.array([[5.0, 5.0]]), 1e3, 1.0)
    assert far[0] == pytest.approx(math.log(1e3) - 40.5, abs=1e-12)


def test_mine_gain_turns_a_robot_to_the_frontier_beside_a_find():
    """Two frontier cells 20 m west and east of a robot heading north, equal Phi: a tie, settled
    by the lowest index (west, k = 0); a found mine beside the east one turns it east (k = 36)."""
    cells = np.array([[29, 49], [69, 49]])  # centres (29.5, 49.5) and (69.5, 49.5)
    flat = np.zeros(2)
    assert choose_heading([49.5, 49.5], math.pi / 2, cells, flat)[0] == 0
    pulled = add_mine_gain(flat, cells, np.array([[72.5, 49.5]]), 1000.0, 1.0 / 200.0)
    assert choose_heading([49.5, 49.5], math.pi / 2, cells, pulled)[0] == 36


def test_mine_gain_pulls_to_the_finds_and_is_off_at_zero():
    kw = dict(seed=0, until=150, record=True, **{**SMALL, "n_mines": 200}, mine_layout="clustered")
    plain = rollout("discoverage", **kw)[3]
    assert np.array_equal(rollout("discoverage", params={"mine_gain": 0}, **kw)[3], plain)
    env, _, _, pulled = rollout("discoverage", params={"mine_gain": 1000.0}, **kw)
    assert not np.array_equal(pulled, plain)
    no_mines = {**kw, "n_mines": 0}
    assert np.array_equal(
        rollout("discoverage", params={"mine_gain": 1000.0}, **no_mines)[3],
        rollout("discoverage", **no_mines)[3],
    )


def test_idle_stop_stands_still_under_speed_control():
    # The thesis's five robots: those whose Voronoi cell is explored stop (docs/controllers.md §1).
    env = mrcov_env.parallel_env("thesis-multi5", n_mines=0, speed_control=True)
    obs, _ = env.reset(seed=0)
    pol = make_policy("discoverage")
    pol.reset(env, 0)
    idle_seen = 0
    while env.agents:
        actions = pol.act(obs, env.world)
        before = env.world.positions
        stopped = pol.stopped.copy()
        obs, *_ = env.step(actions)
        after = env.world.positions
        idle_seen += stopped.sum()
        assert np.array_equal(before[stopped], after[stopped])
    assert idle_seen > 0


# ---------------------------------------------------------------------------- B3 / B4
def _min_spacing_after(traj, t0):
    d = np.sqrt(((traj[:, :, None] - traj[:, None, :]) ** 2).sum(-1))
    n = traj.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d[t0:].min()


def test_collision_avoidance_keeps_robots_apart():
    env, steps, _, with_ca = rollout(
        "discoverage", "thesis-collision6", params={"collision_avoidance": True}, record=True
    )
    assert env.world.coverage == 1.0
    rc = env.world.scenario.collision_distance
    assert _min_spacing_after(with_ca, 10) >= rc  # docs/controllers.md §8b: 22.9 m
    without = rollout("discoverage", "thesis-collision6", record=True)[3]
    assert _min_spacing_after(without, 10) < rc  # 2.3 m
    assert len(with_ca) - 1 == 225 and len(without) - 1 == 202  # docs/controllers.md §8b


def test_segment_distance():
    a, b = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    pts = np.array([[5.0, 3.0], [-4.0, 3.0], [13.0, -4.0], [2.0, 0.0]])
    assert np.allclose(segment_distance(pts, a, b), [3.0, 5.0, 5.0, 0.0])
    assert np.allclose(segment_distance(pts, a, a), np.hypot(pts[:, 0], pts[:, 1]))


def _obstacle_clearance(traj, obstacles):
    """Per move of a robot that moved: the smallest distance of its path to an obstacle's rim."""
    a, b = traj[:-1], traj[1:]
    moved = np.linalg.norm(b - a, axis=-1) > 0
    d = segment_distance(obstacles[None, None, :, :2], a[:, :, None, :], b[:, :, None, :])
    return (d - obstacles[:, 2]).min(axis=-1)[moved]


def test_obstacle_avoidance_never_touches_an_obstacle():
    env, steps, _, traj = rollout("discoverage", "obstacles-5", record=True)
    obstacles = np.array(env.world.scenario.obstacles)
    assert env.world.coverage == 1.0
    assert _obstacle_clearance(traj, obstacles).min() > 0.0  # margin 1 m: 1.01 m here
    env, steps, _, traj = rollout(
        "discoverage", "obstacles-5", params={"obstacle_avoidance": False}, record=True
    )
    assert _obstacle_clearance(traj, obstacles).min() < 1e-3  # runs into obstacles


# ---------------------------------------------------------------------------- B5 gradients
def test_sector_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    for _ in range(4):
        P = rng.uniform(15, 45, (3, 2))
        H = rng.uniform(-math.pi, math.pi, 3)
        phi = rng.uniform(0, 1, (60, 60)) * (rng.random((60, 60)) < 0.7)
        R, Theta = 12.0, float(rng.uniform(0.3, 2.5))
        for i in range(3):
            g = sector_gradient(i, P, H, phi, R, Theta)
            fd = []
            for j in range(3):
                h = 1e-6
                Pp, Hp, Pm, Hm = P.copy(), H.copy(), P.copy(), H.copy()
                if j < 2:
                    Pp[i, j] += h
                    Pm[i, j] -= h
                else:
                    Hp[i] += h
                    Hm[i] -= h
                fd.append(
                    (
                        sector_objective(Pp, Hp, phi, R, Theta)
                        - sector_objective(Pm, Hm, phi, R, Theta)
                    )
                    / (2 * h)
                )
            assert np.allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_disk_gradient_matches_finite_differences():
    def phi_fn(x):
        return np.exp(
            -((x[..., 0] - 30) ** 2 + (x[..., 1] - 25) ** 2) / (2 * 15.0**2)
        ) + 0.1 * np.sin(x[..., 0] / 7)

    P = np.array([[20.0, 30.0]])
    g = disk_gradient(0, P, 10.0, phi_fn)
    h = 1e-3
    fd = [
        (disk_objective(0, P + h * e, 10.0, phi_fn) - disk_objective(0, P - h * e, 10.0, phi_fn))
        / (2 * h)
        for e in np.eye(2)[:, None, :]
    ]
    assert np.allclose(g[:2], fd, rtol=1e-4)
    assert g[2] == 0.0


def test_disk_gradient_with_a_neighbour_is_the_union_area_derivative():
    # phi = 1: F = area of the union; d(area)/d(distance) = sqrt(4 R^2 - D^2), away from the other
    R, D = 10.0, 12.0
    P = np.array([[50.0, 50.0], [50.0 + D, 50.0]])
    g = disk_gradient(0, P, R, lambda x: np.ones(x.shape[:-1]), n_boundary=20000)
    assert g[0] == pytest.approx(-math.sqrt(4 * R * R - D * D), rel=1e-3)
    assert g[1] == pytest.approx(0.0, abs=1e-6)


def test_grid_sampler():
    phi = np.arange(12.0).reshape(3, 4)
    fn = grid_sampler(phi)
    assert fn(np.array([[0.2, 0.9], [2.99, 3.5], [-0.1, 1.0], [1.0, 4.0]])).tolist() == [
        0.0,
        11.0,
        0.0,
        0.0,
    ]


# ---------------------------------------------------------------------------- S1 / S2
def test_lane_geometry():
    s = 0.95 * 2 * 20
    lanes = lane_positions(0.0, 300.0, s)
    assert lanes.tolist() == pytest.approx([19, 57, 95, 133, 171, 209, 247, 281])
    assert lane_positions(0.0, 60.0, s).tolist() == pytest.approx([19, 41])
    assert lane_positions(0.0, 30.0, s).tolist() == pytest.approx([15])
    wps = strip_waypoints(0.0, 60.0, 300.0, s)
    assert wps.tolist() == [[19, 1], [19, 299], [41, 299], [41, 1]]


@pytest.mark.parametrize(
    "overrides",
    [{}, {"speed_control": True}, {"kinematics": "holonomic"}, {"n_robots": 1}, {"n_robots": 7}],
)
def test_lawnmower_leaves_no_gap(overrides):
    kw = {"n_mines": 0, "max_steps": 3000, **overrides}
    env, steps, _, _ = rollout("lawnmower", **kw)
    assert env.world.coverage == 1.0  # terminated by full coverage, not by the sweep's end
    assert steps < 3000


def test_lawnmower_warns_on_gappy_spacing():
    env = mrcov_env.parallel_env("thesis-multi5")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="gaps"):
        make_policy("lawnmower", overlap=1.2).reset(env, 0)


def test_random_bounce_keeps_heading_until_the_edge():
    env = mrcov_env.parallel_env("thesis-multi5", n_mines=0)
    obs, _ = env.reset(seed=0)
    s = env.world.scenario
    pol = make_policy("random")
    pol.reset(env, 0)
    changes = 0
    for _ in range(300):
        p, h = env.world.positions, env.world.headings
        obs, *_ = env.step(pol.act(obs, env.world))
        changed = np.abs(wrap_angles(env.world.headings - h)) > 1e-5
        ahead = p + s.speed * np.column_stack([np.cos(h), np.sin(h)])
        leaves = ((ahead < 0) | (ahead > [s.width, s.height])).any(axis=1)
        assert not (changed & ~leaves).any()
        changes += changed.sum()
    assert changes > 0
