"""Per-robot knowledge (mrcov_env.core.knowledge) against a plain reference: sets of explored cells
and found mines per robot, recomputed from each step's footprints and the history of meetings."""

import numpy as np
import pytest
from one_world import OneWorld

from mrcov_env.core import World
from mrcov_env.core import kernels as K
from mrcov_env.core.geometry import sector_quality_at
from mrcov_env.core.knowledge import components
from mrcov_env.scenario import Scenario


def footprint(world, i):
    """Cells robot i sensed this step: truly explored, centre within the radius, and (sector) a
    positive quality."""
    s = world.scenario
    x, y = world.positions[i]
    th = world.headings[i]
    explored = world.interior(K.EXPLORED) != 0
    cells = set()
    for ix, iy in np.argwhere(explored):
        dx, dy = ix + 0.5 - x, iy + 0.5 - y
        if dx * dx + dy * dy > s.vision_radius**2:
            continue
        if s.sensor == "sector":
            p = sector_quality_at(
                dx, dy, np.cos(th), np.sin(th), s.vision_radius, s.sensor_half_angle
            )
            if p <= 0.0:
                continue
        cells.add((int(ix), int(iy)))
    return cells


class Reference:
    def __init__(self, world):
        self.world = world
        n = world.n
        self.cells = [set() for _ in range(n)]
        self.mines = [set() for _ in range(n)]
        self.seen = np.zeros((n, n), np.int64)
        self.pos = np.repeat(world.positions[None], n, axis=0)
        self.head = np.repeat(world.headings[None], n, axis=0)

    def step(self, links):
        w = self.world
        s = w.scenario
        for i in range(w.n):
            own = footprint(w, i)
            self.cells[i] |= own
            if s.sensor == "disk":
                self.mines[i] |= {int(w.mine_grid[c]) for c in own if w.mine_grid[c] >= 0}
        if s.sensor == "sector":
            for m in np.flatnonzero(w.mine_step == w.step_count):
                self.mines[int(w.mine_finder[m])].add(int(m))
        for i in range(w.n):
            self.seen[i, i] = w.step_count
            self.pos[i, i] = w.positions[i]
            self.head[i, i] = w.headings[i]
        if s.comm_hops is None:
            label = components(links)
            groups = [np.flatnonzero(label == c) for c in range(label.max() + 1)]
            rounds = [[(i, g) for g in groups for i in g]]
        else:
            rounds = [
                [(i, np.flatnonzero(links[i]).tolist() + [i]) for i in range(w.n)]
            ] * s.comm_hops
        for r in rounds:
            cells = [set().union(*(self.cells[j] for j in g)) for _, g in r]
            mines = [set().union(*(self.mines[j] for j in g)) for _, g in r]
            seen, pos, head = self.seen.copy(), self.pos.copy(), self.head.copy()
            for (i, g), c, m in zip(r, cells, mines, strict=True):
                self.cells[i], self.mines[i] = c, m
                for k in range(w.n):
                    best = max(g, key=lambda j: (seen[j, k], -j))
                    self.seen[i, k], self.pos[i, k] = seen[best, k], pos[best, k]
                    self.head[i, k] = head[best, k]


def frontier_of(explored, free):
    grown = np.zeros_like(explored)
    p = np.pad(explored, 1)
    for dx in (0, 1, 2):
        for dy in (0, 1, 2):
            grown |= p[dx : dx + explored.shape[0], dy : dy + explored.shape[1]]
    return grown & ~explored & free


def random_scenario(rng):
    return Scenario(
        width=int(rng.integers(20, 45)),
        height=int(rng.integers(20, 45)),
        n_robots=int(rng.integers(2, 7)),
        start_positions="random",
        n_mines=int(rng.integers(0, 40)),
        vision_radius=float(rng.uniform(2.0, 6.0)),
        sensor=str(rng.choice(["disk", "sector"])),
        speed=float(rng.uniform(1.0, 4.0)),
        obstacles=((10.0, 10.0, 3.0),) if rng.random() < 0.5 else (),
        comm_range=float(rng.uniform(3.0, 25.0)),
        comm_every=int(rng.integers(1, 4)),
        comm_loss=float(rng.choice([0.0, 0.3])),
        comm_hops=[None, 1, 2][int(rng.integers(3))],
        obs_local_size=8,
        obs_global_size=8,
    )


@pytest.mark.parametrize("episode", range(24))
def test_knowledge_matches_the_history_of_meetings(episode):
    rng = np.random.default_rng(episode)
    s = random_scenario(rng)
    world = OneWorld(s, pad=4, global_size=8)
    world.reset(np.random.default_rng(episode))
    know = world.knowledge
    ref = Reference(world)
    free = world.free
    for t in range(30):
        if t:
            controls = np.column_stack(
                [rng.uniform(-np.pi, np.pi, s.n_robots), rng.uniform(0, s.speed, s.n_robots)]
            )
            world.step(controls)
        links = know.links
        if t % s.comm_every or s.n_robots == 1:
            assert not links.any()
        d = np.hypot(*(world.positions[:, None] - world.positions[None]).transpose(2, 0, 1))
        assert not (links & (d > s.comm_range)).any()  # links only in range
        if s.comm_loss == 0 and t % s.comm_every == 0:
            assert (links == ((d <= s.comm_range) & ~np.eye(s.n_robots, dtype=bool))).all()
        ref.step(links)
        truth = world.interior(K.EXPLORED) != 0
        union = np.zeros_like(truth)
        for i in range(s.n_robots):
            explored = know.interior(i, K.EXPLORED) != 0
            assert {tuple(c) for c in np.argwhere(explored)} == ref.cells[i], (t, i)
            assert know.count[i] == len(ref.cells[i])
            frontier = know.interior(i, K.FRONTIER) != 0
            assert (frontier == frontier_of(explored, free)).all(), (t, i)
            assert set(np.flatnonzero(know.mines[i] >= 0).tolist()) == ref.mines[i], (t, i)
            mines = know.interior(i, K.MINES) != 0
            assert mines.sum() == len(ref.mines[i])
            union |= explored
        assert (union == truth).all()  # every explored cell is known to the robot that saw it
        assert (know.seen == ref.seen).all(), t
        assert (know.positions == ref.pos).all(), t
        assert (know.headings == ref.head).all(), t


def test_an_unlimited_range_is_the_shared_map():
    s = Scenario(width=60, height=50, n_robots=4, n_mines=30, comm_range=1e6, obs_local_size=8)
    world = OneWorld(s, pad=4)
    world.reset(np.random.default_rng(3))
    rng = np.random.default_rng(4)
    for _ in range(20):
        world.step(np.column_stack([rng.uniform(-3, 3, 4), np.full(4, 4.0)]))
        for i in range(4):
            for p in (K.EXPLORED, K.FRONTIER, K.MINES, K.GAIN):
                assert (world.knowledge.interior(i, p) == world.interior(p)).all()
            assert (world.knowledge.gplanes[i] == world.gplanes).all()
            assert (world.knowledge.gains[i].total == world.gain.total).all()


def test_the_default_allocates_no_knowledge():
    assert World(Scenario(obs_local_size=8), pad=4).knowledge is None


def test_a_merge_replays_only_what_changed():
    """Two robots far apart, then one exchange: each replays the other's log, not the map."""
    s = Scenario(width=200, height=40, n_robots=2, start_positions=((10, 20), (190, 20)),
                 n_mines=0, vision_radius=5.0, comm_range=50.0, obs_local_size=8)  # fmt: skip
    world = OneWorld(s, pad=4)
    world.reset(np.random.default_rng(0))
    k = world.knowledge
    assert (k.clock == np.diag(k.log_len)).all()  # out of range: nothing exchanged
    a, b = k.log_len.copy()
    world.positions[:] = ((100, 20), (120, 20))
    world.step(np.zeros((2, 2)))
    assert k.links[0, 1]
    assert (k.clock == k.log_len[None]).all()
    assert k.count[0] == k.count[1] == world.explored_count
    assert k.log_len[0] > a and k.log_len[1] > b


# ---------------------------------------------------------------------- scenario and env
@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"comm_range": -1.0}, "comm_range"),
        ({"comm_range": float("nan")}, "comm_range"),
        ({"comm_range": 2e6}, "comm_range"),
        ({"comm_range": 50.0, "comm_every": 0}, "comm_every"),
        ({"comm_range": 50.0, "comm_loss": 1.5}, "comm_loss"),
        ({"comm_range": 50.0, "comm_loss": -0.1}, "comm_loss"),
        ({"comm_range": 50.0, "comm_hops": 0}, "comm_hops"),
        ({"comm_every": 2}, "comm_every"),  # set without a range: nothing to exchange
        ({"comm_loss": 0.3}, "comm_loss"),
        ({"comm_hops": 1}, "comm_hops"),
    ],
)
def test_bad_values_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"Scenario.{field} = "):
        Scenario(**kwargs)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"comm_range": "far"}, "comm_range"), ({"comm_range": 50.0, "comm_hops": 1.5}, "comm_hops"),
     ({"comm_range": 50.0, "comm_every": True}, "comm_every")],
)  # fmt: skip
def test_wrong_types_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(TypeError, match=f"Scenario.{field} must be"):
        Scenario(**kwargs)


def test_toml_round_trip(tmp_path):
    for s in (Scenario(comm_range=75, comm_every=3, comm_loss=0.3, comm_hops=2),
              Scenario(comm_range=40.0), Scenario()):  # fmt: skip
        path = tmp_path / "s.toml"
        s.to_toml(path)
        assert Scenario.from_toml(path) == s
    assert Scenario(comm_range=75).comm_range == 75.0


def small_env(**kw):
    import mrcov_env

    base = {"width": 80, "height": 60, "n_mines": 20, "obs_local_size": 16, "obs_global_size": 8,
            "max_steps": 40}  # fmt: skip
    return mrcov_env.parallel_env("thesis-multi5", **{**base, **kw})


def test_pettingzoo_api_and_determinism_with_loss():
    from pettingzoo.test import parallel_api_test

    kw = {"comm_range": 15.0, "comm_loss": 0.3, "comm_every": 2, "start_positions": "random"}
    parallel_api_test(small_env(**kw), num_cycles=40)
    runs = []
    for _ in range(2):
        env = small_env(**kw)
        obs, _ = env.reset(seed=5)
        out = []
        rng = np.random.default_rng(0)
        while env.agents:
            acts = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents}
            obs, _, _, _, infos = env.step(acts)
            out.append((obs, infos, env.state()))
        runs.append(out)
    for (o1, i1, s1), (o2, i2, s2) in zip(*runs, strict=True):
        assert i1 == i2 and (s1 == s2).all()
        for a in o1:
            for key in o1[a]:
                assert (o1[a][key] == o2[a][key]).all()


def test_observations_and_infos_read_each_robots_knowledge():
    env = small_env(comm_range=10.0, start_positions=((5, 5), (75, 55), (5, 55), (75, 5), (40, 30)))
    obs, infos = env.reset(seed=0)
    w = env._world
    k = w.knowledge
    for _ in range(15):
        acts = {a: np.array([0.3], np.float32) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
    for i, a in enumerate(env.possible_agents):
        assert infos[a]["coverage"] == w.coverage
        assert infos[a]["known_coverage"] == k.count[i] / w.n_free < w.coverage
        assert infos[a]["neighbours"] == [f"robot_{j}" for j in np.flatnonzero(k.links[i])]
        g = obs[a]["global"]
        assert (g[:5] == k.gplanes[i]).all()
        assert obs[a]["state"][4] == np.float32(k.count[i] / w.n_free)
    state = env.state()  # the true global state
    assert (state[: 5 * 64] == (w.gplanes.astype(np.float32).ravel() / 255)).all()


def test_the_default_infos_have_no_knowledge_keys():
    _, infos = small_env().reset(seed=0)
    assert set(infos["robot_0"]) == {"coverage", "mines_found", "distance", "collisions"}


# ---------------------------------------------------------------------- per-robot views
def test_robot_views_read_each_robots_knowledge():
    env = small_env(comm_range=10.0, start_positions=((5, 5), (75, 55), (5, 55), (75, 5), (40, 30)))
    env.reset(seed=0)
    for _ in range(5):
        env.step({a: np.array([0.2], np.float32) for a in env.agents})
    view, k = env.world, env._world.knowledge
    assert not view.shared
    for i in range(5):
        r = view.robot(i)
        assert r.index == i and not r.shared
        assert (r.explored == (k.interior(i, K.EXPLORED) != 0)).all()
        assert (r.frontier_cells() == np.argwhere(k.interior(i, K.FRONTIER) != 0)).all()
        assert (r.positions == k.positions[i]).all() and (r.positions[i] == view.positions[i]).all()
        assert (r.position_age == view.step_count - k.seen[i]).all() and r.position_age[i] == 0
        assert (r.gain == k.gains[i].total).all()
        assert r.coverage == k.coverage(i) < view.coverage
        labels = r.voronoi_labels()
        assert (r.voronoi_labels_of(np.argwhere(labels >= 0)) == labels.ravel()).all()
    with pytest.raises(IndexError, match="robot index 5"):
        view.robot(5)
    shared = small_env()
    shared.reset(seed=0)
    assert shared.world.shared and shared.world.robot(2) is shared.world
    assert (shared.world.position_age == 0).all()


def run(policy, steps=40, **kw):
    from baselines import make_policy

    env = small_env(max_steps=steps, start_positions="random", **kw)
    obs, _ = env.reset(seed=1)
    p = make_policy(policy[0], **policy[1]) if isinstance(policy, tuple) else make_policy(policy)
    p.reset(env, 1)
    trace = []
    while env.agents:
        obs, _, _, _, infos = env.step(p.act(obs, env.world))
        trace.append(env.world.positions)
    return np.array(trace), infos


@pytest.mark.parametrize("name", ["discoverage", "vig", "nearest-frontier"])
def test_an_unlimited_range_decides_as_the_shared_map(name):
    """Every robot knows everything at every step, so its own decision is the team's."""
    shared, _ = run(name)
    own, _ = run(name, comm_range=1e6)
    assert (shared == own).all()


@pytest.mark.parametrize(
    "policy",
    [
        "discoverage",
        "vig",
        "nearest-frontier",
        "gradient",
        ("discoverage", {"idle_mode": "rendezvous"}),
    ],
)
def test_controllers_run_on_their_own_knowledge(policy):
    trace, infos = run(policy, comm_range=12.0, comm_loss=0.2)
    assert np.isfinite(trace).all()
    assert all(0 < i["known_coverage"] <= i["coverage"] for i in infos.values())


def test_rendezvous_heads_for_the_freshest_stale_teammate():
    from baselines import make_policy

    env = small_env(n_robots=2, comm_range=5.0, start_positions=((10, 30), (70, 30)), n_mines=0,
                    speed_control=True)  # fmt: skip
    obs, _ = env.reset(seed=0)
    p = make_policy("discoverage", idle_mode="rendezvous")
    p.reset(env, 0)
    assert p._rendezvous_target(env.world.robot(0)) == -1  # all seen at the start
    env._world.knowledge.seen[0, 1] = -3  # robot 0 last saw robot 1 three steps before the start
    assert p._rendezvous_target(env.world.robot(0)) == 1
    p.visited[0, 1] = -3
    assert p._rendezvous_target(env.world.robot(0)) == -1
    with pytest.raises(ValueError, match="rendezvous"):
        make_policy("discoverage", idle_mode="rendezvous", geodesic=True)


def test_redundancy_and_age():
    env = small_env(comm_range=8.0, start_positions="random")
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    while env.agents:
        env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
    view, k = env.world, env._world.knowledge
    assert view.redundant_cells == k.log_len.sum() - env._world.explored_count > 0
    assert view.redundant_steps.sum() > 0
    assert (view.knowledge_age >= 0).all() and view.knowledge_age.max() > 0
    assert (view.links == k.links).all()
    shared = small_env()
    shared.reset(seed=2)
    assert shared.world.redundant_cells == 0 and not shared.world.redundant_steps.any()
    assert (shared.world.knowledge_age == 0).all() and shared.world.links.sum() == 20


def test_the_render_draws_the_exchange_graph():
    from mrcov_env.render import Renderer

    env = small_env(comm_range=30.0, render_mode="rgb_array", start_positions="line")
    env.reset(seed=0)
    assert env.render().ndim == 3
    assert env.world.links.any()
    r = Renderer(env.scenario)
    linked = r.draw(env.world)
    env._world.knowledge.links[:] = False
    assert (r.draw(env.world) != linked).any()  # the lines are gone


def test_the_centralised_env_runs_on_per_robot_knowledge():
    from mrcov_env.wrappers import CentralisedCoverageEnv

    env = CentralisedCoverageEnv("thesis-multi5", width=80, height=60, n_mines=20,
                                 obs_local_size=16, obs_global_size=8, comm_range=10.0)  # fmt: skip
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)


def test_the_comm_experiment_writes_only_its_section(tmp_path):
    from experiments import comm

    job = (("discoverage", {"idle_mode": "rendezvous"}), 5, ("40 m", 40.0, 0.0), [0])
    row = comm._one(job)
    assert "| discoverage rendezvous | 5 | 40 m |" in comm.table([row])
    report = tmp_path / "EXPERIMENTS.md"
    report.write_text(f"## A\n\nkeep a\n\n{comm.HEADING}\n\nOLD-TABLE\n\n## B\n\nkeep b\n")
    comm.write_section(report, comm.section([row], [0], "cmd", [], tmp_path))
    text = report.read_text()
    assert "OLD-TABLE" not in text and "keep a" in text and text.endswith("keep b\n")
    assert "What survives" in text


def test_a_pickled_env_continues_identically():
    import pickle

    env = small_env(comm_range=15.0, comm_loss=0.3, start_positions="random")
    env.reset(seed=3)
    acts = {a: np.array([0.4], np.float32) for a in env.agents}
    env.step(acts)
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(5):
        o1, *_, i1 = env.step(acts)
        o2, *_, i2 = twin.step(acts)
        assert i1 == i2 and all((o1[a]["local"] == o2[a]["local"]).all() for a in o1)


def test_one_robot_and_the_aec_api():
    from pettingzoo.test import api_test

    import mrcov_env

    env = small_env(n_robots=1, comm_range=20.0, start_positions=((40.0, 30.0),))
    env.reset(seed=0)
    *_, infos = env.step({"robot_0": np.array([0.1], np.float32)})
    assert infos["robot_0"]["known_coverage"] == infos["robot_0"]["coverage"]
    assert infos["robot_0"]["neighbours"] == []
    kw = {"width": 60, "height": 60, "n_mines": 10, "obs_local_size": 16, "obs_global_size": 8}
    api_test(mrcov_env.env("thesis-multi5", comm_range=20.0, max_steps=30, **kw), num_cycles=30)
