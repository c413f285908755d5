"""The engine: K independent worlds of one scenario, stepped together; the only world stepper.

Each of the K ``World`` objects keeps its whole state in slice k of (K, ...) arrays (positions
(K, N, 2), planes (K, C, W, H), ...; ``World(arrays=...)``), and :meth:`WorldBatch.step` moves and
senses all K worlds with numba kernels that run in parallel over the worlds (``prange``,
``nogil``; with ``parallel=False`` or a small batch the same kernels run in the calling thread).
What a world does in Python is part of the same step, between the kernels: its draws at reset
(start poses, mines), the sector sensor's chance detections (from the world's generator) and,
under limited communication, each robot's knowledge. Every env and front end of mrcov steps its
worlds through this class (a single ``parallel_env`` is a batch of one); the kernels are tested
against the plain numpy references in ``core/reference.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from mrcov_env.core import dynamics as D
from mrcov_env.core import kernels as K
from mrcov_env.core.gain import add_gaussians, quantise_gain
from mrcov_env.core.jit import parallel_and_serial
from mrcov_env.core.walls import stop_at_walls
from mrcov_env.core.world import World, clear_maps
from mrcov_env.scenario import Scenario

__all__ = ["PARALLEL_WORLDS", "BatchRecord", "WorldBatch", "run_worlds", "run_worlds_serial"]

# Fewer worlds than this run in the calling thread: waking numba's threads costs ~5 us on an idle
# machine and up to milliseconds on a busy one, more than a few worlds' step.
PARALLEL_WORLDS = 4
# A reset's controls: none (an empty array rather than None, for one compilation of each kernel).
NO_CONTROLS = np.zeros((0, 0, 0))


class BatchRecord:
    """What one step changed in every world: ``StepRecord``'s fields with a leading K axis.

    The arrays are the batch's own, overwritten by the next step."""

    __slots__ = ("new_cells", "mines_found", "collisions", "blocked", "distance", "min_spacing")

    def __init__(self, batch: WorldBatch):
        a = batch.arrays
        self.new_cells = a["new"]  # (K, N)
        self.mines_found = batch.mines_found  # (K, N)
        self.collisions = a["coll"]  # (K, N)
        self.blocked = a["blocked"]  # (K, N)
        self.distance = a["dist"]  # (K, N)
        self.min_spacing = batch.min_spacing  # (K,)


class WorldBatch:
    """``n_worlds`` worlds of ``scenario``; ``worlds[k]`` is world k (a ``World`` on slice k)."""

    def __init__(
        self,
        scenario: Scenario,
        n_worlds: int,
        pad: int = 0,
        global_size: int = 32,
        parallel: bool = True,
    ):
        """``parallel=False`` runs every kernel in the calling thread: numba's thread pool then
        never starts (a process that also runs torch needs the cores for torch's threads)."""
        self.scenario = scenario
        self.n_worlds = n_worlds
        self.pad, self.global_size, self.parallel = pad, global_size, parallel
        self.arrays: dict[str, np.ndarray] = {}
        self.worlds: list[World] = []
        for k in range(n_worlds):
            self.worlds.append(World(scenario, pad, global_size, arrays=self._allocator(k)))
        w = self.worlds[0]
        self.n = w.n
        # Per-world Python paths: limited communication updates each robot's knowledge inside a
        # world's step; the sector sensor finds mines by chance from the world's generator.
        self.python_step = w.knowledge is not None
        self.sector = w.sensor == K.SENSOR_SECTOR
        self._all = np.arange(n_worlds, dtype=np.int64)
        self.mines_found = np.zeros((n_worlds, self.n), np.int64)
        self.min_spacing = np.zeros(n_worlds)
        self.n_found = np.zeros(n_worlds, np.int64)
        self.record = BatchRecord(self)
        w, s, a = self.worlds[0], scenario, self.arrays
        # No walls: an empty grid per world, not None, so that every scenario gives the kernels the
        # same types and numba compiles each once (None or an array: two compilations).
        walls = a.get("walls", np.zeros((n_worlds, 0, 0), np.bool_))
        # The kernels' arguments after the world index (and the controls), fixed for the batch.
        self.sense_args = (
            a["positions"], a["headings"], a["wheel_speeds"], a["start"], a["dist"], a["blocked"],
            a["distance"], a["counts"], a["new"], a["planes"], a["quality"], a["mine_grid"],
            a["mine_finder"], a["gcounts"], a["gplanes"], self.n_found, w.kinematics, w.diffdrive,
            w.torque_mode, w.model, w.width, w.height, w.obstacles, walls, w.sensor,
            float(s.vision_radius), float(s.sensor_half_angle), float(s.sector_coverage_threshold),
            w.pad, a["block_free_div"], w.factor, a["sensed"], bool(s.line_of_sight),
        )  # fmt: skip
        names = ("planes", "gplanes", "gcounts", "quality", "gain_total")
        self.clear_args = (*(a[name] for name in names), *w.map_templates())
        for name, mine in zip(names, w.map_arrays(), strict=True):
            assert np.shares_memory(a[name], mine)  # the batch's arrays are the worlds' arrays
        g = w.gain
        self.account_args = (
            self.n_found, a["new"], a["counts"], a["mine_cells"], a["mine_finder"], a["mine_step"],
            self.mines_found, a["gain_total"], a["gain_gaussians"],
            a["gain_n_gaussians"], g.unit, float(s.vig_radius), float(s.vig_max_amplitude),
            g.scale, w.pad, w.factor, w.block_cells, a["planes"], a["gplanes"], a["positions"],
            float(s.collision_distance), a["coll"], a["collisions"], self.min_spacing,
        )  # fmt: skip

    def __getstate__(self) -> dict:
        # The worlds' arrays are views of ``arrays``: pickle the (K, ...) arrays once and rebuild
        # the views, rather than each view as a copy of its own (which would unlink the worlds).
        return {
            "args": (self.scenario, self.n_worlds, self.pad, self.global_size, self.parallel),
            "arrays": self.arrays,
            "rngs": [w.rng for w in self.worlds],
            "knowledge": [w.knowledge for w in self.worlds],
            "last_step": (self.mines_found, self.min_spacing, self.n_found),
        }

    def __setstate__(self, state: dict) -> None:
        self.__init__(*state["args"])
        for name, full in state["arrays"].items():
            self.arrays[name][...] = full
        for w, rng, knowledge in zip(self.worlds, state["rngs"], state["knowledge"], strict=True):
            w.rng = rng
            if knowledge is not None:
                knowledge.world = w
                w.knowledge = knowledge
        last = (self.mines_found, self.min_spacing, self.n_found)
        for mine, saved in zip(last, state["last_step"], strict=True):
            mine[...] = saved

    def threads(self, n_worlds: int) -> bool:
        """Whether a kernel over ``n_worlds`` worlds runs on numba's threads."""
        return self.parallel and n_worlds >= PARALLEL_WORLDS

    def _allocator(self, k: int):
        def array(name: str, shape: tuple, dtype) -> np.ndarray:
            full = self.arrays.get(name)
            if full is None:
                full = self.arrays[name] = np.zeros((self.n_worlds, *shape), dtype)
            return full[k]

        return array

    @property
    def nbytes(self) -> int:
        """Bytes of the worlds' state arrays (the shared read-only grids counted once)."""
        w = self.worlds[0]
        return sum(a.nbytes for a in self.arrays.values()) + w.free.nbytes + w.gain.static.nbytes

    def reset(self, worlds: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Start the next episode of each world ``worlds[j]`` from ``rngs[j]``: the draws world by
        world (start poses, mines), then the first sensing of all of them, from the start poses."""
        worlds = np.asarray(worlds, np.int64)
        for k, rng in zip(worlds, rngs, strict=True):
            # knowledge copies the cleared maps when it resets: clear them first, in Python
            self.worlds[k].begin_episode(rng, clear=self.python_step)
        self._move_and_sense(worlds, NO_CONTROLS, clear=not self.python_step)

    def step(self, controls: np.ndarray) -> BatchRecord:
        """Move every world's robots by ``controls`` (K, N, C) and sense from the new poses: the
        thesis's synchronous step. ``controls`` per robot: turn [rad] and speed [m], or
        holonomic vx, vy [m] and yaw [rad], or diffdrive's wheel torques [N m] with
        ``action_mode="torque"``. Returns the batch's record of the step."""
        self._move_and_sense(self._all, controls, clear=False)
        return self.record

    def _move_and_sense(self, worlds: np.ndarray, controls, clear: bool) -> None:
        run = run_worlds if self.threads(len(worlds)) else run_worlds_serial
        args = (self.clear_args, self.sense_args, self.account_args)
        if not (self.python_step or self.sector):  # one kernel call for the whole step
            run(worlds, controls, clear, True, *args, True)
            return
        run(worlds, controls, clear, False, *args, True)
        if self.sector:  # chance detections, from each world's generator in turn
            for k in worlds:
                self.n_found[k] += self.worlds[k].detect_mines_sector()
        run(worlds, NO_CONTROLS, False, True, *args, False)
        if self.python_step:  # each robot adds what it sensed, then robots in range exchange
            for k in worlds:
                self.worlds[k].knowledge.update()


@njit(cache=True, nogil=True)
def move_and_sense(
    k, controls, positions, headings, wheel_speeds, start, dist, blocked, distance, counts, new,
    planes, quality, mine_grid, mine_finder, gcounts, gplanes, n_found, kinematics, diffdrive,
    torque_mode, model, width, height, obstacles, walls, sensor, radius, half_angle, threshold,
    pad, block_free_div, factor, sensed, line_of_sight,
):  # fmt: skip
    """A step of world k up to the sensing; ``controls`` empty (``NO_CONTROLS``): the sensing
    alone, from the start poses (a reset's). A step's sensing visits only the cells its moves can
    bring into range (``K.sense``'s ``incremental``), from where the last sensing was made
    (``sensed``); with ``line_of_sight``, every unexplored cell of the footprint, each tested for
    line of sight."""
    # each world's own map (walls: (K, W, H) blocked cells, (K, 0, 0) on maps without walls;
    # block_free_div (K, G, G))
    walls_k = walls[k]
    moving = controls.shape[0] > 0
    if moving:
        start[k] = positions[k]
        if diffdrive:
            D.move_diffdrive(
                positions[k], headings[k], wheel_speeds[k], controls[k], torque_mode, model,
                D.SUBSTEPS, width, height, obstacles, walls_k, dist[k], blocked[k],
            )  # fmt: skip
        else:
            K.move(
                positions[k], headings[k], controls[k], kinematics, width, height, obstacles,
                dist[k], blocked[k],
            )  # fmt: skip
            if walls_k.shape[0] > 0:
                stop_at_walls(start[k], positions[k], walls_k, dist[k], blocked[k])
        distance[k] += dist[k]
        counts[k, 1] += 1
    new[k] = 0
    n_found[k] = K.sense(
        positions[k], headings[k], sensor, radius, half_angle, threshold, pad, planes[k],
        quality[k], mine_grid[k], mine_finder[k], new[k], gcounts[k], gplanes[k],
        block_free_div[k], factor, sensed[k], moving, line_of_sight,
    )  # fmt: skip
    sensed[k, :, :] = positions[k]


@njit(cache=True, nogil=True)
def account(
    k, n_found, new, counts, mine_cells, mine_finder, mine_step, mines_found, total, gaussians,
    n_gaussians, unit, vig_radius, vig_max, scale, pad, factor, block_cells, planes, gplanes,
    positions, collision_distance, coll, collisions, min_spacing,
):  # fmt: skip
    """``World._sense`` after the sensing, for world k: the explored count, the mines found this
    step and their information gain, collisions."""
    counts[k, 0] += new[k].sum()
    mines_found[k] = 0
    if n_found[k]:
        n_all, n_new = 0, 0
        for m in range(mine_finder.shape[1]):
            if mine_finder[k, m] >= 0:
                n_all += 1
                if mine_step[k, m] < 0:
                    n_new += 1
        found = np.empty((n_all, 2))
        fresh = np.empty((n_new, 2))
        a, b = 0, 0
        for m in range(mine_finder.shape[1]):
            if mine_finder[k, m] >= 0:
                found[a, 0], found[a, 1] = mine_cells[k, m, 0] + 0.5, mine_cells[k, m, 1] + 0.5
                a += 1
                if mine_step[k, m] < 0:
                    mine_step[k, m] = counts[k, 1]
                    mines_found[k, mine_finder[k, m]] += 1
                    fresh[b, 0], fresh[b, 1] = found[a - 1, 0], found[a - 1, 1]
                    b += 1
        box = np.empty(4, np.int64)
        if add_gaussians(
            total[k], gaussians[k], n_gaussians[k], found, fresh, counts[k, 0], unit, vig_radius,
            vig_max, box,
        ):  # fmt: skip
            quantise_gain(total[k], scale, pad, factor, block_cells, planes[k], gplanes[k], box)
    _, min_spacing[k] = K.pair_collisions(positions[k], collision_distance, coll[k])
    for i in range(coll.shape[1]):
        collisions[k, i] += coll[k, i] > 0


def _run_worlds(worlds, controls, clear, finish, clear_args, sense_args, account_args,
                sense):  # fmt: skip
    """For each world k in ``worlds``: its maps cleared (``clear``: a reset's), its robots moved
    by ``controls`` (``NO_CONTROLS``: a reset's first sensing) and sensed (``sense``), then, with
    ``finish``, the step's accounting (explored count, mines and their gain, collisions)."""
    for j in prange(len(worlds)):
        k = worlds[j]
        if clear:
            clear_maps(k, *clear_args)
        if sense:
            move_and_sense(k, controls, *sense_args)
        if finish:
            account(k, *account_args)


run_worlds, run_worlds_serial = parallel_and_serial(_run_worlds)
