"""What every scripted controller shares: angle wrapping, parameter checks, the action encoder
(one target per robot -> an action in the env's action space) and the nearest-frontier step.

Every controller reads the shared map through ``WorldView`` and acts only through ``env.step``,
exactly as a learned policy does.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np
from gymnasium import spaces

TWO_PI = 2.0 * math.pi


def wrap_scalar(a: float) -> float:
    """``wrap`` for one Python float (the env's arithmetic: ``(a + pi) % 2 pi``, 0 -> 2 pi)."""
    r = (a + math.pi) % TWO_PI
    if r == 0.0:
        r = TWO_PI
    return r - math.pi


def wrap(a):
    """Map angles into (-pi, pi] (the env's convention), scalars or arrays."""
    if isinstance(a, float):
        return wrap_scalar(a)
    r = np.mod(np.asarray(a, dtype=np.float64) + math.pi, TWO_PI)
    r = np.where(r == 0.0, TWO_PI, r) - math.pi
    return float(r) if r.ndim == 0 else r


def frontier_cells(world) -> tuple[np.ndarray, np.ndarray]:
    """Frontier cells as ``(cells (K, 2) int64 (ix, iy), flat indices (K,))``, row-major order."""
    cells = world.frontier_cells()
    return cells, cells[:, 0] * world.scenario.height + cells[:, 1]


def nearest_frontier_targets(
    world, positions: np.ndarray, cells: np.ndarray, labels: np.ndarray | None = None
) -> list[np.ndarray | None]:
    """Per robot: centre of the Euclidean-nearest frontier cell of its own Voronoi cell, or of all
    frontier cells when its own has none; None when there is no frontier at all (docs/controllers.md S3).

    Ties go to the first cell in row-major order.
    """
    n = len(positions)
    if len(cells) == 0:
        return [None] * n
    if labels is None:
        labels = world.voronoi_labels_of(cells)
    centres = cells + 0.5
    out: list[np.ndarray | None] = []
    for i in range(n):
        own = labels == i
        pool = centres[own] if own.any() else centres
        d2 = ((pool - positions[i]) ** 2).sum(axis=1)
        out.append(pool[int(np.argmin(d2))])
    return out


class ActionEncoder:
    """Turns "go towards heading theta* at a fraction of full speed" into the env's action.

    - unicycle ``Box(1,)``: ``wrap(theta* - theta) / max_turn_rate`` clipped to [-1, 1] (the env
      turns first, then moves ``speed`` metres along the new heading);
    - unicycle with ``speed_control`` ``Box(2,)``: the same turn, then ``2 * fraction - 1``;
    - holonomic ``Box(3,)``: ``(fraction cos theta*, fraction sin theta*, turn)``, the sensor yaw
      following the direction of travel;
    - ``Discrete(k)``: the available turn rate closest to the wanted turn.

    ``stay`` holds a robot in place: speed -1 with ``speed_control``, zero velocity when holonomic;
    at constant speed on a unicycle the robot turns as far as it can (by pi with the thesis's
    instant turns), so it oscillates +-speed about its place.
    """

    def __init__(self, scenario, action_space: spaces.Space):
        self.scenario = s = scenario
        self.space = action_space
        self.max_turn = s.max_turn_rate
        self.discrete = isinstance(action_space, spaces.Discrete)
        self.holonomic = s.kinematics == "holonomic"
        self.speed_control = bool(s.speed_control) and not self.holonomic
        if self.discrete:
            self.turns = np.linspace(-1.0, 1.0, action_space.n) * s.max_turn_rate

    def _turn(self, target: float, heading: float) -> float:
        return min(1.0, max(-1.0, wrap_scalar(float(target) - float(heading)) / self.max_turn))

    def heading(self, target: float, heading: float, fraction: float = 1.0):
        """Action for: turn towards ``target`` [rad], then move ``fraction`` of full speed."""
        fraction = min(max(float(fraction), 0.0), 1.0)
        if self.discrete:
            return np.int64(np.argmin(np.abs(self.turns - wrap_scalar(target - heading))))
        turn = self._turn(target, heading)
        if self.holonomic:
            return np.array(
                [fraction * math.cos(target), fraction * math.sin(target), turn], np.float32
            )
        if self.speed_control:
            return np.array([turn, 2.0 * fraction - 1.0], np.float32)
        return np.array([turn], np.float32)

    def velocity(self, vx: float, vy: float, yaw: float, heading: float):
        """Holonomic action for a velocity [m/step] and a yaw change [rad]; on a unicycle the
        nearest equivalent: head along (vx, vy) at speed min(|v|, speed)."""
        s = self.scenario
        if self.holonomic:
            return np.array(
                [vx / s.speed, vy / s.speed, min(1.0, max(-1.0, yaw / self.max_turn))], np.float32
            )
        norm = math.hypot(vx, vy)
        target = math.atan2(vy, vx) if norm > 0.0 else heading
        return self.heading(target, heading, norm / s.speed)

    def stay(self, heading: float):
        """Action that keeps the robot where it is (as closely as the kinematics allow)."""
        if self.discrete:
            return np.int64(self.space.n - 1)
        if self.holonomic:
            return np.zeros(3, np.float32)
        if self.speed_control:
            return np.array([0.0, -1.0], np.float32)
        return np.array([1.0], np.float32)

    @property
    def can_stop(self) -> bool:
        """Whether ``stay`` really stands still (otherwise it oscillates)."""
        return self.holonomic or self.speed_control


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
        self.encoder = ActionEncoder(self.scenario, base.action_space(self.agents[0]))
        self.seed = seed

    def live_agents(self, observations: dict) -> list[str]:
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
