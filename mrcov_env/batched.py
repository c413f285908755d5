"""K worlds of one scenario as one batched multi-agent env: every robot of every world is a slot.

``BatchedEnv(scenario, n_envs=K, **overrides)`` steps K independent worlds in one call per step
(``core.batch.WorldBatch``: numba kernels parallel over the worlds) and writes every robot's
observation straight into preallocated ``(K * N, ...)`` buffers, so there is no Python loop per
world or robot on the hot path. It is the engine under the front ends for other libraries
(``agents.make_vec_env``'s SB3 ``VecEnv``, the Gymnasium ``VectorEnv`` of ``mrcov/Coverage-v0``,
``agents.envs.torchrl_env``); use it directly for custom training loops.

Layout: slot ``k * N + i`` is ``robot_i`` of world ``k``. ``reset(seed)`` / ``step(actions)``:

- observations: ``obs_mode="dict"``: ``{"local": (K N, 7, S, S) uint8, "global": (K N, 7, G, G)
  uint8, "state": (K N, 7) float32}`` (S, G: the images' sides at the scenario's
  ``obs_local_cell`` / ``obs_global_cell``; with ``obs_frontier`` / ``obs_mine_frontier`` also
  ``"frontier"`` (K N, 8) and ``"mine_frontier"`` (K N, 5) float32, ``mrcov_env.observations``);
  ``"flat"`` / ``"image"``: one array ``(K N, *shape)``. Row
  ``k N + i`` is what ``parallel_env`` gives ``robot_i`` of world k. The arrays are two sets of
  preallocated buffers used in turn: an observation stays valid until the step after next (what
  SB3's algorithms need: they store the previous observation after the next step); copy it to keep
  it longer.
- actions: ``(K N, *A)`` or ``(K, N, *A)`` (Discrete: integers), checked before anything changes;
  errors name the world and the robot.
- rewards ``(K N,)`` float64; terminated, truncated ``(K,)`` bool: a world's robots end together.
- auto-reset: a world whose episode ended is reset at once from its own generator (as
  ``parallel_env.reset()`` without a seed), so its rows hold the next episode's first observation;
  ``info["final"]`` (K,) marks those worlds and ``info["final_obs"]`` / ``info["final_info"]`` /
  ``info["final_state"]`` hold their last observation (rows of the ended worlds, in world order),
  metrics and ``state()``.
- info: arrays of the metrics ``parallel_env`` reports per robot: ``coverage`` (K,),
  ``mines_found`` (K,), ``distance`` (K, N), ``collisions`` (K, N), and ``episode_step`` (K,);
  with ``comm_range`` also ``known_coverage`` (K, N), ``known_mines`` (K, N) and ``links``
  (K, N, N) bool (robot i's ``neighbours`` are the robots j with ``links[k, i, j]``).
- ``reset(seed, worlds=...)`` resets only some worlds (indices or a (K,) mask), the others go on.

Seeds: ``reset(seed=s)`` starts world k from ``s + k`` (or ``seed`` a sequence of K ints), so world
k equals ``parallel_env(...).reset(seed=s + k)`` step by step, to the bit (``tests/test_batched.py``);
with ``Scenario.map_generator`` each world draws its own map from its seed, at every reset.
``max_episode_steps`` truncates episodes sooner than the scenario's ``max_steps`` (what robots
observe, ``time_left``, still counts down to ``max_steps``). ``parallel=False`` keeps every kernel
in the calling thread: numba's OpenMP threads would fight torch's for the cores when one process
also trains (SB3 ``make_vec_env`` and the TorchRL front end pass it; BENCHMARKS.md §8). Limited
communication (``comm_range``) steps each world in Python: the same results, without the speed.

Memory: before allocating anything, ``BatchedEnv`` refuses in one line (``ValueError`` naming
``n_envs``, the estimate and the largest ``n_envs`` that fits) a batch whose
:func:`mrcov_env.scenario.memory_estimate` exceeds ``MAX_BATCH_BYTES`` (16 GiB: two thirds of a
24 GiB machine); one world is bounded by ``MAX_WORLD_BYTES`` (8 GiB) when its scenario validates.
Arguments are checked up front too: ``n_envs`` and ``max_episode_steps`` are integers >= 1,
``parallel`` a bool, world indices (``world(k)``, ``np_random(k)``) integers in 0 .. K - 1.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numba import config as numba_config
from numba import njit, prange

from mrcov_env.actions import ActionCodec
from mrcov_env.core import WorldView
from mrcov_env.core.batch import WorldBatch, account, move_and_sense
from mrcov_env.core.jit import parallel_and_serial
from mrcov_env.core.paths import path_scratch, scratch_row
from mrcov_env.observations import (
    _NO_FEATURES,
    _NO_SCRATCH,
    CHANNELS,
    CONTACT_KEY,
    STATE_FIELDS,
    ObservationBuilder,
    extra_keys,
    fill_states,
    fill_states_serial,
    observe_world,
    observe_worlds,
    observe_worlds_serial,
    observed_sizes,
    scenario_encoder,
    state_space,
)
from mrcov_env.presets import resolve_scenario
from mrcov_env.rewards import fill_batch_rewards, reward_weights
from mrcov_env.scenario import Scenario, check_memory
from mrcov_env.untrusted import shorten

__all__ = ["BatchedEnv", "batched_env", "check_seed", "resolve_scenario"]


def check_seed(seed) -> None:
    """Gymnasium's and PettingZoo's seeds: None or a non-negative integer (numpy would also take
    sequences and say nothing of ``seed`` when refusing the rest)."""
    if seed is None:
        return
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(
            f"seed must be None or a non-negative int, got {type(seed).__name__} {shorten(seed)}"
        )
    if seed < 0:
        raise ValueError(f"seed = {shorten(seed)} is invalid: expected None or a non-negative int")


INFO_KEYS = ("coverage", "mines_found", "distance", "collisions", "episode_step")
COMM_INFO_KEYS = ("known_coverage", "known_mines", "links")  # with comm_range only


class BatchedEnv:
    """``n_envs`` independent worlds of one scenario, stepped together; one slot per robot.

    ``n_envs`` worlds whose ``memory_estimate`` is above ``MAX_BATCH_BYTES`` are refused before
    any allocation (see the module docstring); ``repr()`` works in every state."""

    def __init__(
        self,
        scenario: str | Scenario = "thesis-multi5",
        n_envs: int = 1,
        *,
        max_episode_steps: int | None = None,
        parallel: bool = True,
        autoreset: bool = True,
        **overrides: Any,
    ):
        self._label = scenario if isinstance(scenario, str) else None  # for repr, set first
        if _not_int(n_envs) or n_envs < 1:
            raise ValueError(f"n_envs = {shorten(n_envs)} is invalid: expected an integer >= 1")
        if max_episode_steps is not None and (_not_int(max_episode_steps) or max_episode_steps < 1):
            raise ValueError(
                f"max_episode_steps = {shorten(max_episode_steps)} is invalid: expected an "
                "integer >= 1 or None"
            )
        if not isinstance(parallel, (bool, np.bool_)):
            raise TypeError(
                f"parallel must be a bool (True: numba's threads step the worlds; False: the "
                f"calling thread only), got {type(parallel).__name__} {shorten(parallel)}"
            )
        parallel = bool(parallel)
        if not isinstance(autoreset, (bool, np.bool_)):
            raise TypeError(
                f"autoreset must be a bool, got {type(autoreset).__name__} {shorten(autoreset)}"
            )
        self.autoreset = bool(autoreset)
        s = resolve_scenario(scenario, overrides)
        check_memory(s, n_envs)  # before anything is allocated: refuses naming n_envs
        self.scenario = s
        self.n_envs = k = int(n_envs)
        self.n_robots = n = s.n_robots
        self.num_slots = k * n
        self._max_episode_steps = max_episode_steps
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self._codec = ActionCodec(s)
        self._encoder = scenario_encoder(s)
        self.single_observation_space: spaces.Space = self._encoder.space
        self.single_action_space: spaces.Space = self._codec.space
        self.state_space = state_space(s)
        self._batch = WorldBatch(
            s, k, pad=s.obs_local_size // 2, global_size=s.obs_global_size, parallel=parallel
        )
        # the frontier_path floods' work arrays, kept between steps: one row per thread that may
        # run them (only a map with walls or obstacles needs them; core.paths.path_scratch)
        self._path_scratch = _NO_SCRATCH
        if s.obs_frontier_path and s.has_blocked_cells:
            rows = numba_config.NUMBA_NUM_THREADS if parallel else 1
            cells = self._batch.arrays["planes"][0, 0].size
            self._path_scratch = path_scratch(cells, n, rows)
        size, g = observed_sizes(s)  # the images' sides at the scenario's cells
        self._buffers = [
            {
                "local": np.zeros((k * n, len(CHANNELS), size, size), np.uint8),
                "global": np.zeros((k * n, len(CHANNELS), g, g), np.uint8),
                "state": np.zeros((k * n, len(STATE_FIELDS)), np.float32),
                # the frontier keys (obs_frontier, obs_mine_frontier; obs_mode "dict" only)
                **{key: np.zeros((k * n, *box.shape), box.dtype)
                   for key, box in extra_keys(s).items()},
            }
            for _ in range(2)
        ]  # fmt: skip
        if s.obs_mode != "dict":  # the parts, then the mode's one array, per buffer set
            space = self.single_observation_space
            for b in self._buffers:
                b["encoded"] = np.zeros((k * n, *space.shape), space.dtype)
        self._turn = 0
        self._all = np.arange(k, dtype=np.int64)
        self._weights = reward_weights(s)
        self._rewards = np.zeros((k, n))
        self._rngs: list[np.random.Generator | None] = [None] * k
        self._started = False
        self._ended = np.zeros(k, bool)  # without autoreset: worlds whose episode ended
        self._info_keys = INFO_KEYS + (COMM_INFO_KEYS if self._batch.python_step else ())
        limit = s.max_steps if max_episode_steps is None else min(s.max_steps, max_episode_steps)
        self._goals = (  # _episode_ends' rule: the scenario's goals and the step limit
            float(s.goal_coverage), bool(s.goal_all_mines), int(s.n_mines), int(limit)
        )  # fmt: skip

    # ------------------------------------------------------------------ API
    def reset(
        self,
        seed: int | Sequence[int] | None = None,
        options: dict | None = None,
        *,
        worlds: Sequence[int] | np.ndarray | None = None,
    ):
        """Reset every world, or only ``worlds`` (indices or a (K,) bool mask; the others go on
        untouched): world k from ``seed + k`` (``seed`` an int), from ``seed[j]`` for the j-th world
        reset (a sequence), or from its own generator going on (None; fresh entropy the first
        time). ``options`` is accepted for the env protocol; no option is defined."""
        chosen = self._chosen(worlds)
        seeds = self._seeds(seed, chosen)
        if not self._started and len(chosen) < self.n_envs:
            raise RuntimeError(
                "reset(worlds=...) before the first full reset(): reset every world first"
            )
        for k, s in zip(chosen, seeds, strict=True):
            if s is not None or self._rngs[k] is None:
                self._rngs[k] = np.random.default_rng(s)
        self._batch.reset(chosen, [self._rngs[k] for k in chosen])
        self._started = True
        self._ended[chosen] = False
        return self.observe(), self._info()

    def step(self, actions: Any):
        """Step every world by ``actions``; returns ``(obs, rewards, terminated, truncated,
        info)`` with ended worlds already reset (see the module docstring)."""
        self._check_steppable()
        controls = self._codec.decode_batch(actions)  # checks everything before any change
        if len(controls) != self.n_envs:
            raise ValueError(
                f"actions are for {len(controls)} worlds, expected {self.n_envs} "
                f"({self.n_envs} x {self.n_robots} = {self.num_slots} slots)"
            )
        return self._step(controls)

    def step_controls(self, controls: np.ndarray):
        """:meth:`step` from physical controls ``(K, N, C)`` already decoded and checked (what
        ``ActionCodec.decode`` gives a front end that checks actions its own way)."""
        self._check_steppable()
        return self._step(controls)

    def _step(self, controls: np.ndarray):
        batch = self._batch
        if batch.python_step or batch.sector:
            rec = batch.step(controls)
            obs = self.observe()
        else:  # one kernel call: each world is observed while its planes are still in cache
            rec, buffers = batch.record, self._buffers[self._turn]
            self._turn ^= 1
            fused = _step_and_observe if batch.threads(self.n_envs) else _step_and_observe_serial
            fused(controls, batch.sense_args, batch.account_args, *self._obs_args(buffers))
            self._contact(self._all, buffers)
            obs = self._encode(buffers)
        fill_batch_rewards(
            *self._weights, rec.new_cells, rec.mines_found, rec.collisions, rec.blocked,
            self._rewards,
        )  # fmt: skip
        info = self._info()
        terminated, truncated, info["final"] = _episode_ends(
            self._batch.arrays["counts"], info["mines_found"], self._n_free, *self._goals
        )
        ended = np.flatnonzero(info["final"])
        if not self.autoreset:
            self._ended |= info["final"]
        elif len(ended):
            rows = (ended[:, None] * self.n_robots + np.arange(self.n_robots)).ravel()
            info["final_obs"] = _take(obs, rows)
            info["final_info"] = {key: info[key][ended] for key in self._info_keys}
            info["final_state"] = self._states(ended)
            self._batch.reset(ended, [self._rngs[k] for k in ended])
            self._observe(ended, self._buffers[self._turn ^ 1])
            info.update(self._info())
            obs = self._encode(self._buffers[self._turn ^ 1])
        return obs, self._rewards.reshape(-1).copy(), terminated, truncated, info

    def _check_steppable(self) -> None:
        if not self._started:
            raise RuntimeError("step() called before reset(): call reset() first")
        if self._ended.any():
            raise RuntimeError(
                f"step() called with ended worlds {np.flatnonzero(self._ended).tolist()} "
                "(autoreset=False): call reset(worlds=...) on them first"
            )

    def observe(self):
        """Every world's observation from its current state, written into the next buffers."""
        buffers = self._buffers[self._turn]
        self._turn ^= 1
        self._observe(self._all, buffers)
        return self._encode(buffers)

    def state(self) -> np.ndarray:
        """(K, 5 G^2 + 4 N) float32: world k's ``parallel_env.state()`` (centralised critics)."""
        if not self._started:
            raise RuntimeError("state() called before reset(): call reset() first")
        return self._states(self._all)

    def world(self, k: int) -> WorldView:
        """Read-only view of world k, what scripted controllers read."""
        return WorldView(self._batch.worlds[self._index(k, "world")])

    def np_random(self, k: int, create: bool = False) -> np.random.Generator | None:
        """World k's generator: None before the first reset, unless ``create``, which gives it
        one from fresh entropy (what ``reset()`` without a seed would)."""
        k = self._index(k, "np_random")
        if create and self._rngs[k] is None:
            self._rngs[k] = np.random.default_rng()
        return self._rngs[k]

    @property
    def _n_free(self) -> np.ndarray:
        # (K,) each world's free cells, a view of the batch's own array, not kept: a generated
        # map's (map_generator) change every episode, and a kept view would be a stale copy in
        # an unpickled env
        return self._batch.arrays["n_free"][:, 0]

    @property
    def max_episode_steps(self) -> int | None:
        """The time limit given to the constructor (fixed: the step's episode-end rule holds it)."""
        return self._max_episode_steps

    @property
    def codec(self) -> ActionCodec:
        """The scenario's action codec (a front end that checks actions its own way decodes with
        it, then calls :meth:`step_controls`)."""
        return self._codec

    @property
    def worlds(self) -> list:
        """The worlds' own state objects (``core.World``), for faces that draw trails or hand
        out a ``WorldView``; read them, the engine writes them."""
        return self._batch.worlds

    @property
    def nbytes(self) -> int:
        """Bytes of the worlds' state plus the observation buffers."""
        buffers = sum(arr.nbytes for b in self._buffers for arr in b.values())
        return self._batch.nbytes + buffers

    def close(self) -> None:
        """Nothing to release (no windows, no processes); here for the usual env protocol."""

    def __repr__(self) -> str:
        # Works in every state, a half-built env's included (a failed __init__ shown in a
        # traceback's locals): each attribute is read with a default.
        label = getattr(self, "_label", None)
        s = getattr(self, "scenario", None)
        what = []
        if label is not None:
            what.append(shorten(label))
        if isinstance(s, Scenario):
            what.append(f"{s.width} x {s.height} m")
        k, n = getattr(self, "n_envs", None), getattr(self, "n_robots", None)
        if k is not None and n is not None:
            what.append(f"{k} worlds x {n} robots")
        if not hasattr(self, "_batch"):
            what.append("not built")
        return f"BatchedEnv({', '.join(what)})"

    # ------------------------------------------------------------------ helpers
    def _index(self, k: Any, method: str) -> int:
        """A world index, checked: ints and numpy integers (not bools) in 0 .. n_envs - 1."""
        if _not_int(k):
            raise TypeError(
                f"BatchedEnv.{method}(k): k must be an integer world index (int or numpy "
                f"integer), got {type(k).__name__} {shorten(k)}"
            )
        if not 0 <= k < self.n_envs:
            raise IndexError(
                f"world index {shorten(int(k))} is out of range: expected 0 .. {self.n_envs - 1}"
            )
        return int(k)

    def _chosen(self, worlds) -> np.ndarray:
        """World indices from None (all), a (K,) bool mask or indices, checked."""
        k = self.n_envs
        if worlds is None:
            return self._all
        arr = np.asarray(worlds)
        if arr.dtype == np.bool_:
            if arr.shape != (k,):
                raise ValueError(f"worlds mask has shape {arr.shape}, expected ({k},)")
            return np.flatnonzero(arr)
        if arr.dtype.kind not in "iu" or arr.ndim != 1:
            raise TypeError(
                f"worlds must be a ({k},) bool mask or 1-D world indices, got {shorten(worlds)}"
            )
        if len(arr) and (arr.min() < 0 or arr.max() >= k or len(np.unique(arr)) != len(arr)):
            raise ValueError(
                f"worlds = {shorten(arr.tolist())}: expected distinct indices in 0 .. {k - 1}"
            )
        return np.sort(arr).astype(np.int64)

    def _seeds(self, seed, chosen: np.ndarray) -> list[int | None]:
        m = len(chosen)
        if seed is None or isinstance(seed, (int, np.integer, bool, np.bool_, float)):
            check_seed(seed)
            return [None] * m if seed is None else [int(seed) + int(j) for j in chosen]
        seeds = list(seed) if isinstance(seed, Sequence) and not isinstance(seed, str) else None
        if seeds is None or len(seeds) != m:
            raise TypeError(
                f"seed must be None, a non-negative int or a sequence of {m} of them (one per "
                f"world reset), got {shorten(seed)}"
            )
        for s in seeds:
            check_seed(s)
        return seeds

    def _observe(self, worlds: np.ndarray, buffers: dict) -> None:
        if self._batch.python_step:  # limited communication: each robot's own knowledge
            n = self.n_robots
            for k in worlds:
                rows = slice(k * n, (k + 1) * n)
                builder = ObservationBuilder(self._batch.worlds[k], self._path_scratch)
                for key, part in builder.parts().items():
                    buffers[key][rows] = part
            return
        observe = observe_worlds if self._batch.threads(len(worlds)) else observe_worlds_serial
        observe(worlds, *self._obs_args(buffers))
        self._contact(worlds, buffers)

    def _contact(self, worlds: np.ndarray, buffers: dict) -> None:
        """The ``contact`` key of the robots of ``worlds``: whether their last move was cut."""
        out = buffers.get(CONTACT_KEY)
        if out is not None:
            blocked = self._batch.arrays["blocked"]
            out.reshape(blocked.shape)[worlds] = blocked[worlds]

    def _states(self, worlds: np.ndarray) -> np.ndarray:
        a, w = self._batch.arrays, self._batch.worlds[0]
        out = np.empty((len(worlds), self.state_space.shape[0]), np.float32)
        pick = (lambda x: x) if len(worlds) == self.n_envs else (lambda x: x[worlds])
        fill = fill_states if self._batch.threads(len(worlds)) else fill_states_serial
        fill(pick(a["positions"]), pick(a["headings"]), pick(a["gplanes"]), w.width,
                    w.height, out)  # fmt: skip
        return out

    def _obs_args(self, buffers: dict) -> tuple:
        a, w, s = self._batch.arrays, self._batch.worlds[0], self.scenario
        frontier = buffers.get("frontier", _NO_FEATURES[0])  # (0, F): the key is not observed
        mines = buffers.get("mine_frontier", _NO_FEATURES[1])
        paths = buffers.get("frontier_path", _NO_FEATURES[2])
        return (
            a["positions"], a["headings"], a["planes"], a["gplanes"], a["counts"],
            a["mine_finder"], self._n_free, s.max_steps, w.factor, s.obs_local_size,
            buffers["local"], buffers["global"], buffers["state"], frontier, mines, paths,
            self._path_scratch,
        )  # fmt: skip

    def _encode(self, buffers: dict):
        if self.scenario.obs_mode == "dict":
            return dict(buffers)
        parts = buffers["local"], buffers["global"], buffers["state"]
        return self._encoder.encode(*parts, out=buffers["encoded"])

    def _info(self) -> dict[str, np.ndarray]:
        a = self._batch.arrays
        info = {
            "coverage": a["counts"][:, 0] / self._n_free,
            "mines_found": (a["mine_finder"] >= 0).sum(axis=1),
            "distance": a["distance"].copy(),
            "collisions": a["collisions"].copy(),
            "episode_step": a["counts"][:, 1].copy(),
        }
        if self._batch.python_step:  # limited communication: what each robot knows
            knowledge = [world.knowledge for world in self._batch.worlds]
            worlds = self._batch.worlds
            info["known_coverage"] = np.stack(
                [k.count / world.n_free for k, world in zip(knowledge, worlds, strict=True)]
            )
            info["known_mines"] = np.stack([k.mine_n.copy() for k in knowledge])
            info["links"] = np.stack([k.links.copy() for k in knowledge])
        return info


@njit(nogil=True, inline="always")
def _step_and_observe_world(
    k, controls, sense_args, account_args, positions, headings, planes, gplanes, counts,
    mine_finder, n_free, max_steps, factor, size, local, glob, state, frontier, mines, paths,
    scratch,
):  # fmt: skip
    move_and_sense(k, controls, *sense_args)
    account(k, *account_args)
    observe_world(
        k, positions, headings, planes, gplanes, counts, mine_finder, n_free, max_steps, factor,
        size, local, glob, state, frontier, mines, paths, scratch,
    )  # fmt: skip


def _step_and_observe_impl(
    controls, sense_args, account_args, positions, headings, planes, gplanes, counts,
    mine_finder, n_free, max_steps, factor, size, local, glob, state, frontier, mines, paths,
    scratch,
):  # fmt: skip
    """``WorldBatch.step`` and ``observe_worlds`` fused, world by world: each world is observed
    while its planes are still in cache (in ``observe_worlds``' chunks, one ``scratch`` row
    each)."""
    chunks, worlds = scratch[0].shape[0], controls.shape[0]
    for c in prange(chunks):
        row = scratch_row(scratch, c)
        for k in range(c * worlds // chunks, (c + 1) * worlds // chunks):
            _step_and_observe_world(
                k, controls, sense_args, account_args, positions, headings, planes, gplanes,
                counts, mine_finder, n_free, max_steps, factor, size, local, glob, state,
                frontier, mines, paths, row,
            )  # fmt: skip


_step_and_observe, _step_and_observe_serial = parallel_and_serial(_step_and_observe_impl)


@njit(cache=True, nogil=True)
def _episode_ends(counts, mines_found, n_free, goal_coverage, goal_all_mines, n_mines, limit):
    """(terminated, truncated, final) (K,) bool: a world ends when it has explored
    ``goal_coverage`` of its free cells (and, with ``goal_all_mines``, found all ``n_mines``), or
    is cut at ``limit`` steps."""
    k = counts.shape[0]
    terminated = np.empty(k, np.bool_)
    truncated = np.empty(k, np.bool_)
    for w in range(k):
        done = counts[w, 0] >= goal_coverage * n_free[w]
        if goal_all_mines:
            done = done or mines_found[w] == n_mines
        terminated[w] = done
        truncated[w] = not done and counts[w, 1] >= limit
    return terminated, truncated, terminated | truncated


def _not_int(value: Any) -> bool:
    """Not an int or a numpy integer (bools are refused: True is not a count or an index)."""
    return isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer))


def _take(obs, rows: np.ndarray):
    return {key: v[rows] for key, v in obs.items()} if isinstance(obs, dict) else obs[rows]


def batched_env(
    scenario: str | Scenario = "thesis-multi5", n_envs: int = 1, **kwargs
) -> BatchedEnv:
    """``BatchedEnv(scenario, n_envs, **kwargs)``: K worlds stepped as one."""
    return BatchedEnv(scenario, n_envs, **kwargs)
