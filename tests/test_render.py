"""Tests of the OpenCV renderer and the matplotlib window (mrcov_env.render)."""

import os
import subprocess
import sys

import cv2
import numpy as np
import pytest
from one_world import OneWorld

from mrcov_env.core import World, WorldView
from mrcov_env.presets import get_scenario
from mrcov_env.render import (
    FOUND_MINE_COLOUR,
    FRONTIER_COLOUR,
    OBSTACLE_COLOUR,
    HumanWindow,
    Renderer,
    robot_colour,
)

SCENARIOS = {
    "disk": lambda: get_scenario("thesis-multi5"),
    "sector": lambda: get_scenario("thesis-multi5", sensor="sector"),
    "obstacles": lambda: get_scenario("obstacles-5"),
}


def _turns(n: int, t: int) -> np.ndarray:
    """Deterministic turn rates that fan the robots out, then drive straight."""
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    return sign * 0.06 * (1 + np.arange(n)) * (t < 12)


def _run(scenario, steps: int = 20):
    """A world stepped ``steps`` times and the (T, N, 2) trail of its positions."""
    world = OneWorld(scenario, pad=32, global_size=32)
    world.reset(np.random.default_rng(0))
    n = scenario.n_robots
    trails = [world.positions.copy()]
    for t in range(steps):
        world.step(np.column_stack([_turns(n, t), np.full(n, scenario.speed)]))
        trails.append(world.positions.copy())
    return world, np.array(trails)


def _snapshot(world: World) -> dict:
    return {
        "planes": world.planes.copy(),
        "gplanes": world.gplanes.copy(),
        "positions": world.positions.copy(),
        "headings": world.headings.copy(),
        "gain": world.gain.total.copy(),
        "mine_finder": world.mine_finder.copy(),
        "step": world.step_count,
    }


def _pixel(renderer: Renderer, xy) -> tuple[int, int]:
    """(row, col) of the pixel holding map point ``xy``."""
    col, row = renderer.to_pixels(np.asarray(xy, float))
    h, w = renderer.shape[:2]
    return min(max(int(row), 0), h - 1), min(max(int(col), 0), w - 1)


def _near(img: np.ndarray, rc: tuple[int, int], colour, tol: int = 40, k: int = 1) -> bool:
    """Whether some pixel within ``k`` of ``rc`` is within ``tol`` of ``colour`` (per channel)."""
    r, c = rc
    patch = img[max(r - k, 0) : r + k + 1, max(c - k, 0) : c + k + 1].astype(int)
    return bool((np.abs(patch - np.array(colour)).max(axis=-1) <= tol).any())


def _has_colour(img: np.ndarray, colour) -> np.ndarray:
    return (img == np.array(colour, np.uint8)).all(axis=-1)


@pytest.fixture(scope="module", params=sorted(SCENARIOS))
def rendered(request):
    scenario = SCENARIOS[request.param]()
    world, trails = _run(scenario)
    renderer = Renderer(scenario)
    return request.param, world, trails, renderer, renderer.draw(WorldView(world), trails)


def test_dtype_and_shape(rendered):
    _, world, _, renderer, img = rendered
    s = renderer.scale
    assert s == 2  # 300 x 300 map: longer side about 600 px
    assert img.dtype == np.uint8
    assert img.shape == (world.height * s, world.width * s, 3)
    assert img.flags.c_contiguous


def test_frontier_colour_and_y_axis(rendered):
    _, world, _, renderer, img = rendered
    cells = WorldView(world).frontier_cells()
    assert len(cells) > 0
    s, h = renderer.scale, world.height
    rows_up = (h - 1 - cells[:, 1]) * s + s // 2  # y up: row 0 is y = height
    rows_down = cells[:, 1] * s + s // 2  # what a y-down image would hold
    cols = cells[:, 0] * s + s // 2
    hits_up = _has_colour(img[rows_up, cols], FRONTIER_COLOUR).mean()
    hits_down = _has_colour(img[rows_down, cols], FRONTIER_COLOUR).mean()
    # overlays (footprints on the frontier's edge, trails, mines) cover some frontier cells
    assert hits_up > 0.3
    assert hits_down < hits_up / 3


def test_robot_colour_at_robot_pixel(rendered):
    _, world, _, renderer, img = rendered
    pos = world.positions
    d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    isolated = d.min(axis=1) * renderer.scale > 4 * renderer._robot_r
    isolated[-1] = True  # the last robot is drawn on top of the others
    for i in np.flatnonzero(isolated):
        r, c = _pixel(renderer, pos[i])
        assert tuple(img[r, c]) == robot_colour(i), f"robot {i} at pixel {(r, c)}"


def test_found_mines_and_obstacles_drawn(rendered):
    name, world, _, renderer, img = rendered
    if world.n_mines_found:
        assert _has_colour(img, FOUND_MINE_COLOUR).sum() > 0
    if name == "obstacles":
        x, y, _ = world.scenario.obstacles[0]
        assert tuple(img[_pixel(renderer, (x, y))]) == OBSTACLE_COLOUR


def test_draw_leaves_world_unchanged():
    scenario = SCENARIOS["obstacles"]()
    world, trails = _run(scenario)
    before = _snapshot(world)
    trails_before = trails.copy()
    renderer = Renderer(scenario)
    renderer.draw(WorldView(world), trails)
    renderer.draw(WorldView(world), None)
    after = _snapshot(world)
    for key, value in before.items():
        np.testing.assert_array_equal(after[key], value, err_msg=key)
    np.testing.assert_array_equal(trails, trails_before)


def test_image_changes_between_steps():
    scenario = SCENARIOS["disk"]()
    world, trails = _run(scenario, steps=5)
    renderer = Renderer(scenario)
    view = WorldView(world)
    a = renderer.draw(view, trails)
    n = scenario.n_robots
    world.step(np.column_stack([np.zeros(n), np.full(n, scenario.speed)]))
    trails = np.concatenate([trails, world.positions[None]])
    b = renderer.draw(view, trails)
    assert a.shape == b.shape
    assert (a != b).any(axis=-1).sum() > 100
    # drawing again without a step gives the same frame (no hidden state drifts)
    np.testing.assert_array_equal(renderer.draw(view, trails), b)


def test_y_axis_up_for_robots():
    scenario = get_scenario("thesis-single", start_headings=np.pi / 2)
    world = OneWorld(scenario, pad=32, global_size=32)
    world.reset(np.random.default_rng(0))
    renderer = Renderer(scenario)
    r0, c0 = _pixel(renderer, world.positions[0])
    for _ in range(5):
        world.step(np.array([[0.0, scenario.speed]]))
    r1, c1 = _pixel(renderer, world.positions[0])
    assert r1 < r0 and c1 == c0  # moving north moves up the image
    img = renderer.draw(WorldView(world), None)
    assert tuple(img[r1, c1]) == robot_colour(0)


@pytest.mark.parametrize("sensor", ["disk", "sector"])
def test_footprint_shape(sensor):
    scenario = get_scenario("thesis-multi5", sensor=sensor)
    world = OneWorld(scenario, pad=32, global_size=32)
    world.reset(np.random.default_rng(0))
    renderer = Renderer(scenario)
    img = renderer.draw(WorldView(world), None)
    i = scenario.n_robots - 1  # the last robot: drawn on top, at one end of the line
    pos, th, rad = world.positions[i], world.headings[i], scenario.vision_radius
    ahead = pos + rad * np.array([np.cos(th), np.sin(th)])
    aside = pos + rad * np.array([np.cos(th + np.pi / 2), np.sin(th + np.pi / 2)])
    assert _near(img, _pixel(renderer, ahead), robot_colour(i))
    assert _near(img, _pixel(renderer, aside), robot_colour(i)) == (sensor == "disk")


def test_scale_and_bad_input():
    small = get_scenario("thesis-single", width=60, height=30, n_mines=5)
    assert Renderer(small).scale == 10
    assert Renderer(get_scenario("large-10")).scale == 1
    world = OneWorld(small, pad=32, global_size=32)
    world.reset(np.random.default_rng(1))
    img = Renderer(small, scale=3).draw(WorldView(world), np.zeros((4, 1, 2)) + 10.0)
    assert img.shape == (90, 180, 3) and img.dtype == np.uint8
    big = get_scenario("large-10")
    world = OneWorld(big, pad=32, global_size=32)
    world.reset(np.random.default_rng(1))
    assert Renderer(big).draw(WorldView(world), None).shape == (600, 600, 3)
    with pytest.raises(ValueError, match="scale"):
        Renderer(small, scale=0)
    with pytest.raises(ValueError, match="trails"):
        Renderer(small).draw(WorldView(world), np.zeros((3, 2)))


def test_sample_png(tmp_path):
    sample = str(tmp_path / "render.png")
    scenario = get_scenario("obstacles-5")
    world, trails = _run(scenario, steps=30)
    img = Renderer(scenario).draw(WorldView(world), trails)
    assert cv2.imwrite(sample, cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    back = cv2.cvtColor(cv2.imread(sample), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(back, img)


def test_human_window_headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    window = HumanWindow()
    window.close()  # closing an unopened window is fine
    frame = np.zeros((40, 60, 3), np.uint8)
    window.show(frame)
    assert window.is_open and not window.interactive
    window.show(np.full((40, 60, 3), 200, np.uint8))
    window.show(np.zeros((20, 30, 3), np.uint8))  # a new frame size
    window.close()
    window.close()
    assert not window.is_open


def test_human_window_agg_backend_subprocess():
    code = (
        "import numpy as np\n"
        "from mrcov_env.render import HumanWindow\n"
        "w = HumanWindow()\n"
        "for v in (0, 128, 255):\n"
        "    w.show(np.full((30, 50, 3), v, np.uint8))\n"
        "assert not w.interactive\n"
        "w.close(); w.close()\n"
        "print('ok')\n"
    )
    env = dict(os.environ, MPLBACKEND="Agg", DISPLAY=":0")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run(
        [sys.executable, "-W", "error::UserWarning", "-c", code],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_trail_layer_incremental_and_reset():
    scenario = get_scenario("thesis-single", start_headings=0.3)
    world = OneWorld(scenario, pad=32, global_size=32)
    world.reset(np.random.default_rng(0))
    view = WorldView(world)
    renderer = Renderer(scenario)
    trails = [world.positions.copy()]
    for t in range(25):
        world.step(np.array([[0.08 * np.sin(t / 3.0), scenario.speed]]))
        trails.append(world.positions.copy())
        frame = renderer.draw(view, np.array(trails))
    # drawn step by step, the trail looks as if drawn at once (up to anti-aliasing at the joints)
    fresh = Renderer(scenario).draw(view, np.array(trails))
    assert np.abs(frame.astype(int) - fresh).max() <= 32
    # a new episode (shorter trails) clears the old trajectory
    world.reset(np.random.default_rng(1))
    again = renderer.draw(view, world.positions[None])
    np.testing.assert_array_equal(again, Renderer(scenario).draw(view, world.positions[None]))
    np.testing.assert_array_equal(again, Renderer(scenario).draw(view, None))
