"""Scenario.map_file: the loader's formats and errors, the Scenario field, the motion at walls and
the shipped example maps (reachable, reproducible, runnable by every scripted controller)."""

import math
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest
from one_world import OneWorld
from pettingzoo.test import parallel_api_test
from scipy import ndimage

import mrcov_env
from baselines import make_policy
from mrcov_env.core.generation import free_cell_count, obstacle_mask, start_poses
from mrcov_env.core.walls import wall_hit
from mrcov_env.core.world import World
from mrcov_env.evaluation import evaluate
from mrcov_env.maps import EXAMPLE_MAPS, example_map, load_map, make_examples
from mrcov_env.presets import SCENARIOS, get_scenario
from mrcov_env.render import OBSTACLE_COLOUR, Renderer
from mrcov_env.scenario import Scenario

ROS = """image: {image}
resolution: {resolution}
origin: [0.0, 0.0, 0.0]
negate: {negate}
occupied_thresh: 0.65
free_thresh: 0.196
"""


def ros_map(folder: Path, pixels: np.ndarray, resolution=1.0, negate=0, extra="", name="m"):
    """Write ``pixels`` (image order, row 0 at the top) as a ROS map pair; returns the YAML."""
    cv2.imwrite(str(folder / f"{name}.png"), pixels)
    path = folder / f"{name}.yaml"
    text = ROS.format(image=f"{name}.png", resolution=resolution, negate=negate) + extra
    path.write_text(text, encoding="utf-8")
    return path


def free_map(folder: Path, w=20, h=10, walls=(), name="m"):
    """A w x h m map (1 m pixels), free but for ``walls`` cells (ix, iy)."""
    img = np.full((h, w), 254, np.uint8)
    for ix, iy in walls:
        img[h - 1 - iy, ix] = 0
    return ros_map(folder, img, name=name)


# ---------------------------------------------------------------------- the loader


def test_ros_trinary_thresholds_negate_and_orientation(tmp_path):
    # grey 0: p = 1 occupied; 100: p = 0.61 unknown; 205: p = 0.196 unknown; 254: free
    row = np.array([[0, 100, 205, 254, 255]], np.uint8)
    img = np.vstack([row, np.full((1, 5), 254, np.uint8)])  # the top row holds the values
    grid = load_map(ros_map(tmp_path, img))
    assert grid.shape == (5, 2)
    np.testing.assert_array_equal(grid[:, 1], [True, True, True, False, False])  # iy=1: the top
    assert not grid[:, 0].any()
    neg = load_map(ros_map(tmp_path, img, negate=1, name="neg"))  # p = x / 255
    np.testing.assert_array_equal(neg[:, 1], [False, True, True, True, True])
    assert neg[:, 0].all()
    assert not grid.flags.writeable


def test_ros_colour_is_averaged_and_scale_mode_blocks_transparent_pixels(tmp_path):
    img = np.zeros((1, 3, 4), np.uint8)
    img[0, 0] = (254, 254, 254, 255)
    img[0, 1] = (255, 255, 0, 255)  # mean 170: p = 0.33, unknown
    img[0, 2] = (254, 254, 254, 100)  # free in colour, not opaque
    tri = load_map(ros_map(tmp_path, img))
    np.testing.assert_array_equal(tri[:, 0], [False, True, False])
    scale = load_map(ros_map(tmp_path, img, extra="mode: scale\n", name="s"))
    np.testing.assert_array_equal(scale[:, 0], [False, True, True])


def test_resampling_to_1m_cells(tmp_path):
    img = np.full((4, 8), 254, np.uint8)
    img[3, 5] = 0  # one occupied pixel, bottom row: x in [2.5, 3) m at 0.5 m per pixel
    grid = load_map(ros_map(tmp_path, img, resolution=0.5))
    assert grid.shape == (4, 2)
    assert grid.sum() == 1 and grid[2, 0]
    # 0.3 m pixels: 10 px = 3 m, 11 px = 3.3 m -> 4 cells, the last only partly covered: blocked
    odd = load_map(ros_map(tmp_path, np.full((10, 11), 254, np.uint8), 0.3, name="odd"))
    assert odd.shape == (4, 3)
    assert odd[3].all() and not odd[:3].any()
    # a pixel straddling two cells blocks both: pixel 3 spans [0.9, 1.2) m
    img = np.full((10, 10), 254, np.uint8)
    img[:, 3] = 0
    straddle = load_map(ros_map(tmp_path, img, 0.3, name="straddle"))
    assert straddle[0].all() and straddle[1].all() and not straddle[2].any()
    # 2 m pixels: every pixel covers 2 x 2 cells
    img = np.full((2, 2), 254, np.uint8)
    img[0, 1] = 0  # top right
    coarse = load_map(ros_map(tmp_path, img, 2.0, name="coarse"))
    assert coarse.shape == (4, 4) and coarse[2:, 2:].all() and coarse.sum() == 4


def test_plain_images_and_npy(tmp_path):
    img = np.full((3, 4), 200, np.uint8)
    img[0, 0] = 10  # dark: occupied, top left = (0, 2)
    cv2.imwrite(str(tmp_path / "plain.pgm"), img)
    cv2.imwrite(str(tmp_path / "plain.png"), img)
    for name in ("plain.pgm", "plain.png"):
        grid = load_map(tmp_path / name)
        assert grid.shape == (4, 3) and grid.sum() == 1 and grid[0, 2]
    arr = np.zeros((6, 5), bool)
    arr[1, 2] = True
    np.save(tmp_path / "grid.npy", arr)
    np.testing.assert_array_equal(load_map(tmp_path / "grid.npy"), arr)


def write_yaml(folder: Path, text: str) -> Path:
    path = folder / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "text, match",
    [
        (ROS.format(image="nope.png", resolution=1, negate=0), r"image '.*nope.png' not found"),
        ("image: m.png\nresolution: 1\n", r"missing key\(s\) \['origin', 'negate'"),
        (
            ROS.format(image="m.png", resolution=1, negate=0).replace("0.196", "0.7"),
            "thresholds out of order: free_thresh = 0.7 > occupied_thresh = 0.65",
        ),  # fmt: skip
        (ROS.format(image="m.png", resolution=0, negate=0), r"resolution = 0, expected"),
        (ROS.format(image="m.png", resolution=1, negate=2), "negate = 2, expected"),
        (ROS.format(image="m.png", resolution=1, negate=0) + "mode: raw\n", "mode = 'raw' is not"),
        (ROS.format(image="m.png", resolution=1, negate=0) + "mode: odd\n", "mode = 'odd'"),
        ("image: [unclosed\n", "not valid YAML"),
        ("- 1\n- 2\n", "expected a YAML mapping"),
    ],
)
def test_bad_yaml_names_the_file_and_the_fault(tmp_path, text, match):
    cv2.imwrite(str(tmp_path / "m.png"), np.full((2, 2), 254, np.uint8))
    path = write_yaml(tmp_path, text)
    with pytest.raises((ValueError, FileNotFoundError), match=match) as exc:
        load_map(path)
    assert "bad.yaml" in str(exc.value)


def test_bad_files_name_the_file_and_the_fault(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"map file '.*missing.png' not found"):
        load_map(tmp_path / "missing.png")
    with pytest.raises(IsADirectoryError, match="is a directory"):
        load_map(tmp_path)
    (tmp_path / "text.png").write_text("not an image", encoding="utf-8")
    with pytest.raises(ValueError, match=r"'.*text.png' is not an image OpenCV can read"):
        load_map(tmp_path / "text.png")
    (tmp_path / "img.png").write_text("not an image", encoding="utf-8")
    with pytest.raises(ValueError, match=r"image '.*img.png' is not an image"):
        load_map(write_yaml(tmp_path, ROS.format(image="img.png", resolution=1, negate=0)))
    with pytest.raises(ValueError, match="has no free cell"):
        load_map(free_map(tmp_path, 2, 2, walls=[(0, 0), (0, 1), (1, 0), (1, 1)]))
    np.save(tmp_path / "wide.npy", np.zeros((4097, 1), bool))
    with pytest.raises(ValueError, match=r"too large: 4097 x 1 cells .* at most 4096 per side"):
        load_map(tmp_path / "wide.npy")
    np.save(tmp_path / "ints.npy", np.zeros((3, 3), np.int64))
    with pytest.raises(ValueError, match=r"'.*ints.npy' holds a int64 array .* 2-D boolean"):
        load_map(tmp_path / "ints.npy")
    with pytest.raises(ValueError, match="too large"):  # 0.05 m pixels: 4100 px = 205 m is fine
        load_map(ros_map(tmp_path, np.full((1, 4097), 254, np.uint8), 1.0, name="long"))


def test_a_rewritten_file_is_read_again(tmp_path):
    path = free_map(tmp_path)
    assert not load_map(path).any()
    free_map(tmp_path, walls=[(3, 4)])
    assert load_map(path)[3, 4]


# ---------------------------------------------------------------------- the Scenario field


def test_width_and_height_follow_the_file(tmp_path):
    path = free_map(tmp_path, 20, 10)
    s = Scenario(map_file=str(path), n_robots=2, n_mines=3)
    assert (s.width, s.height) == (20, 10) and s.map_file == str(path.resolve())
    assert Scenario(map_file=path, width=20, n_robots=2, n_mines=3) == s  # a Path is accepted
    with pytest.raises(ValueError, match=r"Scenario.width = 30 is invalid with map_file .* 20 "):
        Scenario(map_file=str(path), width=30, n_robots=2, n_mines=3)
    assert s.replace(map_file=None).width == 300 == Scenario().width
    other = free_map(tmp_path, 12, 8, name="other")
    assert (s.replace(map_file=str(other)).width, s.replace(map_file=str(other)).height) == (12, 8)
    assert Scenario().map_file is None
    with pytest.raises(TypeError, match="Scenario.map_file must be None or a file path"):
        Scenario(map_file=3)
    with pytest.raises(ValueError, match="Scenario.map_file = ''"):
        Scenario(map_file="")
    with pytest.raises(FileNotFoundError, match="not found"):
        Scenario(map_file=str(tmp_path / "nope.yaml"))


def test_obstacles_add_on_top_and_mines_fit_the_free_space(tmp_path):
    path = free_map(tmp_path, 20, 10, walls=[(0, 0), (19, 9)])
    s = Scenario(map_file=str(path), n_robots=1, start_positions=((10.5, 5.5),), n_mines=0)
    assert free_cell_count(s) == 198
    t = s.replace(obstacles=((3.5, 3.5, 1.0),))
    mask = obstacle_mask(t)
    assert mask[0, 0] and mask[19, 9] and mask[3, 3] and mask[2, 3] and free_cell_count(t) == 193
    with pytest.raises(ValueError, match=r"n_mines = 199 is invalid: expected at most .* \(198\)"):
        s.replace(n_mines=199)
    with pytest.raises(ValueError, match="cover every free cell of map_file"):
        s.replace(obstacles=((10.0, 5.0, 30.0),), start_positions="random")


def test_starts_in_walls_are_refused_naming_the_robot_and_cell(tmp_path):
    path = free_map(tmp_path, 40, 10, walls=[(20, 5)])
    with pytest.raises(ValueError, match=r"layout 'line' puts robot 0 at \(20, 5\), inside a wall "
                       r"of map_file '.*m.yaml' \(cell \(20, 5\)"):  # fmt: skip
        Scenario(map_file=str(path), n_robots=1, n_mines=0)
    with pytest.raises(ValueError, match=r"start_positions puts robot 1 at \(20.5, 5.9\)"):
        Scenario(map_file=str(path), n_robots=2, start_positions=((1, 1), (20.5, 5.9)), n_mines=0)
    ok = Scenario(map_file=str(path), n_robots=2, start_positions=((1, 1), (20.5, 6.0)), n_mines=0)
    assert ok.n_robots == 2


def test_random_and_jittered_starts_and_mines_keep_to_free_space(tmp_path):
    rng = np.random.default_rng(0)
    img = np.where(rng.random((30, 40)) < 0.4, 0, 254).astype(np.uint8)
    img[14] = 254  # y = 15: the line layout's row
    path = ros_map(tmp_path, img)
    free = ~load_map(path)
    for layout, jitter in (("random", 0.0), ("line", 3.0)):
        s = Scenario(map_file=str(path), n_robots=3, start_positions=layout,
                     start_jitter=jitter, n_mines=50, mine_layout="clustered")  # fmt: skip
        world = OneWorld(s)
        for seed in range(10):
            world.reset(np.random.default_rng(seed))
            cells = np.floor(world.positions).astype(int)
            assert free[cells[:, 0], cells[:, 1]].all(), (layout, seed)
            assert free[world.mine_cells[:, 0], world.mine_cells[:, 1]].all()


def test_toml_round_trip_keeps_the_path_relative_to_the_file(tmp_path):
    maps, runs = tmp_path / "maps", tmp_path / "runs" / "a"
    maps.mkdir()
    runs.mkdir(parents=True)
    s = Scenario(map_file=str(free_map(maps)), n_robots=2, n_mines=3)
    text = s.to_toml(runs / "s.toml")
    assert 'map_file = "../../maps/m.yaml"' in text
    assert Scenario.from_toml(runs / "s.toml") == s
    (tmp_path / "by_hand.toml").write_text('map_file = "maps/m.yaml"\nn_robots = 2\nn_mines = 3\n')
    assert Scenario.from_toml(tmp_path / "by_hand.toml") == s
    assert s.map_file in s.to_toml()  # no target: the absolute path


def test_frozen_hashable_and_pickled_to_a_worker(tmp_path):
    s = get_scenario("office-5")
    assert hash(s) == hash(get_scenario("office-5", n_robots=5))
    assert pickle.loads(pickle.dumps(s)) == s
    env = mrcov_env.parallel_env("office-5")
    env.reset(seed=3)
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.unwrapped.world.free, env.unwrapped.world.free)


# ---------------------------------------------------------------------- motion at walls


def test_a_robot_stops_short_of_a_wall(tmp_path):
    walls = [(10, iy) for iy in range(10)]
    s = Scenario(map_file=str(free_map(tmp_path, 20, 10, walls=walls)), n_robots=1,
                 start_positions=((7.5, 5.0),), n_mines=0, speed=4.5)  # fmt: skip
    world = OneWorld(s)
    world.reset(np.random.default_rng(0))
    rec = world.step(np.array([[0.0, 4.5]]))
    assert rec.blocked[0] and 10.0 - 1e-5 < world.positions[0, 0] < 10.0
    assert math.isclose(rec.distance[0], world.positions[0, 0] - 7.5)
    rec = world.step(np.array([[0.0, 4.5]]))  # pushing on: stays put, still blocked
    assert rec.blocked[0] and rec.distance[0] < 1e-5 and world.positions[0, 0] < 10.0
    rec = world.step(np.array([[math.pi, 4.5]]))  # turning away frees it
    assert not rec.blocked[0] and math.isclose(rec.distance[0], 4.5)


def test_wall_hit_matches_dense_sampling_on_random_maps():
    rng = np.random.default_rng(1)
    for _ in range(300):
        walls = rng.random((12, 9)) < 0.3
        while True:
            x0, y0 = rng.uniform(0, 12), rng.uniform(0, 9)
            if not walls[int(x0), int(y0)]:
                break
        dx, dy = rng.uniform(-6, 6, size=2)
        dx, dy = np.clip(x0 + dx, 0, 12) - x0, np.clip(y0 + dy, 0, 9) - y0
        t = wall_hit(x0, y0, dx, dy, walls)
        ts = np.linspace(0.0, 1.0, 20001)
        cx = np.minimum(np.floor(x0 + ts * dx).astype(int), 11)
        cy = np.minimum(np.floor(y0 + ts * dy).astype(int), 8)
        hit = walls[cx, cy]
        if not hit.any():
            assert t == 2.0
        else:
            assert abs(t - ts[np.argmax(hit)]) <= 1e-4, (x0, y0, dx, dy, t)


# ---------------------------------------------------------------------- the example maps


def test_examples_are_reproduced_by_their_script(tmp_path):
    for name in EXAMPLE_MAPS:
        made = make_examples.write(name, tmp_path)
        np.testing.assert_array_equal(load_map(made), load_map(example_map(name)))
        assert Path(example_map(name)).with_suffix(".png").is_file()


@pytest.mark.parametrize("name", EXAMPLE_MAPS)
def test_every_free_cell_is_reachable_from_the_starts(name):
    s = SCENARIOS[name]
    assert s.map_file == example_map(name) and s.n_robots == 5
    free = ~obstacle_mask(s)
    labels, _ = ndimage.label(free)  # 4-connected: robots cannot pass between diagonal cells
    for seed in range(5):
        pos, _ = start_poses(s.replace(start_jitter=5.0), np.random.default_rng(seed))
        cells = np.floor(pos).astype(int)
        start_labels = set(labels[cells[:, 0], cells[:, 1]].tolist())
        assert len(start_labels) == 1 and 0 not in start_labels
        assert (labels[free] == start_labels.pop()).all()
    assert (~load_map(example_map(name))).sum() > 0.3 * s.width * s.height


@pytest.mark.parametrize("name", EXAMPLE_MAPS)
def test_map_presets_pass_the_pettingzoo_api_test_and_are_deterministic(name):
    parallel_api_test(mrcov_env.parallel_env(name, max_steps=30), num_cycles=30)
    runs = []
    for _ in range(2):
        env = mrcov_env.parallel_env(name, start_jitter=5.0)
        obs, _ = env.reset(seed=7)
        rng = np.random.default_rng(0)
        for _ in range(40):
            obs, rew, *_ = env.step({a: env.action_space(a).sample() * 0 + rng.uniform(-1, 1, 1)
                                     .astype(np.float32) for a in env.agents})  # fmt: skip
        runs.append((env.unwrapped.world.positions.copy(), obs, rew))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for a in runs[0][1]:
        for k in runs[0][1][a]:
            np.testing.assert_array_equal(runs[0][1][a][k], runs[1][1][a][k])
    assert runs[0][2] == runs[1][2]


@pytest.mark.parametrize("name", EXAMPLE_MAPS)
def test_the_render_draws_the_walls(name):
    env = mrcov_env.parallel_env(name, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    s = env.unwrapped.scenario
    assert img.shape[:2] == (s.height * Renderer(s).scale, s.width * Renderer(s).scale)
    walls = ~env.unwrapped.world.free
    cells = img[:: Renderer(s).scale, :: Renderer(s).scale][::-1].transpose(1, 0, 2)
    drawn = (cells[walls] == OBSTACLE_COLOUR).all(axis=1)  # but where robots, mines, text overlay
    assert drawn.mean() > 0.8 and not (cells[~walls] == OBSTACLE_COLOUR).all(axis=-1).any()


@pytest.mark.parametrize(
    "policy", ["discoverage", "vig", "nearest-frontier", "lawnmower", "random"]
)
def test_scripted_controllers_run_on_the_maps(policy):
    for name in EXAMPLE_MAPS:
        (res,) = evaluate(make_policy(policy), name, [0], step_limit=150)
        assert res.steps == 150 and 0 < res.final_coverage <= 1


def _free_cells_in_a_fresh_process(scenario: Scenario) -> int:
    return World(scenario).n_free


def test_a_spawned_worker_loads_the_map_itself():
    import concurrent.futures
    import multiprocessing

    s = SCENARIOS["cave-5"]
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=ctx) as pool:
        assert pool.submit(_free_cells_in_a_fresh_process, s).result() == free_cell_count(s)
