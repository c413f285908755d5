"""A learned policy's action as a target direction ``(cos, sin)`` instead of a heading change.

The env's unicycle action is a heading *change*, while the image observations are axis-aligned: to
imitate DisCoverage (which picks an absolute heading from the frontier's bearings), a network would
have to rotate what it sees by the heading it reads from ``state``. Acting with a direction vector
lets it read the direction straight off the images; the conversion to the env's action uses the
heading in the observation itself (``state[2:4]`` = cos, sin), so the env and its API are unchanged
and every env step still receives an action in the env's own space.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

VECTOR_SPACE = spaces.Box(-1.0, 1.0, (2,), np.float32)


def supports(action_space: spaces.Space) -> bool:
    """Only the plain unicycle turn ``Box(-1, 1, (1,))`` has a direction-vector form."""
    return isinstance(action_space, spaces.Box) and action_space.shape == (1,)


def to_turn(vectors: np.ndarray, state: np.ndarray, max_turn_rate: float) -> np.ndarray:
    """(K, 2) target directions -> (K, 1) env actions (heading change / max_turn_rate, clipped)."""
    target = np.arctan2(vectors[:, 1], vectors[:, 0])
    heading = np.arctan2(state[:, 3], state[:, 2])
    turn = (target - heading + np.pi) % (2.0 * np.pi) - np.pi
    return np.clip(turn / max_turn_rate, -1.0, 1.0).astype(np.float32)[:, None]


def to_vector(turns: np.ndarray, state: np.ndarray, max_turn_rate: float) -> np.ndarray:
    """(K, 1) env actions -> (K, 2) unit target directions (for behaviour cloning)."""
    target = np.arctan2(state[:, 3], state[:, 2]) + turns[:, 0] * max_turn_rate
    return np.stack([np.cos(target), np.sin(target)], axis=1).astype(np.float32)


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
        self.venv.step_async(to_turn(np.asarray(actions), self._state, self.max_turn_rate))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._state = obs["state"]  # after an auto-reset: the new episode's first state
        return obs, rewards, dones, infos
