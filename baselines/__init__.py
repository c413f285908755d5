"""Scripted coverage controllers (``docs/controllers.md``), found by name.

    policy = make_policy("discoverage", idle_mode="global")
    policy.reset(env, seed); actions = policy.act(observations, env.world)

Every controller implements ``mrcov_env.evaluation.Policy``, reads the shared map through the
read-only ``WorldView`` and acts only through ``env.step``, with actions in the env's action space.
All are deterministic given ``reset(env, seed)``.
"""

from __future__ import annotations

import difflib

from baselines._common import ScriptedPolicy
from baselines.coverage_planner import BoustrophedonPlanner
from baselines.discoverage import DisCoverage
from baselines.gradient import GradientCoverage
from baselines.lawnmower import Lawnmower
from baselines.nearest_frontier import NearestFrontier
from baselines.random_bounce import RandomBounce
from baselines.vig import VIG

POLICIES: dict[str, type[ScriptedPolicy]] = {
    "discoverage": DisCoverage,
    "vig": VIG,
    "gradient": GradientCoverage,
    "random": RandomBounce,
    "lawnmower": Lawnmower,
    "nearest-frontier": NearestFrontier,
    "boustrophedon": BoustrophedonPlanner,
}


def make_policy(name: str, **params) -> ScriptedPolicy:
    """A new controller by name (``POLICIES``) with keyword parameters.

    An unknown name raises ``ValueError`` listing the names; an unknown parameter raises
    ``TypeError`` listing that controller's parameters; a bad value raises ``ValueError`` (or
    ``TypeError`` for a wrong type) naming the parameter.
    """
    cls = POLICIES.get(name) if isinstance(name, str) else None
    if cls is None:
        close = difflib.get_close_matches(str(name), POLICIES, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(
            f"unknown policy {name!r}{hint}: expected one of {', '.join(map(repr, POLICIES))}"
        )
    valid = cls.param_names()
    unknown = [k for k in params if k not in valid]
    if unknown:
        parts = []
        for key in unknown:
            close = difflib.get_close_matches(key, valid, n=1)
            parts.append(f"{key!r} (did you mean {close[0]!r}?)" if close else repr(key))
        raise TypeError(
            f"policy {name!r} got unknown parameter(s) {', '.join(parts)}: valid "
            f"parameters are {', '.join(valid) if valid else '(none)'}"
        )
    return cls(**params)


__all__ = [
    "POLICIES",
    "BoustrophedonPlanner",
    "DisCoverage",
    "GradientCoverage",
    "Lawnmower",
    "NearestFrontier",
    "RandomBounce",
    "ScriptedPolicy",
    "VIG",
    "make_policy",
]
