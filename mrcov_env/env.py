"""The PettingZoo ``ParallelEnv`` around the world: spaces, action checks, observations, flags.

See ``mrcov_v0`` for the user-facing documentation (arguments, spaces, rewards, version history).
"""

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mrcov_env.actions import ActionCodec
from mrcov_env.core import World, WorldView
from mrcov_env.observations import (
    ObservationBuilder,
    fill_states_serial,
    robot_encoder,
    state_space,
)
from mrcov_env.presets import get_scenario
from mrcov_env.rewards import step_rewards
from mrcov_env.scenario import Scenario
from mrcov_env.untrusted import shorten


def check_seed(seed) -> None:
    """Gymnasium's and PettingZoo's seeds: None or a non-negative integer (numpy would also take
    sequences and say nothing of ``seed`` when refusing the rest)."""
    if seed is None:
        return
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(
            f"seed must be None or a non-negative int, got {type(seed).__name__} {shorten(seed)}"
        )
    if seed < 0:
        raise ValueError(f"seed = {shorten(seed)} is invalid: expected None or a non-negative int")


def resolve_scenario(scenario: str | Scenario, overrides: dict) -> Scenario:
    """A preset name or Scenario plus overrides (PettingZoo's ``max_cycles`` = ``max_steps``)."""
    if "max_cycles" in overrides:  # PettingZoo's name for the episode limit (max_cycles_test)
        overrides = dict(overrides)
        overrides["max_steps"] = overrides.pop("max_cycles")
    return get_scenario(scenario, **overrides)


class MrcovParallelEnv(ParallelEnv):
    """Multi-robot coverage and mine clearance, all robots acting at once."""

    metadata = {
        "name": "mrcov_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | Scenario = "thesis-multi5",
        render_mode: str | None = None,
        **overrides,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r} is invalid: expected None or one of "
                f"{self.metadata['render_modes']}"
            )
        self.scenario = s = resolve_scenario(scenario, overrides)
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(s.n_robots)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._world = World(s, pad=s.obs_local_size // 2, global_size=s.obs_global_size)
        self._obs = ObservationBuilder(self._world)
        self._encoder = robot_encoder(s.obs_local_size, s.obs_global_size, s.obs_mode)
        self._view = WorldView(self._world)
        self._rng: np.random.Generator | None = None
        self._codec = ActionCodec(s)
        self._trails: list[np.ndarray] = []
        self._renderer = None
        self._window = None

    # ------------------------------------------------------------------ spaces
    # Every robot gets the same space object on every call, as PettingZoo expects.
    def observation_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._encoder.space

    def action_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._codec.space

    @functools.cached_property
    def state_space(self) -> spaces.Box:
        """Whole-map planes (explored, frontier, gain, obstacles, mines found) in [0, 1], flattened,
        then each robot's (x / width, y / height, cos, sin): for centralised critics."""
        return state_space(self.scenario)

    def _check_agent(self, agent) -> None:
        if agent not in self._index:
            raise KeyError(
                f"unknown agent {agent!r}: expected one of robot_0 ... "
                f"robot_{len(self.possible_agents) - 1}"
            )

    # ------------------------------------------------------------------ API
    @property
    def np_random(self) -> np.random.Generator:
        """The generator the world draws from (Gymnasium's name; SuperSuit's and PettingZoo's
        frame-skip wrappers draw from it): seeded by ``reset(seed=...)``, unseeded before."""
        if self._rng is None:
            self._rng = np.random.default_rng()
        return self._rng

    @property
    def world(self) -> WorldView:
        """Read-only view of the world, for scripted controllers and metrics."""
        return self._view

    def reset(self, seed: int | None = None, options: dict | None = None):
        check_seed(seed)
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self._world.reset(self._rng)
        self.agents = list(self.possible_agents)
        self._trails = [self._world.positions.copy()]
        obs = self._observations()
        infos = self._infos()
        return obs, infos

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError(
                "step() called with no live agents: call reset() first "
                "(before the first step, and after an episode ends)"
            )
        controls = self._controls(actions)  # validates everything before any state changes
        w = self._world
        record = w.step(controls)
        if self.render_mode is not None:
            self._trails.append(w.positions.copy())
        s = self.scenario
        rew = step_rewards(s, record)
        done = w.explored_count >= s.goal_coverage * w.n_free or (
            s.goal_all_mines and w.n_mines_found == len(w.mine_finder)
        )
        trunc = not done and w.step_count >= s.max_steps
        agents = self.agents
        obs = self._observations()
        rewards = {a: float(rew[self._index[a]]) for a in agents}
        terminations = dict.fromkeys(agents, bool(done))
        truncations = dict.fromkeys(agents, bool(trunc))
        infos = self._infos()
        if done or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        w = self._world
        if w.rng is None:
            raise RuntimeError("state() called before reset(): call reset() first")
        out = np.empty((1, self.state_space.shape[0]), np.float32)
        fill_states_serial(
            w.positions[None], w.headings[None], w.gplanes[None], w.width, w.height, out
        )
        return out[0]

    def render(self):
        if self.render_mode is None:
            return None
        from mrcov_env.render import HumanWindow, Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.scenario)
        frame = self._renderer.draw(self._view, np.stack(self._trails) if self._trails else None)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = HumanWindow(self.metadata["name"])
        self._window.show(frame)
        return None

    def close(self):
        if self._window is not None:
            self._window.close()
            self._window = None

    # ------------------------------------------------------------------ helpers
    def _observations(self) -> dict:
        obs = self._encoder.encode(*self._obs.build())
        if isinstance(obs, dict):
            return {a: {k: v[self._index[a]] for k, v in obs.items()} for a in self.agents}
        return {a: obs[self._index[a]] for a in self.agents}

    def _infos(self) -> dict:
        w = self._world
        coverage, found = w.coverage, w.n_mines_found
        distance, collisions = w.distance.tolist(), w.collisions.tolist()  # Python floats, ints
        infos = {
            a: {
                "coverage": coverage,
                "mines_found": found,
                "distance": distance[i],
                "collisions": collisions[i],
            }
            for a, i in ((a, self._index[a]) for a in self.agents)
        }
        k = w.knowledge
        if k is not None:  # limited communication: what each robot knows, and who it talked to
            names = self.possible_agents
            known = (k.count / w.n_free).tolist()
            mines = k.mine_n.tolist()
            links = k.links.tolist()  # row i: whom robot i exchanged with (Knowledge.neighbours)
            for a, info in infos.items():
                i = self._index[a]
                info["known_coverage"] = known[i]
                info["known_mines"] = mines[i]
                info["neighbours"] = [names[j] for j, linked in enumerate(links[i]) if linked]
        return infos

    def _controls(self, actions) -> np.ndarray:
        """Check every action and turn them into physical controls; raise before changing anything."""
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions must be a dict {{agent: action}}, got {type(actions).__name__}"
            )
        live = set(self.agents)
        unknown = [a for a in actions if a not in live]
        if unknown:
            raise KeyError(
                f"actions for unknown or finished agent(s) {unknown}: live agents are {self.agents}"
            )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"no action for agent(s) {missing}: every live agent must act each step")
        return self._codec.decode(actions, self._index)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_window"] = None
        return state
