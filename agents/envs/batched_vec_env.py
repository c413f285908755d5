"""``mrcov_env.batched.BatchedEnv`` -> stable-baselines3 ``VecEnv``: K worlds stepped in one call.

Slot ``k * n_robots + i`` is ``robot_i`` of world ``k``; the SB3 conventions (``terminal_observation``,
``TimeLimit.truncated``, ``episode`` / ``episode_team`` infos, ``reset_infos``, ``max_episode_steps``,
``critic=True``, limited communication's ``known_*`` and ``neighbours`` infos) are
``agents.envs.slots.WorldSlots``'s, which the worker processes of ``agents.envs.vec_env.MultiAgentVecEnv``
step too; ``seed()`` gives world ``k`` the seed ``seed + k``. World ``k`` equals a single
``parallel_env`` reset with ``seed + k``, step by step (``tests/test_frontends.py`` checks it
against copies of ``parallel_env`` stepped one by one).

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

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from agents.envs._worker import slot_actions
from agents.envs.slots import WorldSlots

__all__ = ["BatchedVecEnv"]


class BatchedVecEnv(VecEnv):
    """SB3 ``VecEnv`` over one ``BatchedEnv`` of ``n_envs`` worlds, one slot per robot.

    :param scenario: a scenario name or ``Scenario``, with ``overrides`` as for ``parallel_env``.
    :param n_envs: worlds stepped together.
    :param monitor: add SB3 ``Monitor``-style ``episode`` infos at episode ends.
    :param critic: add the centralised critic's ``critic`` key (``agents.envs.critic_obs``).
    :param critic_robots: lay that key out for a team of this many (>= the team size), so that
        batches of different team sizes give one key (``agents.envs.mixture``).
    :param max_episode_steps: truncate episodes after this many steps, sooner than ``max_steps``.
    :param parallel: step the worlds on numba's threads. Off by default: threads pay for worlds
        of real size and cost for tiny ones (their start and join outweigh the work), and
        numba's OpenMP threads spin after each call, so they compete with other threads of the
        process (BENCHMARKS.md §8 once measured a short ``train.py`` run at 71 s with them against
        9 s without), and with other processes: alone PPO on thesis-multi5 ran 1.2-1.35x the
        samples/s of serial kernels, two such runs side by side 4x slower (BENCHMARKS.md §9;
        ``train.py --env-threads``).
    """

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
    ):
        self._slots = slots = WorldSlots(
            scenario, n_envs, overrides, monitor=monitor, critic=critic,
            critic_robots=critic_robots, max_episode_steps=max_episode_steps, parallel=parallel,
        )  # fmt: skip
        self.n_copies = k = slots.k
        self.n_robots = n = slots.n
        self.possible_agents = list(slots.agents)
        self.monitor = monitor
        self.critic = critic
        self.closed = False
        self._seed: int | None = None
        self._actions: np.ndarray | None = None
        super().__init__(k * n, slots.observation_space, slots.action_space)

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
        obs, self.reset_infos = self._slots.reset(self._seed)
        self._seed = None
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._check_open("step_async")
        layout = f"{self.n_copies} worlds x {self.n_robots} robots"
        self._actions = slot_actions(actions, self.action_space, self.num_envs, layout)

    def step_wait(self):
        self._check_open("step_wait")
        if self._actions is None:
            raise RuntimeError("BatchedVecEnv.step_wait called without step_async")
        actions, self._actions = self._actions, None
        obs, rewards, dones, infos, reset_infos = self._slots.step(actions)
        for slot, info in reset_infos.items():
            self.reset_infos[slot] = info
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Close the batched env; calling it again does nothing."""
        if not self.closed:
            self._slots.close()
            self.closed = True

    # ------------------------------------------------------------------ per-world access
    def _worlds(self, indices: VecEnvIndices) -> list[int]:
        return [s // self.n_robots for s in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._slots.get_attr(attr_name, self._worlds(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._slots.set_attr(attr_name, value, sorted(set(self._worlds(indices))))

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        return self._slots.env_method(
            method_name, method_args, method_kwargs, self._worlds(indices)
        )

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """True only for ``CriticObservation`` with ``critic=True`` (what the copies of
        ``MultiAgentVecEnv`` are wrapped in)."""
        return self._slots.is_wrapped(wrapper_class, self._worlds(indices))

    def get_images(self) -> list[None]:
        return [None] * self.num_envs

    def render(self, mode: str | None = None) -> None:
        return None

    def __repr__(self) -> str:
        return (
            f"BatchedVecEnv({self.n_copies} worlds x {self.n_robots} robots = {self.num_envs} "
            f"slots)"
        )
