"""Block-max pooling of a batch of observations, and the VecEnv wrapper that did it for training
before the env could build its observation at the resolution the learner reads.

Training no longer pools: ``agents.observation.view.LearnerView`` asks the env for the cells it reads
(``Scenario.obs_local_cell`` / ``obs_global_cell``, bit-identical to pooling the 1 m
observation) and for the frontier keys (``Scenario.obs_frontier``), and ``LearnedPolicy`` pools
only an env that gives finer images than its model reads (an evaluation on the plain scenario).
What is here stays for code written against it: :func:`pool_observations` (a numba block max on
the uint8 bytes: a single frontier, mine or robot cell stays visible) and
:class:`PooledObservationVecEnv`, whose pools and frontier keys ``agents.learning.ppo.make_ppo`` records in
the model's view like an env's own.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents.observation.view import DEFAULT_POOLS
from mrcov_env.observations import (
    FRONTIER_KEY,
    FRONTIER_SPACE,
    MINE_KEY,
    MINE_SPACE,
    block_max,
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
    so any obs_local_size / obs_global_size can be pooled (``LearnerView.fit``'s rule)."""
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
    and ``mines``, the ``frontier`` and ``mine_frontier`` keys)."""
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


def pool_observations(
    obs: Mapping[str, np.ndarray],
    pools: Mapping[str, int],
    geometry: tuple | None = None,
    mine_geometry: tuple | None = None,
) -> dict:
    """A batch ``{key: (K, *shape)}`` with the pooled keys block-max-pooled (others as they are,
    not copied; ``mrcov_env.observations.block_max``). ``geometry``
    (``agents.observation.frontier_features.geometry``): also add the ``frontier`` key, computed from the
    unpooled images; ``mine_geometry`` (the same): the ``mine_frontier`` key."""
    out = dict(obs)
    if geometry is not None:
        out[FRONTIER_KEY] = frontier_features(obs["local"], obs["global"], obs["state"], geometry)
    if mine_geometry is not None:
        out[MINE_KEY] = mine_features(obs["local"], obs["state"], mine_geometry)
    for key, p in pools.items():
        if p > 1:
            out[key] = block_max(obs[key], int(p))
    return out


class PooledObservationVecEnv(VecEnvWrapper):
    """A VecEnv whose observations (and ``terminal_observation`` infos) are pooled; with a
    ``geometry`` (the scenario's, ``agents.observation.frontier_features.geometry``) they gain the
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
