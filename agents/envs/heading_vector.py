"""A learned policy's action as a target direction ``(cos, sin)`` instead of a heading change: the
SB3 side (the vector action space and a VecEnv that acts with it).

The env's unicycle action is a heading *change*, while the image observations are axis-aligned: to
imitate DisCoverage (which picks an absolute heading from the frontier's bearings), a network would
have to rotate what it sees by the heading it reads from ``state``. Acting with a direction vector
lets it read the direction straight off the images. The conversion itself is
``mrcov_env.actions.vector_to_turn`` / ``turn_to_vector``, with the heading in the observation, so
the env and its API are unchanged and every env step still receives an action in its own space.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from mrcov_env.actions import vector_to_turn

VECTOR_SPACE = spaces.Box(-1.0, 1.0, (2,), np.float32)


def supports(action_space: spaces.Space) -> bool:
    """Only the plain unicycle turn ``Box(-1, 1, (1,))`` has a direction-vector form."""
    return isinstance(action_space, spaces.Box) and action_space.shape == (1,)


class HeadingVectorVecEnv(VecEnvWrapper):
    """A VecEnv whose slots act with direction vectors; converted with each slot's last state."""

    def __init__(self, venv, max_turn_rate: float):
        if not supports(venv.action_space):
            raise ValueError(f"direction-vector actions need Box(-1, 1, (1,)) turn actions, the env "
                             f"has {venv.action_space}")  # fmt: skip
        super().__init__(venv, action_space=VECTOR_SPACE)
        self.max_turn_rate = max_turn_rate
        self._state: np.ndarray | None = None

    def reset(self):
        obs = self.venv.reset()
        self._state = obs["state"]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(vector_to_turn(np.asarray(actions), self._state, self.max_turn_rate))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._state = obs["state"]  # after an auto-reset: the new episode's first state
        return obs, rewards, dones, infos
