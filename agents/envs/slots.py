"""K worlds of the engine as SB3's slots: the one place SB3's per-slot conventions are made.

:class:`WorldSlots` wraps a ``mrcov_env.batched.BatchedEnv`` (slot ``k * N + i`` is ``robot_i`` of
world ``k``) and turns its batched step into what SB3's ``VecEnv`` returns: float32 rewards,
``dones`` per slot, one info dict per slot with ``terminal_observation`` and
``TimeLimit.truncated`` at an episode's end, ``Monitor``'s ``episode`` and, in the first slot of a
world, ``episode_team`` (coverage, mines, steps, steps to 90 %), and the next episode's first
infos (``reset_infos``). It imports neither torch nor stable-baselines3, so the worker processes of
``agents.envs.vec_env.MultiAgentVecEnv`` hold one shard each (``out``: shared-memory buffers the
observations are written into), and ``agents.envs.batched_vec_env.BatchedVecEnv`` holds one in-process.
Its command methods (``reset``, ``step``, ``get_attr``, ...) are the worker protocol of
``agents.envs._worker``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from agents.envs.critic_obs import CRITIC_KEY
from mrcov_env.batched import BatchedEnv

__all__ = ["WorldSlots"]

_INFO_KEYS = ("coverage", "mines_found", "distance", "collisions")
_COMM_KEYS = ("known_coverage", "known_mines")


class WorldSlots:
    """``n_envs`` worlds of ``scenario`` (``overrides`` as for ``parallel_env``), one slot per
    robot. ``critic``: every observation gains the centralised critic's key. ``critic_robots``
    (>= the team size; default: the team size): the critic's key is laid out for a team of that
    many, the missing robots' poses and one-hot columns zero, so that teams of every size give
    one key (a mixture of scenarios, ``agents.envs.mixture``). ``out``: ``{key: (slots,
    *shape)}`` buffers the observations are copied into (a worker's shared memory); the methods
    then return None for the observation."""

    def __init__(
        self,
        scenario: Any = "thesis-multi5",
        n_envs: int = 1,
        overrides: dict | None = None,
        *,
        monitor: bool = True,
        critic: bool = False,
        critic_robots: int | None = None,
        max_episode_steps: int | None = None,
        parallel: bool = False,
        out: dict | None = None,
    ):
        env = BatchedEnv(
            scenario, n_envs, max_episode_steps=max_episode_steps, parallel=parallel,
            **(overrides or {}),
        )  # fmt: skip
        if critic and env.scenario.obs_mode != "dict":
            raise ValueError(
                f"critic=True needs obs_mode='dict' (the critic's key joins the Dict), got "
                f"obs_mode={env.scenario.obs_mode!r}"
            )
        self.env = env
        self.k, self.n = k, n = env.n_envs, env.n_robots
        self.agents = list(env.possible_agents)
        self.monitor, self.critic, self.out = monitor, critic, out
        if critic_robots is None:
            critic_robots = n
        elif (
            isinstance(critic_robots, bool)
            or not isinstance(critic_robots, int)
            or (critic_robots < n)
        ):
            raise ValueError(f"critic_robots = {critic_robots!r}: expected an integer >= the "
                             f"team size {n}")  # fmt: skip
        space = env.single_observation_space
        # the critic's key: state() (map planes, then 4 numbers per robot), zeros for the poses
        # of robots a team of critic_robots would have beyond this one, the one-hot index
        self._state_size = size = env.state_space.shape[0]
        self._pad = 4 * (critic_robots - n)
        width = size + self._pad + critic_robots
        if critic:
            space = spaces.Dict(
                {**space.spaces, CRITIC_KEY: spaces.Box(-1.0, 1.0, (width,), np.float32)}
            )
        self.observation_space = space
        self.action_space = env.single_action_space
        tail = np.zeros((n, self._pad + critic_robots), np.float32)
        tail[:, self._pad : self._pad + n] = np.eye(n, dtype=np.float32)
        self._tail = np.tile(tail, (k, 1))  # every slot's columns after its world's state()
        if critic:  # two buffers used in turn: the padding and one-hot index written once
            self._critic = [np.empty((k * n, width), np.float32) for _ in range(2)]
            for buffer in self._critic:
                buffer[:, size:] = self._tail
            self._turn = 0
        self._comm = env.scenario.comm_range is not None
        self._attrs: list[dict[str, Any]] = [{} for _ in range(k)]  # set_attr's, per world
        self.t_start = time.time()
        self._returns = np.zeros((k, n))
        self._lengths = np.zeros(k, np.int64)
        self._to90 = np.full(k, -1, np.int64)  # step that reached 90 % coverage; -1: not yet

    # ------------------------------------------------------------------ helpers
    def with_critic(self, obs, states: np.ndarray | None = None):
        """``obs`` with the critic key of ``states`` (default: every world's ``state()``, written
        into one of two preallocated buffers used in turn, like the batched env's observations;
        given ``states`` get a fresh array)."""
        if not self.critic:
            return obs
        fresh = states is not None
        states = self.env.state() if states is None else states
        k, size = len(states), self._state_size
        if fresh:
            critic = np.empty((k * self.n, size + self._tail.shape[1]), np.float32)
            critic[:, size:] = self._tail[: k * self.n]
        else:
            critic = self._critic[self._turn]
            self._turn ^= 1
        critic.reshape(k, self.n, -1)[:, :, :size] = states[:, None, :]
        return {**obs, CRITIC_KEY: critic}

    def slot_infos(self, info: dict, worlds=None) -> list[dict]:
        """One info dict per slot of the worlds in ``info`` (arrays (K,) and (K, N)): what
        ``parallel_env`` gives each robot."""
        cov, mines = info["coverage"].tolist(), info["mines_found"].tolist()
        dist, coll = info["distance"].tolist(), info["collisions"].tolist()
        out = [
            {"coverage": cov[k], "mines_found": mines[k], "distance": d, "collisions": c}
            for k in range(len(cov))
            for d, c in zip(dist[k], coll[k], strict=True)
        ]
        if self._comm and "links" in info:  # limited communication: what each robot knows
            known, found = info["known_coverage"].tolist(), info["known_mines"].tolist()
            names = np.array(self.agents)
            for k in range(len(cov)):
                for i in range(self.n):
                    slot = out[k * self.n + i]
                    slot["known_coverage"] = known[k][i]
                    slot["known_mines"] = found[k][i]
                    slot["neighbours"] = names[info["links"][k, i]].tolist()
        return out

    def _emit(self, obs):
        """The observation as returned: written into ``out`` (None returned), or as it is."""
        if self.out is None:
            return obs
        if isinstance(obs, dict):
            for key, arr in obs.items():
                self.out[key][...] = arr
        else:
            self.out[None][...] = obs
        return None

    def _start_episodes(self, worlds, coverage: np.ndarray) -> None:
        self._returns[worlds] = 0.0
        self._lengths[worlds] = 0
        self._to90[worlds] = np.where(coverage >= 0.9, 0, -1)

    # ------------------------------------------------------------------ commands
    def reset(self, seeds: Sequence[int | None] | int | None = None, options=None):
        """Every world from its seed (``seeds[k]``, or ``seeds + k`` for an int; None: its own
        generator going on). Returns (observation, per-slot infos); the observation is a copy."""
        obs, info = self.env.reset(seed=seeds)
        self._start_episodes(slice(None), info["coverage"])
        obs = {key: arr.copy() for key, arr in obs.items()} if isinstance(obs, dict) else obs.copy()
        states = self.env.state() if self.critic else None  # a fresh critic key: a copy too
        return self._emit(self.with_critic(obs, states)), self.slot_infos(info)

    def step(self, actions: np.ndarray):
        """``(obs, rewards, dones, infos, reset_infos)``; ended worlds are already reset and
        ``reset_infos`` maps their slots to the next episode's first infos. The observation is
        the batched env's buffer (valid until the step after next), unless written into ``out``."""
        obs, rew, terminated, truncated, info = self.env.step(actions)
        n = self.n
        ended = np.flatnonzero(info["final"])
        step_info = info  # what each slot's info reports: the step's values, terminal ones if ended
        if len(ended):
            step_info = {key: info[key].copy() for key in (*_INFO_KEYS, *self._comm_keys(info))}
            for key in step_info:
                step_info[key][ended] = info["final_info"][key]
        self._returns += rew.reshape(self.k, n)
        self._lengths += 1
        reached = (self._to90 < 0) & (step_info["coverage"] >= 0.9)
        self._to90[reached] = self._lengths[reached]
        infos = self.slot_infos(step_info)
        reset_infos = (
            self._end_episodes(ended, infos, terminated, truncated, info) if len(ended) else {}
        )
        dones = np.repeat(terminated | truncated, n)
        return self._emit(self.with_critic(obs)), rew.astype(np.float32), dones, infos, reset_infos

    def _comm_keys(self, info: dict) -> tuple:
        return (*_COMM_KEYS, "links") if self._comm and "links" in info else ()

    def _end_episodes(self, ended, infos, terminated, truncated, info) -> dict[int, dict]:
        """SB3's episode-end infos for the slots of ``ended``; returns their next episode's
        first infos by slot."""
        n = self.n
        final = info["final_obs"]
        if self.critic:
            final = self.with_critic(final, info["final_state"])
        keyed = isinstance(final, dict)
        keys = (*_INFO_KEYS, *self._comm_keys(info))
        new_infos = self.slot_infos({key: info[key][ended] for key in keys})
        now = round(time.time() - self.t_start, 6)
        reset_infos = {}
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
                reset_infos[slot] = new_infos[j * n + i]
            first = infos[k * n]
            to90 = int(self._to90[k])
            first["episode_team"] = {
                "coverage": first["coverage"],
                "mines_found": first["mines_found"],
                "steps": length,
                "steps_to_90": to90 if to90 >= 0 else None,
            }
        self._start_episodes(ended, info["coverage"][ended])
        return reset_infos

    # ------------------------------------------------------------------ per-world access
    def attr(self, k: int, name: str) -> Any:
        if name in self._attrs[k]:
            return self._attrs[k][name]
        if name == "world":
            return self.env.world(k)
        if name == "render_mode":
            return None
        return getattr(self.env, name)

    def get_attr(self, name: str, copies: Sequence[int]) -> list:
        return [self.attr(k, name) for k in copies]

    def set_attr(self, name: str, value: Any, copies: Sequence[int]) -> None:
        """Stores ``value`` for the worlds ``copies`` (read back by ``get_attr``)."""
        for k in copies:
            self._attrs[k][name] = value

    def env_method(self, name: str, args, kwargs, copies: Sequence[int]) -> list:
        if name == "state" and not args and not kwargs:
            states = self.env.state()
            return [states[k].copy() for k in copies]
        return [self.attr(k, name)(*args, **kwargs) for k in copies]

    def is_wrapped(self, wrapper_class: type, copies: Sequence[int]) -> list[bool]:
        """True only for ``agents.envs.critic_obs.CriticObservation`` with ``critic=True``: what a
        copy of ``parallel_env`` with the critic key is wrapped in."""
        from agents.envs.critic_obs import CriticObservation

        return [self.critic and issubclass(CriticObservation, wrapper_class)] * len(copies)

    def render(self, copies: Sequence[int]) -> list:
        return [None] * len(copies)

    def info(self) -> dict:
        return {
            "agents": self.agents,
            "observation_space": self.observation_space,
            "action_space": self.action_space,
        }

    def close(self) -> None:
        self.env.close()
