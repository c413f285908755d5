"""The PettingZoo ``ParallelEnv``: one world of the engine (``BatchedEnv`` with ``n_envs=1``).

It adds what PettingZoo asks of a parallel env -- agents by name, dict actions and observations,
per-agent rewards, flags and infos, rendering -- and no mechanics of its own: moving, sensing, the
rewards and the episode's end are the engine's (``mrcov_env.batched``), the same code every
vectorised front end runs. See ``mrcov_v0`` for the user-facing documentation (arguments,
spaces, rewards, version history).
"""

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mrcov_env.batched import BatchedEnv, check_seed, resolve_scenario
from mrcov_env.core import WorldView
from mrcov_env.scenario import Scenario

__all__ = ["MrcovParallelEnv", "check_seed", "resolve_scenario"]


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
        # parallel=False: one world gains nothing from numba's threads, which would compete
        # with the caller's (torch's) for the cores
        self._engine = engine = BatchedEnv(
            resolve_scenario(scenario, overrides), 1, parallel=False, autoreset=False
        )
        self.scenario = s = engine.scenario
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(s.n_robots)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        # the dicts ParallelEnv declares, which wrappers (skrl's, PettingZoo's own) read
        agents = self.possible_agents
        self.observation_spaces = dict.fromkeys(agents, engine.single_observation_space)
        self.action_spaces = dict.fromkeys(agents, engine.single_action_space)
        self._world = engine.worlds[0]  # the world's state, for the view and the trails
        self._view = WorldView(self._world)
        self._names = np.array(self.possible_agents)
        self._trails: list[np.ndarray] = []
        self._renderer = None
        self._window = None

    # ------------------------------------------------------------------ spaces
    # Every robot gets the same space object on every call, as PettingZoo expects.
    def observation_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._engine.single_observation_space

    def action_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._engine.single_action_space

    @functools.cached_property
    def state_space(self) -> spaces.Box:
        """Whole-map planes (explored, frontier, gain, obstacles, mines found) in [0, 1], flattened,
        then each robot's (x / width, y / height, cos, sin): for centralised critics."""
        return self._engine.state_space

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
        return self._engine.np_random(0, create=True)

    @property
    def world(self) -> WorldView:
        """Read-only view of the world, for scripted controllers and metrics."""
        return self._view

    def reset(self, seed: int | None = None, options: dict | None = None):
        check_seed(seed)
        obs, info = self._engine.reset(seed)
        self.agents = list(self.possible_agents)
        self._trails = [self._world.positions.copy()]
        return self._split(obs), self._infos(info)

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError(
                "step() called with no live agents: call reset() first "
                "(before the first step, and after an episode ends)"
            )
        controls = self._check_actions(actions)  # validates everything before any state changes
        obs, rew, terminated, truncated, info = self._engine.step_controls(controls[None])
        if self.render_mode is not None:
            self._trails.append(self._world.positions.copy())
        agents = self.agents
        observations = self._split(obs)
        rewards = {a: float(rew[self._index[a]]) for a in agents}
        terminations = dict.fromkeys(agents, bool(terminated[0]))
        truncations = dict.fromkeys(agents, bool(truncated[0]))
        infos = self._infos(info)
        if terminated[0] or truncated[0]:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self._engine.state()[0]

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
    def _split(self, obs) -> dict:
        """The engine's rows, one per robot, as PettingZoo's dict; copied, since the engine
        reuses its buffers two steps later and a caller may keep what it was given."""
        if isinstance(obs, dict):
            obs = {k: v.copy() for k, v in obs.items()}
            return {a: {k: v[self._index[a]] for k, v in obs.items()} for a in self.agents}
        obs = obs.copy()
        return {a: obs[self._index[a]] for a in self.agents}

    def _infos(self, info: dict) -> dict:
        coverage, found = float(info["coverage"][0]), int(info["mines_found"][0])
        distance, collisions = info["distance"][0].tolist(), info["collisions"][0].tolist()
        infos = {
            a: {
                "coverage": coverage,
                "mines_found": found,
                "distance": distance[i],
                "collisions": collisions[i],
            }
            for a, i in ((a, self._index[a]) for a in self.agents)
        }
        if "links" in info:  # limited communication: what each robot knows, and who it talked to
            known = info["known_coverage"][0].tolist()
            mines = info["known_mines"][0].tolist()
            links = info["links"][0]  # row i: whom robot i exchanged with (Knowledge.neighbours)
            for a, entry in infos.items():
                i = self._index[a]
                entry["known_coverage"] = known[i]
                entry["known_mines"] = mines[i]
                entry["neighbours"] = self._names[links[i]].tolist()
        return infos

    def _check_actions(self, actions) -> np.ndarray:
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
        return self._engine.codec.decode(actions, self._index)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_window"] = None
        del state["_world"], state["_view"]  # the engine rebuilds its worlds when unpickled
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._world = self._engine.worlds[0]
        self._view = WorldView(self._world)
