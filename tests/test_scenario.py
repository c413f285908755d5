"""Tests for mrcov_env.scenario and mrcov_env.core.generation: defaults, validation messages,
layouts, start poses, the obstacle mask, presets, TOML."""

from __future__ import annotations

import dataclasses
import math
import pickle
import re

import numpy as np
import pytest

from mrcov_env.core.generation import free_cell_count, obstacle_mask, start_poses
from mrcov_env.presets import PRESET_SOURCES, SCENARIOS, get_scenario
from mrcov_env.scenario import START_LAYOUTS, Scenario

# ---------------------------------------------------------------------- defaults


def test_defaults_match_baselines_section_0():
    s = Scenario()
    assert (s.width, s.height) == (300, 300)
    assert s.vision_radius == 20.0
    assert s.speed == 4.5
    assert s.max_turn_rate == math.pi  # instantaneous heading changes
    assert s.start_headings == 0.0  # initial heading 0
    assert s.gain_centre == (150.0, 150.0)
    assert s.gain_sigma == 50.0
    assert s.vig_radius == 20.0 and s.vig_max_amplitude == 1.0
    assert free_cell_count(s) == 300 * 300


def test_field_order_and_names():
    names = [f.name for f in dataclasses.fields(Scenario)]
    assert names[:6] == [
        "width",
        "height",
        "n_robots",
        "start_positions",
        "start_headings",
        "start_jitter",
    ]
    assert names[-10:] == ["max_steps", "obs_local_size", "obs_global_size", "obs_mode",
                           "obs_local_cell", "obs_global_cell", "obs_frontier",
                           "obs_mine_frontier", "obs_frontier_path", "obs_contact"]  # fmt: skip
    assert len(names) == 72


def test_frozen_hashable_picklable():
    s = Scenario(obstacles=[[10, 10, 5]], start_positions=[[1, 2]] * 5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.width = 10  # type: ignore[misc]
    assert hash(s) == hash(Scenario(obstacles=((10.0, 10.0, 5.0),), start_positions=((1, 2),) * 5))
    assert pickle.loads(pickle.dumps(s)) == s


def test_normalisation():
    s = Scenario(
        n_robots=2,
        start_positions=np.array([[10, 20], [30, 40]]),
        start_headings=[0, 1],
        obstacles=[[100, 100, 5]],
        gain_mu=[120, 130],
        width=np.int64(200),
        speed=5,
    )
    assert s.start_positions == ((10.0, 20.0), (30.0, 40.0))
    assert all(type(v) is float for p in s.start_positions for v in p)
    assert s.start_headings == (0.0, 1.0)
    assert s.obstacles == ((100.0, 100.0, 5.0),)
    assert s.gain_mu == (120.0, 130.0) and s.gain_centre == (120.0, 130.0)
    assert type(s.width) is int and type(s.speed) is float


# ---------------------------------------------------------------------- validation


def _names(field: str) -> str:
    return re.escape(f"Scenario.{field}")


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"width": 0}, "width"),
        ({"height": -3}, "height"),
        ({"n_robots": 0}, "n_robots"),
        ({"n_mines": -1}, "n_mines"),
        ({"mine_clusters": 0}, "mine_clusters"),
        ({"max_steps": 0}, "max_steps"),
        ({"obs_local_size": 63}, "obs_local_size"),
        ({"obs_local_size": 6}, "obs_local_size"),
        ({"obs_global_size": 3}, "obs_global_size"),
        ({"discrete_turns": 1}, "discrete_turns"),
        ({"discrete_turns": -2}, "discrete_turns"),
        ({"discrete_turns": 5, "speed_control": True}, "discrete_turns"),
        ({"discrete_turns": 5, "kinematics": "holonomic"}, "discrete_turns"),
        ({"start_jitter": -0.1}, "start_jitter"),
        ({"mine_cluster_sigma": 0.0}, "mine_cluster_sigma"),
        ({"vision_radius": 0.0}, "vision_radius"),
        ({"speed": -4.5}, "speed"),
        ({"speed": math.nan}, "speed"),
        ({"speed": math.inf}, "speed"),
        ({"reward_mine": math.nan}, "reward_mine"),
        ({"penalty_time": -math.inf}, "penalty_time"),
        ({"sensor_half_angle": 0.0}, "sensor_half_angle"),
        ({"sensor_half_angle": 4.0}, "sensor_half_angle"),
        ({"sector_coverage_threshold": 0.0}, "sector_coverage_threshold"),
        ({"sector_coverage_threshold": 1.5}, "sector_coverage_threshold"),
        ({"max_turn_rate": 0.0}, "max_turn_rate"),
        ({"max_turn_rate": 3.2}, "max_turn_rate"),
        ({"collision_distance": -1.0}, "collision_distance"),
        ({"gain_sigma": 0.0}, "gain_sigma"),
        ({"vig_radius": -1.0}, "vig_radius"),
        ({"vig_max_amplitude": 0.0}, "vig_max_amplitude"),
        ({"goal_coverage": 0.0}, "goal_coverage"),
        ({"goal_coverage": 1.01}, "goal_coverage"),
        ({"mine_layout": "gaussian"}, "mine_layout"),
        ({"sensor": "cone"}, "sensor"),
        ({"kinematics": "ackermann"}, "kinematics"),
        ({"vig_mode": "dens"}, "vig_mode"),
        ({"reward_mode": "shared"}, "reward_mode"),
        ({"start_positions": "circle"}, "start_positions"),
        ({"start_positions": ((1.0, 1.0),) * 4}, "start_positions"),
        ({"start_positions": ((1.0, 1.0),) * 4 + ((301.0, 1.0),)}, "start_positions"),
        ({"start_positions": ((1.0, 1.0),) * 4 + ((1.0, -0.5),)}, "start_positions"),
        ({"start_positions": ((1.0, 1.0),) * 4 + ((math.nan, 1.0),)}, "start_positions[4]"),
        ({"start_positions": ((1.0, 1.0, 1.0),) * 5}, "start_positions[0]"),
        (
            {"start_positions": ((1.0, 1.0),) * 4 + ((50.0, 50.0),), "obstacles": ((52, 50, 5),)},
            "start_positions",
        ),
        ({"start_headings": (0.0, 1.0)}, "start_headings"),
        ({"start_headings": math.nan}, "start_headings"),
        ({"start_headings": (0.0, 0.0, math.inf, 0.0, 0.0)}, "start_headings[2]"),
        ({"obstacles": ((10.0, 10.0, 0.0),)}, "obstacles[0]"),
        ({"obstacles": ((10.0, 10.0, -1.0),)}, "obstacles[0]"),
        ({"obstacles": ((10.0, math.nan, 5.0),)}, "obstacles[0]"),
        ({"obstacles": ((10.0, 5.0),)}, "obstacles[0]"),
        ({"gain_mu": (math.inf, 0.0)}, "gain_mu"),
        ({"gain_mu": (1.0, 2.0, 3.0)}, "gain_mu"),
        ({"width": 10, "height": 10, "n_mines": 101}, "n_mines"),
        ({"width": 10, "height": 10, "n_mines": 100, "obstacles": ((2, 2, 1),)}, "n_mines"),
        ({"width": 10, "height": 10, "obstacles": ((5, 5, 20),), "n_mines": 0}, "obstacles"),
        # deterministic layouts that do not fit are refused
        ({"start_positions": "grid", "obstacles": ((150.0, 150.0, 15.0),)}, "start_positions"),
        ({"start_positions": "line", "obstacles": ((150.0, 150.0, 3.0),)}, "start_positions"),
        (
            {"start_positions": "grid", "n_robots": 20, "width": 40, "n_mines": 10},
            "start_positions",
        ),
    ],
)
def test_bad_values_raise_value_error_naming_field(overrides, field):
    with pytest.raises(ValueError, match=_names(field)) as exc:
        Scenario(**overrides)
    assert "expected" in str(exc.value) or "supported" in str(exc.value)


def test_message_format():
    with pytest.raises(ValueError) as exc:
        Scenario(n_robots=0)
    assert str(exc.value) == "Scenario.n_robots = 0 is invalid: expected an integer in [1, 1024]"


def test_choice_message_lists_valid_values():
    with pytest.raises(ValueError) as exc:
        Scenario(sensor="sectr")
    msg = str(exc.value)
    assert "'disk'" in msg and "'sector'" in msg and "did you mean 'sector'" in msg
    with pytest.raises(ValueError) as exc:
        Scenario(start_positions="circle")
    assert all(repr(name) in str(exc.value) for name in START_LAYOUTS)


def test_discrete_with_holonomic_says_unsupported():
    with pytest.raises(ValueError, match="not supported"):
        Scenario(discrete_turns=4, kinematics="holonomic")


def test_layout_refusal_names_robot_and_suggests_explicit_starts():
    with pytest.raises(ValueError) as exc:
        Scenario(start_positions="line", obstacles=((150.0, 150.0, 3.0),))
    msg = str(exc.value)
    assert "robot 2" in msg and "obstacles[0]" in msg and "explicit start_positions" in msg


def test_start_on_obstacle_boundary_is_allowed():
    # "strictly inside" means distance < radius
    s = Scenario(n_robots=1, start_positions=((50.0, 50.0),), obstacles=((55.0, 50.0, 5.0),))
    assert s.start_positions == ((50.0, 50.0),)
    # corners of the map are allowed
    Scenario(n_robots=2, start_positions=((0, 0), (300, 300)))


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"width": "300"}, "width"),
        ({"width": 300.0}, "width"),
        ({"n_robots": True}, "n_robots"),
        ({"max_steps": 10.5}, "max_steps"),
        ({"discrete_turns": np.float64(3.0)}, "discrete_turns"),
        ({"speed": "fast"}, "speed"),
        ({"speed": True}, "speed"),
        ({"speed_control": 1}, "speed_control"),
        ({"goal_all_mines": "yes"}, "goal_all_mines"),
        ({"sensor": 3}, "sensor"),
        ({"start_positions": 5}, "start_positions"),
        ({"start_positions": ("ab", "cd", "ef", "gh", "ij")}, "start_positions[0]"),
        ({"start_headings": "north"}, "start_headings"),
        ({"obstacles": "none"}, "obstacles"),
        ({"obstacles": ((1, 2, "3"),)}, "obstacles[0][2]"),
        ({"gain_mu": 150.0}, "gain_mu"),
    ],
)
def test_wrong_types_raise_type_error_naming_field(overrides, field):
    with pytest.raises(TypeError, match=_names(field)):
        Scenario(**overrides)


def test_reward_weights_may_be_negative_but_finite():
    s = Scenario(reward_explore=-1.0, reward_mine=0.0, penalty_collision=-2.0, penalty_time=0)
    assert s.penalty_time == 0.0


def test_discrete_turns_ok():
    assert Scenario(discrete_turns=7).discrete_turns == 7


# ---------------------------------------------------------------------- unknown keywords


def test_unknown_kwarg_suggests_nearest_field():
    with pytest.raises(TypeError, match=r"'n_robot'.*did you mean 'n_robots'"):
        Scenario(n_robot=3)
    with pytest.raises(TypeError, match=r"did you mean 'vision_radius'"):
        Scenario().replace(vision_radus=10.0)
    with pytest.raises(TypeError, match=r"did you mean 'max_steps'"):
        get_scenario("thesis-multi5", max_step=10)
    with pytest.raises(TypeError, match=r"did you mean 'obstacles'"):
        Scenario.from_dict({"obstacle": []})


def test_unknown_kwarg_without_match_lists_fields():
    with pytest.raises(TypeError, match=r"'zzzz'.*valid fields.*width"):
        Scenario(zzzz=1)


def test_replace_validates():
    s = Scenario()
    assert s.replace(n_robots=3).n_robots == 3
    assert s.n_robots == 5
    with pytest.raises(ValueError, match="Scenario.speed"):
        s.replace(speed=0.0)


# ---------------------------------------------------------------------- layouts


def _pos(scenario, seed=0):
    return start_poses(scenario, np.random.default_rng(seed))


def test_line_layout_five_robots_baselines_8b():
    pos, head = _pos(Scenario(n_robots=5, start_positions="line"))
    np.testing.assert_array_equal(pos[:, 0], [130, 140, 150, 160, 170])
    np.testing.assert_array_equal(pos[:, 1], 150.0)
    np.testing.assert_array_equal(head, 0.0)
    assert pos.dtype == np.float64 and head.dtype == np.float64
    assert pos.shape == (5, 2) and head.shape == (5,)


def test_line_single_robot_at_centre():
    pos, _ = _pos(Scenario(n_robots=1))
    np.testing.assert_array_equal(pos, [[150.0, 150.0]])


def test_line_shrinks_to_fit():
    s = Scenario(width=50, height=50, n_robots=10, n_mines=0)
    pos, _ = _pos(s)
    assert pos[:, 0].min() == pytest.approx(1.0) and pos[:, 0].max() == pytest.approx(49.0)
    np.testing.assert_allclose(np.diff(pos[:, 0]), 48.0 / 9.0)


def test_grid_layout_four_robots_square():
    pos, _ = _pos(Scenario(n_robots=4, start_positions="grid"))
    np.testing.assert_array_equal(pos, [[140, 140], [160, 140], [140, 160], [160, 160]])


def test_spread_layout_four_robots_quadrants():
    pos, _ = _pos(Scenario(n_robots=4, start_positions="spread"))
    np.testing.assert_array_equal(pos, [[75, 75], [225, 75], [75, 225], [225, 225]])


def test_spread_row_major_first_n():
    pos, _ = _pos(Scenario(n_robots=5, start_positions="spread"))
    np.testing.assert_array_equal(pos, [[50, 50], [150, 50], [250, 50], [50, 150], [150, 150]])


def test_explicit_starts_and_headings():
    starts = ((10.0, 20.0), (30.0, 40.0))
    s = Scenario(n_robots=2, start_positions=starts, start_headings=(0.5, -1.0))
    pos, head = start_poses(s)
    np.testing.assert_array_equal(pos, starts)
    np.testing.assert_array_equal(head, [0.5, -1.0])
    pos[0, 0] = 999.0  # a fresh array: the scenario is untouched
    assert start_poses(s)[0][0, 0] == 10.0


def test_deterministic_layouts_draw_nothing():
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    for layout in ("line", "grid", "spread"):
        start_poses(Scenario(start_positions=layout), rng)
    assert rng.bit_generator.state == state


def test_random_layout_deterministic_and_outside_obstacles():
    s = get_scenario("obstacles-5", start_positions="random", n_robots=50)
    a, _ = _pos(s, seed=7)
    b, _ = _pos(s, seed=7)
    c, _ = _pos(s, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (50, 2)
    assert (a >= 0).all() and (a[:, 0] <= 300).all() and (a[:, 1] <= 300).all()
    obs = np.array(s.obstacles)
    d = np.linalg.norm(a[:, None, :] - obs[None, :, :2], axis=-1)
    assert (d >= obs[None, :, 2]).all()


def test_random_layout_with_big_obstacle_rejects():
    # An obstacle covers most of the map: rejection sampling must still land outside it.
    s = Scenario(
        n_robots=20,
        start_positions="random",
        obstacles=((150.0, 150.0, 200.0),),
        n_mines=0,
    )
    pos, _ = _pos(s, seed=1)
    assert (np.linalg.norm(pos - 150.0, axis=1) >= 200.0).all()


def test_rng_required_for_randomness():
    with pytest.raises(TypeError, match="Generator"):
        start_poses(Scenario(start_positions="random"))
    with pytest.raises(TypeError, match="Generator"):
        start_poses(Scenario(start_jitter=1.0), None)


def test_jitter_within_bounds_and_deterministic():
    s = Scenario(n_robots=20, start_jitter=5.0)
    base, _ = start_poses(s.replace(start_jitter=0.0))
    a, _ = _pos(s, seed=11)
    b, _ = _pos(s, seed=11)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, base)
    assert (np.abs(a - base) <= 5.0).all()


def test_jitter_clamped_to_map_and_kept_out_of_obstacles():
    corner = Scenario(n_robots=1, start_positions=((0.0, 300.0),), start_jitter=10.0)
    for seed in range(20):
        pos, _ = _pos(corner, seed)
        assert 0.0 <= pos[0, 0] <= 300.0 and 0.0 <= pos[0, 1] <= 300.0
    # a start right next to an obstacle: jittered starts inside it fall back to the start
    near = Scenario(n_robots=1, start_positions=((100.0, 100.0),), obstacles=((103.0, 100.0, 3.0),))
    near = near.replace(start_jitter=3.0)
    fell_back = 0
    for seed in range(40):
        pos, _ = _pos(near, seed)
        assert np.hypot(pos[0, 0] - 103.0, pos[0, 1] - 100.0) >= 3.0
        fell_back += bool(np.array_equal(pos[0], [100.0, 100.0]))
    assert fell_back > 0


# ---------------------------------------------------------------------- obstacles


def test_obstacle_mask_geometry():
    s = Scenario(width=4, height=3, n_robots=1, n_mines=0, obstacles=((0.5, 0.5, 1.0),))
    m = obstacle_mask(s)
    assert m.shape == (4, 3) and m.dtype == bool
    # centre (0.5, 0.5) d=0; (1.5, 0.5) and (0.5, 1.5) exactly at d = radius -> blocked
    assert m[0, 0] and m[1, 0] and m[0, 1]
    assert not m[1, 1] and not m[2, 0]
    assert m.sum() == 3 and free_cell_count(s) == 12 - 3
    with pytest.raises(ValueError):
        m[3, 2] = True


def test_obstacle_mask_matches_bruteforce():
    s = SCENARIOS["obstacles-5"]
    ix, iy = np.meshgrid(np.arange(300) + 0.5, np.arange(300) + 0.5, indexing="ij")
    ref = np.zeros((300, 300), dtype=bool)
    for x, y, r in s.obstacles:
        ref |= (ix - x) ** 2 + (iy - y) ** 2 <= r * r
    np.testing.assert_array_equal(obstacle_mask(s), ref)
    assert free_cell_count(s) == int((~ref).sum())


def test_obstacle_partly_outside_map():
    s = Scenario(obstacles=((-5.0, -5.0, 10.0), (1000.0, 1000.0, 5.0)))
    assert 0 < obstacle_mask(s).sum() < 100


def test_mines_fill_free_cells_exactly():
    s = Scenario(width=10, height=10, n_robots=1, obstacles=((0.5, 0.5, 1.0),), n_mines=97)
    assert free_cell_count(s) == 97
    with pytest.raises(ValueError, match=r"n_mines.*\(97\)"):  # validation counts the same cells
        s.replace(n_mines=98)


# ---------------------------------------------------------------------- presets


def test_every_preset_has_a_source_and_thesis_turn_rate():
    assert set(SCENARIOS) == set(PRESET_SOURCES)
    expected = {
        "thesis-single", "thesis-multi5", "thesis-collision6", "thesis-vig4", "clustered-5",
        "obstacles-5", "swarm-20", "large-10", "sector-5", "office-5", "field-5", "cave-5",
        "comm-5", "rooms-5", "caves-5", "fields-5",
    }  # fmt: skip
    assert set(SCENARIOS) == expected
    for name, s in SCENARIOS.items():
        assert isinstance(s, Scenario)
        assert s.max_turn_rate == math.pi, name
        assert PRESET_SOURCES[name]


def test_preset_contents():
    single = SCENARIOS["thesis-single"]
    assert (single.n_robots, single.n_mines, single.max_steps) == (1, 100, 3000)
    np.testing.assert_array_equal(start_poses(single)[0], [[150.0, 150.0]])
    multi = SCENARIOS["thesis-multi5"]
    assert (multi.n_robots, multi.n_mines, multi.max_steps) == (5, 150, 1000)
    np.testing.assert_array_equal(start_poses(multi)[0][:, 0], [130, 140, 150, 160, 170])
    col = SCENARIOS["thesis-collision6"]
    assert col.n_robots == 6 and col.collision_distance == 20.0
    np.testing.assert_array_equal(np.diff(start_poses(col)[0][:, 0]), 10.0)
    vig = SCENARIOS["thesis-vig4"]
    np.testing.assert_array_equal(
        start_poses(vig)[0], [[140, 140], [160, 140], [140, 160], [160, 160]]
    )
    clu = SCENARIOS["clustered-5"]
    assert (clu.mine_layout, clu.mine_clusters, clu.mine_cluster_sigma) == ("clustered", 4, 20.0)
    obs = SCENARIOS["obstacles-5"]
    assert len(obs.obstacles) == 6 and all(12 <= r <= 25 for _, _, r in obs.obstacles)
    swarm = SCENARIOS["swarm-20"]
    assert (swarm.n_robots, swarm.n_mines, swarm.max_steps) == (20, 300, 500)
    large = SCENARIOS["large-10"]
    assert (large.width, large.height, large.n_robots, large.n_mines) == (600, 600, 10, 600)
    assert large.gain_mu is None and large.gain_centre == (300.0, 300.0)
    assert large.gain_sigma == 100.0 and large.max_steps == 2000
    sec = SCENARIOS["sector-5"]
    assert sec.sensor == "sector" and sec.max_steps == 1500


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_preset_accepts_any_robot_count(name):
    for n in range(1, 21):
        s = get_scenario(name, n_robots=n)
        pos, head = start_poses(s, np.random.default_rng(n))
        assert pos.shape == (n, 2) and head.shape == (n,)


def test_get_scenario():
    assert get_scenario("thesis-multi5") is SCENARIOS["thesis-multi5"]
    s = Scenario(n_robots=2)
    assert get_scenario(s) is s
    assert get_scenario(s, n_mines=3).n_mines == 3
    with pytest.raises(ValueError) as exc:
        get_scenario("thesis-multi")
    msg = str(exc.value)
    assert all(name in msg for name in SCENARIOS) and "did you mean" in msg
    with pytest.raises(TypeError):
        get_scenario(5)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- serialisation


@pytest.mark.parametrize(
    "scenario",
    [
        Scenario(),
        SCENARIOS["obstacles-5"],
        SCENARIOS["large-10"],
        Scenario(
            n_robots=3,
            start_positions=((10.5, 20.0), (0.0, 300.0), (150.0, 150.0)),
            start_headings=(0.1, math.pi, -2.5),
            obstacles=((60.0, 60.0, 12.5),),
            gain_mu=(100.0, 200.0),
            start_jitter=5.0,
            discrete_turns=9,
            goal_all_mines=True,
            reward_mode="individual",
        ),
        Scenario(obs_local_cell=4, obs_global_cell=2, obs_frontier=True, obs_mine_frontier=True),
        Scenario(line_of_sight=True, sensor="sector", comm_range=60.0, radio="multiwall",
                 radio_tx_power_dbm=15.0, radio_frequency_ghz=5.0, radio_wall_loss_db=6.9,
                 radio_sensitivity_dbm=-82.0),  # fmt: skip
    ],
)
def test_toml_round_trip(tmp_path, scenario):
    path = tmp_path / "s.toml"
    text = scenario.to_toml(path)
    assert path.read_text(encoding="utf-8") == text
    assert Scenario.from_toml(path) == scenario
    assert Scenario.from_dict(scenario.to_dict()) == scenario


def test_toml_omits_none_and_partial_files(tmp_path):
    assert "gain_mu" not in Scenario().to_toml()
    path = tmp_path / "p.toml"
    path.write_text('n_robots = 2\nstart_positions = "spread"\n', encoding="utf-8")
    assert Scenario.from_toml(path) == Scenario(n_robots=2, start_positions="spread")
    path.write_text("n_robot = 2\n", encoding="utf-8")
    with pytest.raises(TypeError, match="did you mean 'n_robots'"):
        Scenario.from_toml(path)
    path.write_text("n_robots = 0\n", encoding="utf-8")
    with pytest.raises(ValueError, match="Scenario.n_robots"):
        Scenario.from_toml(path)


def test_to_dict_is_plain():
    d = SCENARIOS["obstacles-5"].to_dict()
    assert isinstance(d["obstacles"], list) and isinstance(d["obstacles"][0], list)
    assert d["gain_mu"] is None
    assert list(d) == [f.name for f in dataclasses.fields(Scenario)]


@pytest.mark.parametrize(
    "field, value",
    [
        ("width", 10**6),
        ("n_robots", 10**5),
        ("obs_local_size", 10**8),
        ("mine_clusters", 10**30),
        ("gain_sigma", 1e300),
        ("gain_sigma", 1e-300),
        ("vig_radius", 1e-300),
        ("vision_radius", 1e300),
    ],
)
def test_sizes_that_cannot_be_held_are_refused_up_front(field, value):
    with pytest.raises(ValueError, match=field):
        Scenario(**{field: value})
