"""Per-robot knowledge under limited communication (``Scenario.comm_range``).

Each robot keeps its own copy of the observation planes (explored, frontier, gain, obstacles, mines
found; padded and block-downsampled like the world's), the mines it knows, its own information-gain
field Phi (VIG, from the mines it knows) and the last known position of every robot with the step it
was seen. The world keeps the ground truth for metrics; this module only ever adds what a robot has
sensed itself or received at an exchange.

A robot learns a cell by sensing it (a truly explored cell inside its footprint, with a positive
quality for the sector sensor and, with ``line_of_sight``, in its sight) or from a teammate. What it has learned itself goes into its *own
log* (cells and mines in the order it first knew them), so a robot's knowledge is always the union
of a prefix of every robot's own log: the prefix lengths form a vector clock, ``clock[i, k]``. An
exchange is an element-wise maximum of the clocks over the robots that talk (a connected component
of the link graph (robots within ``comm_range`` whose ``Scenario.radio`` link is up,
``core.radio``) with ``comm_hops`` None, else ``comm_hops`` rounds between direct neighbours),
and applying it replays only the log entries between the old and the new clock: a merge costs what
the robot did not know, never the map. Start poses are known to all (the team is deployed together).
"""

import math

import numpy as np
from numba import njit

from mrcov_env.core import kernels as K
from mrcov_env.core.gain import InformationGain, quantise_gain
from mrcov_env.core.geometry import footprint_box, sector_quality_at
from mrcov_env.core.line_of_sight import MEMO, sees
from mrcov_env.core.radio import RADIO_DISK, RADIO_MODELS
from mrcov_env.core.radio import links as radio_links


class Knowledge:
    """What each robot of a ``World`` knows; created by the world when ``comm_range`` is set."""

    def __init__(self, world):
        s = world.scenario
        n, w, h = world.n, world.width, world.height
        self.world = world
        self.n = n
        self.range2 = float(s.comm_range) ** 2
        self.every = s.comm_every
        self.loss = s.comm_loss
        self.hops = 0 if s.comm_hops is None else s.comm_hops  # 0: connected components
        self.planes = np.empty((n, *world.planes.shape), np.uint8)
        self.gplanes = np.empty((n, *world.gplanes.shape), np.uint8)
        self.gcounts = np.zeros((n, *world.gcounts.shape), np.int64)
        self.count = np.zeros(n, np.int64)  # cells each robot knows
        self.log = np.zeros((n, w * h), np.int32)  # own log of cells, as ix * height + iy
        self.log_len = np.zeros(n, np.int64)
        self.clock = np.zeros((n, n), np.int64)
        self.gains = [InformationGain(s) for _ in range(n)]  # Phi_static: one shared copy
        self.positions = np.zeros((n, n, 2))  # positions[i, j]: where robot i last knew robot j
        self.headings = np.zeros((n, n))  # ... its heading then
        self.seen = np.zeros((n, n), np.int64)  # ... and the step it was there
        self.links = np.zeros((n, n), np.bool_)  # who exchanged with whom this step
        self.redundant_steps = np.zeros(n, np.int64)  # robot-steps that sensed only known cells
        self._mines(0)

    def _mines(self, m: int) -> None:
        n = self.n
        self.mines = np.full((n, m), -1, np.int64)  # >= 0: robot i knows mine m
        self.mine_log = np.zeros((n, m), np.int64)  # own log of mines
        self.mine_log_len = np.zeros(n, np.int64)
        self.mine_clock = np.zeros((n, n), np.int64)
        self.mine_seq = np.zeros((n, m), np.int64)  # every mine each robot knows, in learning order
        self.mine_n = np.zeros(n, np.int64)

    def reset(self) -> None:
        """Forget everything but the map and the start poses (called before the first sensing)."""
        w = self.world
        self.planes[:] = w.planes
        self.gplanes[:] = w.gplanes
        self.gcounts[:] = 0
        self.count[:] = 0
        self.log_len[:] = 0
        self.clock[:] = 0
        if self.mines.shape[1] != len(w.mine_cells):
            self._mines(len(w.mine_cells))
        self.mines.fill(-1)
        self.mine_log_len[:] = 0
        self.mine_clock[:] = 0
        self.mine_n[:] = 0
        for g in self.gains:
            g.reset()
        self.positions[:] = w.positions[None]
        self.headings[:] = w.headings[None]
        self.seen[:] = 0
        self.links[:] = False
        self.redundant_steps[:] = 0

    def update(self) -> None:
        """After the world sensed: each robot adds what it sensed (with ``line_of_sight``, only
        the cells it sees), then robots whose link is up (``core.radio``) exchange (every
        ``comm_every`` steps; each link down with probability ``comm_loss``)."""
        w = self.world
        s = w.scenario
        before, logged = self.mine_n.copy(), self.log_len.copy()
        _sense_known(
            w.positions,
            w.headings,
            w.sensor,
            s.vision_radius,
            s.sensor_half_angle,
            w.pad,
            w.planes,
            self.planes,
            w.mine_grid,
            w.sensor == K.SENSOR_DISK,
            self.mines,
            self.count,
            self.gcounts,
            self.gplanes,
            w.block_free_div,
            w.factor,
            self.log,
            self.log_len,
            self.mine_log,
            self.mine_log_len,
            self.mine_seq,
            self.mine_n,
            bool(s.line_of_sight),
        )
        if w.sensor == K.SENSOR_SECTOR:  # the finder of a mine found by chance knows it
            for m in np.flatnonzero(w.mine_step == w.step_count):
                f = int(w.mine_finder[m])
                if self.mines[f, m] < 0:
                    self.mine_log[f, self.mine_log_len[f]] = m
                    self.mine_log_len[f] += 1
                    _learn_mine(f, m, f, w.mine_cells, w.pad, w.factor, self.planes,
                                self.gplanes, self.mines, self.mine_seq, self.mine_n)  # fmt: skip
        self.redundant_steps += (self.log_len > logged) & (w._new == 0)
        n = self.n
        idx = np.arange(n)
        self.positions[idx, idx] = w.positions
        self.headings[idx, idx] = w.headings
        self.seen[idx, idx] = w.step_count
        self.clock[idx, idx] = self.log_len
        self.mine_clock[idx, idx] = self.mine_log_len
        self.links[:] = False
        if w.step_count % self.every == 0 and n > 1:
            self._exchange()
        for i in np.flatnonzero(self.mine_n > before):
            self._update_gain(int(i), int(before[i]))

    def _exchange(self) -> None:
        w = self.world
        s = w.scenario
        model = RADIO_MODELS[s.radio]
        if model == RADIO_DISK:
            links = _in_range(w.positions, self.range2)
        else:  # through the world's obstacle plane: walls and obstacles (core.radio)
            radio = (float(s.radio_tx_power_dbm), float(s.radio_frequency_ghz) * 1e9,
                     float(s.radio_wall_loss_db), float(s.radio_sensitivity_dbm))  # fmt: skip
            links = radio_links(w.positions, model, self.range2, w.planes[K.OBSTACLE], w.pad,
                                *radio)  # fmt: skip
        if self.loss > 0.0:
            iu, ju = np.nonzero(np.triu(links, 1))
            down = w.rng.random(len(iu)) < self.loss
            links[iu[down], ju[down]] = links[ju[down], iu[down]] = False
        self.links[:] = links
        clock, mine_clock = self.clock.copy(), self.mine_clock.copy()
        _relay(links, self.hops, clock, mine_clock, self.positions, self.headings, self.seen)
        _apply(
            clock,
            self.clock,
            self.log,
            w.height,
            w.pad,
            self.planes,
            w.mine_grid,
            self.mines,
            self.count,
            self.gcounts,
            self.gplanes,
            w.block_free_div,
            w.factor,
            mine_clock,
            self.mine_clock,
            self.mine_log,
            w.mine_cells,
            self.mine_seq,
            self.mine_n,
        )

    def _update_gain(self, i: int, before: int) -> None:
        w = self.world
        known = w.mine_cells[self.mine_seq[i, : self.mine_n[i]]] + 0.5
        g = self.gains[i]
        box = g.update(known, known[before:], int(self.count[i]))
        if box is not None:
            quantise_gain(g.total, g.scale, w.pad, w.factor, w.block_cells, self.planes[i],
                          self.gplanes[i], box)  # fmt: skip

    # ------------------------------------------------------------------ one robot's view
    def interior(self, i: int, plane: int) -> np.ndarray:
        """The map part of robot i's padded plane (a view)."""
        w = self.world
        p = w.pad
        return self.planes[i, plane, p : p + w.width, p : p + w.height]

    def coverage(self, i: int) -> float:
        """The fraction of the free cells that robot i knows to be explored."""
        return int(self.count[i]) / self.world.n_free

    @property
    def redundant_cells(self) -> int:
        """Cells sensed anew by a robot that a teammate had already explored: every robot's own
        log counts the cells it explored without knowing of them, the truth counts each once."""
        return int(self.log_len.sum()) - self.world.explored_count

    @property
    def nbytes(self) -> int:
        """Memory held for the per-robot knowledge, in bytes."""
        arrays = [v for v in vars(self).values() if isinstance(v, np.ndarray)]
        gains = sum(g.total.nbytes for g in self.gains) + self.gains[0].static.nbytes
        return sum(a.nbytes for a in arrays) + gains


# ---------------------------------------------------------------------- kernels
@njit(cache=True, nogil=True)
def _learn_mine(i, m, source, mine_cells, pad, factor, planes, gplanes, mines, mine_seq, mine_n):
    mines[i, m] = source
    ix, iy = mine_cells[m, 0], mine_cells[m, 1]
    planes[i, K.MINES, ix + pad, iy + pad] = 255
    gplanes[i, K.MINES, ix // factor, iy // factor] = 255
    mine_seq[i, mine_n[i]] = m
    mine_n[i] += 1


@njit(cache=True, nogil=True)
def _sense_known(
    positions,
    headings,
    sensor,
    radius,
    half_angle,
    pad,
    truth,
    planes,
    mine_grid,
    find_mines,
    mines,
    count,
    gcounts,
    gplanes,
    gfree,
    factor,
    log,
    log_len,
    mine_log,
    mine_log_len,
    mine_seq,
    mine_n,
    line_of_sight,
):
    """Each robot adds the truly explored cells of its footprint (``kernels.sense``'s bounds;
    sector: where its quality is positive; ``line_of_sight``: that it sees) that it did not know,
    to its map and its own log."""
    width, height = mine_grid.shape
    r2 = radius * radius
    obstacle = truth[K.OBSTACLE]
    memo = np.full((MEMO, 4), -1, np.int64)
    for i in range(positions.shape[0]):
        memo[:] = -1
        x, y = positions[i, 0], positions[i, 1]
        ch, sh = math.cos(headings[i]), math.sin(headings[i])
        ix0, ix1, iy0, iy1 = footprint_box(x, y, radius, width, height)
        mine = mines[i]
        for ix in range(ix0, ix1 + 1):
            dx = ix + 0.5 - x
            for iy in range(iy0, iy1 + 1):
                dy = iy + 0.5 - y
                if dx * dx + dy * dy > r2:
                    continue
                if truth[K.EXPLORED, ix + pad, iy + pad] == 0:
                    continue
                if planes[i, K.EXPLORED, ix + pad, iy + pad] != 0:
                    continue
                if (
                    sensor == K.SENSOR_SECTOR
                    and sector_quality_at(dx, dy, ch, sh, radius, half_angle) <= 0.0
                ):
                    continue
                if line_of_sight and not sees(obstacle, pad, x, y, ix, iy, memo):
                    continue
                found = K._mark_explored(ix, iy, i, pad, planes[i], mine_grid, find_mines, mine,
                                         count, gcounts[i], gplanes[i], gfree, factor)  # fmt: skip
                log[i, log_len[i]] = ix * height + iy
                log_len[i] += 1
                if found:
                    m = mine_grid[ix, iy]
                    mine_log[i, mine_log_len[i]] = m
                    mine_log_len[i] += 1
                    mine_seq[i, mine_n[i]] = m
                    mine_n[i] += 1


@njit(cache=True, nogil=True)
def _in_range(positions, range2):
    n = positions.shape[0]
    links = np.zeros((n, n), np.bool_)
    for i in range(n):
        for j in range(i + 1, n):
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            if dx * dx + dy * dy <= range2:
                links[i, j] = links[j, i] = True
    return links


@njit(cache=True, nogil=True)
def components(links):
    """Connected-component label of every robot (labels in order of their lowest member)."""
    n = links.shape[0]
    label = np.full(n, -1, np.int64)
    stack = np.empty(n, np.int64)
    c = 0
    for s in range(n):
        if label[s] >= 0:
            continue
        label[s] = c
        top = 0
        stack[0] = s
        top = 1
        while top > 0:
            top -= 1
            u = stack[top]
            for v in range(n):
                if links[u, v] and label[v] < 0:
                    label[v] = c
                    stack[top] = v
                    top += 1
        c += 1
    return label


@njit(cache=True, nogil=True)
def _relay(links, hops, clock, mine_clock, positions, headings, seen):
    """Element-wise maxima in place: over each connected component (``hops`` 0) or ``hops``
    synchronous rounds between direct neighbours; a pose comes from whoever saw it last."""
    n = links.shape[0]
    if hops == 0:
        label = components(links)
        for c in range(label.max() + 1):
            for k in range(n):
                best_c, best_m, best_s, who = 0, 0, -1, -1
                for i in range(n):
                    if label[i] != c:
                        continue
                    best_c = max(best_c, clock[i, k])
                    best_m = max(best_m, mine_clock[i, k])
                    if seen[i, k] > best_s:
                        best_s, who = seen[i, k], i
                for i in range(n):
                    if label[i] == c:
                        clock[i, k] = best_c
                        mine_clock[i, k] = best_m
                        seen[i, k] = best_s
                        positions[i, k, 0] = positions[who, k, 0]
                        positions[i, k, 1] = positions[who, k, 1]
                        headings[i, k] = headings[who, k]
        return
    for _ in range(hops):
        c0, m0, p0, s0 = clock.copy(), mine_clock.copy(), positions.copy(), seen.copy()
        h0 = headings.copy()
        for i in range(n):
            for j in range(n):
                if not links[i, j]:
                    continue
                for k in range(n):
                    clock[i, k] = max(clock[i, k], c0[j, k])
                    mine_clock[i, k] = max(mine_clock[i, k], m0[j, k])
                    if s0[j, k] > seen[i, k]:
                        seen[i, k] = s0[j, k]
                        positions[i, k, 0] = p0[j, k, 0]
                        positions[i, k, 1] = p0[j, k, 1]
                        headings[i, k] = h0[j, k]


@njit(cache=True, nogil=True)
def _apply(
    clock,
    old_clock,
    log,
    height,
    pad,
    planes,
    mine_grid,
    mines,
    count,
    gcounts,
    gplanes,
    gfree,
    factor,
    mine_clock,
    old_mine_clock,
    mine_log,
    mine_cells,
    mine_seq,
    mine_n,
):
    """Replay, for every robot i and origin k, k's own log between i's old and new clock."""
    n = clock.shape[0]
    for i in range(n):
        for k in range(n):
            if k == i:
                continue
            for e in range(old_clock[i, k], clock[i, k]):
                c = log[k, e]
                ix, iy = c // height, c % height
                if planes[i, K.EXPLORED, ix + pad, iy + pad] == 0:
                    K._mark_explored(ix, iy, i, pad, planes[i], mine_grid, np.bool_(False),
                                     mines[i], count, gcounts[i], gplanes[i], gfree,
                                     factor)  # fmt: skip
            old_clock[i, k] = clock[i, k]
            for e in range(old_mine_clock[i, k], mine_clock[i, k]):
                m = mine_log[k, e]
                if mines[i, m] < 0:
                    _learn_mine(i, m, k, mine_cells, pad, factor, planes, gplanes, mines,
                                mine_seq, mine_n)  # fmt: skip
            old_mine_clock[i, k] = mine_clock[i, k]
