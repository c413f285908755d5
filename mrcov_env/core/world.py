"""One world's state: robots, explored/frontier grids, mines, the gain field.

Pure state, no RL vocabulary; ``core.batch.WorldBatch`` steps it (alone or with others). The state that observations read lives in uint8 planes
padded by ``pad`` cells (so that crops are slices) and in a block-downsampled copy for the
whole-map observation; both are updated incrementally by the sensing kernel, never recomputed.
"""

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from mrcov_env.core import dynamics as D
from mrcov_env.core import kernels as K
from mrcov_env.core.gain import InformationGain, quantise_gain
from mrcov_env.core.generation import episode_map, map_walls, obstacle_mask, start_poses
from mrcov_env.core.geometry import sector_qualities
from mrcov_env.core.knowledge import Knowledge
from mrcov_env.core.line_of_sight import sees_cells
from mrcov_env.core.mines import place_mines
from mrcov_env.scenario import Scenario


def block_side(width: int, height: int, global_size: int) -> int:
    """Cells (metres) per side of one block of the whole-map image: ``global_size`` blocks per
    side cover the longer of the map's sides."""
    return math.ceil(max(width, height) / global_size)


class World:
    """Mutable world state. Create once per scenario, then ``reset(rng)`` and ``step(controls)``."""

    def __init__(
        self,
        scenario: Scenario,
        pad: int = 0,
        global_size: int = 32,
        arrays: Callable | None = None,
    ):
        """``arrays(name, shape, dtype)`` supplies every zeroed state array (default: fresh ones);
        ``core.batch.WorldBatch`` passes slices of its (K, ...) arrays, so K worlds share one
        struct-of-arrays layout that its kernels step at once."""
        self.scenario = scenario
        alloc = arrays or _fresh
        self.n = n = scenario.n_robots
        self.width, self.height = w, h = scenario.width, scenario.height
        self.pad = pad
        self.obstacles = np.array(scenario.obstacles, np.float64).reshape(-1, 3)
        # A generated map (map_generator) is drawn at each episode's begin into this world's own
        # arrays (free, walls, ...; _set_map); a fixed map is the scenario's, every episode.
        self.generated = scenario.map_generator is not None
        self._start = alloc("start", (n, 2), np.float64)  # positions before a step, for walls
        self._sensed = alloc("sensed", (n, 2), np.float64)  # where the last sensing was made
        self.sensor = K.SENSOR_SECTOR if scenario.sensor == "sector" else K.SENSOR_DISK
        self.kinematics = K.HOLONOMIC if scenario.kinematics == "holonomic" else K.UNICYCLE
        self.diffdrive = scenario.kinematics == "diffdrive"
        self.torque_mode = scenario.action_mode == "torque"
        self.model = D.model_array(scenario)

        self.planes = alloc("planes", (K.N_SHARED_PLANES, w + 2 * pad, h + 2 * pad), np.uint8)
        # accumulated sector coverage 1 - prod(1 - p); the disk sensor never reads it
        self.quality = alloc("quality", (w, h) if self.sensor == K.SENSOR_SECTOR else (1, 1), float)

        # Whole-map observation: blocks of factor x factor cells.
        self.global_size = g = global_size
        self.factor = f = block_side(w, h, g)
        self.gplanes = alloc("gplanes", (K.N_SHARED_PLANES, g, g), np.uint8)
        # The map and what is derived from it (_set_map): free cells per block (at least 1, the
        # explored image's divisor), the free-cell count, the map seed (-1: a fixed map), and the
        # blocked cells the motion stops at (the map file's or the generated map's; None without)
        self.block_free_div = alloc("block_free_div", (g, g), np.int64)
        self._n_free = alloc("n_free", (1,), np.int64)
        self._map_seed = alloc("map_seed", (1,), np.int64)
        has_walls = self.generated or scenario.map_file is not None
        self.walls = alloc("walls", (w, h), np.bool_) if has_walls else None
        free = ~obstacle_mask(scenario)  # a generated map's before its first episode: open
        if self.generated:
            self._free = alloc("free", (w, h), np.bool_)
            self.free = self._free.view()  # read-only; _set_map writes through _free
            self.free.flags.writeable = False
            walls = np.zeros((w, h), bool)
        else:
            walls = map_walls(scenario)
        self._set_map(free, walls, -1)
        self.gcounts = alloc("gcounts", (2, g, g), np.int64)  # explored, frontier cells per block

        self.gain = InformationGain(scenario, alloc)
        inside = np.zeros((f * g, f * g), bool)
        inside[:w, :h] = True
        self.block_cells = np.maximum(inside.reshape(g, f, g, f).sum(axis=(1, 3)), 1)
        self._refresh_gain_planes((0, w, 0, h))
        self._static_gain_planes = (self.interior(K.GAIN).copy(), self.gplanes[K.GAIN].copy())
        self.positions = alloc("positions", (n, 2), np.float64)
        self.headings = alloc("headings", (n,), np.float64)
        self.wheel_speeds = alloc("wheel_speeds", (n, 2), np.float64)  # (q'_R, q'_L), diffdrive
        self.distance = alloc("distance", (n,), np.float64)
        self.collisions = alloc("collisions", (n,), np.int64)  # cumulative robot-steps in collision
        m = scenario.n_mines
        self.mine_cells = alloc("mine_cells", (m, 2), np.int64)
        self.mine_grid = alloc("mine_grid", (w, h), np.int32)
        self.mine_grid.fill(-1)
        self.mine_finder = alloc("mine_finder", (m,), np.int64)  # robot that found it, or -1
        self.mine_step = alloc("mine_step", (m,), np.int64)  # step it was found at, or -1
        self._counts = alloc("counts", (2,), np.int64)  # explored cells, steps
        self.rng: np.random.Generator | None = None
        self._new = alloc("new", (n,), np.int64)
        self._dist = alloc("dist", (n,), np.float64)
        self._blocked = alloc("blocked", (n,), np.bool_)
        self._coll = alloc("coll", (n,), np.int64)
        # Each robot's own map under limited communication; None: the one shared map above.
        self.knowledge = None if scenario.comm_range is None else Knowledge(self)

    @property
    def explored_count(self) -> int:
        """Free cells explored so far."""
        return int(self._counts[0])

    @property
    def step_count(self) -> int:
        """Steps since the reset."""
        return int(self._counts[1])

    @property
    def blocked(self) -> np.ndarray:
        """(N,) bool, read-only: whose last move a wall, an obstacle or the map's edge cut short
        (False after a reset)."""
        view = self._blocked.view()
        view.flags.writeable = False
        return view

    # ------------------------------------------------------------------ lifecycle
    def begin_episode(self, rng: np.random.Generator, clear: bool = True) -> None:
        """A reset up to the first sensing: the draws from ``rng`` and the cleared state.
        ``clear=False`` leaves the map-sized arrays to :func:`clear_maps`, which
        ``core.batch.WorldBatch.reset`` runs with the first sensing, for many worlds at once."""
        s = self.scenario
        self.rng = rng
        if self.generated:  # this episode's map first, from its own stream (episode_map)
            drawn = episode_map(s, rng)
            self._set_map(drawn.free, drawn.walls, drawn.seed)
            self.positions[:], self.headings[:] = start_poses(s, rng, self.walls)
        else:
            self.positions[:], self.headings[:] = start_poses(s, rng)
        self.mine_grid[self.mine_cells[:, 0], self.mine_cells[:, 1]] = -1  # the last episode's
        self.mine_cells[:] = place_mines(s, rng, self.free if self.generated else None)
        self.mine_grid[self.mine_cells[:, 0], self.mine_cells[:, 1]] = np.arange(
            len(self.mine_cells)
        )
        self.mine_finder.fill(-1)
        self.mine_step.fill(-1)
        self.gain.n_gaussians[0] = 0
        self.distance[:] = 0.0
        self.wheel_speeds[:] = 0.0
        self.collisions[:] = 0
        self._counts[:] = 0
        self._dist[:] = 0.0
        self._blocked[:] = False
        if clear:
            clear_maps(0, *(a[None] for a in self.map_arrays()), *self.map_templates())
        if self.knowledge is not None:
            self.knowledge.reset()

    def _set_map(self, free: np.ndarray, walls: np.ndarray | None, seed: int) -> None:
        """Everything the world derives from its map, from ``free`` (bool (width, height): the
        cells robots may occupy) and ``walls`` (the map's blocked cells that the motion stops at,
        or None): ``free``, ``walls``, ``n_free``, the OBSTACLE planes (padded: outside the map
        reads as a wall; and the whole-map image's blocked share per block), ``block_free_div``
        and ``map_seed``. The one place they are computed: at construction, and for a generated
        map at each episode's begin (into this world's own arrays: a batch's kernels read slice
        k). Phi_static and its images do not depend on the map."""
        w, h, p, f = self.width, self.height, self.pad, self.factor
        if self.generated:
            self._free[...] = free
        else:  # the scenario's map, as computed at construction
            free.flags.writeable = False
            self.free = free
        if self.walls is not None:
            self.walls[...] = walls
        self._n_free[0] = np.count_nonzero(self.free)
        self._map_seed[0] = seed
        self.planes[K.OBSTACLE] = 255  # outside the map reads as a wall
        self.planes[K.OBSTACLE, p : p + w, p : p + h] = np.where(self.free, 0, 255)
        block_free = self.block_free
        self.gplanes[K.OBSTACLE] = (255 * (f * f - block_free)) // (f * f)
        self.block_free_div[...] = np.maximum(block_free, 1)

    @property
    def block_free(self) -> np.ndarray:
        """Free cells per block of the whole-map image, int64 (G, G) (a fresh array)."""
        w, h, f, g = self.width, self.height, self.factor, self.global_size
        free_padded = np.zeros((f * g, f * g), bool)
        free_padded[:w, :h] = self.free
        return free_padded.reshape(g, f, g, f).sum(axis=(1, 3)).astype(np.int64)

    @property
    def n_free(self) -> int:
        """Free cells of the current map: the coverage denominator."""
        return int(self._n_free[0])

    @property
    def map_seed(self) -> int | None:
        """The map seed of this episode's generated map (``core.generation.episode_map``); None
        for a fixed map (and for a generated one before its first episode)."""
        seed = int(self._map_seed[0])
        return None if seed < 0 else seed

    def map_arrays(self) -> tuple:
        """The map-sized state that :func:`clear_maps` clears (arrays of this world)."""
        return self.planes, self.gplanes, self.gcounts, self.quality, self.gain.total

    def map_templates(self) -> tuple:
        """What :func:`clear_maps` copies in: Phi_static and its two observation images."""
        return (self.gain.static, *self._static_gain_planes, self.pad)

    # ------------------------------------------------------------------ per-world sensing
    def detect_mines_sector(self) -> int:
        """Each unfound mine is found with probability 1 - prod_i(1 - p_i) (one draw per unfound
        mine, in mine order); returns how many were found.

        Only (robot, mine) pairs within the sensing radius are evaluated (``_sector_pairs``, the
        disk sensor's cell lookup); every other pair has p = 0, a factor of exactly 1 in the
        product, so the outcome and the draws are those of the dense robots x mines formula. With
        ``line_of_sight``, a robot that does not see the mine's cell centre has p = 0 too.
        """
        s = self.scenario
        idx = np.flatnonzero(self.mine_finder < 0)
        if len(idx) == 0:
            return 0
        local = np.full(len(self.mine_finder), -1, np.int64)
        local[idx] = np.arange(len(idx))
        args = (self.positions, s.vision_radius, self.mine_grid, local, self.mine_cells[idx])
        counts = _sector_pairs(*args, 0, self.n, None, None)
        miss = np.ones(len(idx))  # prod_i (1 - p_i)
        best = np.zeros(len(idx))  # the largest p_i and the first robot that has it
        finder = np.zeros(len(idx), np.int64)
        ch, sh = np.cos(self.headings), np.sin(self.headings)
        for lo, hi in _chunks(counts, _PAIR_CHUNK):
            robots = np.empty(int(counts[lo:hi].sum()), np.int64)
            mines = np.empty_like(robots)
            _sector_pairs(*args, lo, hi, robots, mines)
            d = self.mine_cells[idx[mines]] + 0.5 - self.positions[robots]
            p = sector_qualities(
                d[:, 0], d[:, 1], ch[robots], sh[robots], s.vision_radius, s.sensor_half_angle
            )
            if s.line_of_sight:  # a robot that does not see the mine's cell has p = 0
                k = np.flatnonzero(p > 0.0)
                seen = sees_cells(self.planes[K.OBSTACLE], self.pad, self.positions, robots[k],
                                  self.mine_cells[idx[mines[k]]])  # fmt: skip
                p[k[~seen]] = 0.0
            _accumulate(robots, mines, p, miss, best, finder)
        hit = self.rng.random(len(idx)) < 1.0 - miss
        for m, f in zip(idx[hit], finder[hit], strict=True):
            self.mine_finder[m] = f
            ix, iy = self.mine_cells[m]
            self.planes[K.MINES, ix + self.pad, iy + self.pad] = 255
            self.gplanes[K.MINES, ix // self.factor, iy // self.factor] = 255
        return int(hit.sum())

    def _refresh_gain_planes(self, box) -> None:
        """Requantise Phi into the observation planes inside ``box`` = (ix0, ix1, iy0, iy1)."""
        g, args = self.gain, (self.pad, self.factor, self.block_cells, self.planes, self.gplanes)
        quantise_gain(g.total, g.scale, *args, np.asarray(box, np.int64))  # as every caller

    # ------------------------------------------------------------------ derived state
    @property
    def coverage(self) -> float:
        """Explored fraction of the free cells."""
        return self.explored_count / self.n_free

    @property
    def n_mines_found(self) -> int:
        return int(np.count_nonzero(self.mine_finder >= 0))

    def interior(self, plane: int) -> np.ndarray:
        """The map part of a padded plane (a view)."""
        p = self.pad
        return self.planes[plane, p : p + self.width, p : p + self.height]


@njit(cache=True, nogil=True)
def clear_maps(k, planes, gplanes, gcounts, quality, total, static, gain_plane, gain_gplane, pad):
    """World k's maps at the start of an episode: nothing explored, no frontier, no mine found,
    Phi = Phi_static (and its images), no sector coverage; the obstacle planes stay."""
    for p in (K.EXPLORED, K.FRONTIER, K.MINES):
        planes[k, p] = 0
        gplanes[k, p] = 0
    gcounts[k] = 0
    quality[k] = 0.0
    total[k] = static
    w, h = gain_plane.shape
    planes[k, K.GAIN, pad : pad + w, pad : pad + h] = gain_plane
    gplanes[k, K.GAIN] = gain_gplane


def _fresh(name: str, shape: tuple, dtype) -> np.ndarray:
    return np.zeros(shape, dtype)


# ---------------------------------------------------------------------- sector mine detection
_PAIR_CHUNK = 1 << 22  # (robot, mine) pairs evaluated at once: bounds the temporary arrays


@njit(cache=True)
def _sector_pairs(positions, radius, mine_grid, local, cells, lo, hi, robots, mines):
    """(robot, unfound mine) pairs of robots ``lo .. hi - 1`` with the mine's centre within about
    ``radius`` (a slightly larger disk: the exact test is the quality's own), robot by robot.

    With ``robots`` None, returns each robot's pair count; otherwise fills ``robots`` and
    ``mines`` (indices into ``cells``, the unfound mines). A robot scans the cells of its box
    through ``mine_grid`` (``local`` maps a mine to its index in ``cells``, -1 when found), or
    the unfound mines when there are fewer of those than cells in the box.
    """
    width, height = mine_grid.shape
    r2 = radius * radius * (1.0 + 1e-9)
    counts = np.zeros(hi - lo, np.int64)
    k = 0
    for i in range(lo, hi):
        x, y = positions[i, 0], positions[i, 1]
        ix0 = max(0, int(math.floor(x - radius - 0.5)))
        ix1 = min(width - 1, int(math.ceil(x + radius - 0.5)))
        iy0 = max(0, int(math.floor(y - radius - 0.5)))
        iy1 = min(height - 1, int(math.ceil(y + radius - 0.5)))
        if ix0 > ix1 or iy0 > iy1:
            continue
        if (ix1 - ix0 + 1) * (iy1 - iy0 + 1) <= len(cells):
            for ix in range(ix0, ix1 + 1):
                dx = ix + 0.5 - x
                for iy in range(iy0, iy1 + 1):
                    dy = iy + 0.5 - y
                    m = mine_grid[ix, iy]
                    if m < 0 or local[m] < 0 or dx * dx + dy * dy > r2:
                        continue
                    if robots is not None:
                        robots[k], mines[k] = i, local[m]
                    k += 1
                    counts[i - lo] += 1
        else:
            for j in range(len(cells)):
                dx = cells[j, 0] + 0.5 - x
                dy = cells[j, 1] + 0.5 - y
                if dx * dx + dy * dy > r2:
                    continue
                if robots is not None:
                    robots[k], mines[k] = i, j
                k += 1
                counts[i - lo] += 1
    return counts


def _chunks(counts: np.ndarray, size: int):
    """Consecutive robot ranges [lo, hi) with about ``size`` pairs each (at least one robot)."""
    lo, total = 0, 0
    for i, c in enumerate(counts):
        if total and total + c > size:
            yield lo, i
            lo, total = i, 0
        total += c
    if total:
        yield lo, len(counts)


@njit(cache=True)
def _accumulate(robots, mines, p, miss, best, finder):
    """Per mine, in robot order: ``miss *= 1 - p`` and the first robot with the largest p."""
    for k in range(len(p)):
        j = mines[k]
        miss[j] *= 1.0 - p[k]
        if p[k] > best[j]:
            best[j] = p[k]
            finder[j] = robots[k]
