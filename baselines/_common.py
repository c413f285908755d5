"""What every scripted controller shares: the policy base class, parameter checks and the frontier
cells. Actions are encoded by ``mrcov_env.actions.ActionCodec`` (``ScriptedPolicy.codec``).

Every controller reads the map through ``WorldView`` and acts only through ``env.step``, exactly
as a learned policy does; under limited communication each robot decides on its own view
(``ScriptedPolicy.act_each``).
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np

from mrcov_env.actions import ActionCodec


def frontier_cells(world) -> tuple[np.ndarray, np.ndarray]:
    """Frontier cells as ``(cells (K, 2) int64 (ix, iy), flat indices (K,))``, row-major order."""
    cells = world.frontier_cells()
    return cells, cells[:, 0] * world.scenario.height + cells[:, 1]


class ScriptedPolicy:
    """Base class of the scripted controllers (``mrcov_env.evaluation.Policy``).

    Subclasses take their parameters as keyword-only ``__init__`` arguments with defaults;
    ``make_policy`` checks names against that signature.
    """

    name = "scripted"

    def reset(self, env: Any, seed: int | None) -> None:
        """Bind to ``env`` (after ``env.reset(seed=seed)``) and clear internal state."""
        self.env = env
        base = getattr(env, "unwrapped", env)
        self.scenario = base.scenario
        self.agents = list(base.possible_agents)
        self.index = {a: i for i, a in enumerate(self.agents)}
        self.codec = ActionCodec(self.scenario)
        self.seed = seed

    per_robot_state: tuple[str, ...] = ()  # (N, ...) arrays whose row i is robot i's own

    def act_each(self, observations: dict, world: Any, act: Any) -> dict:
        """``act(observations, view)`` once on the shared map; under limited communication once
        per live robot on its own view ``world.robot(i)``, keeping robot i's action and row i of
        each ``per_robot_state`` array (every run starts from the same state)."""
        if world.shared:
            return act(observations, world)
        start = {k: getattr(self, k).copy() for k in self.per_robot_state}
        kept = {k: v.copy() for k, v in start.items()}
        out = {}
        try:
            for agent in self.live_agents(observations):
                i = self.index[agent]
                for k, v in start.items():
                    setattr(self, k, v.copy())
                self._only = agent
                out[agent] = act(observations, world.robot(i))[agent]
                for k, v in kept.items():
                    v[i] = getattr(self, k)[i]
        finally:
            self._only = None
        for k, v in kept.items():
            setattr(self, k, v)
        return out

    def live_agents(self, observations: dict) -> list[str]:
        """The agents to act for: the env's live agents (one of them inside ``act_each``)."""
        if getattr(self, "_only", None) is not None:
            return [self._only]
        agents = getattr(self.env, "agents", None)
        return list(agents) if agents is not None else list(observations)

    @classmethod
    def param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def __repr__(self) -> str:
        parts = ", ".join(
            f"{k}={getattr(self, k)!r}" for k in self.param_names() if hasattr(self, k)
        )
        return f"{type(self).__name__}({parts})"


def check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(
            f"{name} = {value!r} is invalid: expected one of {', '.join(map(repr, choices))}"
        )


def check_positive(name: str, value, integer: bool = False) -> None:
    kind = (int, np.integer) if integer else (int, float, np.integer, np.floating)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, kind):
        raise TypeError(
            f"{name} must be {'an integer' if integer else 'a number'}, got "
            f"{type(value).__name__} {value!r}"
        )
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} is invalid: expected a finite number > 0")


def check_bool(name: str, value, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(
            f"{name} must be True or False{' or None' if allow_none else ''}, got "
            f"{type(value).__name__} {value!r}"
        )
