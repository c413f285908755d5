"""A centralised, single-agent Gymnasium view of ``mrcov_v0``: one policy drives the whole team.

``CentralisedCoverageEnv(scenario="thesis-multi5", render_mode=None, **overrides)`` wraps the
``ParallelEnv`` (same scenario names and ``Scenario`` overrides, ``max_cycles`` included) so that
single-agent libraries (Stable-Baselines3, Gymnasium's wrappers and vector envs) can train a joint
controller. Importing this module registers it (:func:`register`, idempotent) as
``mrcov/Coverage-v0``: ``gymnasium.make("mrcov/Coverage-v0", n_robots=2, ...)``, or with no import
at all ``gymnasium.make("mrcov_env.gym_wrapper:mrcov/Coverage-v0", ...)``.

Spaces, for N robots, per-robot action size A (1 on the unicycle, 2 with ``speed_control``, 3 for
``holonomic``), crop size S = ``obs_local_size`` and map size G = ``obs_global_size``:

- action: ``Box(-1, 1, (N * A,), float32)``; robot i's action is ``action[i * A:(i + 1) * A]``.
  Finite values outside [-1, 1] are clipped; NaN or infinite values raise ``ValueError``, a wrong
  shape ``ValueError``, a non-numeric action ``TypeError``, all before the world changes.
  Discrete scenarios (``discrete_turns > 0``) are refused with a ``ValueError``.
- observation: ``Dict`` of channel-first ``Box`` es, what SB3's ``MultiInputPolicy`` takes:

  - ``local``: uint8 ``(7 N, S, S)``: robot i's egocentric crop in channels ``7 i ... 7 i + 6``.
  - ``global``: uint8 ``(5 + 2 N, G, G)``: the five shared map planes (explored, frontier, gain,
    obstacles, mines found) once, then for each robot its ``robots`` plane (itself 128, the others
    255) and its ``own_cell`` plane. :attr:`CentralisedCoverageEnv.global_channels` names them.
  - ``state``: float32 ``(7 N,)``: robot i's state vector in ``7 i ... 7 i + 6``.

  SB3's default ``CombinedExtractor`` runs its CNN on 3-D uint8 boxes: it needs images of at
  least 36 x 36 (``obs_local_size``, ``obs_global_size`` >= 36) with fewer channels than pixels
  per side, so with SB3's default extractor pass e.g. ``obs_global_size=40`` (or give it a custom
  ``features_extractor_class``).
- reward: the mean of the robots' rewards: the team reward for ``reward_mode="team"`` (where every
  robot already gets the mean) and the same mean for ``"individual"``.
- terminated / truncated: the robots' flags (all robots end together).
- info: the team metrics: ``coverage`` and ``mines_found`` (as robot 0 reports them), and the
  team's total ``distance`` (m) and ``collisions`` (robot-steps in collision).

Seeding: ``reset(seed=s)`` gives exactly the world of ``parallel_env(...).reset(seed=s)``, and the
env's ``np_random`` is the generator the world draws from.
"""

from __future__ import annotations

import functools
import pickle
import time
import traceback
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mrcov_env.mrcov_v0 import parallel_env
from mrcov_env.observations import CHANNELS, ROBOTS, STATE_FIELDS

__all__ = [
    "ENV_ID",
    "CentralisedCoverageEnv",
    "env_factory",
    "register",
    "subproc_vec_env",
]

ENV_ID = "mrcov/Coverage-v0"
ENTRY_POINT = "mrcov_env.gym_wrapper:CentralisedCoverageEnv"


class CentralisedCoverageEnv(gym.Env):
    """The whole robot team as one Gymnasium agent: joint actions, stacked observations."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self, scenario: Any = "thesis-multi5", render_mode: str | None = None, **overrides: Any
    ):
        self._env = parallel_env(scenario, render_mode=render_mode, **overrides)
        s = self.scenario = self._env.scenario
        if s.discrete_turns:
            raise ValueError(
                f"CentralisedCoverageEnv supports continuous actions only, but the scenario has "
                f"discrete_turns = {s.discrete_turns}: pass discrete_turns=0 (the joint action is "
                "a Box of every robot's continuous action)"
            )
        self.render_mode = render_mode
        self.n_robots = n = s.n_robots
        self.robots = tuple(self._env.possible_agents)
        per_robot = self._env.action_space(self.robots[0])
        self.robot_action_size = a = int(per_robot.shape[0])
        self.action_space = spaces.Box(-1.0, 1.0, (n * a,), np.float32)
        n_ch = len(CHANNELS)
        size, g = s.obs_local_size, s.obs_global_size
        self.global_channels = tuple(CHANNELS[:ROBOTS]) + tuple(
            f"{name}[{i}]" for i in range(n) for name in CHANNELS[ROBOTS:]
        )
        self.observation_space = spaces.Dict(
            {
                "local": spaces.Box(0, 255, (n * n_ch, size, size), np.uint8),
                "global": spaces.Box(0, 255, (len(self.global_channels), g, g), np.uint8),
                "state": spaces.Box(-1.0, 1.0, (n * len(STATE_FIELDS),), np.float32),
            }
        )

    # ------------------------------------------------------------------ API
    @property
    def parallel_env(self):
        """The wrapped PettingZoo ``ParallelEnv``."""
        return self._env

    @property
    def world(self):
        """Read-only view of the world (see ``MrcovParallelEnv.world``)."""
        return self._env.world

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self._env.reset(seed=seed, options=options)
        # One generator: the one the world draws from is the env's np_random (Gymnasium's checker
        # and users who inspect env.np_random see the real state).
        rng = getattr(self._env, "_rng", None)
        if isinstance(rng, np.random.Generator):
            self._np_random = rng
        return self._joint_obs(obs), self._team_info(infos)

    def step(self, action):
        joint = self._joint_action(action)
        actions = {robot: joint[i] for i, robot in enumerate(self.robots)}
        obs, rewards, terms, truncs, infos = self._env.step(actions)
        reward = float(np.mean([rewards[r] for r in self.robots]))
        terminated = bool(any(terms.values()))
        truncated = bool(any(truncs.values())) and not terminated
        return self._joint_obs(obs), reward, terminated, truncated, self._team_info(infos)

    def render(self):
        return self._env.render()

    def close(self):
        self._env.close()

    # ------------------------------------------------------------------ helpers
    def _joint_action(self, action) -> np.ndarray:
        """(N, A) float64 in [-1, 1], or raise before anything changes."""
        shape = self.action_space.shape
        if (
            isinstance(action, (bool, np.bool_, str, bytes))
            or action is None
            or not (isinstance(action, (np.ndarray, list, tuple)) or hasattr(action, "__array__"))
        ):
            raise TypeError(
                f"action must be a float array of shape {shape} (N = {self.n_robots} robots x "
                f"{self.robot_action_size}), got {type(action).__name__}"
            )
        try:
            a = np.asarray(action)
        except (ValueError, TypeError) as e:  # ragged nested lists, unconvertible objects
            raise ValueError(f"action must be a float array of shape {shape}: {e}") from e
        if a.dtype.kind not in "fiu":
            raise TypeError(f"action must be numeric with shape {shape}, got dtype {a.dtype}")
        if a.shape != shape:
            raise ValueError(
                f"action has shape {a.shape}, expected {shape} (N = {self.n_robots} robots x "
                f"{self.robot_action_size} values each)"
            )
        a = a.astype(np.float64)
        bad = ~np.isfinite(a)
        if bad.any():
            robots = sorted({self.robots[i // self.robot_action_size] for i in np.flatnonzero(bad)})
            raise ValueError(
                f"action is {a.tolist()}: NaN and infinite values are not allowed (finite values "
                f"outside [-1, 1] are clipped); bad values for {robots}"
            )
        np.clip(a, -1.0, 1.0, out=a)
        return a.reshape(self.n_robots, self.robot_action_size)

    def _joint_obs(self, obs: dict) -> dict:
        per = [obs[r] for r in self.robots]
        return {
            "local": np.concatenate([o["local"] for o in per], axis=0),
            "global": np.concatenate(
                [per[0]["global"][:ROBOTS]] + [o["global"][ROBOTS:] for o in per], axis=0
            ),
            "state": np.concatenate([o["state"] for o in per]),
        }

    def _team_info(self, infos: dict) -> dict:
        if not infos:
            return {}
        first = infos[self.robots[0]]
        return {
            "coverage": float(first["coverage"]),
            "mines_found": int(first["mines_found"]),
            "distance": float(sum(infos[r]["distance"] for r in self.robots)),
            "collisions": int(sum(infos[r]["collisions"] for r in self.robots)),
        }


def register(env_id: str = ENV_ID) -> bool:
    """Register ``mrcov/Coverage-v0`` with Gymnasium; True if this call added it (idempotent).

    ``gymnasium.make("mrcov/Coverage-v0", scenario="thesis-multi5", n_robots=2, ...)`` then takes
    the same arguments as :class:`CentralisedCoverageEnv`. The episode limit is the scenario's
    ``max_steps`` (the env truncates itself), so no ``max_episode_steps`` is set.
    """
    if env_id in gym.registry:
        return False
    gym.register(id=env_id, entry_point=ENTRY_POINT, nondeterministic=False)
    return True


# ---------------------------------------------------------------------- vectorised (SB3)


def env_factory(scenario: Any = "thesis-multi5", **kwargs: Any) -> functools.partial:
    """A picklable zero-argument factory of :class:`CentralisedCoverageEnv` (plain ``pickle``
    works, so it suits every multiprocessing start method and SB3's ``SubprocVecEnv``)."""
    return functools.partial(CentralisedCoverageEnv, scenario, **kwargs)


class _WorkerFailure:
    """What a worker sends back instead of a reply when its env raised: the exception itself
    (or a ``RuntimeError`` with its text when it does not pickle) and the worker's traceback."""

    def __init__(self, exc: BaseException):
        self.traceback = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        try:
            pickle.loads(pickle.dumps(exc))
            self.exc = exc
        except Exception:
            self.exc = RuntimeError(f"{type(exc).__qualname__}: {exc}")
        self.exc.__traceback__ = None


def _forwarding_worker(remote, parent_remote, env_fn_wrapper) -> None:
    """SB3's own worker loop; an exception that escapes it (from the env's constructor, reset,
    step, ...) is sent to the parent as the reply to the command that raised, then the worker ends."""
    from stable_baselines3.common.vec_env.subproc_vec_env import _worker

    try:
        _worker(remote, parent_remote, env_fn_wrapper)
    except BaseException as exc:  # noqa: B036 - forwarded to the parent, never swallowed
        try:
            remote.send(_WorkerFailure(exc))
        except Exception:
            pass
    finally:
        remote.close()


class _CheckedRemote:
    """The parent's end of a worker's pipe: ``recv`` re-raises what the worker raised, with the
    worker's traceback as a note, and a worker that died silently is a ``RuntimeError``."""

    def __init__(self, conn, process, index: int):
        self._conn, self._process, self.index = conn, process, index
        self.failed = False

    def send(self, obj) -> None:
        try:
            self._conn.send(obj)
        except (BrokenPipeError, ConnectionResetError, EOFError) as e:
            # The worker may have failed before this command (in the env's constructor): its
            # report is waiting in the pipe.
            self.failed = True
            if self.poll(0):
                self.recv()  # raises the worker's exception
            raise self._died() from e

    def recv(self):
        try:
            msg = self._conn.recv()
        except (EOFError, ConnectionResetError) as e:
            self.failed = True
            raise self._died() from e
        if isinstance(msg, _WorkerFailure):
            self.failed = True
            exc = msg.exc
            if hasattr(exc, "add_note"):  # Python >= 3.11
                exc.add_note(f"(raised in SubprocVecEnv worker {self.index}; its traceback:)")
                exc.add_note(msg.traceback.rstrip())
            raise exc
        return msg

    def poll(self, timeout: float = 0.0) -> bool:
        try:
            return self._conn.poll(timeout)
        except (OSError, EOFError):
            return False

    def close(self) -> None:
        self._conn.close()

    def _died(self) -> RuntimeError:
        self._process.join(0.5)
        return RuntimeError(
            f"SubprocVecEnv worker {self.index} died without a reply (exit code "
            f"{self._process.exitcode}): killed, out of memory or crashed in native code"
        )


@functools.cache
def _forwarding_class():
    import multiprocessing as mp

    from stable_baselines3.common.vec_env import SubprocVecEnv, VecEnv
    from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper

    class ForwardingSubprocVecEnv(SubprocVecEnv):
        """SB3's ``SubprocVecEnv`` whose workers send their exceptions to the parent.

        Stock ``SubprocVecEnv`` workers die on an exception (the message goes to the worker's
        stderr) and the parent gets a bare ``EOFError``, after which ``close()`` raises too. Here
        the parent re-raises the worker's exception (same type and message, the worker's
        traceback as a note), and ``close()`` is prompt and idempotent after any failure.
        Everything else is SB3's (same worker loop, same protocol).
        """

        def __init__(self, env_fns, start_method: str | None = "forkserver"):
            self.waiting = False
            self.closed = False
            if start_method is None:
                methods = mp.get_all_start_methods()
                start_method = "forkserver" if "forkserver" in methods else "spawn"
            ctx = mp.get_context(start_method)
            pipes = [ctx.Pipe() for _ in env_fns]
            self.processes = []
            remotes = []
            try:
                for i, ((remote, work_remote), fn) in enumerate(zip(pipes, env_fns, strict=True)):
                    args = (work_remote, remote, CloudpickleWrapper(fn))
                    process = ctx.Process(target=_forwarding_worker, args=args, daemon=True)
                    process.start()
                    self.processes.append(process)
                    work_remote.close()
                    remotes.append(_CheckedRemote(remote, process, i))
                self.remotes = tuple(remotes)
                self.remotes[0].send(("get_spaces", None))
                observation_space, action_space = self.remotes[0].recv()
            except BaseException:
                self.remotes = tuple(remotes)
                self.close()
                raise
            VecEnv.__init__(self, len(env_fns), observation_space, action_space)

        def _recv_all(self):
            """Every worker's reply; then the first worker exception, if any, is raised."""
            results, error = [], None
            for remote in self.remotes:
                try:
                    results.append(remote.recv())
                except Exception as exc:
                    error = error or exc
            self.waiting = False
            if error is not None:
                raise error
            return results

        def step_wait(self):
            results = self._recv_all()
            obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
            return _stack(obs, self.observation_space), np.stack(rews), np.stack(dones), infos

        def reset(self):
            for i, remote in enumerate(self.remotes):
                remote.send(("reset", (self._seeds[i], self._options[i])))
            self.waiting = True
            obs, self.reset_infos = zip(*self._recv_all(), strict=True)
            self._reset_seeds()
            self._reset_options()
            return _stack(obs, self.observation_space)

        def close(self, timeout: float = 5.0) -> None:
            """Stop every worker within ``timeout`` seconds (terminating stragglers); repeatable."""
            if self.closed:
                return
            self.closed = True
            remotes = getattr(self, "remotes", ())
            for remote, process in zip(remotes, self.processes, strict=False):
                if remote.failed or not process.is_alive():
                    continue
                try:
                    if self.waiting and remote.poll(timeout):
                        remote.recv()  # the reply to the command in flight
                    remote.send(("close", None))
                except Exception:
                    pass
            deadline = time.monotonic() + timeout
            for process in self.processes:
                process.join(max(0.0, deadline - time.monotonic()))
                if process.is_alive():
                    process.terminate()
                    process.join(1.0)
            for remote in remotes:
                remote.close()
            self.waiting = False

    def _stack(obs_list, space):
        from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs

        return _stack_obs(obs_list, space)

    ForwardingSubprocVecEnv.__module__ = __name__
    ForwardingSubprocVecEnv.__qualname__ = "ForwardingSubprocVecEnv"
    return ForwardingSubprocVecEnv


_PRELOAD = (
    "mrcov_env.gym_wrapper",
    "stable_baselines3.common.env_util",
    "stable_baselines3.common.vec_env.subproc_vec_env",
)


def subproc_vec_env(
    n_envs: int,
    scenario: Any = "thesis-multi5",
    *,
    seed: int | None = None,
    start_method: str | None = "forkserver",
    preload: bool = True,
    **kwargs: Any,
):
    """``n_envs`` :class:`CentralisedCoverageEnv` s in SB3 worker processes (needs
    stable-baselines3), as a :class:`ForwardingSubprocVecEnv`; ``seed`` seeds env i with
    ``seed + i``. ``kwargs`` go to every env (``render_mode``, ``Scenario`` overrides).

    With ``preload`` (and the forkserver start method) this process's fork server is told to
    import mrcov and SB3's worker once (``multiprocessing.set_forkserver_preload``), so workers
    start without importing SB3 and torch each; it only applies if the server is not running yet.
    """
    if preload and start_method in (None, "forkserver"):
        import multiprocessing as mp

        mp.set_forkserver_preload(list(_PRELOAD))
    fns = [env_factory(scenario, **kwargs) for _ in range(n_envs)]
    venv = _forwarding_class()(fns, start_method)
    if seed is not None:
        venv.seed(seed)
    return venv


def __getattr__(name: str):
    if name == "ForwardingSubprocVecEnv":  # built on first use: SB3 (and torch) load lazily
        return _forwarding_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


register()  # importing this module makes gymnasium.make("mrcov/Coverage-v0") work
