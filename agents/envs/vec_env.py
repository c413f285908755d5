"""Multi-agent ``ParallelEnv`` -> stable-baselines3 ``VecEnv``, with parameter sharing.

Every robot of every env copy is one slot of the ``VecEnv``: ``num_envs = n_envs * n_robots``, slot
``k * n_robots + i`` is ``robot_i`` of copy ``k``. One policy acts for all of them (parameter sharing).
``observation_space`` / ``action_space`` are one robot's; ``reset()`` and ``step()`` return the SB3
``Dict`` layout ``{key: array (num_envs, *shape)}``, or one array ``(num_envs, *shape)`` with
``obs_mode="flat"`` / ``"image"`` (for SB3's ``MlpPolicy`` / ``CnnPolicy``; ``critic=True`` and
mrcov's own policy need ``"dict"``).

Why not SuperSuit (``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``)? Checked with
supersuit 3.11 and SB3 2.9: its SB3 wrapper merges truncation into
termination and never sets ``TimeLimit.truncated``, so PPO stops bootstrapping the value at time
limits and treats a time-out as a real end of the task. Most episodes of this env that do not cover
the whole map end that way, so the value targets near the limit would be wrong for every one of
them. And ``PPO(seed=...)`` crashes on its vector envs because they have no ``seed()``. Writing this
adapter takes about as much code as working around both, and it has neither problem:

* episode end (all robots end together): the copy auto-resets; for each of its slots
  ``dones[i] = terminated or truncated``, ``infos[i]["terminal_observation"]`` is the slot's last
  observation and ``infos[i]["TimeLimit.truncated"] = truncated and not terminated``; the observation
  returned is the first one of the next episode, as SB3's own VecEnvs do;
* ``seed(seed)``: env copy ``k`` is reset with ``seed + k`` at the next ``reset()`` (SB3 calls it from
  ``PPO(seed=...)``), later episodes continue each copy's own generator, so runs repeat exactly --
  in-process or in workers, whatever the number of workers;
* infos: each slot's info is the env's (``coverage``, ``mines_found``, ``distance``, ``collisions``);
  at episode end the slot also gets ``episode = {r, l, t}`` like SB3's ``Monitor`` (so
  ``rollout/ep_rew_mean`` is logged without a wrapper; ``monitor=False`` leaves it out, e.g. for
  ``VecMonitor`` on top, which also works with it in) and the copy's first slot (robot_0) gets
  ``episode_team = {coverage, mines_found, steps, steps_to_90}`` -- once per team episode, so a
  callback (``agents.learning.callbacks.TeamMetricsCallback``) counts each episode once.

Modes: ``n_workers=0`` steps every copy in this process; ``n_workers=w`` spreads the copies over ``w``
worker processes (``multiprocessing``, ``forkserver`` by default) that step in parallel between
``step_async`` and ``step_wait``. Copies made by mrcov's own :class:`EnvFactory` (no rendering)
are a shard of the engine in each worker, stepped as one batch (``agents.envs.slots.WorldSlots``, the
slot conventions ``BatchedVecEnv`` uses too); any other ``ParallelEnv`` factory is stepped copy
by copy (``agents.envs._worker.EnvCopies``). Workers write observations into shared memory (``RawArray``)
rather than pickling them through the pipe; only rewards, flags, infos and terminal observations
travel by pipe. ``env_fns[0]`` is called once in this process as well, to size those buffers.
The env factories are sent with cloudpickle, so lambdas work. As with any start method other than
fork, a script that starts workers needs an ``if __name__ == "__main__":`` guard. An exception in a
worker comes back as a ``RuntimeError`` that includes the worker's traceback, and so does a worker
that died (killed, out of memory). ``get_attr`` / ``set_attr`` / ``env_method`` / ``env_is_wrapped`` take slot indices and act
once per env copy (the result is repeated for each of the copy's slots).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import cloudpickle
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from agents.envs._worker import (
    EnvCopies,
    EnvFactory,
    env_copies,
    obs_keys,
    shared_views,
    slot_actions,
    worker,
)

__all__ = ["EnvFactory", "MultiAgentVecEnv", "make_vec_env"]


class MultiAgentVecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``len(env_fns)`` copies of a PettingZoo ``ParallelEnv``, one slot per robot.

    :param env_fns: one ``() -> ParallelEnv`` per copy (all with the same robots and spaces).
    :param n_workers: 0: every copy in this process; ``w >= 1``: the copies split into ``w``
        contiguous groups, one worker process each (at most one worker per copy).
    :param start_method: multiprocessing start method for the workers (default ``"forkserver"``
        where available, else ``"spawn"``).
    :param monitor: add SB3 ``Monitor``-style ``episode`` infos at episode ends.
    :param max_episode_steps: truncate episodes after this many steps (``TimeLimit.truncated``),
        sooner than the env's own ``max_steps``; None: the env's limit only.
    """

    def __init__(
        self,
        env_fns: Sequence[Callable],
        *,
        n_workers: int = 0,
        start_method: str | None = None,
        monitor: bool = True,
        max_episode_steps: int | None = None,
    ):
        env_fns = list(env_fns)
        if max_episode_steps is not None and (
            not isinstance(max_episode_steps, int) or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps = {max_episode_steps!r}: expected an integer >= 1 or None"
            )
        if not env_fns:
            raise ValueError("env_fns is empty: give at least one env factory")
        if not isinstance(n_workers, int) or n_workers < 0:
            raise ValueError(f"n_workers = {n_workers!r}: expected an integer >= 0")
        self.n_copies = len(env_fns)
        self.closed = False
        self.waiting = False
        self._local: EnvCopies | None = None
        self._remotes: list = []
        self._procs: list = []
        self._shared: list[dict[str, np.ndarray]] = []  # per worker: its observation buffers
        if n_workers == 0:
            self._local = env_copies(env_fns, monitor=monitor, max_episode_steps=max_episode_steps)
            info = self._local.info()
            self._groups = [list(range(self.n_copies))]
        else:
            n_workers = min(n_workers, self.n_copies)
            self._groups = [g.tolist() for g in np.array_split(np.arange(self.n_copies), n_workers)]
            if start_method is None:
                methods = mp.get_all_start_methods()
                start_method = "forkserver" if "forkserver" in methods else "spawn"
            ctx = mp.get_context(start_method)
            probe = env_fns[0]()  # the spaces size the shared observation buffers
            info = EnvCopies([lambda: probe], monitor=False).info()
            probe.close()
            n_robots = len(info["agents"])
            payloads = [cloudpickle.dumps([env_fns[k] for k in g]) for g in self._groups]
            for group, payload in zip(self._groups, payloads, strict=True):
                buffers = {}
                for key, space in obs_keys(info["observation_space"]).items():
                    shape = (len(group) * n_robots, *space.shape)
                    nbytes = int(np.prod(shape)) * np.dtype(space.dtype).itemsize
                    buffers[key] = (ctx.RawArray("B", nbytes), shape, np.dtype(space.dtype).str)
                remote, work_remote = ctx.Pipe()
                proc = ctx.Process(
                    target=worker,
                    args=(work_remote, remote, payload, monitor, buffers, max_episode_steps),
                    daemon=True,
                )
                proc.start()
                work_remote.close()
                self._remotes.append(remote)
                self._procs.append(proc)
                self._shared.append(shared_views(buffers))
            try:
                infos = self._recv_all(range(len(self._remotes)))
            except Exception:
                self.close()
                raise
            for w, other in enumerate(infos):
                if other != info:
                    self.close()
                    raise ValueError(
                        f"worker {w}'s env copies differ from env_fns[0]'s: {other} != {info}"
                    )
        self._where = [(w, j) for w, g in enumerate(self._groups) for j in range(len(g))]
        self.possible_agents: list[str] = list(info["agents"])
        self.n_robots = len(self.possible_agents)
        self._copy_seeds: list[int | None] = [None] * self.n_copies
        self._actions: np.ndarray | None = None
        super().__init__(
            self.n_copies * self.n_robots, info["observation_space"], info["action_space"]
        )

    # ------------------------------------------------------------------ plumbing
    def _recv_all(self, workers: Iterable[int]) -> list:
        """Every worker's answer (all are read, so no pipe is left out of step), then the first
        error, if any, as a ``RuntimeError`` with the worker's traceback."""
        answers = []
        for w in workers:
            try:
                answers.append((w, *self._remotes[w].recv()))
            except (EOFError, ConnectionError) as err:
                answers.append((w, "error", f"the worker process died ({err!r})"))
        for w, status, result in answers:
            if status == "error":
                raise RuntimeError(f"MultiAgentVecEnv worker {w} failed:\n{result}")
        return [result for _, _, result in answers]

    def _send(self, w: int, message: tuple) -> None:
        """Send a command to worker ``w``; a dead worker's broken pipe is left to :meth:`_recv_all`,
        which reports it (a killed worker is a ``RuntimeError``, not a bare ``BrokenPipeError``)."""
        try:
            self._remotes[w].send(message)
        except ConnectionError:
            pass

    def _check_ready(self, cmd: str) -> None:
        if self.closed:
            raise RuntimeError(f"MultiAgentVecEnv.{cmd}: the VecEnv is closed")
        if self.waiting and self._local is None:
            raise RuntimeError(f"MultiAgentVecEnv.{cmd}: a step is pending, call step_wait() first")

    def _call(self, cmd: str, per_group_args: list[tuple]) -> list:
        """Run ``cmd`` on every group (in parallel with workers); one result per group."""
        self._check_ready(cmd)
        if self._local is not None:
            return [getattr(self._local, cmd)(*per_group_args[0])]
        for w, args in enumerate(per_group_args):
            self._send(w, (cmd, args))
        return self._recv_all(range(len(self._remotes)))

    def _on_copies(self, cmd: str, copies: list[int], *args) -> dict[int, Any]:
        """Run ``cmd(*args, local_copy_indices)`` on the groups holding ``copies``."""
        wanted: dict[int, list[int]] = {}
        for k in copies:
            w, j = self._where[k]
            wanted.setdefault(w, []).append(j)
        out: dict[int, Any] = {}
        self._check_ready(cmd)
        if self._local is not None:
            res = getattr(self._local, cmd)(*args, wanted.get(0, []))
            return dict(zip(copies, res, strict=True)) if res is not None else {}
        for w, js in wanted.items():
            self._send(w, (cmd, (*args, js)))
        for (w, js), res in zip(wanted.items(), self._recv_all(wanted), strict=True):
            if res is not None:
                for j, r in zip(js, res, strict=True):
                    out[self._groups[w][j]] = r
        return out

    def _slots_to_copies(self, indices: VecEnvIndices) -> tuple[list[int], list[int]]:
        slots = list(self._get_indices(indices))
        copies = [s // self.n_robots for s in slots]
        return slots, list(dict.fromkeys(copies))

    def _concat(self, parts: list[dict | None]) -> dict[str, np.ndarray] | np.ndarray:
        """One observation from the groups' parts (None: read the worker's shared buffers,
        copied, since the worker overwrites them at the next step): a dict, or the array of a
        non-Dict space (stored under the key None)."""
        parts = [{None: p} if isinstance(p, np.ndarray) else p for p in parts]  # a shard's array
        if self._local is None:
            parts = [self._shared[w] if p is None else p for w, p in enumerate(parts)]
            if len(parts) == 1:
                parts = [{key: arr.copy() for key, arr in parts[0].items()}]
            else:
                parts = [{key: np.concatenate([p[key] for p in parts]) for key in parts[0]}]
        return parts[0][None] if None in parts[0] else parts[0]

    def _group_slices(self, arrays: Iterable) -> list:
        n, out, start = self.n_robots, [], 0
        arrays = list(arrays)
        for g in self._groups:
            stop = start + len(g) * n
            out.append([a[start:stop] if a is not None else None for a in arrays])
            start = stop
        return out

    # ------------------------------------------------------------------ VecEnv API
    def seed(self, seed: int | None = None) -> list[int | None]:
        """Env copy ``k`` is reset with ``seed + k`` at the next ``reset()``; returns each slot's seed."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._copy_seeds = [int(seed) + k for k in range(self.n_copies)]
        return [self._copy_seeds[s // self.n_robots] for s in range(self.num_envs)]

    def reset(self) -> dict[str, np.ndarray]:
        if self.waiting:  # a pending step is abandoned, as the VecEnv API allows
            self.step_wait()
        seeds = self._copy_seeds
        options = [self._options[k * self.n_robots] for k in range(self.n_copies)]
        args = [([seeds[k] for k in g], [options[k] for k in g]) for g in self._groups]
        results = self._call("reset", args)
        self._copy_seeds = [None] * self.n_copies
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [info for _, infos in results for info in infos]
        return self._concat([obs for obs, _ in results])

    def step_async(self, actions: np.ndarray) -> None:
        self._check_ready("step_async")
        layout = f"{self.n_copies} env copies x {self.n_robots} robots"
        actions = slot_actions(actions, self.action_space, self.num_envs, layout)
        if self._local is not None:
            self._actions = actions
        else:
            for w, (part,) in enumerate(self._group_slices([actions])):
                self._send(w, ("step", (part,)))
        self.waiting = True

    def step_wait(self):
        if not self.waiting:
            raise RuntimeError("MultiAgentVecEnv.step_wait called without step_async")
        self.waiting = False
        if self._local is not None:
            actions, self._actions = self._actions, None
            results = [self._local.step(actions)]
        else:
            results = self._recv_all(range(len(self._remotes)))
        obs = self._concat([r[0] for r in results])
        rewards = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        offset = 0
        for g, r in zip(self._groups, results, strict=True):
            for slot, info in r[4].items():
                self.reset_infos[offset + slot] = info
            offset += len(g) * self.n_robots
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Close every env copy and stop the workers; calling it again does nothing."""
        if self.closed:
            return
        if self._local is not None:
            self._local.close()
        else:
            if self.waiting:
                for w in range(len(self._remotes)):
                    try:
                        self._remotes[w].recv()
                    except (EOFError, OSError):
                        pass
            for remote in self._remotes:
                try:
                    remote.send(("close", None))
                except (BrokenPipeError, OSError):
                    pass
            for remote in self._remotes:
                try:
                    if remote.poll(5):
                        remote.recv()
                except (EOFError, OSError):
                    pass
                remote.close()
            for proc in self._procs:
                proc.join(5)
                if proc.is_alive():
                    proc.terminate()
                    proc.join(1)
        self.waiting = False
        self.closed = True

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        slots, copies = self._slots_to_copies(indices)
        got = self._on_copies("get_attr", copies, attr_name)
        return [got[s // self.n_robots] for s in slots]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        _, copies = self._slots_to_copies(indices)
        self._on_copies("set_attr", copies, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        slots, copies = self._slots_to_copies(indices)
        got = self._on_copies("env_method", copies, method_name, method_args, method_kwargs)
        return [got[s // self.n_robots] for s in slots]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        slots, copies = self._slots_to_copies(indices)
        got = self._on_copies("is_wrapped", copies, wrapper_class)
        return [got[s // self.n_robots] for s in slots]

    def get_images(self) -> list[np.ndarray | None]:
        """One frame per slot: each copy's frame (rendered once), repeated for its robots."""
        got = self._on_copies("render", list(range(self.n_copies)))
        return [got[s // self.n_robots] for s in range(self.num_envs)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Env copy 0's frame (an ``rgb_array`` with ``render_mode="rgb_array"``); None otherwise."""
        if self.render_mode is None or (mode is not None and mode != self.render_mode):
            return None
        return self._on_copies("render", [0])[0]

    def __repr__(self) -> str:
        mode = "in-process" if self._local is not None else f"{len(self._remotes)} workers"
        return (
            f"MultiAgentVecEnv({self.n_copies} copies x {self.n_robots} robots = {self.num_envs} "
            f"slots, {mode})"
        )


def make_vec_env(
    scenario: Any = "thesis-multi5",
    n_envs: int = 1,
    seed: int | None = None,
    overrides: dict | None = None,
    start_method: str | None = None,
    *,
    n_workers: int = 0,
    monitor: bool = True,
    render_mode: str | None = None,
    critic: bool = False,
    max_episode_steps: int | None = None,
    parallel: bool = False,
) -> VecEnv:
    """``n_envs`` copies of ``mrcov_env.parallel_env(scenario, **overrides)`` as one SB3 VecEnv.

    ``seed``: copy ``k`` starts from ``seed + k`` (``PPO(seed=...)`` re-seeds the same way).
    ``n_workers=0`` (default) steps the copies as one ``mrcov_env.batched.BatchedEnv``
    (``agents.envs.batched_vec_env.BatchedVecEnv``: one call per step); ``n_workers >= 1`` spreads
    them over that many worker processes with ``start_method`` (default ``forkserver``), each
    stepping its share as one batch (``MultiAgentVecEnv``). ``render_mode`` also takes
    ``MultiAgentVecEnv``, whose copies of ``parallel_env`` draw themselves. The same seeds give
    the same episodes, numbers and infos every way. ``critic=True`` adds the centralised
    critic's ``critic`` key to every observation (``agents.envs.critic_obs``); ``max_episode_steps``
    truncates training episodes sooner than the env does. ``parallel=True`` steps the in-process
    batch on numba's threads (``BatchedVecEnv``'s ``parallel``; ``train.py --env-threads``);
    workers step their shards in their own thread.
    """
    from agents.envs.batched_vec_env import BatchedVecEnv

    if not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs = {n_envs!r}: expected an integer >= 1")
    if not isinstance(parallel, bool):
        raise ValueError(f"parallel = {parallel!r}: expected True or False")
    if parallel and (n_workers or render_mode is not None):
        raise ValueError(
            f"parallel=True threads the in-process batch; with n_workers = {n_workers} and "
            f"render_mode = {render_mode!r} there is none (expected n_workers = 0, no render_mode)"
        )
    if n_workers == 0 and render_mode is None:
        venv = BatchedVecEnv(scenario, n_envs, overrides, monitor=monitor, critic=critic,
                             max_episode_steps=max_episode_steps, parallel=parallel)  # fmt: skip
    else:
        factory = EnvFactory(scenario, overrides, render_mode, critic)
        venv = MultiAgentVecEnv(
            [factory] * n_envs,
            n_workers=n_workers,
            start_method=start_method,
            monitor=monitor,
            max_episode_steps=max_episode_steps,
        )
    if seed is not None:
        venv.seed(seed)
    return venv
