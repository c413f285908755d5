"""Differential-drive dynamics (``kinematics="diffdrive"``, ``mrcov_env.core.dynamics``): the
Scenario's new fields and their validation, the model's basic motions, friction and energy, the
integrator against ``scipy``'s ``solve_ivp``, the heading-rate controller, and the env in both
action modes (PettingZoo API, determinism, pickling, map edges and obstacles, DisCoverage)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher
from pettingzoo.test import parallel_api_test
from scipy.integrate import solve_ivp

import mrcov_env
from baselines import make_policy
from mrcov_env.actions import ActionCodec
from mrcov_env.core import dynamics as D
from mrcov_env.evaluation import evaluate
from mrcov_env.scenario import Scenario

DIFF = Scenario(kinematics="diffdrive")
TORQUE = Scenario(kinematics="diffdrive", action_mode="torque")
SMALL = dict(width=60, height=60, n_robots=3, n_mines=5, max_steps=60, obs_local_size=16,
             obs_global_size=8, kinematics="diffdrive")  # fmt: skip


def drive(s, torques, q0=(0.0, 0.0), substeps=D.SUBSTEPS, start=(500.0, 500.0), heading=0.0):
    """One robot on an open 1000 m map under a torque sequence (N m): the state after each step
    as rows (x, y, heading, q'_R, q'_L)."""
    pos, hd = np.array([start]), np.array([heading])
    ws = np.array([q0], np.float64)
    dist, blocked = np.zeros(1), np.zeros(1, bool)
    out = []
    for tau in np.asarray(torques, np.float64):
        D.move_diffdrive(pos, hd, ws, tau[None, :], True, D.model_array(s), substeps, 1000, 1000,
                         np.zeros((0, 3)), np.zeros((0, 0), bool), dist, blocked)  # fmt: skip
        out.append([pos[0, 0], pos[0, 1], hd[0], ws[0, 0], ws[0, 1]])
    return np.array(out)


def mass_matrix(s):
    """Thesis eq. 2.9-2.12, written out again (x_c = 0, y_c = cog_offset)."""
    R, L, m, mw, yc = s.wheel_radius, s.axle_half_length, s.mass, s.wheel_mass, s.cog_offset
    inertia = s.inertia + 2 * mw * L**2 + m * yc**2
    m11 = R**2 / 4 * m + R**2 / (4 * L**2) * inertia + R**2 * mw - R**2 / (2 * L) * m * yc
    m12 = R**2 / 4 * m - R**2 / (4 * L**2) * inertia + R**2 / 2 * mw
    m22 = R**2 / 4 * m + R**2 / (4 * L**2) * inertia + R**2 * mw + R**2 / (2 * L) * m * yc
    return np.array([[m11 + s.wheel_inertia, m12], [m12, m22 + s.wheel_inertia]])


def energy(s, q):
    return 0.5 * q @ mass_matrix(s) @ q


# ---------------------------------------------------------------------- scenario


def test_defaults_unchanged_and_documented_values():
    s = Scenario()
    assert s.kinematics == "unicycle" and s.action_mode == "heading"
    assert mrcov_env.parallel_env().action_space("robot_0").shape == (1,)
    assert mrcov_env.parallel_env(kinematics="diffdrive").action_space("robot_0").shape == (1,)
    assert mrcov_env.parallel_env(**SMALL, action_mode="torque").action_space("robot_0").shape == (
        2,
    )


@pytest.mark.parametrize(
    "field,value",
    [("wheel_radius", 0.0), ("axle_half_length", -0.1), ("mass", 0.0), ("mass", math.inf),
     ("wheel_mass", -1.0), ("inertia", -0.5), ("wheel_inertia", -1e-3), ("cog_offset", 0.28),
     ("cog_offset", -0.5), ("viscous_friction", -0.1), ("static_friction", -0.1),
     ("static_friction", 20.0), ("max_torque", 0.0), ("max_torque", 1e7)],
)  # fmt: skip
def test_bad_dynamics_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"Scenario\.{field} = "):
        Scenario(kinematics="diffdrive", **{field: value})
    with pytest.raises(
        ValueError, match=rf"Scenario\.{field} = "
    ):  # validated whatever the kinematics
        Scenario(**{field: value})


def test_wrong_types_and_singular_mass_matrix():
    with pytest.raises(TypeError, match="Scenario.mass must be a real number"):
        Scenario(kinematics="diffdrive", mass="heavy")
    with pytest.raises(TypeError, match="Scenario.action_mode must be a string"):
        Scenario(kinematics="diffdrive", action_mode=1)
    with pytest.raises(ValueError, match="Scenario.action_mode = 'torques'.*did you mean 'torque'"):
        Scenario(kinematics="diffdrive", action_mode="torques")
    with pytest.raises(ValueError, match=r"Scenario.inertia = 0.*not positive definite"):
        Scenario(kinematics="diffdrive", inertia=0.0, wheel_mass=0.0, wheel_inertia=0.0)


@pytest.mark.parametrize(
    "kw", [dict(), dict(kinematics="holonomic"), dict(kinematics="diffdrive", speed_control=True)]
)
def test_torque_mode_only_with_diffdrive(kw):
    with pytest.raises(ValueError, match="Scenario.action_mode = 'torque' is invalid"):
        Scenario(action_mode="torque", **kw)


def test_new_fields_round_trip_through_toml(tmp_path):
    s = TORQUE.replace(mass=30.0, cog_offset=0.02, static_friction=0.5)
    s.to_toml(tmp_path / "s.toml")
    assert Scenario.from_toml(tmp_path / "s.toml") == s
    assert Scenario.from_dict(s.to_dict()) == s and hash(s) == hash(Scenario.from_dict(s.to_dict()))


def test_dynamics_fields_are_ignored_by_the_unicycle():
    def episode(**kw):
        env = mrcov_env.parallel_env("thesis-multi5", **{**SMALL, "kinematics": "unicycle", **kw})
        env.reset(seed=4)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(15):
            act = {a: rng.uniform(-1, 1, (1,)).astype(np.float32) for a in env.agents}
            out.append(env.step(act)[0]["robot_1"]["state"].tobytes())
        return out

    assert episode() == episode(mass=10.0, max_torque=3.0, cog_offset=0.1)


# ---------------------------------------------------------------------- the model


def test_kernels_release_the_gil():
    kernels = {k: f for k, f in vars(D).items()
               if isinstance(f, CPUDispatcher) and f.__module__ == D.__name__}  # fmt: skip
    assert len(kernels) == 4
    assert [k for k, f in kernels.items() if not f.targetoptions.get("nogil")] == []


def test_equal_torques_drive_straight():
    traj = drive(DIFF, [[8.0, 8.0]] * 10, heading=0.7)
    assert np.abs(traj[:, 2] - 0.7).max() < 1e-12 and np.all(traj[:, 3] == traj[:, 4])
    along = (traj[:, :2] - 500.0) @ [math.cos(0.7), math.sin(0.7)]
    across = (traj[:, :2] - 500.0) @ [-math.sin(0.7), math.cos(0.7)]
    assert np.all(np.diff(along) > 0) and np.abs(across).max() < 1e-9


def test_opposite_torques_turn_in_place():
    traj = drive(DIFF, [[1.0, -1.0]] * 5)
    assert np.abs(traj[:, :2] - 500.0).max() < 1e-9
    assert np.allclose(traj[:, 3], -traj[:, 4], rtol=0, atol=1e-12)
    assert 0.1 < traj[0, 2] < traj[1, 2]  # counter-clockwise: the right wheel forwards


def test_zero_torque_friction_brings_the_robot_to_rest_and_never_adds_energy():
    s = DIFF.replace(cog_offset=0.05)  # the Coriolis terms of eq. 2.14 at work
    model, q = D.model_array(s), np.array([40.0, 25.0])
    energies = [energy(s, q)]
    for _ in range(400):
        q = np.array(D.wheel_step(q[0], q[1], 0.0, 0.0, model, 0.1))
        energies.append(energy(s, q))
    assert np.all(np.diff(energies) <= 1e-12 * energies[0])
    assert np.all(q == 0.0)  # stuck, not creeping about zero
    traj = drive(s, np.zeros((60, 2)), q0=(40.0, 25.0))
    assert np.all(traj[-10:, 3:] == 0.0) and np.all(traj[-10:, :3] == traj[-1, :3])


def test_speed_bounded_under_max_torque():
    s = DIFF.replace(viscous_friction=0.5)
    limit = (s.max_torque - s.static_friction) / s.viscous_friction  # where friction balances it
    q = drive(s, np.full((60, 2), s.max_torque))[:, 3]
    assert np.all(np.diff(q) >= 0) and q.max() <= limit and q[-1] > 0.995 * limit
    back = drive(s, np.full((60, 2), -s.max_torque))[:, 3]
    assert np.array_equal(back, -q)


def _reference(s, torques, q0):
    """The model of thesis eq. 2.7-2.17 by DOP853 (rtol = atol = 1e-10), one step of 1 s per torque."""
    m, R, L = mass_matrix(s), s.wheel_radius, s.axle_half_length

    def rhs(t, y, tau):
        _, _, th, qr, ql = y
        h12 = (qr - ql) * R**3 / (2 * L) * s.mass * s.cog_offset
        q = np.array([qr, ql])
        friction = s.viscous_friction * q + s.static_friction * np.sign(q)
        qdd = np.linalg.solve(m, tau - np.array([h12 * ql, -h12 * qr]) - friction)
        v, w = R / 2 * (qr + ql), R / (2 * L) * (qr - ql)
        return [v * math.cos(th), v * math.sin(th), w, qdd[0], qdd[1]]

    y, out = np.array([500.0, 500.0, 0.0, *q0]), []
    for tau in torques:
        y = solve_ivp(rhs, (0.0, 1.0), y, args=(tau,), method="DOP853", rtol=1e-10, atol=1e-10).y[
            :, -1
        ]
        out.append(y)
    return np.array(out)


def _errors(a, b):
    """Largest position [m], heading [rad] and wheel-speed [rad/s] errors over the steps."""
    dth = np.abs((a[:, 2] - b[:, 2] + math.pi) % (2 * math.pi) - math.pi)
    return np.hypot(*(a[:, :2] - b[:, :2]).T).max(), dth.max(), np.abs(a[:, 3:] - b[:, 3:]).max()


@pytest.mark.parametrize("seed", range(3))
def test_integrator_against_solve_ivp(seed):
    """20 s of random torques, 10 sub-steps per 1 s step (the env's), with the Coriolis terms on.

    Smooth (no static friction, torques in [-1, 1] x max_torque, speeds up to ~100 rad/s): below
    1 m, 0.15 rad and 0.15 rad/s; second order: 4 x the sub-steps gives 10 x less error. With
    static friction (torques in [0.3, 1] x max_torque from 5 rad/s, so no wheel reverses and the
    reference stays smooth; up to ~200 rad/s, ~500 m): below 2.5 m, 0.05 rad and 0.06 rad/s.
    """
    rng = np.random.default_rng(seed)
    s = DIFF.replace(static_friction=0.0, cog_offset=0.05)
    torques = rng.uniform(-1, 1, (20, 2)) * s.max_torque
    ref = _reference(s, torques, (0.0, 0.0))
    coarse = _errors(drive(s, torques), ref)
    fine = _errors(drive(s, torques, substeps=4 * D.SUBSTEPS), ref)
    assert np.all(np.array(coarse) < [1.0, 0.15, 0.15])
    assert np.all(np.array(fine) < np.array(coarse) / 10)

    s = DIFF.replace(cog_offset=0.05)
    torques = rng.uniform(0.3, 1, (20, 2)) * s.max_torque
    got = _errors(drive(s, torques, q0=(5.0, 5.0)), _reference(s, torques, (5.0, 5.0)))
    assert np.all(np.array(got) < [2.5, 0.05, 0.06])


def test_tracking_controller_reaches_the_commanded_speed_and_turn():
    s = DIFF.replace(max_turn_rate=1.0)
    env = mrcov_env.parallel_env("thesis-multi5", **{**SMALL, "width": 400, "height": 400},
                                 max_turn_rate=1.0, speed_control=True)  # fmt: skip
    env.reset(seed=0)
    w = env.unwrapped._world
    for _ in range(8):  # turn 0.3 rad/s at 3/4 of the speed: a circle of 11 m radius
        before = w.headings.copy()
        env.step({a: np.array([0.3, 0.5], np.float32) for a in env.agents})
    turned = (w.headings - before + math.pi) % (2 * math.pi) - math.pi
    assert np.allclose(turned, 0.3, atol=1e-6)
    assert np.allclose(w.distance - w.distance.mean(), 0.0, atol=1e-9)
    # the wheel speeds are the references (v* ± L omega*) / R, but for the 1e-4 that applying the
    # static friction after the trapezoidal step leaves (dt F_v TRACKING_TIME F_s / 2 M^2)
    ref = ((0.75 * s.speed + s.axle_half_length * 0.3) / s.wheel_radius,
           (0.75 * s.speed - s.axle_half_length * 0.3) / s.wheel_radius)  # fmt: skip
    assert np.allclose(w.wheel_speeds, ref, rtol=1e-4)
    # far beyond what the wheels can follow in a sub-step: the torques saturate
    assert D.tracking_torques(0.0, 0.0, 0.0, 50.0, D.model_array(s)) == (20.0, -20.0)


# ---------------------------------------------------------------------- the env


@pytest.mark.parametrize("mode", ["heading", "torque"])
def test_pettingzoo_parallel_api(mode):
    parallel_api_test(
        mrcov_env.parallel_env("thesis-multi5", **SMALL, action_mode=mode), num_cycles=60
    )


def _episode(env, seed, steps=40):
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        act = {a: rng.uniform(-1.5, 1.5, env.action_space(a).shape).astype(np.float32)
               for a in env.agents}  # fmt: skip
        obs, rew, *_ = env.step(act)
        out.append((obs["robot_0"]["state"].tobytes(), obs["robot_2"]["local"].tobytes(), rew))
    return out


@pytest.mark.parametrize("mode", ["heading", "torque"])
def test_same_seed_same_episode_and_pickle_mid_episode(mode):
    kw = dict(**SMALL, action_mode=mode, cog_offset=0.03, obstacles=((30.0, 40.0, 5.0),))
    a, b = (mrcov_env.parallel_env("thesis-multi5", **kw) for _ in range(2))
    assert _episode(a, 3) == _episode(b, 3)
    env = mrcov_env.parallel_env("thesis-multi5", **kw)
    env.reset(seed=5)
    act = {ag: np.full(env.action_space(ag).shape, 0.8, np.float32) for ag in env.agents}
    for _ in range(5):
        env.step(act)
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.unwrapped._world.wheel_speeds, env.unwrapped._world.wheel_speeds)
    assert np.any(env.unwrapped._world.wheel_speeds != 0.0)
    for _ in range(5):
        o1, r1, *_ = env.step(act)
        o2, r2, *_ = clone.step(act)
        assert r1 == r2 and o1["robot_1"]["state"].tobytes() == o2["robot_1"]["state"].tobytes()


def test_map_edges_and_obstacles_hold_under_random_torques():
    obstacles = ((20.0, 20.0, 6.0), (40.0, 35.0, 8.0))
    env = mrcov_env.parallel_env("thesis-multi5", **{**SMALL, "max_steps": 300},
                                 action_mode="torque", obstacles=obstacles,
                                 start_positions=((5.0, 5.0), (55.0, 55.0), (50.0, 10.0)))  # fmt: skip
    env.reset(seed=1)
    w = env.unwrapped._world
    rng = np.random.default_rng(1)
    blocked = 0
    for _ in range(300):
        env.step({a: rng.uniform(-0.2, 1.0, (2,)).astype(np.float32) for a in env.agents})
        assert np.all((w.positions >= 0.0) & (w.positions <= 60.0))
        for x, y, r in obstacles:
            assert np.all(np.hypot(w.positions[:, 0] - x, w.positions[:, 1] - y) >= r)
        blocked += int(w._blocked.sum())
    assert blocked > 0  # the obstacles were hit, and held


def test_map_file_walls_hold_in_every_sub_step():
    env = mrcov_env.parallel_env("office-5", kinematics="diffdrive", action_mode="torque",
                                 max_steps=200)  # fmt: skip
    env.reset(seed=2)
    w = env.unwrapped._world
    rng = np.random.default_rng(2)
    blocked = 0
    for _ in range(200):
        env.step({a: rng.uniform(-0.3, 1.0, (2,)).astype(np.float32) for a in env.agents})
        cells = np.floor(w.positions).astype(int)
        assert w.free[cells[:, 0], cells[:, 1]].all()
        blocked += int(w._blocked.sum())
    assert blocked > 0


def test_a_wall_stops_the_translation_not_the_turn(tmp_path):
    grid = np.zeros((60, 20), bool)
    grid[30:, :] = True  # a wall from x = 30 m
    np.save(tmp_path / "wall.npy", grid)
    kw = {**SMALL, "width": None, "height": None, "n_robots": 1, "vision_radius": 1.0}
    env = mrcov_env.parallel_env("thesis-multi5", **kw, map_file=str(tmp_path / "wall.npy"),
                                 start_positions=((10.0, 10.0),), action_mode="torque")  # fmt: skip
    env.reset(seed=0)
    w = env.unwrapped._world
    for _ in range(6):
        env.step({"robot_0": np.array([1.0, 1.0], np.float32)})
        if w._blocked[0]:
            break
    assert w._blocked[0] and 29.99 < w.positions[0, 0] < 30.0
    assert np.all(w.wheel_speeds[0] == 0.0)  # stopped at the wall, not spinning its wheels
    before = w.positions[0].copy()
    env.step({"robot_0": np.array([0.05, -0.05], np.float32)})  # +-1 N m
    assert np.array_equal(w.positions[0], before) and w.headings[0] > 0.1  # but free to turn


def test_scripted_controllers_need_the_heading_mode():
    codec = ActionCodec(TORQUE)
    for call in (lambda: codec.encode_heading(1.0, 0.0), lambda: codec.encode_stay(0.0),
                 lambda: codec.encode_velocity(1.0, 0.0, 0.0, 0.0)):  # fmt: skip
        with pytest.raises(ValueError, match="action_mode='torque' takes wheel torques"):
            call()
    # a (1,) action is a turn only in the heading mode: in the torque mode it is refused
    env = mrcov_env.parallel_env("thesis-multi5", **SMALL, action_mode="torque")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"has shape \(1,\), expected \(2,\)"):
        env.step({a: np.zeros(1, np.float32) for a in env.agents})


def test_discoverage_covers_with_dynamics():
    kw = {**SMALL, "max_steps": 200}
    for kinematics in ("diffdrive", "unicycle"):
        (res,) = evaluate(make_policy("discoverage"), "thesis-multi5", [0],
                          overrides={**kw, "kinematics": kinematics})  # fmt: skip
        assert res.t90 is not None, kinematics
