"""The centralised env (``mrcov/Coverage-v0``, one agent = the whole team) as a Gymnasium
``VectorEnv`` over ``mrcov_env.batched.BatchedEnv``: K worlds in one call per step.

``gymnasium.make_vec("mrcov/Coverage-v0", num_envs=K, vectorization_mode="vector_entry_point",
**kwargs)`` returns it (``kwargs``: those of :class:`~mrcov_env.wrappers.centralised
.CentralisedCoverageEnv`, plus ``max_episode_steps``), and so does ``make_vec`` without a
``vectorization_mode`` (Gymnasium prefers a registered vector entry point). Env ``k`` is bit-identical, step by step, to the k-th env of
``SyncVectorEnv`` over ``CentralisedCoverageEnv`` with ``autoreset_mode=SAME_STEP`` and the same
seeds (``reset(seed=s)``: env ``k`` gets ``s + k``): the same joint observations, rewards, flags
and infos, ``final_obs`` / ``final_info`` included (``tests/test_frontends.py``).

Same-step autoreset (``metadata["autoreset_mode"]``): an env whose episode ends is reset at
once; the observation returned is the next episode's first, the last one is in
``info["final_obs"]`` (an object array, None for the envs that did not end) and its info in
``info["final_info"]``, each key with its ``_key`` mask, as ``SyncVectorEnv`` lays them out.

Differences from ``SyncVectorEnv``: no rendering (``render_mode`` must be None); ``reset``'s
``options`` are ignored (the single env ignores them too); ``max_episode_steps`` is the batched
env's time limit, which reports a truncation only where the episode did not terminate on that
step (Gymnasium's ``TimeLimit`` would report both).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mrcov_env.batched import BatchedEnv
from mrcov_env.wrappers.centralised import CentralisedCoverageEnv, joint_observations, team_infos

__all__ = ["CoverageVectorEnv"]


class CoverageVectorEnv(VectorEnv):
    """``num_envs`` centralised envs of one scenario, stepped as one batched world."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Any = "thesis-multi5",
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        **overrides: Any,
    ):
        if render_mode is not None:
            raise ValueError(
                f"render_mode = {render_mode!r}: CoverageVectorEnv does not render; use "
                "vectorization_mode='sync' (SyncVectorEnv of CentralisedCoverageEnv) to render"
            )
        # One single env gives the spaces, the joint layout and the checks of the scenario.
        self._single = single = CentralisedCoverageEnv(scenario, **overrides)
        s = single.scenario
        self._env = BatchedEnv(
            s.replace(obs_mode="dict"), num_envs, max_episode_steps=max_episode_steps
        )
        self.num_envs = self._env.n_envs
        self.n_robots = s.n_robots
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(single.observation_space, self.num_envs)
        self.action_space = batch_space(single.action_space, self.num_envs)
        self.render_mode = None

    @property
    def scenario(self):
        return self._single.scenario

    def world(self, k: int):
        """Read-only view of env ``k``'s world."""
        return self._env.world(k)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if options and "reset_mask" in options:
            raise ValueError(
                "options['reset_mask']: CoverageVectorEnv resets all envs at once (each env "
                "resets itself when its episode ends, autoreset_mode SAME_STEP)"
            )
        if isinstance(seed, int):
            super().reset(seed=seed)  # the vector env's own np_random, as Gymnasium seeds it
        obs, info = self._env.reset(seed=seed)
        return self._joint_obs(obs), self._infos(info)

    def step(self, actions):
        obs, rewards, terminated, truncated, info = self._env.step(self._actions(actions))
        k, n = self.num_envs, self.n_robots
        reward = rewards.reshape(k, n).mean(axis=1)
        truncated = truncated & ~terminated
        infos = self._infos(info)
        ended = info["final"]
        if ended.any():
            final_obs = np.full(k, None, dtype=object)
            joint = self._joint_obs(info["final_obs"])
            for j, w in enumerate(np.flatnonzero(ended)):
                final_obs[w] = (
                    {key: arr[j] for key, arr in joint.items()}
                    if isinstance(joint, dict)
                    else joint[j]
                )
            infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
            infos["final_info"] = self._infos(info["final_info"], ended)
            infos["_final_info"] = ended.copy()
        return self._joint_obs(obs), reward, terminated.copy(), truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        self._env.close()
        self._single.close()

    # ------------------------------------------------------------------ helpers
    def _actions(self, actions) -> np.ndarray:
        """(K, N, A) float64 in [-1, 1]; the batched env refuses NaN naming the world and robot."""
        shape = self.action_space.shape
        a = np.asarray(actions)
        if a.dtype.kind not in "fiu":
            raise TypeError(f"actions must be numeric with shape {shape}, got dtype {a.dtype}")
        if a.shape != shape:
            raise ValueError(
                f"actions have shape {a.shape}, expected {shape} ({self.num_envs} envs x "
                f"{self.n_robots} robots x {self._single.robot_action_size} values each)"
            )
        a = np.clip(a.astype(np.float64), -1.0, 1.0)
        return a.reshape(self.num_envs, self.n_robots, -1)

    def _joint_obs(self, obs: dict):
        """The batched env's per-robot rows -> each world's joint observation (fresh arrays)."""
        return joint_observations(obs, self.n_robots, self._single._encoder)

    def _infos(self, info: dict, where: np.ndarray | None = None) -> dict:
        """The team infos of ``CentralisedCoverageEnv`` with ``SyncVectorEnv``'s ``_key`` masks;
        ``where``: the envs the rows of ``info`` belong to (the others stay zero)."""
        k = self.num_envs
        rows = np.ones(k, bool) if where is None else where
        team = team_infos(info["coverage"], info["mines_found"], info["distance"],
                          info["collisions"])  # fmt: skip
        out = {}
        for key, values in team.items():
            out[key] = np.zeros(k, values.dtype)
            out[key][rows] = values
            out[f"_{key}"] = rows.copy()
        return out
