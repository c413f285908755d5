"""The ``Policy`` protocol: what scripted controllers (``baselines``) and learned agents
(``agents``) share, so that one rollout (:mod:`mrcov_env.evaluation.rollout`) runs them all.

``reset(env, seed)`` at the start of an episode, then ``act(observations, world)`` every step,
returning ``{agent: action}`` in the env's action space. Scripted controllers read ``world``
(``env.unwrapped.world``, the map the thesis's robots share); learned ones read ``observations``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from mrcov_env.core import WorldView

__all__ = ["Policy"]


@runtime_checkable
class Policy(Protocol):
    """Anything that acts in ``mrcov_v0`` through ``env.step``."""

    def reset(self, env: Any, seed: int | None) -> None:
        """Called after ``env.reset(seed=seed)``, before the first ``act``."""

    def act(self, observations: dict, world: WorldView) -> dict:
        """Actions for every live agent, in ``env.action_space(agent)``."""
