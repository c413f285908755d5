"""A centralised, single-agent Gymnasium view of ``mrcov_v0``: one policy drives the whole team.

An adapter to another API (Gymnasium's single-agent ``Env``), hence in :mod:`mrcov_env.wrappers`,
above the env it wraps. For SB3 training with one policy shared by every robot, use
``agents.make_vec_env`` (the multi-agent ``VecEnv``, in-process or in worker processes) instead.

``CentralisedCoverageEnv(scenario="thesis-multi5", render_mode=None, **overrides)`` wraps the
``ParallelEnv`` (same scenario names and ``Scenario`` overrides, ``max_cycles`` included) so that
single-agent libraries (Stable-Baselines3, Gymnasium's wrappers and vector envs) can train a joint
controller. Importing this module registers it (:func:`register`, idempotent) as
``mrcov/Coverage-v0``: ``gymnasium.make("mrcov/Coverage-v0", n_robots=2, ...)``, or with no import
at all ``gymnasium.make("mrcov_env.wrappers.centralised:mrcov/Coverage-v0", ...)``.

Spaces, for N robots, per-robot action size A (1 on the unicycle, 2 with ``speed_control``, 3 for
``holonomic``), crop size S = ``obs_local_size`` and map size G = ``obs_global_size``:

- action: ``Box(-1, 1, (N * A,), float32)``; robot i's action is ``action[i * A:(i + 1) * A]``.
  Finite values outside [-1, 1] are clipped; NaN or infinite values raise ``ValueError``, a wrong
  shape ``ValueError``, a non-numeric action ``TypeError``, all before the world changes.
  Discrete scenarios (``discrete_turns > 0``) are refused with a ``ValueError``.
- observation: ``Dict`` of channel-first ``Box`` es, what SB3's ``MultiInputPolicy`` takes:

  - ``local``: uint8 ``(7 N, S, S)``: robot i's egocentric crop in channels ``7 i ... 7 i + 6``.
  - ``global``: uint8 ``(5 + 2 N, G, G)``: the five shared map planes (explored, frontier, gain,
    obstacles, mines found) once, then for each robot its ``robots`` plane (itself 128, the others
    255) and its ``own_cell`` plane. :attr:`CentralisedCoverageEnv.global_channels` names them.
  - ``state``: float32 ``(7 N,)``: robot i's state vector in ``7 i ... 7 i + 6``.
  - the scenario's 1-D keys (``frontier``, ``mine_frontier``, ``frontier_path``, ``contact``,
    where it observes them): float32 ``(F N,)``, robot i's F values in ``F i ... F i + F - 1``.

  SB3's default ``CombinedExtractor`` runs its CNN on 3-D uint8 boxes: it needs images of at
  least 36 x 36 (``obs_local_size``, ``obs_global_size`` >= 36, as by default) with fewer
  channels than pixels per side (here 7 N < S and 5 + 2 N < G).
- ``obs_mode="flat"`` / ``"image"``: the same three parts laid out as ``mrcov_env.observations``
  describes for one robot: ``flat`` is ``local / 255``, ``global / 255`` and ``state`` above in
  one float32 ``Box``; ``image`` one uint8 ``Box`` (16 N + 5, S, S): ``local``, ``global`` in the
  top-left G x G corner, then one constant plane per state value (8-bit). SB3's ``CnnPolicy``
  reads it channel-first only while 16 N + 5 < S.
- reward: the mean of the robots' rewards: the team reward for ``reward_mode="team"`` (where every
  robot already gets the mean) and the same mean for ``"individual"``.
- terminated / truncated: the robots' flags (all robots end together).
- info: the team metrics: ``coverage`` and ``mines_found`` (as robot 0 reports them), and the
  team's total ``distance`` (m) and ``collisions`` (robot-steps in collision).

Seeding: ``reset(seed=s)`` gives exactly the world of ``parallel_env(...).reset(seed=s)``, and the
env's ``np_random`` is the generator the world draws from.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mrcov_env.actions import as_action_array
from mrcov_env.mrcov_v0 import parallel_env
from mrcov_env.observations import (
    CHANNELS,
    ROBOTS,
    STATE_LOW,
    ObservationEncoder,
    extra_keys,
    observed_sizes,
)

__all__ = [
    "ENV_ID",
    "CentralisedCoverageEnv",
    "env_factory",
    "joint_observations",
    "register",
    "team_infos",
]

ENV_ID = "mrcov/Coverage-v0"
ENTRY_POINT = "mrcov_env.wrappers.centralised:CentralisedCoverageEnv"


class CentralisedCoverageEnv(gym.Env):
    """The whole robot team as one Gymnasium agent: joint actions, stacked observations."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self, scenario: Any = "thesis-multi5", render_mode: str | None = None, **overrides: Any
    ):
        self._env = parallel_env(scenario, render_mode=render_mode, **overrides)
        s = self.scenario = self._env.scenario
        if s.obs_mode != "dict":  # the joint layout is built from the robots' dict parts
            self._env = parallel_env(s.replace(obs_mode="dict"), render_mode=render_mode)
        if s.discrete_turns:
            raise ValueError(
                f"CentralisedCoverageEnv supports continuous actions only, but the scenario has "
                f"discrete_turns = {s.discrete_turns}: pass discrete_turns=0 (the joint action is "
                "a Box of every robot's continuous action)"
            )
        self.render_mode = render_mode
        self.n_robots = n = s.n_robots
        self.robots = tuple(self._env.possible_agents)
        per_robot = self._env.action_space(self.robots[0])
        self.robot_action_size = a = int(per_robot.shape[0])
        self.action_space = spaces.Box(-1.0, 1.0, (n * a,), np.float32)
        n_ch = len(CHANNELS)
        size, g = observed_sizes(s)  # the images at their cell sizes (obs_local_cell, ...)
        self.global_channels = tuple(CHANNELS[:ROBOTS]) + tuple(
            f"{name}[{i}]" for i in range(n) for name in CHANNELS[ROBOTS:]
        )
        extra = {  # every robot's values of each 1-D key, in robot order
            key: spaces.Box(np.tile(box.low, n), np.tile(box.high, n), dtype=box.dtype)
            for key, box in extra_keys(s).items()
        }
        self._encoder = ObservationEncoder(
            s.obs_mode,
            spaces.Box(0, 255, (n * n_ch, size, size), np.uint8),
            spaces.Box(0, 255, (len(self.global_channels), g, g), np.uint8),
            np.tile(STATE_LOW, n),
            extra,
        )
        self.observation_space = self._encoder.space

    # ------------------------------------------------------------------ API
    @property
    def parallel_env(self):
        """The wrapped PettingZoo ``ParallelEnv``."""
        return self._env

    @property
    def world(self):
        """Read-only view of the world (see ``MrcovParallelEnv.world``)."""
        return self._env.world

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self._env.reset(seed=seed, options=options)
        # One generator: the one the world draws from is the env's np_random (Gymnasium's checker
        # and users who inspect env.np_random see the real state).
        self._np_random = self._env.np_random
        return self._joint_obs(obs), self._team_info(infos)

    def step(self, action):
        joint = self._joint_action(action)
        actions = {robot: joint[i] for i, robot in enumerate(self.robots)}
        obs, rewards, terms, truncs, infos = self._env.step(actions)
        reward = float(np.mean([rewards[r] for r in self.robots]))
        terminated = bool(any(terms.values()))
        truncated = bool(any(truncs.values())) and not terminated
        return self._joint_obs(obs), reward, terminated, truncated, self._team_info(infos)

    def render(self):
        return self._env.render()

    def close(self):
        self._env.close()

    # ------------------------------------------------------------------ helpers
    def _joint_action(self, action) -> np.ndarray:
        """(N, A) float64 in [-1, 1], or raise before anything changes."""
        shape = self.action_space.shape
        if (
            isinstance(action, (bool, np.bool_, str, bytes))
            or action is None
            or not (isinstance(action, (np.ndarray, list, tuple)) or hasattr(action, "__array__"))
        ):
            raise TypeError(
                f"action must be a float array of shape {shape} (N = {self.n_robots} robots x "
                f"{self.robot_action_size}), got {type(action).__name__}"
            )
        a = as_action_array(action, "action", f"a float array of shape {shape}")
        if a.dtype.kind not in "fiu":
            raise TypeError(f"action must be numeric with shape {shape}, got dtype {a.dtype}")
        if a.shape != shape:
            raise ValueError(
                f"action has shape {a.shape}, expected {shape} (N = {self.n_robots} robots x "
                f"{self.robot_action_size} values each)"
            )
        a = a.astype(np.float64)
        bad = ~np.isfinite(a)
        if bad.any():
            robots = sorted({self.robots[i // self.robot_action_size] for i in np.flatnonzero(bad)})
            raise ValueError(
                f"action is {a.tolist()}: NaN and infinite values are not allowed (finite values "
                f"outside [-1, 1] are clipped); bad values for {robots}"
            )
        np.clip(a, -1.0, 1.0, out=a)
        return a.reshape(self.n_robots, self.robot_action_size)

    def _joint_obs(self, obs: dict):
        rows = {key: np.stack([obs[r][key] for r in self.robots]) for key in obs[self.robots[0]]}
        joint = joint_observations(rows, self.n_robots, self._encoder)
        return {key: v[0] for key, v in joint.items()} if isinstance(joint, dict) else joint[0]

    def _team_info(self, infos: dict) -> dict:
        if not infos:
            return {}
        per = [infos[r] for r in self.robots]
        team = team_infos(
            np.array([per[0]["coverage"]]), np.array([per[0]["mines_found"]]),
            np.array([[i["distance"] for i in per]]), np.array([[i["collisions"] for i in per]]),
        )  # fmt: skip
        return {key: value[0].item() for key, value in team.items()}


def joint_observations(rows: dict, n_robots: int, encoder: ObservationEncoder):
    """Each world's joint observation from the per-robot rows ``{key: (K N, ...)}`` of the dict
    observation (world-major, as the engine lays them out), as ``encoder``'s mode gives it:
    every robot's crop stacked, the shared whole-map planes once then each robot's own, every
    robot's state and 1-D keys in robot order. Fresh arrays, ``(K, ...)``."""
    n, local = n_robots, rows["local"]
    k = len(local) // n
    local = local.reshape(k, n * local.shape[1], *local.shape[2:]).copy()
    glob = rows["global"].reshape(k, n, *rows["global"].shape[1:])
    glob = np.concatenate(
        [glob[:, 0, :ROBOTS], glob[:, :, ROBOTS:].reshape(k, -1, *glob.shape[3:])], axis=1
    )
    state = rows["state"].reshape(k, -1).copy()
    extra = {key: rows[key].reshape(k, -1).copy() for key in encoder.extra}
    return encoder.encode(local, glob, state, **extra)


def team_infos(coverage, mines_found, distance, collisions) -> dict[str, np.ndarray]:
    """The team's infos per world from the engine's ``(K,)`` and ``(K, N)`` arrays: coverage and
    mines found, distance and collisions summed over the robots in robot order."""
    distance_sum, collision_sum = (
        distance[:, 0].astype(np.float64),
        collisions[:, 0].astype(np.int64),
    )
    for i in range(1, distance.shape[1]):
        distance_sum = distance_sum + distance[:, i]
        collision_sum = collision_sum + collisions[:, i]
    return {
        "coverage": np.asarray(coverage, np.float64),
        "mines_found": np.asarray(mines_found, np.int64),
        "distance": distance_sum,
        "collisions": collision_sum,
    }


def register(env_id: str = ENV_ID) -> bool:
    """Register ``mrcov/Coverage-v0`` with Gymnasium; True if this call added it (idempotent).

    ``gymnasium.make("mrcov/Coverage-v0", scenario="thesis-multi5", n_robots=2, ...)`` then takes
    the same arguments as :class:`CentralisedCoverageEnv`. The episode limit is the scenario's
    ``max_steps`` (the env truncates itself), so no ``max_episode_steps`` is set.
    """
    if env_id in gym.registry:
        return False
    gym.register(id=env_id, entry_point=ENTRY_POINT, nondeterministic=False,
                 vector_entry_point="mrcov_env.wrappers.vector:CoverageVectorEnv")  # fmt: skip
    return True


def env_factory(scenario: Any = "thesis-multi5", **kwargs: Any) -> functools.partial:
    """A picklable zero-argument factory of :class:`CentralisedCoverageEnv` (plain ``pickle``
    works, so it suits every multiprocessing start method and SB3's ``SubprocVecEnv``)."""
    return functools.partial(CentralisedCoverageEnv, scenario, **kwargs)


register()  # importing this module makes gymnasium.make("mrcov/Coverage-v0") work
