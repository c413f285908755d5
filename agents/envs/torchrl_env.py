"""``mrcov_env.batched.BatchedEnv`` as a TorchRL ``EnvBase``: K worlds, batch size ``[K]``.

TorchRL's multi-agent layout, as its ``VmasEnv`` and ``PettingZooWrapper`` give it: one group
(``"agents"`` by default) of the N robots, so every per-robot entry has the shape ``(K, N, ...)``:

- ``(group, "observation")``: the robot's observation (``obs_mode="flat"`` / ``"image"``: one
  tensor; ``"dict"``: ``local`` / ``global`` / ``state`` under it); float32 or uint8, as the env's;
- ``(group, "action")``: ``Bounded`` float32 ``(K, N, A)`` in [-1, 1], or ``Categorical``
  ``(K, N)`` with ``discrete_turns``;
- ``(group, "reward")``: float32 ``(K, N, 1)``;
- ``done`` / ``terminated`` / ``truncated``: bool ``(K, 1)`` per world, and the same per robot
  under the group ``(K, N, 1)`` (every robot of a world ends with it), for losses keyed either way;
- ``(group, "info", "distance" | "collisions")`` ``(K, N, 1)`` and ``("info", "coverage" |
  "mines_found")`` ``(K, 1)``: the env's metrics, float64 / int64 as the batched env reports them.

The batched env resets an ended world inside its step; TorchRL wants the terminal observation in
``"next"`` and the reset in a ``reset`` call with ``"_reset"``. So a step returns the ended worlds'
last observations and keeps their next episode's first; the ``reset`` that follows hands those
over (no second reset), as collectors and ``rollout(break_when_any_done=False)`` do. A ``reset()``
without ``"_reset"`` (rollouts' start) resets every world, one with ``"_reset"`` the worlds it
marks (``BatchedEnv.reset(worlds=...)``); ``set_seed(s)`` makes the next reset start world k from
``s + k``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from mrcov_env.batched import BatchedEnv

__all__ = ["MrcovTorchRLEnv"]

_FLAGS = ("done", "terminated", "truncated")
_METRICS = ("coverage", "mines_found", "distance", "collisions")


def _box_spec(space: spaces.Box, lead: tuple[int, ...]) -> Bounded:
    shape = (*lead, *space.shape)
    low = torch.as_tensor(np.broadcast_to(space.low, space.shape).copy()).expand(shape)
    high = torch.as_tensor(np.broadcast_to(space.high, space.shape).copy()).expand(shape)
    dtype = torch.uint8 if space.dtype == np.uint8 else torch.float32
    return Bounded(low.to(dtype), high.to(dtype), shape, dtype=dtype)


class MrcovTorchRLEnv(EnvBase):
    """K worlds of one scenario as a batched TorchRL env; one group of the N robots.

    :param scenario: a scenario name or ``Scenario``, with ``overrides`` as for ``parallel_env``.
    :param n_envs: worlds, the env's batch size.
    :param group: the robots' group name.
    :param max_episode_steps: truncate episodes sooner than the scenario's ``max_steps``.
    :param device: where the tensors go (the worlds step on the CPU; tested on the CPU only).
    """

    batch_locked = True

    def __init__(
        self,
        scenario: Any = "thesis-multi5",
        n_envs: int = 1,
        *,
        group: str = "agents",
        max_episode_steps: int | None = None,
        device: Any = "cpu",
        parallel: bool = False,
        **overrides: Any,
    ):
        # parallel: numba's threads for the worlds; off by default, as in agents.envs.batched_vec_env
        # (they fight torch's threads for the cores when this process also trains)
        self._env = env = BatchedEnv(
            scenario, n_envs, max_episode_steps=max_episode_steps, parallel=parallel, **overrides
        )
        super().__init__(batch_size=torch.Size([env.n_envs]), device=device)
        self.n_envs, self.n_robots, self.group = env.n_envs, env.n_robots, group
        self.group_map = {group: list(env.possible_agents)}
        self._seed: int | None = None
        self._next: TensorDict | None = None  # the worlds' current observation after a step
        self._ended = torch.zeros(env.n_envs, dtype=torch.bool)
        self._make_specs()

    @property
    def scenario(self):
        return self._env.scenario

    def world(self, k: int):
        """Read-only view of world ``k``."""
        return self._env.world(k)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        k, n, g = self.n_envs, self.n_robots, self.group
        lead = (k, n)
        space = self._env.single_observation_space
        if isinstance(space, spaces.Dict):
            obs = Composite({key: _box_spec(sub, lead) for key, sub in space.items()}, shape=lead)
        else:
            obs = _box_spec(space, lead)
        act = self._env.single_action_space
        if isinstance(act, spaces.Discrete):
            action = Categorical(int(act.n), shape=lead, dtype=torch.int64)
        else:
            action = _box_spec(act, lead)
        f64 = dict(dtype=torch.float64)
        i64 = dict(dtype=torch.int64)
        self.observation_spec = Composite(
            {
                g: Composite(
                    {
                        "observation": obs,
                        "info": Composite(
                            {
                                "distance": Unbounded((k, n, 1), **f64),
                                "collisions": Unbounded((k, n, 1), **i64),
                            },
                            shape=lead,
                        ),
                    },
                    shape=lead,
                ),
                "info": Composite(
                    {
                        "coverage": Unbounded((k, 1), **f64),
                        "mines_found": Unbounded((k, 1), **i64),
                    },
                    shape=(k,),
                ),
            },
            shape=(k,),
        )
        self.action_spec = Composite({g: Composite({"action": action}, shape=lead)}, shape=(k,))
        self.reward_spec = Composite(
            {g: Composite({"reward": Unbounded((k, n, 1))}, shape=lead)}, shape=(k,)
        )

        def flags(shape):
            return {f: Categorical(2, shape, dtype=torch.bool) for f in _FLAGS}

        self.done_spec = Composite(
            {**flags((k, 1)), g: Composite(flags((k, n, 1)), shape=lead)}, shape=(k,)
        )

    # ------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        self._seed = seed

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        # the worlds to reset now: those that ended reset themselves inside the step
        fresh = None if mask is None else mask.reshape(self.n_envs).cpu() & ~self._ended
        if fresh is not None and not fresh.any() and self._next is not None:
            out = self._next  # the ended worlds' first observations, kept by the step
        elif fresh is None or fresh.all():
            out = self._tensordict(*self._env.reset(seed=self._seed), *self._no_flags())
        else:
            obs, info = self._env.reset(seed=self._seed, worlds=fresh.numpy())
            out = self._tensordict(obs, info, *self._no_flags())
        self._seed, self._next = None, None
        self._ended[:] = False
        return out

    def _no_flags(self) -> tuple[torch.Tensor, torch.Tensor]:
        zeros = torch.zeros(self.n_envs, dtype=torch.bool)
        return zeros, zeros

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((self.group, "action")).detach().cpu().numpy()
        obs, rewards, terminated, truncated, info = self._env.step(action)
        terminated, truncated = torch.from_numpy(terminated), torch.from_numpy(truncated)
        ended = np.flatnonzero(info["final"])
        if len(ended):
            self._next = self._tensordict(obs, info, *self._no_flags())
            obs, info = self._with_final(obs, info, ended)
        out = self._tensordict(obs, info, terminated, truncated)
        reward = torch.from_numpy(rewards.astype(np.float32))
        out.set((self.group, "reward"), reward.reshape(self.n_envs, self.n_robots, 1))
        self._ended = terminated | truncated
        return out

    # ------------------------------------------------------------------ helpers
    def _with_final(self, obs, info, ended: np.ndarray):
        """``obs`` and ``info`` with the ended worlds' rows replaced by their terminal ones."""
        n = self.n_robots
        rows = (ended[:, None] * n + np.arange(n)).ravel()
        final = info["final_obs"]
        if isinstance(obs, dict):
            obs = {key: arr.copy() for key, arr in obs.items()}
            for key in obs:
                obs[key][rows] = final[key]
        else:
            obs = obs.copy()
            obs[rows] = final
        metrics = {key: info[key].copy() for key in _METRICS}
        for key in _METRICS:
            metrics[key][ended] = info["final_info"][key]
        return obs, metrics

    def _tensordict(self, obs, info, terminated, truncated) -> TensorDict:
        k, n, g = self.n_envs, self.n_robots, self.group

        def per_robot(arr: np.ndarray) -> torch.Tensor:  # a copy: the env reuses its buffers
            return torch.from_numpy(arr.reshape(k, n, *arr.shape[1:]).copy())

        if isinstance(obs, dict):
            observation = TensorDict(
                {key: per_robot(arr) for key, arr in obs.items()}, batch_size=(k, n)
            )
        else:
            observation = per_robot(obs)
        done = (terminated | truncated).reshape(k, 1)
        flags = {
            "done": done,
            "terminated": terminated.reshape(k, 1),
            "truncated": truncated.reshape(k, 1),
        }
        robots = {
            "observation": observation,
            "info": TensorDict(
                {
                    "distance": torch.from_numpy(info["distance"]).reshape(k, n, 1),
                    "collisions": torch.from_numpy(info["collisions"]).reshape(k, n, 1),
                },
                batch_size=(k, n),
            ),
            **{f: v.unsqueeze(1).expand(k, n, 1).clone() for f, v in flags.items()},
        }
        world_info = {
            "coverage": torch.from_numpy(info["coverage"].astype(np.float64)).reshape(k, 1),
            "mines_found": torch.from_numpy(info["mines_found"].astype(np.int64)).reshape(k, 1),
        }
        return TensorDict(
            {g: TensorDict(robots, batch_size=(k, n)), "info": world_info, **flags},
            batch_size=(k,),
            device=self.device,
        )
