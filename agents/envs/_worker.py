"""The part of the VecEnv adapter that steps env copies: shared by the in-process mode and by the
worker processes. It imports neither torch nor stable-baselines3, so a worker starts in the time it
takes to import numpy and ``mrcov_env``.

mrcov's own copies (:class:`EnvFactory`, no rendering) are a shard of the engine: one
``agents.envs.slots.WorldSlots`` of as many worlds as the worker has copies, stepped in one call.
:class:`EnvCopies` steps any other ``ParallelEnv`` (a wrapped one, another library's, or mrcov's
with a ``render_mode``) copy by copy, with the same slot conventions.
"""

from __future__ import annotations

import pickle
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

__all__ = [
    "EnvCopies",
    "EnvFactory",
    "env_copies",
    "obs_keys",
    "shared_views",
    "slot_actions",
    "worker",
]


def obs_keys(space) -> dict:
    """``{key: space}`` of a ``Dict`` space, ``{None: space}`` of any other (obs_mode "flat" or
    "image"), as SB3's ``obs_space_info`` keys them."""
    return dict(space.spaces) if isinstance(space, spaces.Dict) else {None: space}


def slot_actions(actions, action_space, num_envs: int, layout: str) -> np.ndarray:
    """SB3's batch of actions as ``(num_envs, *shape)``: a flat ``(num_envs,)`` batch of a
    ``(1,)`` space is reshaped; any other shape is refused naming ``layout`` (how the slots are
    made, e.g. "4 worlds x 5 robots")."""
    actions = np.asarray(actions)
    shape = getattr(action_space, "shape", None) or ()
    if shape == (1,) and actions.shape == (num_envs,):
        actions = actions.reshape(num_envs, 1)
    if actions.shape != (num_envs, *shape):
        raise ValueError(
            f"actions have shape {actions.shape}, expected {(num_envs, *shape)} "
            f"({layout}, action shape {shape})"
        )
    return actions


class EnvFactory:
    """A picklable ``() -> ParallelEnv``: ``mrcov_env.parallel_env(scenario, render_mode, **overrides)``."""

    def __init__(
        self,
        scenario: Any = "thesis-multi5",
        overrides: dict | None = None,
        render_mode=None,
        critic: bool = False,
    ):
        self.scenario = scenario
        self.overrides = dict(overrides or {})
        self.render_mode = render_mode
        self.critic = critic  # add the centralised critic's key (agents.envs.critic_obs)

    def __call__(self):
        import mrcov_env

        env = mrcov_env.parallel_env(self.scenario, render_mode=self.render_mode, **self.overrides)
        if self.critic and env.scenario.obs_mode != "dict":
            raise ValueError(
                f"critic=True needs obs_mode='dict' (the critic's key joins the Dict), got "
                f"obs_mode={env.scenario.obs_mode!r}"
            )
        if self.critic:
            from agents.envs.critic_obs import CriticObservation

            env = CriticObservation(env)
        return env

    def same_worlds(self, other: Any) -> bool:
        """Whether ``other`` makes the same env, with nothing to render: copies of it can be
        worlds of one batch."""
        return (
            isinstance(other, EnvFactory)
            and self.render_mode is None
            and other.render_mode is None
            and (self.scenario, self.overrides, self.critic)
            == (other.scenario, other.overrides, other.critic)
        )

    def __repr__(self) -> str:
        return (
            f"EnvFactory({self.scenario!r}, {self.overrides!r}, render_mode={self.render_mode!r}, "
            f"critic={self.critic!r})"
        )


class EnvCopies:
    """Some copies of a ParallelEnv stepped in lockstep, each robot one slot (copy-major order).

    Auto-resets a copy when its episode ends, with SB3's ``terminal_observation`` and
    ``TimeLimit.truncated`` conventions, and keeps the per-slot ``episode`` and per-copy
    ``episode_team`` statistics. ``max_episode_steps`` ends episodes sooner than the env's own
    ``max_steps`` (a truncation, so PPO bootstraps the value there) without changing what the
    robots observe (``time_left`` still counts down to the env's limit).
    """

    def __init__(
        self,
        env_fns: Sequence[Callable],
        monitor: bool = True,
        out: dict[str, np.ndarray] | None = None,
        max_episode_steps: int | None = None,
    ):
        self.envs = [fn() for fn in env_fns]
        self.max_episode_steps = max_episode_steps  # a time limit of the adapter's own
        self.out = out  # shared buffers {key: (slots, *shape)}: observations go there, not back
        self.monitor = monitor
        first = self.envs[0]
        self.agents = list(first.possible_agents)
        self.n = len(self.agents)
        self.observation_space = first.observation_space(self.agents[0])
        self.action_space = first.action_space(self.agents[0])
        for k, env in enumerate(self.envs):
            if list(env.possible_agents) != self.agents:
                raise ValueError(
                    f"env copy {k} has agents {env.possible_agents}, copy 0 has {self.agents}: "
                    "every copy must have the same robots"
                )
            for a in self.agents:
                if env.observation_space(a) != self.observation_space or (
                    env.action_space(a) != self.action_space
                ):
                    raise ValueError(
                        f"env copy {k}, {a}: spaces differ from copy 0's robot_0; parameter "
                        "sharing needs one observation and one action space for every slot"
                    )
        self.keys = obs_keys(self.observation_space)
        self.t_start = time.time()
        m = len(self.envs)
        self._returns = np.zeros((m, self.n))
        self._lengths = np.zeros(m, np.int64)
        self._to90: list[int | None] = [None] * m

    # ------------------------------------------------------------------ helpers
    def _stack(self, per_copy: list[dict]) -> dict[str, np.ndarray] | None:
        """The copies' observations as ``{key: (slots, *shape)}``: new arrays, or None once written
        into the shared buffers."""
        out = {}
        for key, space in self.keys.items():
            if self.out is not None:
                arr = self.out[key]
            else:
                arr = np.empty((len(per_copy) * self.n, *space.shape), space.dtype)
            for k, obs in enumerate(per_copy):
                for i, a in enumerate(self.agents):
                    arr[k * self.n + i] = obs[a] if key is None else obs[a][key]
            out[key] = arr
        return None if self.out is not None else out

    def _check_all(self, k: int, got, what: str) -> None:
        if set(got) != set(self.agents):
            raise RuntimeError(
                f"env copy {k}: {what} has agents {sorted(got)}, expected all of {self.agents}: "
                "the adapter needs every robot to act until the episode ends for all"
            )

    def _start_episode(self, k: int, infos: dict) -> None:
        self._returns[k] = 0.0
        self._lengths[k] = 0
        cov = infos.get(self.agents[0], {}).get("coverage")
        self._to90[k] = 0 if cov is not None and cov >= 0.9 else None

    # ------------------------------------------------------------------ commands
    def reset(self, seeds: Sequence[int | None], options: Sequence[dict | None]):
        obs_all, infos_all = [], []
        for k, env in enumerate(self.envs):
            obs, infos = env.reset(seed=seeds[k], options=options[k] or None)
            self._check_all(k, obs, "reset()'s observation")
            self._start_episode(k, infos)
            obs_all.append(obs)
            infos_all.extend(dict(infos.get(a, {})) for a in self.agents)
        return self._stack(obs_all), infos_all

    def step(self, actions: np.ndarray):
        n = self.n
        rewards = np.zeros(len(self.envs) * n, np.float32)
        dones = np.zeros(len(self.envs) * n, bool)
        obs_all, infos_all, reset_infos = [], [], {}
        for k, env in enumerate(self.envs):
            act = {a: actions[k * n + i] for i, a in enumerate(self.agents)}
            obs, rew, term, trunc, infos = env.step(act)
            self._check_all(k, obs, "step()'s observation")
            terminated = any(term.values())
            truncated = any(trunc.values())
            limit = self.max_episode_steps
            if limit is not None and self._lengths[k] + 1 >= limit and not terminated:
                truncated = True  # bootstrapped like the env's own time limit
            r = np.array([rew[a] for a in self.agents], np.float64)
            rewards[k * n : (k + 1) * n] = r
            self._returns[k] += r
            self._lengths[k] += 1
            slot_infos = [dict(infos.get(a, {})) for a in self.agents]
            cov = slot_infos[0].get("coverage")
            if self._to90[k] is None and cov is not None and cov >= 0.9:
                self._to90[k] = int(self._lengths[k])
            if terminated or truncated:
                dones[k * n : (k + 1) * n] = True
                length = int(self._lengths[k])
                for i, (a, info) in enumerate(zip(self.agents, slot_infos, strict=True)):
                    info["terminal_observation"] = obs[a]
                    info["TimeLimit.truncated"] = bool(truncated and not terminated)
                    if self.monitor:
                        info["episode"] = {
                            "r": round(float(self._returns[k, i]), 6),
                            "l": length,
                            "t": round(time.time() - self.t_start, 6),
                        }
                slot_infos[0]["episode_team"] = {
                    "coverage": cov,
                    "mines_found": slot_infos[0].get("mines_found"),
                    "steps": length,
                    "steps_to_90": self._to90[k],
                }
                obs, new_infos = env.reset()
                self._check_all(k, obs, "reset()'s observation")
                self._start_episode(k, new_infos)
                for i, a in enumerate(self.agents):
                    reset_infos[k * n + i] = dict(new_infos.get(a, {}))
            obs_all.append(obs)
            infos_all.extend(slot_infos)
        return self._stack(obs_all), rewards, dones, infos_all, reset_infos

    def get_attr(self, name: str, copies: Sequence[int]) -> list:
        return [getattr(self.envs[k], name) for k in copies]

    def set_attr(self, name: str, value: Any, copies: Sequence[int]) -> None:
        for k in copies:
            setattr(self.envs[k], name, value)

    def env_method(self, name: str, args, kwargs, copies: Sequence[int]) -> list:
        return [getattr(self.envs[k], name)(*args, **kwargs) for k in copies]

    def is_wrapped(self, wrapper_class: type, copies: Sequence[int]) -> list[bool]:
        out = []
        for k in copies:
            env, found = self.envs[k], False
            while env is not None and not found:
                found = isinstance(env, wrapper_class)
                env = getattr(env, "env", None)
            out.append(found)
        return out

    def render(self, copies: Sequence[int]) -> list:
        return [self.envs[k].render() for k in copies]

    def info(self) -> dict:
        return {
            "agents": self.agents,
            "observation_space": self.observation_space,
            "action_space": self.action_space,
        }

    def close(self) -> None:
        for env in self.envs:
            env.close()


def env_copies(
    env_fns: Sequence[Callable],
    monitor: bool = True,
    out: dict[str, np.ndarray] | None = None,
    max_episode_steps: int | None = None,
):
    """What steps ``env_fns``' copies: a batch of the engine (``WorldSlots``) when they are all
    mrcov's :class:`EnvFactory` of one scenario without rendering, else :class:`EnvCopies`."""
    first = env_fns[0]
    if isinstance(first, EnvFactory) and all(first.same_worlds(f) for f in env_fns):
        from agents.envs.slots import WorldSlots

        return WorldSlots(first.scenario, len(env_fns), first.overrides, monitor=monitor,
                          critic=first.critic, max_episode_steps=max_episode_steps,
                          out=out)  # fmt: skip
    return EnvCopies(env_fns, monitor=monitor, out=out, max_episode_steps=max_episode_steps)


def shared_views(buffers: dict[str, tuple[Any, tuple, str]]) -> dict[str, np.ndarray]:
    """numpy views of ``{key: (RawArray, shape, dtype)}``."""
    return {
        key: np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape)
        for key, (raw, shape, dtype) in buffers.items()
    }


def worker(
    remote, parent_remote, payload: bytes, monitor: bool, buffers: dict, max_episode_steps
) -> None:
    """A worker process's loop: build the copies, then answer ``(command, args)`` messages with
    ``("ok", result)`` or ``("error", traceback)``. Observations are written into ``buffers``
    (shared with the main process) before the answer is sent."""
    parent_remote.close()
    try:
        copies = env_copies(
            pickle.loads(payload),
            monitor=monitor,
            out=shared_views(buffers),
            max_episode_steps=max_episode_steps,
        )
        remote.send(("ok", copies.info()))
    except Exception:
        remote.send(("error", traceback.format_exc()))
        remote.close()
        return
    try:
        while True:
            try:
                cmd, args = remote.recv()
            except EOFError:
                break
            if cmd == "close":
                copies.close()
                remote.send(("ok", None))
                break
            try:
                remote.send(("ok", getattr(copies, cmd)(*args)))
            except Exception:
                remote.send(("error", traceback.format_exc()))
    except KeyboardInterrupt:
        pass
    finally:
        remote.close()
