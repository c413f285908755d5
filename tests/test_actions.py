"""mrcov_env.actions: the action space and decoding of every mode, encode -> decode round trips,
the validation errors, and the direction-vector head (including its boundary at exactly behind)."""

import math

import numpy as np
import pytest

import mrcov_env
from mrcov_env.actions import ActionCodec, turn_to_vector, vector_to_turn
from mrcov_env.core.geometry import wrap_angle

MODES = {
    "unicycle": dict(max_turn_rate=1.0),
    "speed": dict(speed_control=True, max_turn_rate=1.0),
    "holonomic": dict(kinematics="holonomic", max_turn_rate=1.0),
    "discrete": dict(discrete_turns=7, max_turn_rate=1.0),
    "thesis": {},
}


def codec(mode: str, **kw) -> ActionCodec:
    return ActionCodec(mrcov_env.get_scenario("thesis-multi5", n_robots=3, **MODES[mode], **kw))


def index(n: int = 3) -> dict:
    return {f"robot_{i}": i for i in range(n)}


@pytest.mark.parametrize("mode", sorted(MODES))
def test_space_is_the_envs(mode):
    env = mrcov_env.parallel_env("thesis-multi5", n_robots=3, **MODES[mode])
    assert env.action_space("robot_1") == codec(mode).space
    assert env.action_space("robot_0") is env.action_space("robot_2")


def test_decode_unicycle_clips_and_fast_path_agrees():
    c = codec("unicycle")
    acts = {a: np.array([v], np.float32) for a, v in zip(index(), [0.5, -3.0, 2.0], strict=True)}
    fast = c.decode(acts, index())
    slow = c.decode({a: [float(v[0])] for a, v in acts.items()}, index())
    assert np.array_equal(fast, slow)
    assert np.array_equal(
        fast, [[0.5, c.scenario.speed], [-1.0, c.scenario.speed], [1.0, c.scenario.speed]]
    )


def test_decode_speed_control_fast_path_agrees_with_the_checked_path():
    c = codec("speed")
    values = [[0.5, -3.0], [-0.25, 0.4], [2.0, 1.0]]
    acts = {a: np.array(v, np.float32) for a, v in zip(index(), values, strict=True)}
    fast = c.decode(acts, index())
    slow = c.decode({a: [float(x) for x in v] for a, v in acts.items()}, index())
    assert np.array_equal(fast, slow)
    speed = c.scenario.speed
    assert np.array_equal(fast[0], [0.5, 0.0]) and np.array_equal(fast[2], [1.0, speed])
    nan = dict(acts, robot_1=np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match=r"robot_1 is \[nan, 0.0\]"):
        c.decode(nan, index())


def test_decode_speed_holonomic_and_discrete():
    s = codec("speed").scenario
    out = codec("speed").decode({"robot_0": [0.2, -1.0], "robot_1": [0.0, 0.0]}, index())
    assert np.array_equal(out[:2], [[0.2, 0.0], [0.0, 0.5 * s.speed]])
    assert np.array_equal(out[2], [0.0, s.speed])  # no action: straight on
    h = codec("holonomic").decode({"robot_0": [1.0, 1.0, -0.5]}, index())
    assert np.allclose(h[0], [s.speed / math.sqrt(2), s.speed / math.sqrt(2), -0.5])
    d = codec("discrete")
    assert np.array_equal(d.turns, np.linspace(-1, 1, 7))
    out = d.decode({"robot_0": 0, "robot_1": np.int64(6), "robot_2": np.array(3)}, index())
    assert np.array_equal(out[:, 0], [-1.0, 1.0, 0.0])


def _decode_batch_with_numpy(c: ActionCodec, a: np.ndarray) -> np.ndarray:
    """The batch decoding's numpy arithmetic before the unicycle's kernel (the reference)."""
    s = c.scenario
    a = np.clip(a.astype(np.float64), -1.0, 1.0)
    controls = np.empty((*a.shape[:2], 2))
    controls[..., 0] = a[..., 0] * s.max_turn_rate
    controls[..., 1] = (a[..., 1] + 1.0) / 2.0 * s.speed if s.speed_control else s.speed
    return controls


@pytest.mark.parametrize("mode", ["unicycle", "speed", "thesis", "holonomic"])
def test_decode_batch_equals_decode_world_by_world_and_the_numpy_arithmetic(mode):
    c = codec(mode)
    rng = np.random.default_rng(5)
    for trial in range(50):
        k = int(rng.integers(1, 6))
        dtype = (np.float32, np.float64, np.int64)[trial % 3]
        a = rng.uniform(-2.5, 2.5, (k, 3, *c.space.shape))
        a[rng.random(a.shape) < 0.1] = 0.0
        a = (np.round(a) if dtype is np.int64 else a).astype(dtype)
        before = a.copy()
        flat = a.reshape(k * 3, *c.space.shape)
        out = c.decode_batch(flat if trial % 2 else a)
        assert np.array_equal(a, before)  # the caller's array is not clipped in place
        for w in range(k):
            acts = {f"robot_{i}": a[w, i].astype(np.float64) for i in range(3)}
            assert np.array_equal(out[w], c.decode(acts, index()))
        if mode != "holonomic":
            assert np.array_equal(out, _decode_batch_with_numpy(c, a))


@pytest.mark.parametrize("mode", ["unicycle", "speed"])
def test_decode_batch_names_the_first_robot_with_a_non_finite_value(mode):
    c = codec(mode)
    a = np.zeros((4, 3, *c.space.shape))
    a[2, 1, -1] = np.inf
    a[3, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"world 2, robot_1 is \[.*inf\]: NaN and infinite"):
        c.decode_batch(a)


@pytest.mark.parametrize(
    "mode, action, error, text",
    [
        ("unicycle", [np.nan], ValueError, r"robot_1 is \[nan\]"),
        ("unicycle", [0.1, 0.2], ValueError, r"robot_1 has shape \(2,\)"),
        ("unicycle", "left", TypeError, "robot_1 must be a float array"),
        ("unicycle", True, TypeError, "robot_1"),
        ("discrete", 7, ValueError, r"robot_1 is 7, expected an integer in \[0, 6\]"),
        ("discrete", 1.0, TypeError, r"robot_1 must be an integer in \[0, 6\], got 1.0"),
    ],
)
def test_decode_errors_name_the_robot_and_value(mode, action, error, text):
    with pytest.raises(error, match=text):
        codec(mode).decode({"robot_0": codec(mode).encode_stay(0.0), "robot_1": action}, index())


@pytest.mark.parametrize("mode", sorted(MODES))
def test_encode_heading_round_trip(mode):
    c = codec(mode)
    s = c.scenario
    rng = np.random.default_rng(0)
    for _ in range(300):
        target, heading, fraction = rng.uniform(-4, 4), rng.uniform(-np.pi, np.pi), rng.random()
        a = c.encode_heading(target, heading, fraction)
        assert c.space.contains(a)
        ctrl = c.decode({"robot_0": a}, index())[0]
        want = wrap_angle(target - heading)
        if c.holonomic:
            assert ctrl[0] == pytest.approx(fraction * s.speed * math.cos(target), abs=1e-6)
            assert ctrl[1] == pytest.approx(fraction * s.speed * math.sin(target), abs=1e-6)
            assert ctrl[2] == pytest.approx(np.clip(want, -1, 1), abs=1e-6)
            continue
        if c.discrete:
            assert ctrl[0] == c.turns[np.argmin(np.abs(c.turns - want))]
        else:
            assert ctrl[0] == pytest.approx(
                np.clip(want, -s.max_turn_rate, s.max_turn_rate), abs=1e-6
            )
        speed = fraction * s.speed if c.speed_control else s.speed
        assert ctrl[1] == pytest.approx(speed, abs=1e-6)


def test_encoder_turns_to_the_target_heading():
    c = codec("thesis")
    for target, heading in [(0.3, -2.0), (-math.pi, 0.5), (math.pi, -math.pi), (2.0, 2.0)]:
        a = c.encode_heading(target, heading)
        turn = c.decode({"robot_0": a}, index())[0, 0]
        assert wrap_angle(heading + turn - target) == pytest.approx(0, abs=1e-6)


def test_encode_velocity_and_stay():
    h = codec("holonomic")
    v = h.scenario.speed
    ctrl = h.decode({"robot_0": h.encode_velocity(0.3 * v, -0.4 * v, 0.25, 1.0)}, index())[0]
    assert np.allclose(ctrl, [0.3 * v, -0.4 * v, 0.25], atol=1e-6)
    u = codec("speed")
    ctrl = u.decode({"robot_0": u.encode_velocity(0.0, 0.5 * v, 0.0, math.pi / 2)}, index())[0]
    assert np.allclose(ctrl, [0.0, 0.5 * v], atol=1e-6)
    for mode, moves in [("holonomic", False), ("speed", False), ("unicycle", True)]:
        c = codec(mode)
        assert c.can_stop is not moves
        ctrl = c.decode({"robot_0": c.encode_stay(0.3)}, index())[0]
        speed = ctrl[1] if not c.holonomic else math.hypot(ctrl[0], ctrl[1])
        assert bool(speed > 0) is moves
    d = codec("discrete")
    assert d.encode_stay(0.0) == 6


def test_direction_vectors_round_trip_and_keep_the_old_arithmetic():
    rng = np.random.default_rng(1)
    heading = rng.uniform(-np.pi, np.pi, 2000)
    state = np.zeros((2000, 7), np.float32)
    state[:, 2], state[:, 3] = np.cos(heading), np.sin(heading)
    turns = rng.uniform(-1, 1, (2000, 1)).astype(np.float32)
    for rate in (math.pi, 0.5):
        back = vector_to_turn(turn_to_vector(turns, state, rate), state, rate)
        assert back.dtype == np.float32 and back.shape == (2000, 1)
        assert np.allclose(back, turns, atol=1e-5)
    vectors = rng.normal(size=(2000, 2)).astype(np.float32)
    vectors[:50] = -state[:50, 2:4]  # exactly behind for some of them
    target = np.arctan2(vectors[:, 1], vectors[:, 0])
    head = np.arctan2(state[:, 3], state[:, 2])
    old = ((target - head + np.pi) % (2.0 * np.pi) - np.pi) / math.pi
    assert np.array_equal(
        vector_to_turn(vectors, state, math.pi)[:, 0], np.clip(old, -1, 1).astype(np.float32)
    )


def test_a_target_exactly_behind_turns_clockwise():
    """The direction-vector head's boundary (``negative_pi``), unlike ``encode_heading``'s."""
    for heading, target in [((-1, 0), (1, 0)), ((1, 0), (-1, 0))]:
        state = np.array([[0, 0, *heading, 0, 0, 0]], np.float32)
        assert vector_to_turn(np.array([target], np.float32), state, math.pi)[0, 0] == -1.0
    assert codec("thesis").encode_heading(math.pi, 0.0)[0] == 1.0  # (-pi, pi]: counter-clockwise
