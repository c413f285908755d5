"""Batches of worlds of different scenarios -- team sizes, maps, sensing, communication -- as one
SB3 ``VecEnv``, so that one policy trains on all of them at once.

Each part is a ``BatchedVecEnv`` of one scenario (the engine steps K worlds of one scenario as
one batch); the mixture lays their slots end to end. Every part must give the same observation
and action spaces: the learner's view makes the actor's keys independent of the team and the map
size (a crop in metres, a whole-map image of fixed side, the robot's own state), and the
critic's key is laid out for the largest team of the mixture (``critic_robots``). ``seed(s)``
gives the worlds of the mixture the seeds ``s, s + 1, ...`` in order, part after part, so no two
worlds share one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from agents.envs.batched_vec_env import BatchedVecEnv
from mrcov_env.presets import resolve_scenario

__all__ = ["MixtureVecEnv", "make_mixture_vec_env"]


class MixtureVecEnv(VecEnv):
    """The slots of ``parts`` (``BatchedVecEnv``s with equal spaces) end to end."""

    def __init__(self, parts: Sequence[BatchedVecEnv]):
        parts = list(parts)
        if not parts:
            raise ValueError("MixtureVecEnv needs at least one part")
        first = parts[0]
        for i, part in enumerate(parts[1:], 1):
            for what in ("observation_space", "action_space"):
                if getattr(part, what) != getattr(first, what):
                    raise ValueError(
                        f"MixtureVecEnv part {i} ({part!r}): its {what} {getattr(part, what)} "
                        f"differs from part 0's {getattr(first, what)}; expected equal spaces "
                        "(the same observation cells and sizes, keys and critic_robots)"
                    )
        self.parts = parts
        self._ends = np.cumsum([p.num_envs for p in parts])
        self._starts = self._ends - [p.num_envs for p in parts]
        self._actions: np.ndarray | None = None
        super().__init__(int(self._ends[-1]), first.observation_space, first.action_space)

    def _split(self, indices: VecEnvIndices) -> list[tuple[int, list[int]]]:
        """(part, its own slot indices) for the mixture's slots ``indices``."""
        out: dict[int, list[int]] = {}
        for s in self._get_indices(indices):
            c = int(np.searchsorted(self._ends, s, side="right"))
            out.setdefault(c, []).append(int(s - self._starts[c]))
        return list(out.items())

    def _join(self, pieces: list) -> Any:
        if isinstance(pieces[0], dict):
            return {key: np.concatenate([p[key] for p in pieces]) for key in pieces[0]}
        return np.concatenate(pieces)

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> list[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        seeds, worlds = [], 0
        for part in self.parts:
            seeds += part.seed(seed + worlds)
            worlds += part.n_copies
        return seeds

    def reset(self):
        obs = self._join([part.reset() for part in self.parts])
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if len(actions) != self.num_envs:
            raise ValueError(
                f"MixtureVecEnv.step_async: {len(actions)} actions, expected one per slot "
                f"({self.num_envs})"
            )
        for part, a, b in zip(self.parts, self._starts, self._ends, strict=True):
            part.step_async(actions[a:b])

    def step_wait(self):
        obs, rewards, dones, infos = zip(*(part.step_wait() for part in self.parts), strict=True)
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        return (self._join(list(obs)), np.concatenate(rewards), np.concatenate(dones),
                [info for part in infos for info in part])  # fmt: skip

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [
            v for c, idx in self._split(indices) for v in self.parts[c].get_attr(attr_name, idx)
        ]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for c, idx in self._split(indices):
            self.parts[c].set_attr(attr_name, value, idx)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None,
                   **method_kwargs) -> list[Any]:  # fmt: skip
        return [v for c, idx in self._split(indices) for v in self.parts[c].env_method(
            method_name, *method_args, indices=idx, **method_kwargs)]  # fmt: skip

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [v for c, idx in self._split(indices)
                for v in self.parts[c].env_is_wrapped(wrapper_class, idx)]  # fmt: skip

    def get_images(self) -> list[None]:
        return [None] * self.num_envs

    def render(self, mode: str | None = None) -> None:
        return None

    def __repr__(self) -> str:
        inner = ", ".join(repr(p) for p in self.parts)
        return f"MixtureVecEnv({len(self.parts)} parts, {self.num_envs} slots: {inner})"


def make_mixture_vec_env(
    parts: Sequence[tuple[Any, int, dict | None]],
    seed: int | None = None,
    *,
    critic: bool = False,
    monitor: bool = True,
    max_episode_steps: int | None = None,
    parallel: bool = False,
) -> MixtureVecEnv:
    """``(scenario, worlds, overrides)`` per part, each a ``BatchedVecEnv``; with ``critic`` the
    critic's key is laid out for the largest team among them; ``parallel``: each part's worlds
    on numba's threads (``BatchedVecEnv``'s)."""
    scenarios = [resolve_scenario(s, o) for s, _, o in parts]  # checked before any world exists
    largest = max(s.n_robots for s in scenarios) if critic else None
    batches = [BatchedVecEnv(s, k, monitor=monitor, critic=critic, critic_robots=largest,
                             max_episode_steps=max_episode_steps, parallel=parallel)
               for s, (_, k, _) in zip(scenarios, parts, strict=True)]  # fmt: skip
    venv = MixtureVecEnv(batches)
    if seed is not None:
        venv.seed(seed)
    return venv
