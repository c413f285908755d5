"""Per-robot observations: an egocentric crop, the whole map downsampled, and a state vector.

The parts, for crop size S = ``obs_local_size`` and map size G = ``obs_global_size``: ``local``
uint8 (7, S, S), ``global`` uint8 (7, G, G), ``state`` float32 (7,). Image channels (uint8, channel-first), the same for ``local`` and ``global``:
``explored, frontier, gain, obstacles, mines_found, robots, own_cell``. In ``robots`` the other
robots are 255 and the robot itself 128; ``own_cell`` is 255 on the robot's own Voronoi cell.
The crop is axis-aligned and centred on the robot's cell (the heading is in ``state``); outside the
map reads as obstacle. The first five channels are copied straight from the world's padded planes,
which sensing keeps up to date, so building observations allocates one array per step and per key.
``state`` is ``STATE_FIELDS``: x / width, y / height, cos and sin of the heading, team coverage,
time left, fraction of mines found; each in [``STATE_LOW``, 1] (0 or -1 to 1).

With ``comm_range`` set, each robot reads its own knowledge (``mrcov_env.core.knowledge``): its
planes, the other robots where it last knew them, its Voronoi cell from those positions, and in
``state`` the coverage and mines that it knows of.

``Scenario.obs_mode`` chooses how the parts reach the robot (:class:`ObservationEncoder`), all of
them without loss except the image mode's 8-bit state:

- ``"dict"`` (default): ``Dict(local, global, state)`` as above, for SB3's ``MultiInputPolicy``
  (whose ``NatureCNN`` needs S, G >= 36) and mrcov's own agents.
- ``"flat"``: one float32 ``Box`` of ``7 S^2 + 7 G^2 + 7`` values: ``local / 255`` and
  ``global / 255`` flattened in C order (channel, row, column), then ``state``; bounds 0 to 1 for
  the images and -1 to 1 for the state. For every Box-only wrapper and MLP.
- ``"image"``: one uint8 channel-first ``Box`` (21, S, S) for stock CNNs (SB3's ``CnnPolicy``
  with S >= 36): channels 0-6 are ``local``; 7-13 are ``global`` in the top-left G x G corner,
  zero elsewhere (so G <= S is required); 14-20 are constant planes, one per state field, holding
  ``round((v - low) * 255 / (1 - low))`` with ``low`` its ``STATE_LOW`` (decode:
  ``low + q * (1 - low) / 255``, within (1 - low) / 510 of the true value).
"""

import math

import numpy as np
from gymnasium import spaces
from numba import njit, prange

from mrcov_env.core import World
from mrcov_env.core import kernels as K

CHANNELS = ("explored", "frontier", "gain", "obstacles", "mines_found", "robots", "own_cell")
ROBOTS, OWN_CELL = 5, 6
STATE_FIELDS = ("x", "y", "cos_heading", "sin_heading", "coverage", "time_left", "mines_found")
STATE_LOW = np.array((0, 0, -1, -1, 0, 0, 0), np.float32)  # each field's lower bound; upper: 1


class ObservationEncoder:
    """Lays out batches of the three parts as one ``obs_mode`` gives them; also used by the
    centralised env on the team's stacked parts (``state_low``: each state value's lower bound)."""

    def __init__(self, mode: str, local: spaces.Box, glob: spaces.Box, state_low: np.ndarray):
        self.mode = mode
        (c, s, _), (cg, g, _), f = local.shape, glob.shape, len(state_low)
        self._split = (c * s * s, c * s * s + cg * g * g)
        self._corner = (c, c + cg, g)
        self._low = np.asarray(state_low, np.float32)
        self._scale = np.float32(255.0) / (np.float32(1.0) - self._low)
        if mode == "dict":
            self.space = spaces.Dict(
                {"local": local, "global": glob, "state": spaces.Box(-1.0, 1.0, (f,), np.float32)}
            )
        elif mode == "flat":
            low = np.zeros(self._split[1] + f, np.float32)
            low[self._split[1] :] = -1.0
            self.space = spaces.Box(low, np.float32(1.0), dtype=np.float32)
        else:  # "image"; Scenario.validate checks the mode and G <= S
            self.space = spaces.Box(0, 255, (c + cg + f, s, s), np.uint8)

    def encode(self, local: np.ndarray, glob: np.ndarray, state: np.ndarray, out=None):
        """Batches (K, ...) of the parts -> ``{key: (K, ...)}`` or one (K, ...) array, fresh or
        written into ``out`` (a (K, ...) array of the mode's space: the batched env's buffers)."""
        if self.mode == "dict":
            return {"local": local, "global": glob, "state": state}
        k = len(local)
        if out is None:
            out = np.empty((k, *self.space.shape), self.space.dtype)
        if self.mode == "flat":
            a, b = self._split
            np.divide(local.reshape(k, -1), np.float32(255.0), out=out[:, :a])
            np.divide(glob.reshape(k, -1), np.float32(255.0), out=out[:, a:b])
            out[:, b:] = state
            return out
        c, cs, g = self._corner
        out[:, :c] = local
        out[:, c:cs, :g, :g] = glob
        out[:, c:cs, g:] = 0  # the map's channels outside its top-left corner
        out[:, c:cs, :g, g:] = 0
        q = np.clip(np.rint((state - self._low) * self._scale), 0, 255).astype(np.uint8)
        out[:, cs:] = q[:, :, None, None]
        return out


def robot_encoder(local_size: int, global_size: int, mode: str = "dict") -> ObservationEncoder:
    """One robot's encoder; its ``space`` is the robot's observation space in ``mode``."""
    n_ch = len(CHANNELS)
    local = spaces.Box(0, 255, (n_ch, local_size, local_size), np.uint8)
    glob = spaces.Box(0, 255, (n_ch, global_size, global_size), np.uint8)
    return ObservationEncoder(mode, local, glob, STATE_LOW)


def crop_origins(positions: np.ndarray, width: int, height: int, size: int) -> np.ndarray:
    """(N, 2) map cell at the crop's corner: the robot's cell minus half the crop."""
    cells = np.floor(positions).astype(np.int64)
    np.clip(cells, 0, (width - 1, height - 1), out=cells)
    return cells - size // 2


@njit(cache=True, nogil=True)
def _robots_and_own_cells(known, origins, width, height, out):
    """Fill the ``robots`` and ``own_cell`` channels of every robot's crop; robot i sees the
    others at ``known[i]`` (N, 2)."""
    n, _, size, _ = out.shape
    for i in range(n):
        x0, y0 = origins[i, 0], origins[i, 1]
        out[i, ROBOTS] = 0
        for j in range(n):
            a = min(max(int(math.floor(known[i, j, 0])), 0), width - 1) - x0
            b = min(max(int(math.floor(known[i, j, 1])), 0), height - 1) - y0
            if 0 <= a < size and 0 <= b < size:
                out[i, ROBOTS, a, b] = 128 if j == i else 255
        K.own_cell_crop(known[i], i, x0, y0, out[i, OWN_CELL])


@njit(cache=True, nogil=True)
def _copy_crop(planes, x0, y0, out):
    """The shared planes' S x S window at padded cell (x0, y0) into ``out``'s first channels, row
    by row (contiguous slices: numba's copy of a 3-D slice is slower)."""
    size = out.shape[1]
    for c in range(K.N_SHARED_PLANES):
        for a in range(size):
            out[c, a, :] = planes[c, x0 + a, y0 : y0 + size]


@njit(cache=True, nogil=True)
def _same_rows(known, i, j):
    for k in range(known.shape[1]):
        if known[i, k, 0] != known[j, k, 0] or known[i, k, 1] != known[j, k, 1]:
            return False
    return True


@njit(cache=True, nogil=True)
def _global(known, gplanes, factor, out):
    """Robot i's whole-map image from ``known[i]`` and ``gplanes[i]``, or ``gplanes[0]`` for
    every robot on the shared map (one block of planes: every robot knows the same positions, so
    the Voronoi labels are computed once)."""
    n, _, size, _ = out.shape
    shared = gplanes.shape[0] == 1
    labels = K.voronoi_labels(known[0], size, size, float(factor))
    for i in range(n):
        if i and not shared and not _same_rows(known, i, i - 1):  # a component knows alike
            labels = K.voronoi_labels(known[i], size, size, float(factor))
        # flat loops over contiguous memory: numba's multi-dimensional slice copies are slower
        src = gplanes[0 if shared else i].reshape(-1)
        dst = out[i].reshape(-1)
        for q in range(src.size):
            dst[q] = src[q]
        flat_labels = labels.reshape(-1)
        robots = out[i, ROBOTS].reshape(-1)
        own = out[i, OWN_CELL].reshape(-1)
        for q in range(flat_labels.size):
            robots[q] = 0
            own[q] = 255 if flat_labels[q] == i else 0
    for j in range(n):
        for i in range(n):
            a = min(int(known[j, i, 0] // factor), size - 1)
            b = min(int(known[j, i, 1] // factor), size - 1)
            out[j, ROBOTS, a, b] = max(out[j, ROBOTS, a, b], 128 if j == i else 255)


@njit(cache=True, nogil=True)
def fill_state(positions, headings, width, height, coverage, time_left, found, out):
    """``STATE_FIELDS`` of each robot into ``out`` (N, 7); ``coverage`` and ``found`` (fraction of
    the mines) per robot, ``time_left`` for all. One kernel for every path, so they agree to the bit."""
    for i in range(positions.shape[0]):
        out[i, 0] = positions[i, 0] / width
        out[i, 1] = positions[i, 1] / height
        out[i, 2] = math.cos(headings[i])
        out[i, 3] = math.sin(headings[i])
        out[i, 4] = coverage[i]
        out[i, 5] = time_left
        out[i, 6] = found[i]
        for f in range(out.shape[1]):
            out[i, f] = min(max(out[i, f], np.float32(-1.0)), np.float32(1.0))


@njit(cache=True, nogil=True)
def _crop_origin(x, size_extent, size):
    """The map cell at a crop's corner along one axis: the robot's cell minus half the crop."""
    return min(max(int(math.floor(x)), 0), size_extent - 1) - size // 2


def state_space(scenario) -> spaces.Box:
    """The space of one world's ``state()``: the whole-map planes (explored, frontier, gain,
    obstacles, mines found) in [0, 1], flattened, then each robot's (x / width, y / height, cos,
    sin): the centralised critic's input."""
    g = scenario.obs_global_size
    return spaces.Box(-1.0, 1.0, (5 * g * g + 4 * scenario.n_robots,), np.float32)


@njit(nogil=True, inline="always")
def _fill_state_row(k, positions, headings, gplanes, width, height, out):
    n_planes = gplanes.shape[1] * gplanes.shape[2] * gplanes.shape[3]
    flat = gplanes[k].ravel()
    for j in range(n_planes):
        out[k, j] = np.float32(flat[j]) / np.float32(255.0)
    for i in range(positions.shape[1]):
        pose = (
            positions[k, i, 0] / width,
            positions[k, i, 1] / height,
            math.cos(headings[k, i]),
            math.sin(headings[k, i]),
        )
        for f in range(4):
            v = np.float32(pose[f])
            out[k, n_planes + 4 * i + f] = min(max(v, np.float32(-1.0)), np.float32(1.0))


@njit(cache=True, nogil=True, parallel=True)
def fill_states(positions, headings, gplanes, width, height, out):
    """Every world's ``state()`` into ``out`` (K, 5 G^2 + 4 N), from (K, ...) world arrays."""
    for k in prange(out.shape[0]):
        _fill_state_row(k, positions, headings, gplanes, width, height, out)


@njit(cache=True, nogil=True)
def fill_states_serial(positions, headings, gplanes, width, height, out):
    """:func:`fill_states` in the calling thread (as ``observe_worlds_serial``)."""
    for k in range(out.shape[0]):
        _fill_state_row(k, positions, headings, gplanes, width, height, out)


@njit(nogil=True, inline="always")
def observe_world(
    k, positions, headings, planes, gplanes, counts, mine_finder, n_free, max_steps, factor,
    local, glob, state,
):  # fmt: skip
    """World k of a batch on its shared map: every robot's parts into rows ``k N .. k N + N - 1``
    of ``local``, ``glob`` and ``state``, from ``core.batch``'s (K, ...) world arrays (a single
    world is K = 1). Inlined into its callers: as a called function it runs 1.5x slower."""
    n = positions.shape[1]
    size = local.shape[2]
    pad = size // 2
    width = planes.shape[2] - 2 * pad
    height = planes.shape[3] - 2 * pad
    m_total = mine_finder.shape[1]
    rows = slice(k * n, (k + 1) * n)
    origins = np.empty((n, 2), np.int64)
    for i in range(n):
        ox = _crop_origin(positions[k, i, 0], width, size)
        oy = _crop_origin(positions[k, i, 1], height, size)
        origins[i, 0], origins[i, 1] = ox, oy
        _copy_crop(planes[k], ox + pad, oy + pad, local[k * n + i])
    known = np.empty((n, n, 2))
    for i in range(n):
        known[i] = positions[k]
    _robots_and_own_cells(known, origins, width, height, local[rows])
    _global(known, gplanes[k : k + 1], factor, glob[rows])
    n_found = 0
    for m in range(m_total):
        n_found += mine_finder[k, m] >= 0
    coverage = np.full(n, counts[k, 0] / n_free)
    found = np.full(n, n_found / m_total if m_total else 0.0)
    time_left = max(0.0, 1.0 - counts[k, 1] / max_steps)
    fill_state(positions[k], headings[k], width, height, coverage, time_left, found, state[rows])


@njit(cache=True, nogil=True, parallel=True)
def observe_worlds(
    worlds, positions, headings, planes, gplanes, counts, mine_finder, n_free, max_steps, factor,
    local, glob, state,
):  # fmt: skip
    """:func:`observe_world` for each world index in ``worlds``, in parallel."""
    for j in prange(len(worlds)):
        observe_world(
            worlds[j], positions, headings, planes, gplanes, counts, mine_finder, n_free,
            max_steps, factor, local, glob, state,
        )  # fmt: skip


@njit(cache=True, nogil=True)
def observe_worlds_serial(
    worlds, positions, headings, planes, gplanes, counts, mine_finder, n_free, max_steps, factor,
    local, glob, state,
):  # fmt: skip
    """:func:`observe_worlds` in the calling thread: a single env's or a few worlds' observation
    is too short to pay for waking numba's threads (up to milliseconds on a busy machine)."""
    for j in range(len(worlds)):
        observe_world(
            worlds[j], positions, headings, planes, gplanes, counts, mine_finder, n_free,
            max_steps, factor, local, glob, state,
        )  # fmt: skip


_WORLD_0 = np.zeros(1, np.int64)  # a single world is world 0 of a batch of one


class ObservationBuilder:
    """Builds every robot's observation from the world after a step."""

    def __init__(self, world: World):
        s = world.scenario
        if world.pad != s.obs_local_size // 2:
            raise ValueError(f"world.pad = {world.pad} must be obs_local_size / 2")
        self.world = world
        self.n = world.n
        self.local_size = s.obs_local_size
        self.global_size = world.global_size

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(local (N, C, S, S), global (N, C, G, G), state (N, F)) as fresh arrays."""
        w = self.world
        n, n_ch, size, g = self.n, len(CHANNELS), self.local_size, self.global_size
        local = np.empty((n, n_ch, size, size), np.uint8)
        glob = np.empty((n, n_ch, g, g), np.uint8)
        state = np.empty((n, len(STATE_FIELDS)), np.float32)
        if w.knowledge is None:  # the batch kernel on this world alone (K = 1)
            observe_worlds_serial(
                _WORLD_0, w.positions[None], w.headings[None], w.planes[None], w.gplanes[None],
                w._counts[None], w.mine_finder[None], w.n_free, w.scenario.max_steps, w.factor,
                local, glob, state,
            )  # fmt: skip
        else:
            self._build_known(local, glob, state)
        return local, glob, state

    def _build_known(self, local, glob, state) -> None:
        """Each robot from its own knowledge (``comm_range``)."""
        w = self.world
        s = w.scenario
        k, n, size = w.knowledge, self.n, self.local_size
        origins = crop_origins(w.positions, w.width, w.height, size)
        corners = origins + w.pad
        for i in range(n):  # each robot's own planes: numpy's strided copy is faster here
            x, y = corners[i]
            local[i, : K.N_SHARED_PLANES] = k.planes[i, :, x : x + size, y : y + size]
        _robots_and_own_cells(k.positions, origins, w.width, w.height, local)
        _global(k.positions, k.gplanes, w.factor, glob)
        found = k.mine_n / s.n_mines if s.n_mines else np.zeros(n)
        time_left = max(0.0, 1.0 - w.step_count / s.max_steps)
        fill_state(w.positions, w.headings, w.width, w.height, k.count / w.n_free, time_left,
                   found.astype(np.float64), state)  # fmt: skip
