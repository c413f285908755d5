"""The centralised critic's input, MAPPO-style: every robot's observation gains a ``critic`` key,
the env's ``state()`` (the whole map's planes, every robot's pose) followed by the robot's one-hot
index, so the value of a robot's state is estimated from what decides the team reward.

Only training envs carry it (``agents.make_vec_env(..., critic=True)``); the actor's features
extractor never reads it, so a trained policy acts on the plain env's observation.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.wrappers import BaseParallelWrapper

__all__ = ["CRITIC_KEY", "CriticObservation"]

CRITIC_KEY = "critic"


class CriticObservation(BaseParallelWrapper):
    """Adds ``critic = concat(state(), one_hot(robot index))`` to each robot's ``Dict``."""

    def __init__(self, env):
        super().__init__(env)
        self._eye = np.eye(len(env.possible_agents), dtype=np.float32)
        self._index = {a: i for i, a in enumerate(env.possible_agents)}

    @functools.cache  # noqa: B019 -- one space object per agent, as PettingZoo asks
    def observation_space(self, agent):
        inner = self.env.observation_space(agent)
        n = self.env.state_space.shape[0] + len(self._index)
        return spaces.Dict({**inner.spaces, CRITIC_KEY: spaces.Box(-1.0, 1.0, (n,), np.float32)})

    def _with_critic(self, observations: dict) -> dict:
        state = self.env.state()
        return {
            a: {**obs, CRITIC_KEY: np.concatenate([state, self._eye[self._index[a]]])}
            for a, obs in observations.items()
        }

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._with_critic(obs), infos

    def step(self, actions):
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return self._with_critic(obs), rewards, terms, truncs, infos
