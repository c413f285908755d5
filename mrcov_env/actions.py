"""The env's actions, in one place: their space, how the env decodes them into physical controls,
how a scripted controller encodes a wanted heading or velocity into one, and the learned policy's
direction-vector head.

Actions per scenario (every component in [-1, 1]; finite values outside are clipped):

- unicycle ``Box(1,)``: turn ``a * max_turn_rate`` [rad], then move ``speed`` metres;
- unicycle with ``speed_control`` ``Box(2,)``: the same turn, then ``(a[1] + 1) / 2 * speed``;
- holonomic ``Box(3,)``: velocity ``a[:2] * speed`` (scaled back to ``speed`` when longer) and yaw
  ``a[2] * max_turn_rate``;
- ``Discrete(k)`` (``discrete_turns=k``): turn ``TURNS[a]`` with ``TURNS = linspace(-1, 1, k) *
  max_turn_rate``, then move ``speed`` metres;
- diffdrive (``kinematics="diffdrive"``): the unicycle's actions, as a heading rate and speed that
  ``mrcov_env.core.dynamics``'s wheel-torque controller tracks over the step; with
  ``action_mode="torque"`` ``Box(2,)``: wheel torques ``(tau_R, tau_L) = a * max_torque`` [N m].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from numbers import Integral, Real
from typing import Any

import numpy as np
from gymnasium import spaces
from numba import njit

from mrcov_env.core.geometry import wrap_angle, wrap_angles
from mrcov_env.scenario import Scenario


class ActionCodec:
    """A scenario's action space, decoding (env action -> controls) and encoding (wanted motion ->
    env action). ``stay`` holds a robot in place: speed -1 with ``speed_control``, zero velocity
    when holonomic; at constant speed on a unicycle the robot turns as far as it can (by pi with
    the thesis's instant turns), so it oscillates +-speed about its place (``can_stop`` is False).
    """

    def __init__(self, scenario: Scenario):
        self.scenario = s = scenario
        self.max_turn = s.max_turn_rate
        self.holonomic = s.kinematics == "holonomic"
        self.speed_control = bool(s.speed_control) and not self.holonomic
        self.discrete = bool(s.discrete_turns)
        self.torque = s.action_mode == "torque"
        self.turns = (
            np.linspace(-1.0, 1.0, s.discrete_turns) * self.max_turn if self.discrete else None
        )
        if self.discrete:
            self.space: spaces.Space = spaces.Discrete(s.discrete_turns)
        else:
            dim = 3 if self.holonomic else 2 if self.speed_control or self.torque else 1
            self.space = spaces.Box(-1.0, 1.0, (dim,), np.float32)

    @property
    def can_stop(self) -> bool:
        """Whether ``stay`` really stands still (otherwise it oscillates)."""
        return self.holonomic or self.speed_control

    # ------------------------------------------------------------------ decode
    def decode(self, actions: Mapping[str, Any], index: Mapping[str, int]) -> np.ndarray:
        """Physical controls for ``World.step``: (N, 2) turn [rad], speed [m], or holonomic (N, 3)
        vx, vy [m], yaw [rad], or (N, 2) wheel torques [N m]. ``actions`` maps agent names to
        actions, ``index`` every agent (in robot order) to its robot; robots without an action
        drive straight on (zero torque). Raises with the agent and value on the first invalid
        action, before anything is returned."""
        fast = self._decode_fast(actions, index)
        if fast is not None:
            return fast
        s = self.scenario
        if self.holonomic:
            controls = np.zeros((s.n_robots, 3))
        else:
            controls = np.zeros((s.n_robots, 2))
            controls[:, 1] = 0.0 if self.torque else s.speed
        for agent, action in actions.items():
            i = index[agent]
            if self.discrete:
                controls[i, 0] = self.turns[self._discrete(agent, action)]
                continue
            a = self._continuous(agent, action)
            if self.torque:
                controls[i] = a * s.max_torque
            elif self.holonomic:
                v = a[:2] * s.speed
                norm = float(np.hypot(v[0], v[1]))
                if norm > s.speed:  # the speed is the largest step in any direction
                    v *= s.speed / norm
                controls[i] = (v[0], v[1], a[2] * s.max_turn_rate)
            else:
                controls[i, 0] = a[0] * s.max_turn_rate
                if s.speed_control:
                    controls[i, 1] = (a[1] + 1.0) / 2.0 * s.speed
        return controls

    def _decode_fast(self, actions: Mapping[str, Any], index: Mapping[str, int]):
        """The common case, as the batch's kernel does it: every robot of the unicycle acting
        with a finite float array of the action's shape. None means: take the checked per-robot
        path (which also names a NaN or infinite value)."""
        s = self.scenario
        if self.discrete or self.holonomic or self.torque or len(actions) != s.n_robots:
            return None
        shape = self.space.shape
        acts = [actions[a] for a in index]
        if not all(type(a) is np.ndarray and a.shape == shape and a.dtype.kind == "f" for a in acts):
            return None
        a = np.stack(acts).astype(np.float64)[None]  # one world of a batch
        controls = np.empty((1, s.n_robots, 2))
        if _unicycle_controls(a, s.max_turn_rate, s.speed, self.speed_control, controls) >= 0:
            return None
        return controls[0]

    def decode_batch(self, actions: Any) -> np.ndarray:
        """Controls (K, N, C) for ``WorldBatch.step`` from a batch of actions, (K, N, *A) or
        (K * N, *A) with K worlds of N robots (``Discrete``: integers (K, N) or (K * N,)); the same
        controls ``decode`` gives each world. Raises naming the first bad world and robot."""
        s = self.scenario
        n = s.n_robots
        shape = () if self.discrete else self.space.shape
        arr = as_action_array(actions, "actions", f"an array of shape (K * {n}, *{shape})")
        if arr.dtype.kind not in ("iu" if self.discrete else "fiu") or arr.dtype == np.bool_:
            kind = "integers" if self.discrete else "numeric"
            raise TypeError(f"actions must be {kind}, got dtype {arr.dtype}")
        if arr.ndim == len(shape) + 1 and arr.shape[1:] == shape and len(arr) % n == 0:
            arr = arr.reshape(len(arr) // n, n, *shape)
        if arr.ndim != len(shape) + 2 or arr.shape[1:] != (n, *shape) or len(arr) == 0:
            raise ValueError(
                f"actions have shape {arr.shape}, expected (K, {n}, *{shape}) or (K * {n}, *{shape})"
                f" for K worlds of {n} robots with action shape {shape}"
            )
        if self.discrete:
            bad = (arr < 0) | (arr >= s.discrete_turns)
            if bad.any():
                k, i = np.argwhere(bad)[0]
                raise ValueError(
                    f"action for world {k}, robot_{i} is {arr[k, i]}, expected an integer in "
                    f"[0, {s.discrete_turns - 1}]"
                )
            controls = np.zeros((*arr.shape, 2))
            controls[..., 0] = self.turns[arr]
            controls[..., 1] = s.speed
            return controls
        a = np.ascontiguousarray(arr, dtype=np.float64)  # C float64: one compilation below
        if not (self.torque or self.holonomic):  # the unicycle: one kernel call, not ten numpy's
            controls = np.empty((*a.shape[:2], 2))
            bad = _unicycle_controls(a, s.max_turn_rate, s.speed, self.speed_control, controls)
            if bad >= 0:
                _refuse_non_finite(a, bad // n, bad % n)
            return controls
        finite = np.isfinite(a).all(axis=-1)
        if not finite.all():
            _refuse_non_finite(a, *np.argwhere(~finite)[0])
        a = np.clip(a, -1.0, 1.0)  # a new array: ``a`` may be the caller's
        if self.torque:
            return a * s.max_torque
        v = a[..., :2] * s.speed  # holonomic
        norm = np.hypot(v[..., 0], v[..., 1])
        fast = norm > s.speed  # the speed is the largest step in any direction
        v[fast] *= (s.speed / norm[fast])[:, None]
        return np.concatenate([v, a[..., 2:] * s.max_turn_rate], axis=-1)

    def _continuous(self, agent, action) -> np.ndarray:
        shape = self.space.shape
        if isinstance(action, (bool, np.bool_)) or not (
            isinstance(action, (np.ndarray, list, tuple, Real)) or hasattr(action, "__array__")
        ):
            raise TypeError(
                f"action for {agent} must be a float array of shape {shape}, got "
                f"{type(action).__name__}"
            )
        a = as_action_array(action, f"action for {agent}", f"a float array of shape {shape}")
        if a.dtype.kind not in "fiu":
            raise TypeError(
                f"action for {agent} must be numeric with shape {shape}, got dtype {a.dtype}"
            )
        if a.shape != shape:
            raise ValueError(f"action for {agent} has shape {a.shape}, expected {shape}")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(
                f"action for {agent} is {a.tolist()}: NaN and infinite values are not "
                f"allowed (finite values outside [-1, 1] are clipped)"
            )
        return np.clip(a, -1.0, 1.0)

    def _discrete(self, agent, action) -> int:
        k = self.scenario.discrete_turns
        a = action
        if not isinstance(action, Integral) and hasattr(action, "__array__"):
            arr = as_action_array(action, f"action for {agent}", f"an integer in [0, {k - 1}]")
            a = arr.item() if arr.shape == () else action
        if isinstance(a, (bool, np.bool_)) or not isinstance(a, Integral):
            raise TypeError(
                f"action for {agent} must be an integer in [0, {k - 1}], got {action!r}"
            )
        if not 0 <= a < k:
            raise ValueError(f"action for {agent} is {a}, expected an integer in [0, {k - 1}]")
        return int(a)

    # ------------------------------------------------------------------ encode
    def _check_encodable(self, what: str) -> None:
        if self.torque:
            raise ValueError(
                f"ActionCodec.{what}: action_mode='torque' takes wheel torques, not a heading; "
                "scripted controllers need action_mode='heading' (the default), whose "
                "low-level controller tracks their heading rate and speed on the diffdrive"
            )

    def encode_heading(self, target: float, heading: float, fraction: float = 1.0):
        """Action for: turn towards ``target`` [rad], then move ``fraction`` of full speed.

        The turn is ``wrap(target - heading) / max_turn_rate`` clipped to [-1, 1] (discrete: the
        nearest available turn); holonomic: ``(fraction cos target, fraction sin target, turn)``,
        the sensor yaw following the direction of travel.
        """
        self._check_encodable("encode_heading")
        fraction = min(max(float(fraction), 0.0), 1.0)
        if self.discrete:
            return np.int64(np.argmin(np.abs(self.turns - wrap_angle(target - heading))))
        turn = min(1.0, max(-1.0, wrap_angle(float(target) - float(heading)) / self.max_turn))
        if self.holonomic:
            return np.array(
                [fraction * math.cos(target), fraction * math.sin(target), turn], np.float32
            )
        if self.speed_control:
            return np.array([turn, 2.0 * fraction - 1.0], np.float32)
        return np.array([turn], np.float32)

    def encode_velocity(self, vx: float, vy: float, yaw: float, heading: float):
        """Holonomic action for a velocity [m/step] and a yaw change [rad]; on a unicycle the
        nearest equivalent: head along (vx, vy) at speed min(|v|, speed)."""
        self._check_encodable("encode_velocity")
        s = self.scenario
        if self.holonomic:
            return np.array(
                [vx / s.speed, vy / s.speed, min(1.0, max(-1.0, yaw / self.max_turn))], np.float32
            )
        norm = math.hypot(vx, vy)
        target = math.atan2(vy, vx) if norm > 0.0 else heading
        return self.encode_heading(target, heading, norm / s.speed)

    def encode_stay(self, heading: float):
        """Action that keeps the robot where it is (as closely as the kinematics allow)."""
        self._check_encodable("encode_stay")
        if self.discrete:
            return np.int64(self.space.n - 1)
        if self.holonomic:
            return np.zeros(3, np.float32)
        if self.speed_control:
            return np.array([0.0, -1.0], np.float32)
        return np.array([1.0], np.float32)


def _refuse_non_finite(a: np.ndarray, k: int, i: int):
    raise ValueError(
        f"action for world {k}, robot_{i} is {a[k, i].tolist()}: NaN and infinite values are not "
        "allowed (finite values outside [-1, 1] are clipped)"
    )


@njit(cache=True, nogil=True)
def _unicycle_controls(a, max_turn_rate, speed, speed_control, out):
    """A batch's unicycle controls (K, N, 2) into ``out`` from its actions ``a`` (K, N, A) float64,
    the numpy path's arithmetic op for op: each value clipped to [-1, 1], the turn times
    ``max_turn_rate``, the speed ``speed`` or, with ``speed_control``, ``(a + 1) / 2 * speed``.
    Returns ``k * N + i`` of the first robot with a NaN or infinite value (then ``out`` is
    unwritten), else -1."""
    n = a.shape[1]
    for k in range(a.shape[0]):
        for i in range(n):
            for c in range(a.shape[2]):
                if not np.isfinite(a[k, i, c]):
                    return k * n + i
    for k in range(a.shape[0]):
        for i in range(n):
            out[k, i, 0] = min(max(a[k, i, 0], -1.0), 1.0) * max_turn_rate
            if speed_control:
                out[k, i, 1] = (min(max(a[k, i, 1], -1.0), 1.0) + 1.0) / 2.0 * speed
            else:
                out[k, i, 1] = speed
    return -1


def as_action_array(action: Any, what: str, expected: str) -> np.ndarray:
    """``np.asarray(action)`` for any array-like (a CPU torch tensor too), with errors that name
    ``what``; a masked array is refused: its mask would be silently ignored."""
    if isinstance(action, np.ma.MaskedArray):
        raise TypeError(f"{what} is a masked array: expected {expected} (masks are not applied)")
    try:
        return np.asarray(action)
    except (ValueError, TypeError, RuntimeError) as exc:  # ragged lists, GPU tensors
        raise ValueError(f"{what} is {_short(action)}: expected {expected} ({exc})") from None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


# ---------------------------------------------------------------------------- direction vectors
# A learned policy may act with a target direction (cos, sin) instead of the unicycle's heading
# change, converted with the heading in its own observation (``state[:, 2:4]`` = cos, sin), so
# the env keeps its action space. They take the turn rate alone: the SB3 wrappers and DAgger's
# labels that call them carry no scenario. The arithmetic stays in the arrays' dtype (float32).
def vector_to_turn(vectors: np.ndarray, state: np.ndarray, max_turn_rate: float) -> np.ndarray:
    """(K, 2) target directions -> (K, 1) env actions (heading change / max_turn_rate, clipped).

    A target exactly behind turns clockwise (``wrap_angles(..., negative_pi=True)``)."""
    target = np.arctan2(vectors[:, 1], vectors[:, 0])
    heading = np.arctan2(state[:, 3], state[:, 2])
    turn = wrap_angles(target - heading, negative_pi=True)
    return np.clip(turn / max_turn_rate, -1.0, 1.0).astype(np.float32)[:, None]


def turn_to_vector(turns: np.ndarray, state: np.ndarray, max_turn_rate: float) -> np.ndarray:
    """(K, 1) env actions -> (K, 2) unit target directions (for behaviour cloning)."""
    target = np.arctan2(state[:, 3], state[:, 2]) + turns[:, 0] * max_turn_rate
    return np.stack([np.cos(target), np.sin(target)], axis=1).astype(np.float32)
