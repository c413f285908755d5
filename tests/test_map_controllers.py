"""Controllers on maps (issue 24, item 4): the path-following controllers with collision avoidance
(docs/controllers.md §4b) and the boustrophedon coverage planner (S4)."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import mrcov_env
from baselines import geodesic as geo
from baselines import make_policy
from baselines.coverage_planner import (
    BoustrophedonPlanner,
    Plan,
    column_runs,
    decompose,
    densify,
    sweep_radius,
)
from mrcov_env.actions import ActionCodec
from mrcov_env.core.walls import wall_hit
from mrcov_env.evaluation import evaluate

GEODESIC = ("discoverage", "vig", "nearest-frontier")


def run(policy, scenario, seed=0, steps=None, **overrides):
    """Coverage curve, robot-steps stopped by a wall, and the env after the episode."""
    env = mrcov_env.parallel_env(scenario, **overrides)
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    curve, blocked = [env.world.coverage], 0
    while env.agents and (steps is None or len(curve) <= steps):
        obs, *_ = env.step(policy.act(obs, env.world))
        blocked += int(env.unwrapped._world._blocked.sum())
        curve.append(env.world.coverage)
    return np.array(curve), blocked, env


# ---------------------------------------------------------------------------- §4b avoidance
@pytest.mark.parametrize("name", GEODESIC)
def test_avoidance_on_office_means_fewer_collisions_and_about_the_same_coverage(name):
    """office-5 with a 10 m collision distance (the preset's 1 m is never violated), ±5 m start
    jitter, seeds 0-2: fewer collision robot-steps with avoidance, every run still complete and
    not much slower."""
    overrides = {"collision_distance": 10.0, "start_jitter": 5.0}
    res = {}
    for ca in (False, True):
        policy = make_policy(name, geodesic=True, collision_avoidance=ca)
        res[ca] = evaluate(policy, "office-5", [0, 1, 2], overrides=overrides)
    assert all(r.final_coverage == 1.0 for rs in res.values() for r in rs)
    coll = {ca: sum(r.collisions for r in rs) for ca, rs in res.items()}
    assert coll[True] < 0.7 * coll[False], coll
    t100 = {ca: np.mean([r.t100 for r in rs]) for ca, rs in res.items()}
    assert t100[True] <= 1.25 * t100[False], t100


@pytest.mark.parametrize("speed_control", [False, True])
@pytest.mark.parametrize("name", GEODESIC)
def test_avoiding_robots_are_not_stuck_against_walls(name, speed_control):
    """The hardest case for the avoidance, a 20 m collision distance in 12 m corridors: the robots
    still complete office-5, coverage grows in every 30 steps until then, and no robot-step is
    stopped by a wall."""
    policy = make_policy(name, geodesic=True, collision_avoidance=True)
    curve, blocked, _ = run(policy, "office-5", collision_distance=20.0,
                            speed_control=speed_control)  # fmt: skip
    assert curve[-1] == 1.0 and len(curve) - 1 < 300
    marks = curve[::30]
    assert (np.diff(marks) > 0).all(), marks
    assert blocked == 0


def test_avoidance_keeps_the_path_when_nobody_is_near():
    """With everyone beyond the radius the wanted motions come back unchanged, so the controller
    is the plain path follower; the preset's 1 m collision distance leaves office-5 runs as they
    are."""
    free = np.ones((60, 60), bool)
    P = np.array([[10.0, 10.0], [40.0, 40.0], [10.0, 50.0]])
    th = np.zeros(3)
    wanted = {0: (0.3, 1.0), 1: (-2.0, 0.5), 2: None}
    s = mrcov_env.get_scenario("thesis-multi5")
    out = geo.avoid_collisions(wanted, P, th, np.zeros(3, bool), free, np.zeros((0, 3)),
                               np.linspace(-math.pi, math.pi, 72, endpoint=False), 4.5,
                               ActionCodec(s), 10.0)  # fmt: skip
    assert out == wanted
    for name in GEODESIC:
        a = run(make_policy(name, geodesic=True), "office-5", steps=60)[0]
        b = run(make_policy(name, geodesic=True, collision_avoidance=True), "office-5", steps=60)[0]
        assert np.array_equal(a, b), name


def test_avoidance_steps_stay_in_free_space_and_reduce_the_violation():
    """Random maps and robot groups: every avoiding step is free (``clear_fraction`` 1), never
    more violating than the wanted one, within 90 degrees of it; a robot that would stay moves
    only to lower its violation."""
    rng = np.random.default_rng(0)
    s = mrcov_env.get_scenario("thesis-multi5")
    codec = ActionCodec(s.replace(speed_control=True))
    thetas = np.linspace(-math.pi, math.pi, 72, endpoint=False)
    checked = 0
    while checked < 300:
        w, h = 40, 40
        free = rng.random((w, h)) > 0.15
        cells = np.argwhere(free)
        P = cells[rng.choice(len(cells), 4, replace=False)] + rng.uniform(0.1, 0.9, (4, 2))
        th = rng.uniform(-math.pi, math.pi, 4)
        stopped = rng.random(4) < 0.3
        wanted = {i: (None if rng.random() < 0.25 else (float(rng.uniform(-math.pi, math.pi)),
                                                         float(rng.uniform(0.2, 1.0))))
                  for i in range(4)}  # fmt: skip
        radius = 6.0
        out = geo.avoid_collisions(wanted, P, th, stopped, free, np.zeros((0, 3)), thetas, 2.0,
                                   codec, radius)  # fmt: skip
        pred = geo.predicted_positions(free, np.zeros((0, 3)), P, th, stopped, 2.0)

        def violation(i, q, pred=pred, radius=radius):
            d = np.hypot(*(pred[np.arange(4) != i] - q).T)
            return np.maximum(0.0, radius - d).sum()

        for i, m in out.items():
            if m == wanted[i]:
                continue
            checked += 1
            length = 2.0 * m[1]
            q = P[i] + length * np.array([math.cos(m[0]), math.sin(m[0])])
            assert geo.clear_fraction(free, np.zeros((0, 3)), *P[i], *q) == 1.0
            if wanted[i] is None:
                assert violation(i, q) < violation(i, P[i])
            else:
                qw = P[i] + length * np.array([math.cos(wanted[i][0]), math.sin(wanted[i][0])])
                if geo.clear_fraction(free, np.zeros((0, 3)), *P[i], *qw) == 1.0:
                    assert violation(i, q) <= violation(i, qw) + 1e-9
                assert abs(geo.wrap_differences(m[0] - wanted[i][0])) < math.pi / 2


def test_a_free_step_is_never_stopped_by_the_env():
    """``clear_fraction`` 1 (what the followers and the avoidance call free) implies that the
    env's wall walk lets the move through, on random maps and on moves through lattice corners
    (cell centre to cell centre diagonals, where the two rules settle ties)."""
    rng = np.random.default_rng(1)
    none = np.zeros((0, 3))
    for _ in range(200):
        w, h = rng.integers(5, 30, 2)
        free = rng.random((w, h)) > rng.uniform(0.05, 0.4)
        cells = np.argwhere(free)
        if len(cells) < 2:
            continue
        for _ in range(30):
            a = cells[rng.integers(len(cells))] + 0.5
            if rng.random() < 0.5:
                k = rng.integers(1, 6)
                b = a + k * rng.choice([-1.0, 1.0], 2)  # a diagonal through lattice corners
            else:
                b = a + rng.uniform(-8, 8, 2)
            b = np.clip(b, 0.0, [w - 1e-9, h - 1e-9])
            if geo.clear_fraction(free, none, a[0], a[1], b[0], b[1]) == 1.0:
                assert wall_hit(a[0], a[1], b[0] - a[0], b[1] - a[1], ~free) > 1.0, (a, b)


# ---------------------------------------------------------------------------- S4 the planner
def test_decomposition_is_boustrophedon():
    """An open rectangle is one cell; a block in the middle splits the sweep into four (left,
    below, above, right): a split and a merge event."""
    assert column_runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 2), (4, 4)]
    mask = np.ones((30, 20), bool)
    assert len(decompose(mask)) == 1
    mask[10:20, 8:12] = False
    cells = decompose(mask)
    assert len(cells) == 4
    total = np.zeros(mask.shape, int)
    for c in cells:
        total += c.mask(mask.shape)
        lo, hi = np.array(c.lo), np.array(c.hi)
        assert (hi >= lo).all()
    assert np.array_equal(total, mask.astype(int))  # a partition


@pytest.fixture(scope="module")
def plans():
    out = {}
    for name in ("office-5", "cave-5", "field-5", "obstacles-5", "thesis-multi5"):
        env = mrcov_env.parallel_env(name)
        env.reset(seed=0)
        policy = make_policy("boustrophedon")
        policy.reset(env, 0)
        out[name] = (env, policy)
    return out


@pytest.mark.parametrize("name", ["office-5", "cave-5", "field-5", "obstacles-5", "thesis-multi5"])
def test_every_planned_point_is_free_and_every_leg_clear(plans, name):
    env, policy = plans[name]
    free = env.world.free
    for route in policy.plan.routes:
        ij = np.floor(route).astype(int)
        assert free[ij[:, 0], ij[:, 1]].all()
        for a, b in zip(route[:-1], route[1:], strict=True):
            assert geo.clear_fraction(free, np.zeros((0, 3)), *a, *b) == 1.0


@pytest.mark.parametrize("name", ["office-5", "cave-5", "field-5", "obstacles-5", "thesis-multi5"])
def test_sweep_footprints_cover_every_free_cell(plans, name):
    """The plain check: every free cell's centre lies within sqrt(R^2 - v^2/4) of a point of some
    robot's planned route (a k-d tree over the routes, not the planner's own kernel)."""
    env, policy = plans[name]
    s = env.unwrapped.scenario
    r = math.sqrt(s.vision_radius**2 - s.speed**2 / 4.0)
    pts = densify(np.concatenate(policy.plan.routes), 1.0)
    centres = np.argwhere(env.world.free) + 0.5
    d, _ = cKDTree(pts).query(centres)
    assert (d <= r + 1e-9).all(), (name, int((d > r).sum()))


def test_plan_is_deterministic_and_balanced(plans):
    env, policy = plans["office-5"]
    again = make_policy("boustrophedon")
    env.reset(seed=0)
    again.reset(env, 0)
    assert len(again.plan.routes) == len(policy.plan.routes)
    for a, b in zip(again.plan.routes, policy.plan.routes, strict=True):
        assert np.array_equal(a, b)
    load = policy.plan.load
    assert load.max() <= 1.05 * load.min()  # approach + piece, metres


@pytest.mark.parametrize("skip", [True, False])
def test_planner_covers_office_within_max_steps(skip):
    """>= 99 % well within max_steps (in fact 100 %, with no robot-step stopped by a wall), with
    and without skipping what is already explored; the sweep alone (``finished="stop"``, no
    skipping) leaves nothing for helpers: the follower keeps to the plan."""
    curve, blocked, env = run(make_policy("boustrophedon", skip_explored=skip), "office-5")
    assert curve[-1] >= 0.99 and len(curve) - 1 < env.unwrapped.scenario.max_steps
    assert curve[-1] == 1.0 and blocked == 0
    if not skip:
        alone = run(make_policy("boustrophedon", skip_explored=False, finished="stop"),
                    "office-5")[0]  # fmt: skip
        assert alone[-1] == 1.0


@pytest.mark.parametrize("name", ["cave-5", "field-5", "obstacles-5"])
def test_planner_covers_the_maps(name):
    curve, blocked, env = run(make_policy("boustrophedon"), name, seed=0)
    assert curve[-1] == 1.0 and blocked == 0


def test_planner_on_the_open_map_is_a_lawnmower_and_no_slower():
    """One cell, lanes 0.95 * 2R apart over the whole map, and the split accounts for the walk
    to each piece: the team finishes before the lawnmower's strips do."""
    curve, _, env = run(make_policy("boustrophedon"), "thesis-multi5", seed=0)
    lawn, _, _ = run(make_policy("lawnmower"), "thesis-multi5", seed=0)
    assert curve[-1] == 1.0 and lawn[-1] == 1.0
    assert len(curve) <= len(lawn)
    policy = make_policy("boustrophedon")
    env.reset(seed=0)
    policy.reset(env, 0)
    assert len(policy.plan.cells) == 1 and policy.spacing == pytest.approx(0.95 * 2 * 20.0)


def test_planner_with_line_of_sight_sensing_plans_for_it():
    """With ``line_of_sight`` the plan's check counts only what a route point sees, and office-5
    is still covered."""
    curve, blocked, env = run(make_policy("boustrophedon"), "office-5", line_of_sight=True)
    assert curve[-1] == 1.0 and blocked == 0


def test_plan_follows_the_map_of_each_episode():
    """Maps drawn per episode: the plan is made from the view's free mask at every reset."""
    env = mrcov_env.parallel_env("rooms-5")
    policy = make_policy("boustrophedon")
    masks = []
    for seed in (0, 1):
        env.reset(seed=seed)
        policy.reset(env, seed)
        free = env.world.free
        masks.append(free)
        assert np.array_equal(policy.plan.free, free)
        for route in policy.plan.routes:
            ij = np.floor(route).astype(int)
            assert free[ij[:, 0], ij[:, 1]].all()
    assert not np.array_equal(*masks)


def test_finished_robots_help_or_stop():
    env = mrcov_env.parallel_env("office-5", speed_control=True)
    for finished, moves in (("help", True), ("stop", False)):
        obs, _ = env.reset(seed=0)
        policy = make_policy("boustrophedon", finished=finished)
        policy.reset(env, 0)
        for _ in range(5):
            obs, *_ = env.step(policy.act(obs, env.world))
        policy.done[0] = True
        a = policy.act(obs, env.world)["robot_0"]
        assert (a[1] > -1.0) == moves, (finished, a)


def test_sweep_radius_and_parameter_checks():
    s = mrcov_env.get_scenario("office-5")
    assert sweep_radius(s) == (20.0, pytest.approx(math.sqrt(400 - 4.5**2 / 4) - 0.5))
    assert isinstance(make_policy("boustrophedon"), BoustrophedonPlanner)
    for key, value in (("overlap", 0.0), ("clearance", -1.0), ("finished", "wait")):
        with pytest.raises(ValueError, match=key):
            make_policy("boustrophedon", **{key: value})
    with pytest.raises(TypeError, match="overlap"):
        make_policy("boustrophedon", overlap="wide")
    with pytest.raises(TypeError, match="skip_explored"):
        make_policy("boustrophedon", skip_explored="no")


def test_plan_patches_what_the_lanes_miss():
    """A room whose lane mask is empty (narrower than twice the clearance) is still covered:
    a patch point, or the tour's legs, reach it."""
    free = np.zeros((120, 40), bool)
    free[2:60, 2:38] = True  # a big room
    free[60:100, 18:22] = True  # a 4 m corridor (no lanes: clearance 3.25 m)
    free[100:118, 17:23] = True  # a 6 m closet at its end, 40 m away
    plan = Plan(free, (), np.array([[10.0, 20.0]]), math.sqrt(400 - 4.5**2 / 4), 4.5, 38.0, 3.25)
    assert not plan.lane_mask[100:118].any()
    assert len(plan.patches) >= 1
    assert (plan.covered | ~free).all()


@pytest.mark.parametrize(
    ("name", "params"),
    [("boustrophedon", {}), ("discoverage", {"geodesic": True, "collision_avoidance": True}),
     ("nearest-frontier", {"geodesic": True, "collision_avoidance": True})],
)  # fmt: skip
def test_each_robot_on_its_own_knowledge(name, params):
    """Under limited communication each robot decides on its own view (``act_each``): with an
    unlimited range that is the shared map's decision; with a short one the controllers run."""

    def positions(**overrides):
        env = mrcov_env.parallel_env("office-5", collision_distance=10.0, **overrides)
        obs, _ = env.reset(seed=0)
        policy = make_policy(name, **params)
        policy.reset(env, 0)
        out = []
        for _ in range(40):
            obs, *_ = env.step(policy.act(obs, env.world))
            out.append(env.world.positions)
        return np.array(out), env

    shared, _ = positions()
    own, _ = positions(comm_range=1e6)
    assert np.array_equal(shared, own)
    short, env = positions(comm_range=30.0)
    assert np.isfinite(short).all() and env.world.coverage > 0.2
