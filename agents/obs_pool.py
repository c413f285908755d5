"""The learned policy's view of an observation: image keys block-max-pooled once, where the
observation enters the agent (the training VecEnv, the imitation data, ``LearnedPolicy``).

The env's local crop is 7 x 64 x 64 at 1 m; pooled 4x it is 7 x 16 x 16 at 4 m, with each cell
the max over its block, so a single frontier, mine or robot cell stays visible. Pooling once per
sample, in numpy on the uint8 bytes, instead of inside the network on every PPO epoch and every
imitation minibatch, is what makes the default PPO several times faster than mrcov 0.1's
(BENCHMARKS.md §5); the rollout buffer and the DAgger data shrink by the same factor. The pools
travel with the model (``MappoPolicy(observation_pools=...)``), so a checkpoint pools the env's
observation the way it was trained. The same view adds the ``frontier`` key
(``agents.frontier_features``) for a model trained with it (``MappoPolicy(frontier_features=True)``),
computed from the unpooled images, and the ``mine_frontier`` key for one trained with
``MappoPolicy(mine_features=True)``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from numba import njit
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents.frontier_features import (
    FRONTIER_KEY,
    FRONTIER_SPACE,
    MINE_KEY,
    MINE_SPACE,
    frontier_features,
    mine_features,
)

__all__ = [
    "DEFAULT_POOLS",
    "PooledObservationVecEnv",
    "fit_pools",
    "pool_observations",
    "pooled_space",
]

DEFAULT_POOLS: dict[str, int] = {"local": 4, "global": 2}


def _check(space: spaces.Dict, pools: Mapping[str, int]) -> None:
    for key, p in pools.items():
        sub = space.spaces.get(key)
        if sub is None or len(sub.shape) != 3:
            raise ValueError(f"pools name {key!r}, which is not an image key of {space}")
        if not isinstance(p, int) or p < 1 or sub.shape[1] % p or sub.shape[2] % p:
            raise ValueError(
                f"pools[{key!r}] = {p!r}: expected an integer >= 1 that divides the image's "
                f"sides {sub.shape[1:]}"
            )


def fit_pools(space: spaces.Dict, wanted: Mapping[str, int] = DEFAULT_POOLS) -> dict[str, int]:
    """For each wanted key, the largest pool up to the wanted one that divides the image's sides
    and leaves them at least 8 (SB3 takes a 7-channel image smaller than that for channel-last),
    so any obs_local_size / obs_global_size can be pooled."""
    out = {}
    for key, want in wanted.items():
        sub = space.spaces.get(key)
        if sub is not None and len(sub.shape) == 3:
            h, w = sub.shape[1:]
            fits = [p for p in range(1, want + 1) if h % p == w % p == 0 and min(h, w) // p >= 8]
            out[key] = max(fits, default=1)
    return out


def pooled_space(
    space: spaces.Dict, pools: Mapping[str, int], frontier: bool = False, mines: bool = False
) -> spaces.Dict:
    """``space`` with each pooled image key's sides divided by its pool (and, with ``frontier``
    and ``mines``, the ``frontier`` and ``mine_frontier`` keys of ``agents.frontier_features``)."""
    _check(space, pools)
    out = {}
    for key, sub in space.spaces.items():
        p = pools.get(key, 1)
        if p > 1:
            c, h, w = sub.shape
            sub = spaces.Box(0, 255, (c, h // p, w // p), sub.dtype)
        out[key] = sub
    if frontier:
        out[FRONTIER_KEY] = FRONTIER_SPACE
    if mines:
        out[MINE_KEY] = MINE_SPACE
    return spaces.Dict(out)


@njit(cache=True, nogil=True)
def _block_max(x: np.ndarray, p: int) -> np.ndarray:
    k, c, h, w = x.shape
    out = np.empty((k, c, h // p, w // p), x.dtype)
    for a in range(k):
        for b in range(c):
            for i in range(h // p):
                for j in range(w // p):
                    m = x[a, b, i * p, j * p]
                    for di in range(p):
                        for dj in range(p):
                            v = x[a, b, i * p + di, j * p + dj]
                            if v > m:
                                m = v
                    out[a, b, i, j] = m
    return out


def pool_observations(
    obs: Mapping[str, np.ndarray],
    pools: Mapping[str, int],
    geometry: tuple | None = None,
    mine_geometry: tuple | None = None,
) -> dict:
    """A batch ``{key: (K, *shape)}`` with the pooled keys block-max-pooled (others as they are,
    not copied). A numba loop: numpy's ``max`` over the strided block axes was 10x slower.
    ``geometry`` (``agents.frontier_features.geometry``): also add the ``frontier`` key, computed
    from the unpooled images; ``mine_geometry`` (the same): the ``mine_frontier`` key."""
    out = dict(obs)
    if geometry is not None:
        out[FRONTIER_KEY] = frontier_features(obs["local"], obs["global"], obs["state"], geometry)
    if mine_geometry is not None:
        out[MINE_KEY] = mine_features(obs["local"], obs["state"], mine_geometry)
    for key, p in pools.items():
        if p > 1:
            out[key] = _block_max(np.ascontiguousarray(obs[key]), int(p))
    return out


class PooledObservationVecEnv(VecEnvWrapper):
    """A VecEnv whose observations (and ``terminal_observation`` infos) are pooled; with a
    ``geometry`` (the scenario's, ``agents.frontier_features.geometry``) they gain the
    ``frontier`` key, with a ``mine_geometry`` (the same) the ``mine_frontier`` key."""

    def __init__(
        self,
        venv,
        pools: Mapping[str, int],
        geometry: tuple | None = None,
        mine_geometry: tuple | None = None,
    ):
        self.observation_pools = dict(pools)
        self.geometry = geometry
        self.mine_geometry = mine_geometry
        self.frontier_features = geometry is not None
        self.mine_features = mine_geometry is not None
        space = pooled_space(venv.observation_space, self.observation_pools,
                             self.frontier_features, self.mine_features)  # fmt: skip
        super().__init__(venv, observation_space=space)

    def _view(self, obs):
        return pool_observations(obs, self.observation_pools, self.geometry, self.mine_geometry)

    def reset(self):
        return self._view(self.venv.reset())

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            last = info.get("terminal_observation")
            if last is not None:
                batch = self._view({k: v[None] for k, v in last.items()})
                info["terminal_observation"] = {k: v[0] for k, v in batch.items()}
        return self._view(obs), rewards, dones, infos
