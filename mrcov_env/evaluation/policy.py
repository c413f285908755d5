"""The ``Policy`` protocol: what scripted controllers (``baselines``) and learned agents
(``agents``) share, so that one rollout (:mod:`mrcov_env.evaluation.rollout`) runs them all.

``reset(env, seed)`` at the start of an episode, then ``act(observations, world)`` every step,
returning ``{agent: action}`` in the env's action space. Scripted controllers read ``world``
(``env.unwrapped.world``, the map the thesis's robots share); learned ones read ``observations``.
A policy may also have ``env_scenario(scenario)``: the scenario its env is built with, the same
world with the observation fields it reads (a learned policy whose observation holds a key only
the env computes: ``agents.learning.policy.LearnedPolicy``); :func:`observed_scenario` applies it.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from mrcov_env.core import WorldView
from mrcov_env.presets import resolve_scenario

__all__ = ["Policy", "observed_scenario"]


@runtime_checkable
class Policy(Protocol):
    """Anything that acts in ``mrcov_v0`` through ``env.step``."""

    def reset(self, env: Any, seed: int | None) -> None:
        """Called after ``env.reset(seed=seed)``, before the first ``act``."""

    def act(self, observations: dict, world: WorldView) -> dict:
        """Actions for every live agent, in ``env.action_space(agent)``."""


def observed_scenario(policy: Any, scenario: Any, overrides: Any = None) -> Any:
    """``scenario`` (a preset name, a TOML path or a ``Scenario``) with ``overrides``, resolved,
    then as ``policy.env_scenario`` makes it, where the policy has that method: the scenario
    of the env ``policy`` is evaluated in (the world, and so every metric, is the same)."""
    resolved = resolve_scenario(scenario, dict(overrides or {}))
    fields = getattr(policy, "env_scenario", None)
    return fields(resolved) if callable(fields) else resolved
