"""``mrcov_env.batched.BatchedEnv`` -> stable-baselines3 ``VecEnv``: K worlds stepped in one call.

The same slots and conventions as ``agents.vec_env.MultiAgentVecEnv`` over K ``parallel_env``
copies (slot ``k * n_robots + i`` is ``robot_i`` of world ``k``; ``terminal_observation``,
``TimeLimit.truncated``, ``episode`` / ``episode_team`` infos, ``seed()`` giving world ``k`` the
seed ``seed + k``, ``reset_infos``, ``max_episode_steps``, ``critic=True``), and the same numbers:
world ``k`` of the batched env is bit-identical to a single env reset with ``seed + k``, so a run
gives the episodes ``MultiAgentVecEnv`` gives (``tests/test_frontends.py`` checks it step by step).
What changes is the cost: one batched step instead of a Python loop over K envs and their
per-robot dicts.

``step()``'s observations are the batched env's own buffers, returned without a copy (copying
every robot's images each step would cost a good part of the step): one stays valid until the step
after next, which is what SB3's algorithms need (they keep the last observation for one step); copy
it to keep it longer. ``reset()``'s observation and ``terminal_observation`` are copies.

``get_attr`` / ``set_attr`` / ``env_method`` act per world, as ``MultiAgentVecEnv``'s do per copy:
``get_attr("world")`` is world k's ``WorldView``, ``env_method("state")`` its ``state()``, other
attributes are the batched env's (``scenario``, ``possible_agents``, ...); ``set_attr`` stores a
value for the worlds of the slots given. There is nothing to render (``render_mode`` is None).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from agents._worker import slot_actions
from agents.critic_obs import CRITIC_KEY, CriticObservation
from mrcov_env.batched import BatchedEnv

__all__ = ["BatchedVecEnv"]

_INFO_KEYS = ("coverage", "mines_found", "distance", "collisions")


class BatchedVecEnv(VecEnv):
    """SB3 ``VecEnv`` over one ``BatchedEnv`` of ``n_envs`` worlds, one slot per robot.

    :param scenario: a scenario name or ``Scenario``, with ``overrides`` as for ``parallel_env``.
    :param n_envs: worlds stepped together.
    :param monitor: add SB3 ``Monitor``-style ``episode`` infos at episode ends.
    :param critic: add the centralised critic's ``critic`` key (``agents.critic_obs``).
    :param max_episode_steps: truncate episodes after this many steps, sooner than ``max_steps``.
    :param parallel: step the worlds on numba's threads. Off by default: SB3 trains in this
        process, and numba's OpenMP threads fight torch's for the cores (a short ``train.py`` run
        took 71 s with them against 9 s without; BENCHMARKS.md §8).
    """

    def __init__(
        self,
        scenario: Any = "thesis-multi5",
        n_envs: int = 1,
        overrides: dict | None = None,
        *,
        monitor: bool = True,
        critic: bool = False,
        max_episode_steps: int | None = None,
        parallel: bool = False,
    ):
        env = BatchedEnv(
            scenario, n_envs, max_episode_steps=max_episode_steps, parallel=parallel,
            **(overrides or {}),
        )  # fmt: skip
        if critic and env.scenario.obs_mode != "dict":
            env.close()
            raise ValueError(
                f"critic=True needs obs_mode='dict' (the critic's key joins the Dict), got "
                f"obs_mode={env.scenario.obs_mode!r}"
            )
        self._env = env
        self.n_copies = k = env.n_envs
        self.n_robots = n = env.n_robots
        self.possible_agents = list(env.possible_agents)
        self.monitor = monitor
        self.critic = critic
        self.closed = False
        space = env.single_observation_space
        if critic:
            size = env.state_space.shape[0] + n
            space = spaces.Dict(
                {**space.spaces, CRITIC_KEY: spaces.Box(-1.0, 1.0, (size,), np.float32)}
            )
        self._eye = np.tile(np.eye(n, dtype=np.float32), (k, 1))
        self._attrs: list[dict[str, Any]] = [{} for _ in range(k)]
        self._seed: int | None = None
        self._actions: np.ndarray | None = None
        self.t_start = time.time()
        self._returns = np.zeros((k, n))
        self._lengths = np.zeros(k, np.int64)
        self._to90 = np.full(k, -1, np.int64)  # step that reached 90 % coverage; -1: not yet
        super().__init__(k * n, space, env.single_action_space)

    # ------------------------------------------------------------------ helpers
    def _obs(self, obs, states: np.ndarray | None = None):
        """The batched observation, with the critic key of ``states`` (default: ``state()``)."""
        if not self.critic:
            return obs
        states = self._env.state() if states is None else states
        critic = np.concatenate(
            [np.repeat(states, self.n_robots, axis=0), self._eye[: len(states) * self.n_robots]],
            axis=1,
        )
        return {**obs, CRITIC_KEY: critic}

    def _slot_infos(self, info: dict) -> list[dict]:
        """One info dict per slot of the worlds in ``info`` (arrays (K,) and (K, N))."""
        cov, mines = info["coverage"].tolist(), info["mines_found"].tolist()
        dist, coll = info["distance"].tolist(), info["collisions"].tolist()
        return [
            {"coverage": cov[k], "mines_found": mines[k], "distance": d, "collisions": c}
            for k in range(len(cov))
            for d, c in zip(dist[k], coll[k], strict=True)
        ]

    def _start_episodes(self, worlds, coverage: np.ndarray) -> None:
        self._returns[worlds] = 0.0
        self._lengths[worlds] = 0
        self._to90[worlds] = np.where(coverage >= 0.9, 0, -1)

    def _check_open(self, cmd: str) -> None:
        if self.closed:
            raise RuntimeError(f"BatchedVecEnv.{cmd}: the VecEnv is closed")

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> list[int | None]:
        """World ``k`` is reset with ``seed + k`` at the next ``reset()``; returns each slot's seed."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seed = int(seed)
        return [self._seed + s // self.n_robots for s in range(self.num_envs)]

    def reset(self):
        self._check_open("reset")
        obs, info = self._env.reset(seed=self._seed)
        self._seed = None
        self._reset_seeds()
        self._reset_options()
        self._start_episodes(slice(None), info["coverage"])
        self.reset_infos = self._slot_infos(info)
        obs = {key: arr.copy() for key, arr in obs.items()} if isinstance(obs, dict) else obs.copy()
        return self._obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._check_open("step_async")
        layout = f"{self.n_copies} worlds x {self.n_robots} robots"
        self._actions = slot_actions(actions, self.action_space, self.num_envs, layout)

    def step_wait(self):
        self._check_open("step_wait")
        if self._actions is None:
            raise RuntimeError("BatchedVecEnv.step_wait called without step_async")
        actions, self._actions = self._actions, None
        obs, rew, terminated, truncated, info = self._env.step(actions)
        n = self.n_robots
        ended = np.flatnonzero(info["final"])
        step_info = info  # what each slot's info reports: the step's values, terminal ones if ended
        if len(ended):
            step_info = {key: info[key].copy() for key in _INFO_KEYS}
            for key in _INFO_KEYS:
                step_info[key][ended] = info["final_info"][key]
        self._returns += rew.reshape(self.n_copies, n)
        self._lengths += 1
        reached = (self._to90 < 0) & (step_info["coverage"] >= 0.9)
        self._to90[reached] = self._lengths[reached]
        infos = self._slot_infos(step_info)
        if len(ended):
            self._end_episodes(ended, infos, terminated, truncated, info)
        dones = np.repeat(terminated | truncated, n)
        return self._obs(obs), rew.astype(np.float32), dones, infos

    def _end_episodes(self, ended, infos, terminated, truncated, info) -> None:
        """SB3's episode-end infos for the slots of ``ended``, and their next episode's start."""
        n = self.n_robots
        final = info["final_obs"]
        if self.critic:
            final = self._obs(final, info["final_state"])
        keyed = isinstance(final, dict)
        new_infos = self._slot_infos({key: info[key][ended] for key in _INFO_KEYS})
        now = round(time.time() - self.t_start, 6)
        for j, k in enumerate(ended.tolist()):
            length = int(self._lengths[k])
            limit = bool(truncated[k] and not terminated[k])
            for i in range(n):
                row, slot = j * n + i, k * n + i
                slot_info = infos[slot]
                slot_info["terminal_observation"] = (
                    {key: arr[row].copy() for key, arr in final.items()}
                    if keyed
                    else final[row].copy()
                )
                slot_info["TimeLimit.truncated"] = limit
                if self.monitor:
                    r = round(float(self._returns[k, i]), 6)
                    slot_info["episode"] = {"r": r, "l": length, "t": now}
                self.reset_infos[slot] = new_infos[j * n + i]
            first = infos[k * n]
            to90 = int(self._to90[k])
            first["episode_team"] = {
                "coverage": first["coverage"],
                "mines_found": first["mines_found"],
                "steps": length,
                "steps_to_90": to90 if to90 >= 0 else None,
            }
        self._start_episodes(ended, info["coverage"][ended])

    def close(self) -> None:
        """Close the batched env; calling it again does nothing."""
        if not self.closed:
            self._env.close()
            self.closed = True

    # ------------------------------------------------------------------ per-world access
    def _worlds(self, indices: VecEnvIndices) -> list[int]:
        return [s // self.n_robots for s in self._get_indices(indices)]

    def _attr(self, k: int, name: str) -> Any:
        if name in self._attrs[k]:
            return self._attrs[k][name]
        if name == "world":
            return self._env.world(k)
        if name == "render_mode":
            return None
        return getattr(self._env, name)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [self._attr(k, attr_name) for k in self._worlds(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for k in set(self._worlds(indices)):
            self._attrs[k][attr_name] = value

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        worlds = self._worlds(indices)
        if method_name == "state" and not method_args and not method_kwargs:
            states = self._env.state()
            return [states[k].copy() for k in worlds]
        return [self._attr(k, method_name)(*method_args, **method_kwargs) for k in worlds]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """True only for ``CriticObservation`` with ``critic=True`` (what the copies of
        ``MultiAgentVecEnv`` are wrapped in)."""
        wrapped = self.critic and issubclass(CriticObservation, wrapper_class)
        return [wrapped] * len(self._worlds(indices))

    def get_images(self) -> list[None]:
        return [None] * self.num_envs

    def render(self, mode: str | None = None) -> None:
        return None

    def __repr__(self) -> str:
        return (
            f"BatchedVecEnv({self.n_copies} worlds x {self.n_robots} robots = {self.num_envs} "
            f"slots)"
        )
