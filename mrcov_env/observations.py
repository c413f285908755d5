"""Per-robot observations: an egocentric crop, the whole map downsampled, a state vector, and,
where the scenario asks for them, where the nearest frontier is (the observation contract).

Sizes, for the crop's side S = ``obs_local_size`` metres, its cell ``c = obs_local_cell`` metres,
the map image's G = ``obs_global_size`` blocks and its pooling ``p = obs_global_cell``: ``local``
uint8 (7, S / c, S / c), ``global`` uint8 (7, G / p, G / p), ``state`` float32 (7,). Image channels
(uint8, channel-first), the same for ``local`` and ``global`` (:data:`CHANNELS`, their indices
:data:`EXPLORED` ... :data:`OWN_CELL`): ``explored, frontier, gain, obstacles, mines_found, robots,
own_cell``. In ``robots`` the other robots are 255 and the robot itself 128; ``own_cell`` is 255
on the robot's own Voronoi cell. The crop is axis-aligned and centred on the robot's cell (the
heading is in ``state``); outside the map reads as obstacle. At c = 1 (the default) a crop cell is
a map cell and the first five channels are the world's padded planes; at c > 1 each crop cell is
the max over its c x c map cells -- exactly the block max of the 1 m crop (a single frontier, mine
or robot cell stays visible) -- and the map image's cell is the max over p x p of its G x G blocks.
Every coarse image is built from the world directly (the own cell as one interval per crop column,
:func:`~mrcov_env.core.kernels.own_intervals`; the map image's planes and Voronoi labels once per world), never at 1 m
first. ``state`` is ``STATE_FIELDS``: x / width, y / height, cos and sin of the heading, team
coverage, time left, fraction of mines found; each in [``STATE_LOW``, 1] (0 or -1 to 1).

With ``obs_frontier`` the observation also holds ``frontier`` (float32 (8,), :data:`FRONTIER_KEY`)
and with ``obs_mine_frontier`` ``mine_frontier`` (float32 (5,), :data:`MINE_KEY`): where the nearest
frontier cell of the robot's own Voronoi cell and of the whole map are, and the nearest own-cell
frontier cell beside a found mine (:func:`frontier_features`, :func:`mine_features`). They are
searched on the 1 m crop and the G x G map image whatever the cells, so their values do not depend
on ``obs_local_cell`` / ``obs_global_cell``; the learned policy reads them (``agents.observation.view``).
With ``obs_frontier_path``, ``frontier_path`` (float32 (8,), :data:`FRONTIER_PATH_KEY`) has the same
layout for the nearest frontier cells *along free paths* on the whole 1 m map, of the robot's
geodesic Voronoi cell and at all: the direction of the path's first straight leg and the path's
length (``mrcov_env.core.paths``; on a map with no blocked cell, the ``frontier`` key's values).
With ``obs_contact``, ``contact`` (float32 (1,), :data:`CONTACT_KEY`) is 1 where the robot's last
move was cut short by a wall, an obstacle or the map's edge (a bumper), else 0: a robot pressed
against a wall sees nearly what a free one sees at the learner's coarse cells, and a policy that
cannot tell them apart can stay there (BENCHMARKS.md §5.1).

With ``comm_range`` set, each robot reads its own knowledge (``mrcov_env.core.knowledge``): its
planes, the other robots where it last knew them, its Voronoi cell from those positions, and in
``state`` the coverage and mines that it knows of (built at 1 m, then pooled: the same values).

``Scenario.obs_mode`` chooses how the parts reach the robot (:class:`ObservationEncoder`), all of
them without loss except the image mode's 8-bit state (S' = S / c, G' = G / p below):

- ``"dict"`` (default): ``Dict(local, global, state[, frontier][, mine_frontier][, frontier_path])``, for
  SB3's ``MultiInputPolicy`` (whose ``NatureCNN`` needs S', G' >= 36) and mrcov's own agents.
- ``"flat"``: one float32 ``Box`` of ``7 S'^2 + 7 G'^2 + 7`` values: ``local / 255`` and
  ``global / 255`` flattened in C order (channel, row, column), then ``state``; bounds 0 to 1 for
  the images and -1 to 1 for the state. For every Box-only wrapper and MLP.
- ``"image"``: one uint8 channel-first ``Box`` (21, S', S') for stock CNNs (SB3's ``CnnPolicy``
  with S' >= 36): channels 0-6 are ``local``; 7-13 are ``global`` in the top-left G' x G' corner,
  zero elsewhere (so G' <= S' is required); 14-20 are constant planes, one per state field, holding
  ``round((v - low) * 255 / (1 - low))`` with ``low`` its ``STATE_LOW`` (decode:
  ``low + q * (1 - low) / 255``, within (1 - low) / 510 of the true value).

The frontier keys exist in the dict mode only.
"""

import math

import numpy as np
from gymnasium import spaces
from numba import config as numba_config
from numba import njit, prange

from mrcov_env.core import World
from mrcov_env.core import kernels as K
from mrcov_env.core.jit import parallel_and_serial
from mrcov_env.core.paths import frontier_paths, path_scratch, scratch_row
from mrcov_env.core.world import block_side

# ---------------------------------------------------------------------- the observation contract
CHANNELS = ("explored", "frontier", "gain", "obstacles", "mines_found", "robots", "own_cell")
EXPLORED, FRONTIER, GAIN, OBSTACLES, MINES_FOUND, ROBOTS, OWN_CELL = range(len(CHANNELS))
MAP_PLANES = K.N_SHARED_PLANES  # channels 0 .. 4 are the world's planes, in the world's order
if (K.EXPLORED, K.FRONTIER, K.GAIN, K.OBSTACLE, K.MINES, MAP_PLANES) != (
    EXPLORED, FRONTIER, GAIN, OBSTACLES, MINES_FOUND, ROBOTS
):  # fmt: skip
    raise ImportError("mrcov_env.observations.CHANNELS no longer follows the world's planes")
STATE_FIELDS = ("x", "y", "cos_heading", "sin_heading", "coverage", "time_left", "mines_found")
STATE_LOW = np.array((0, 0, -1, -1, 0, 0, 0), np.float32)  # each field's lower bound; upper: 1
# The observation's keys in obs_mode="dict" (the frontier keys where the scenario asks for them).
LOCAL_KEY, GLOBAL_KEY, STATE_KEY = "local", "global", "state"
FRONTIER_KEY, MINE_KEY, FRONTIER_PATH_KEY = "frontier", "mine_frontier", "frontier_path"
FRONTIER_SPACE = spaces.Box(-1.0, 1.0, (8,), np.float32)
CONTACT_KEY = "contact"
CONTACT_SPACE = spaces.Box(0.0, 1.0, (1,), np.float32)
MINE_SPACE = spaces.Box(-1.0, 1.0, (5,), np.float32)
MINE_REACH = 20.0  # m: a frontier cell this close to a found mine is "beside a find"
_NO_FEATURES = (np.zeros((0, 8), np.float32), np.zeros((0, 5), np.float32),
                np.zeros((0, 8), np.float32))  # fmt: skip
# no frontier_path key, no floods: a row per thread still splits the worlds (_observe_worlds)
_NO_SCRATCH = path_scratch(0, 0, numba_config.NUMBA_NUM_THREADS)


def observed_sizes(scenario) -> tuple[int, int]:
    """(S', G'): the sides of the ``local`` and ``global`` images the scenario's robots get."""
    return (scenario.obs_local_size // scenario.obs_local_cell,
            scenario.obs_global_size // scenario.obs_global_cell)  # fmt: skip


def extra_keys(scenario) -> dict[str, spaces.Box]:
    """The 1-D keys beside the images and ``state`` that the scenario's observation holds
    (``obs_frontier``, ``obs_mine_frontier``, ``obs_frontier_path``, ``obs_contact``), by name."""
    keys = {}
    if scenario.obs_frontier:
        keys[FRONTIER_KEY] = FRONTIER_SPACE
    if scenario.obs_mine_frontier:
        keys[MINE_KEY] = MINE_SPACE
    if scenario.obs_frontier_path:
        keys[FRONTIER_PATH_KEY] = FRONTIER_SPACE
    if scenario.obs_contact:
        keys[CONTACT_KEY] = CONTACT_SPACE
    return keys


def frontier_geometry(scenario) -> tuple[float, float, float]:
    """``(width, height, block side)`` in metres: what :func:`frontier_features` and
    :func:`mine_features` need beyond the observation (the block side of the G x G map image,
    as ``mrcov_env.core.World`` sizes it)."""
    side = block_side(scenario.width, scenario.height, scenario.obs_global_size)
    return float(scenario.width), float(scenario.height), float(side)


class ObservationEncoder:
    """Lays out batches of the parts as one ``obs_mode`` gives them; also used by the
    centralised env on the team's stacked parts (``state_low``: each state value's lower bound;
    ``extra``: further 1-D keys of the dict mode, the frontier keys)."""

    def __init__(
        self,
        mode: str,
        local: spaces.Box,
        glob: spaces.Box,
        state_low: np.ndarray,
        extra: dict[str, spaces.Box] | None = None,
    ):
        self.mode = mode
        (c, s, _), (cg, g, _), f = local.shape, glob.shape, len(state_low)
        self.extra = dict(extra or {})
        if self.extra and mode != "dict":  # Scenario.validate says so first
            raise ValueError(f"the keys {sorted(self.extra)} exist in obs_mode='dict' only")
        self._split = (c * s * s, c * s * s + cg * g * g)
        self._corner = (c, c + cg, g)
        self._low = np.asarray(state_low, np.float32)
        self._scale = np.float32(255.0) / (np.float32(1.0) - self._low)
        if mode == "dict":
            state = spaces.Box(-1.0, 1.0, (f,), np.float32)
            self.space = spaces.Dict(
                {LOCAL_KEY: local, GLOBAL_KEY: glob, STATE_KEY: state, **self.extra}
            )
        elif mode == "flat":
            low = np.zeros(self._split[1] + f, np.float32)
            low[self._split[1] :] = -1.0
            self.space = spaces.Box(low, np.float32(1.0), dtype=np.float32)
        else:  # "image"; Scenario.validate checks the mode and G' <= S'
            self.space = spaces.Box(0, 255, (c + cg + f, s, s), np.uint8)

    def encode(self, local: np.ndarray, glob: np.ndarray, state: np.ndarray, out=None, **extra):
        """Batches (K, ...) of the parts -> ``{key: (K, ...)}`` (with ``extra``'s keys) or one
        (K, ...) array, fresh or written into ``out`` (a (K, ...) array of the mode's space: the
        batched env's buffers)."""
        if self.mode == "dict":
            return {LOCAL_KEY: local, GLOBAL_KEY: glob, STATE_KEY: state, **extra}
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


def robot_encoder(
    local_size: int, global_size: int, mode: str = "dict", extra: dict | None = None
) -> ObservationEncoder:
    """One robot's encoder for images of these sides; its ``space`` is the robot's observation
    space in ``mode``."""
    n_ch = len(CHANNELS)
    local = spaces.Box(0, 255, (n_ch, local_size, local_size), np.uint8)
    glob = spaces.Box(0, 255, (n_ch, global_size, global_size), np.uint8)
    return ObservationEncoder(mode, local, glob, STATE_LOW, extra)


def scenario_encoder(scenario) -> ObservationEncoder:
    """The encoder of the scenario's robots: its image sides (:func:`observed_sizes`), its
    ``obs_mode`` and its frontier keys."""
    return robot_encoder(*observed_sizes(scenario), scenario.obs_mode, extra_keys(scenario))


def crop_origins(positions: np.ndarray, width: int, height: int, size: int) -> np.ndarray:
    """(N, 2) map cell at the crop's corner: the robot's cell minus half the crop."""
    cells = np.floor(positions).astype(np.int64)
    np.clip(cells, 0, (width - 1, height - 1), out=cells)
    return cells - size // 2


# ---------------------------------------------------------------------- pooling
@njit(cache=True, nogil=True)
def _block_max(x: np.ndarray, p: int) -> np.ndarray:
    k, c, h, w = x.shape
    out = np.empty((k, c, h // p, w // p), x.dtype)
    for a in range(k):
        for b in range(c):
            for i in range(h // p):
                for j in range(w // p):
                    m = x[a, b, i * p, j * p]
                    for di in range(p):
                        for dj in range(p):
                            v = x[a, b, i * p + di, j * p + dj]
                            if v > m:
                                m = v
                    out[a, b, i, j] = m
    return out


def block_max(images: np.ndarray, p: int) -> np.ndarray:
    """(K, C, H / p, W / p): each value the max over its p x p block of ``images`` (K, C, H, W),
    whose sides ``p`` divides; ``images`` itself for p = 1. A numba loop: numpy's ``max`` over
    the strided block axes was 10x slower."""
    if p == 1:
        return images
    return _block_max(np.ascontiguousarray(images), int(p))


# ---------------------------------------------------------------------- the own Voronoi cell
# ---------------------------------------------------------------------- 1 m builders (comm_range)
@njit(cache=True, nogil=True)
def _robots_and_own_cells(known, origins, width, height, out):
    """Fill the ``robots`` and ``own_cell`` channels of every robot's 1 m crop; robot i sees the
    others at ``known[i]`` (N, 2)."""
    n, _, size, _ = out.shape
    lo = np.empty(size, np.int64)
    hi = np.empty(size, np.int64)
    for i in range(n):
        x0, y0 = origins[i, 0], origins[i, 1]
        out[i, ROBOTS] = 0
        for j in range(n):
            a = min(max(int(math.floor(known[i, j, 0])), 0), width - 1) - x0
            b = min(max(int(math.floor(known[i, j, 1])), 0), height - 1) - y0
            if 0 <= a < size and 0 <= b < size:
                out[i, ROBOTS, a, b] = 128 if j == i else 255
        K.own_intervals(known[i], i, x0, y0, size, size, lo, hi)
        _draw_own(lo, hi, size, np.int64(1), out[i, OWN_CELL])  # not a literal: one compilation


@njit(cache=True, nogil=True)
def _same_rows(known, i, j):
    for k in range(known.shape[1]):
        if known[i, k, 0] != known[j, k, 0] or known[i, k, 1] != known[j, k, 1]:
            return False
    return True


@njit(cache=True, nogil=True)
def _global(known, gplanes, factor, out):
    """Robot i's G x G map image from ``known[i]`` and ``gplanes[i]`` (limited communication:
    a Voronoi labelling per group of robots that know alike)."""
    n, _, size, _ = out.shape
    labels = K.voronoi_labels(known[0], size, size, float(factor))
    for i in range(n):
        if i and not _same_rows(known, i, i - 1):  # a component knows alike
            labels = K.voronoi_labels(known[i], size, size, float(factor))
        # flat loops over contiguous memory: numba's multi-dimensional slice copies are slower
        src = gplanes[i].reshape(-1)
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
    obstacles, mines found) of the G x G map image in [0, 1], flattened, then each robot's
    (x / width, y / height, cos, sin): the centralised critic's input."""
    g = scenario.obs_global_size
    return spaces.Box(-1.0, 1.0, (MAP_PLANES * g * g + 4 * scenario.n_robots,), np.float32)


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


def _fill_states(positions, headings, gplanes, width, height, out):
    """Every world's ``state()`` into ``out`` (K, 5 G^2 + 4 N), from (K, ...) world arrays."""
    for k in prange(out.shape[0]):
        _fill_state_row(k, positions, headings, gplanes, width, height, out)


fill_states, fill_states_serial = parallel_and_serial(_fill_states)


# ---------------------------------------------------------------------- the frontier keys
@njit(cache=True, nogil=True, inline="always")
def _pose_and_corner(state_k, width, height, size):
    """The robot's position (metres) from ``state``'s x / width and y / height, and its crop's
    corner cell (the crop is centred on the robot's cell, clipped to the map). The frontier keys
    read the position as the observation holds it (float32), wherever they are computed."""
    px, py = float(state_k[0]) * width, float(state_k[1]) * height
    x0 = min(max(math.floor(px), 0.0), width - 1.0) - size // 2
    y0 = min(max(math.floor(py), 0.0), height - 1.0) - size // 2
    return px, py, x0, y0


@njit(cache=True, nogil=True, inline="always")
def _consider(d, dx, dy, own, best):
    """``best[t] = (squared distance, dx, dy)`` of the nearest frontier cell on the own cell
    (t = 0) and of any (t = 1): the first of equals in the search's order wins."""
    for t in range(2):
        if d < best[t, 0] and (t == 1 or own):
            best[t, 0], best[t, 1], best[t, 2] = d, dx, dy


@njit(cache=True, nogil=True, inline="always")
def _nearest(image, x0, y0, side, px, py, best):
    """One pass over ``image``'s frontier and own-cell channels: cell (a, b) is centred at
    ``(x0 + (a + 0.5) * side, y0 + (b + 0.5) * side)``."""
    for a in range(image.shape[1]):
        for b in range(image.shape[2]):
            if image[FRONTIER, a, b] == 0:
                continue
            dx = x0 + (a + 0.5) * side - px
            dy = y0 + (b + 0.5) * side - py
            _consider(dx * dx + dy * dy, dx, dy, image[OWN_CELL, a, b] != 0, best)


@njit(cache=True, nogil=True, inline="always")
def _write_frontier(in_crop, on_map, diag, out_k):
    for t in range(2):
        src = in_crop if in_crop[t, 0] < np.inf else on_map  # the crop first
        o = 4 * t
        if in_crop[t, 0] == np.inf and on_map[t, 0] == np.inf:
            out_k[o : o + 4] = 0.0
            continue
        d = math.sqrt(src[t, 0])
        out_k[o] = src[t, 1] / d if d > 0 else 0.0
        out_k[o + 1] = src[t, 2] / d if d > 0 else 0.0
        out_k[o + 2] = min(d / diag, 1.0)
        out_k[o + 3] = 1.0


@njit(cache=True, nogil=True)
def _features(local, glob, state, width, height, block, out):
    size = local.shape[2]
    diag = math.hypot(width, height)
    in_crop = np.empty((2, 3))
    on_map = np.empty((2, 3))
    for k in range(local.shape[0]):
        px, py, x0, y0 = _pose_and_corner(state[k], width, height, size)
        in_crop[:, 0] = np.inf
        on_map[:, 0] = np.inf
        _nearest(local[k], x0, y0, 1.0, px, py, in_crop)
        if in_crop[0, 0] == np.inf:  # the own cell's frontier (so any) may be off the crop
            _nearest(glob[k], 0.0, 0.0, block, px, py, on_map)
        _write_frontier(in_crop, on_map, diag, out[k])


def frontier_features(
    local: np.ndarray, glob: np.ndarray, state: np.ndarray, geom: tuple[float, float, float]
) -> np.ndarray:
    """(K, 8) float32, the ``frontier`` key, from a batch of 1 m ``local`` crops, G x G
    ``global`` images and ``state`` (``geom``: :func:`frontier_geometry`).

    For each of two targets -- the nearest frontier cell of the robot's own Voronoi cell, and the
    nearest frontier cell at all -- four values: the unit vector towards it (x, y), its distance
    over the map's diagonal (clipped to 1), and 1 if there is one (all four 0 if not). The search
    runs on the 1 m crop first and, only where the crop has no own-cell frontier, on the whole-map
    image (its blocks' centres). Why: a policy that imitates DisCoverage heads, in effect, for the
    nearest frontier of its own cell, and finding the nearest lit pixel of a pooled map is a
    search a small CNN does not learn (BENCHMARKS.md §5.2)."""
    out = np.empty((len(state), FRONTIER_SPACE.shape[0]), np.float32)
    _features(np.ascontiguousarray(local), np.ascontiguousarray(glob), state, *map(float, geom),
              out)  # fmt: skip
    return out


@njit(cache=True, nogil=True, inline="always")
def _write_mine(best, bx, by, bcount, diag, out_k):
    if best == np.inf:
        out_k[:] = 0.0
        return
    d = math.sqrt(best)
    out_k[0] = bx / d if d > 0 else 0.0
    out_k[1] = by / d if d > 0 else 0.0
    out_k[2] = min(d / diag, 1.0)
    out_k[3] = 1.0
    out_k[4] = min(bcount / 10.0, 1.0)


@njit(cache=True, nogil=True, inline="always")
def _count_near(qx, qy, mx, my, n, r2):
    count = 0
    for j in range(n):
        if (qx - mx[j]) ** 2 + (qy - my[j]) ** 2 <= r2:
            count += 1
    return count


@njit(cache=True, nogil=True)
def _mine_features(local, state, width, height, reach, out):
    size = local.shape[2]
    diag = math.hypot(width, height)
    r2 = reach * reach
    mx = np.empty(size * size)
    my = np.empty(size * size)
    for k in range(local.shape[0]):
        px, py, x0, y0 = _pose_and_corner(state[k], width, height, size)
        n = 0
        for a in range(size):
            for b in range(size):
                if local[k, MINES_FOUND, a, b] != 0:
                    mx[n], my[n] = x0 + a + 0.5, y0 + b + 0.5
                    n += 1
        best, bx, by, bcount = np.inf, 0.0, 0.0, 0
        if n:
            for a in range(size):
                for b in range(size):
                    if local[k, FRONTIER, a, b] == 0 or local[k, OWN_CELL, a, b] == 0:
                        continue
                    qx, qy = x0 + a + 0.5, y0 + b + 0.5
                    d = (qx - px) ** 2 + (qy - py) ** 2
                    if d >= best:
                        continue
                    count = _count_near(qx, qy, mx, my, n, r2)
                    if count:
                        best, bx, by, bcount = d, qx - px, qy - py, count
        _write_mine(best, bx, by, bcount, diag, out[k])


def mine_features(local: np.ndarray, state: np.ndarray, geom: tuple[float, float, float]):
    """(K, 5) float32, the ``mine_frontier`` key, from a batch of 1 m crops and ``state``:
    towards the nearest frontier cell of the robot's own Voronoi cell within ``MINE_REACH`` of a
    found mine, both on its crop -- the unit vector (x, y), the distance over the map's diagonal,
    1 if there is one, and how many found mines are that close to it (over 10, clipped to 1); all
    0 if there is none. Why: with clustered mines the finds say where the others are, and a
    teacher that weighs the frontier beside them (DisCoverage's ``mine_gain``) heads there
    (BENCHMARKS.md §5.2). Only the crop is searched: the map image does not hold finds at 1 m."""
    out = np.empty((len(state), MINE_SPACE.shape[0]), np.float32)
    width, height, _ = map(float, geom)
    _mine_features(np.ascontiguousarray(local), state, width, height, MINE_REACH, out)
    return out


# ---------------------------------------------------------------------- one world, any cell
@njit(nogil=True, inline="always")
def _pool_window(plane, x0, y0, size, cell, rows, dst):
    """``plane``'s ``size`` x ``size`` window at (x0, y0), max-pooled over ``cell`` x ``cell``
    blocks into ``dst`` (cell 1: copied): the max over each block's rows first (into the scratch
    ``rows`` of ``size`` values), then over its columns. Loops over row views indexed from 0 (the
    compiler vectorises them; a 2-D index that may be negative it does not: 7x slower)."""
    if cell == 1:
        for a in range(size):
            src = plane[x0 + a, y0 : y0 + size]
            out = dst[a]
            for b in range(size):
                out[b] = src[b]
        return
    sp = size // cell
    for a in range(sp):
        x = x0 + a * cell
        src = plane[x, y0 : y0 + size]
        for b in range(size):
            rows[b] = src[b]
        for da in range(1, cell):
            src = plane[x + da, y0 : y0 + size]
            for b in range(size):
                rows[b] = max(rows[b], src[b])
        out = dst[a]
        if cell == 2:
            for b in range(sp):
                out[b] = max(rows[2 * b], rows[2 * b + 1])
        elif cell == 4:
            for b in range(sp):
                out[b] = max(max(rows[4 * b], rows[4 * b + 1]),
                             max(rows[4 * b + 2], rows[4 * b + 3]))  # fmt: skip
        else:
            for b in range(sp):
                m = rows[b * cell]
                for db in range(1, cell):
                    m = max(m, rows[b * cell + db])
                out[b] = m


@njit(nogil=True, inline="always")
def _crop_planes(plane_k, x0, y0, size, cell, rows, out):
    """The world's planes' ``size`` x ``size`` window at padded cell (x0, y0), max-pooled over
    ``cell`` x ``cell`` blocks, into ``out``'s first channels."""
    for c in range(MAP_PLANES):
        _pool_window(plane_k[c], x0, y0, size, cell, rows, out[c])


@njit(cache=True, nogil=True)
def _draw_own(lo, hi, size, cell, out):
    """The own-cell channel (S / cell)^2 from its column intervals: a coarse cell is lit where
    any of its map cells is."""
    out[:, :] = 0
    for a in range(size):
        if lo[a] <= hi[a]:
            out[a // cell, lo[a] // cell : hi[a] // cell + 1] = 255


@njit(cache=True, nogil=True)
def _draw_robots(pos_k, i, x0, y0, width, height, size, cell, fine, out):
    """The robots channel (S / cell)^2 of robot i's crop at map cell (x0, y0): the block max of
    the 1 m channel, where a map cell holds its last robot (255, or 128 for robot i itself).
    ``fine`` is an all-zero S x S scratch, left all zero."""
    n = pos_k.shape[0]
    out[:, :] = 0
    for j in range(n):
        a = min(max(int(math.floor(pos_k[j, 0])), 0), width - 1) - x0
        b = min(max(int(math.floor(pos_k[j, 1])), 0), height - 1) - y0
        if 0 <= a < size and 0 <= b < size:
            if cell == 1:
                out[a, b] = 128 if j == i else 255
            else:
                fine[a, b] = 128 if j == i else 255
    if cell == 1:
        return
    for j in range(n):
        a = min(max(int(math.floor(pos_k[j, 0])), 0), width - 1) - x0
        b = min(max(int(math.floor(pos_k[j, 1])), 0), height - 1) - y0
        if 0 <= a < size and 0 <= b < size:
            out[a // cell, b // cell] = max(out[a // cell, b // cell], fine[a, b])
    for j in range(n):
        a = min(max(int(math.floor(pos_k[j, 0])), 0), width - 1) - x0
        b = min(max(int(math.floor(pos_k[j, 1])), 0), height - 1) - y0
        if 0 <= a < size and 0 <= b < size:
            fine[a, b] = 0


@njit(cache=True, nogil=True)
def _global_world(pos_k, gplanes_k, labels, factor, out):
    """Every robot's map image (out: (N, 7, G', G')) on the shared map: the world's G x G planes
    and Voronoi labels (``labels``), pooled over (G / G')^2 blocks once for the world."""
    n, _, gs, _ = out.shape
    g = gplanes_k.shape[1]
    cell = g // gs
    if cell == 1:
        pooled = gplanes_k
    else:
        pooled = np.empty((MAP_PLANES, gs, gs), np.uint8)
        rows = np.empty(g, np.uint8)
        for c in range(MAP_PLANES):
            _pool_window(gplanes_k[c], 0, 0, g, cell, rows, pooled[c])
    # which robots' cells each image cell meets: its label (cell 1); else a bit per robot (up to
    # 64 robots), or the block's one label and -1 where it holds several (then searched per robot)
    bits = n <= 64
    present = np.empty((gs, gs) if cell > 1 else (0, 0), np.int64)
    for a in range(present.shape[0]):
        for b in range(gs):
            m = np.int64(0) if bits else np.int64(labels[a * cell, b * cell])
            for da in range(cell):
                for db in range(cell):
                    label = labels[a * cell + da, b * cell + db]
                    if bits:
                        m |= np.int64(1) << label
                    elif label != m:
                        m = -1
            present[a, b] = m
    src = pooled.reshape(-1)
    flat_labels = labels.reshape(-1)
    flat = present.reshape(-1)
    for i in range(n):
        dst = out[i].reshape(-1)  # flat loops over contiguous memory: faster than slice copies
        for q in range(src.size):
            dst[q] = src[q]
        robots = out[i, ROBOTS].reshape(-1)
        own = out[i, OWN_CELL].reshape(-1)
        for q in range(own.size):
            robots[q] = 0
        if cell == 1:
            for q in range(own.size):
                own[q] = 255 if flat_labels[q] == i else 0
        elif bits:
            for q in range(own.size):
                own[q] = 255 if (flat[q] >> i) & 1 else 0
        else:
            for q in range(own.size):
                own[q] = 255 if flat[q] == i else 0
        if cell > 1 and not bits:
            for a in range(gs):
                for b in range(gs):
                    if present[a, b] >= 0:
                        continue
                    for da in range(cell):
                        for db in range(cell):
                            if labels[a * cell + da, b * cell + db] == i:
                                out[i, OWN_CELL, a, b] = 255
    for j in range(n):
        for i in range(n):
            a = min(int(pos_k[i, 0] // factor), g - 1) // cell
            b = min(int(pos_k[i, 1] // factor), g - 1) // cell
            out[j, ROBOTS, a, b] = max(out[j, ROBOTS, a, b], 128 if j == i else 255)


@njit(nogil=True, inline="always")
def _any(row):
    """Whether any of ``row``'s values is non-zero: an OR over it, which the compiler vectorises
    (the search's loop, with its branches, it does not)."""
    m = 0
    for b in range(row.size):
        m |= row[b]
    return m != 0


@njit(cache=True, nogil=True)
def _frontier_world(plane_k, gplanes_k, labels, i, x0, y0, size, lo, hi, state_r, width,
                    height, block, out_r):  # fmt: skip
    """:func:`frontier_features` of robot i from the world: its 1 m crop at padded cell
    (x0, y0) with its own cell as column intervals, and the G x G planes and labels."""
    diag = math.hypot(width, height)
    in_crop = np.empty((2, 3))
    on_map = np.empty((2, 3))
    in_crop[:, 0] = np.inf
    on_map[:, 0] = np.inf
    px, py, cx0, cy0 = _pose_and_corner(state_r, width, height, size)
    side = 1.0
    fr = plane_k[FRONTIER]
    for a in range(size):
        col = fr[x0 + a, y0 : y0 + size]
        if not _any(col):
            continue
        for b in range(size):
            if col[b] == 0:
                continue
            dx = cx0 + (a + 0.5) * side - px
            dy = cy0 + (b + 0.5) * side - py
            _consider(dx * dx + dy * dy, dx, dy, lo[a] <= b <= hi[a], in_crop)
    if in_crop[0, 0] == np.inf:  # the own cell's frontier (so any) may be off the crop
        g = gplanes_k.shape[1]
        zero = 0.0
        fg = gplanes_k[FRONTIER]
        for a in range(g):
            row = fg[a]
            if not _any(row):
                continue
            for b in range(g):
                if row[b] == 0:
                    continue
                dx = zero + (a + 0.5) * block - px
                dy = zero + (b + 0.5) * block - py
                _consider(dx * dx + dy * dy, dx, dy, labels[a, b] == i, on_map)
    _write_frontier(in_crop, on_map, diag, out_r)


@njit(cache=True, nogil=True)
def _mines_world(plane_k, x0, y0, size, lo, hi, state_r, width, height, mx, my, out_r):
    """:func:`mine_features` of one robot from the world (as :func:`_frontier_world`)."""
    diag = math.hypot(width, height)
    r2 = MINE_REACH * MINE_REACH
    px, py, cx0, cy0 = _pose_and_corner(state_r, width, height, size)
    n = 0
    found = plane_k[MINES_FOUND]
    for a in range(size):
        col = found[x0 + a, y0 : y0 + size]
        if not _any(col):
            continue
        for b in range(size):
            if col[b] != 0:
                mx[n], my[n] = cx0 + a + 0.5, cy0 + b + 0.5
                n += 1
    best, bx, by, bcount = np.inf, 0.0, 0.0, 0
    if n:
        fr = plane_k[FRONTIER]
        for a in range(size):
            col = fr[x0 + a, y0 : y0 + size]
            for b in range(size):
                if col[b] == 0 or not (lo[a] <= b <= hi[a]):
                    continue
                qx, qy = cx0 + a + 0.5, cy0 + b + 0.5
                d = (qx - px) ** 2 + (qy - py) ** 2
                if d >= best:
                    continue
                count = _count_near(qx, qy, mx, my, n, r2)
                if count:
                    best, bx, by, bcount = d, qx - px, qy - py, count
    _write_mine(best, bx, by, bcount, diag, out_r)


@njit(nogil=True, inline="always")
def observe_world(
    k, positions, headings, planes, gplanes, counts, mine_finder, n_free, max_steps, factor,
    size, local, glob, state, frontier, mines, paths, scratch,
):  # fmt: skip
    """World k of a batch on its shared map: every robot's parts into rows ``k N .. k N + N - 1``
    of ``local``, ``glob``, ``state`` and, where they have rows (a (0, F) array: not observed),
    ``frontier``, ``mines`` and ``paths`` (the frontier_path key, its floods in ``scratch``, a
    row of ``core.paths.path_scratch``), from ``core.batch``'s (K, ...) world arrays (a single world is
    K = 1); ``size`` is the crop's side in map cells, the images' cells follow from their sides.
    Inlined into its callers: as a called function it runs 1.5x slower."""
    n = positions.shape[1]
    pad = size // 2
    width = planes.shape[2] - 2 * pad
    height = planes.shape[3] - 2 * pad
    cell = size // local.shape[2]
    m_total = mine_finder.shape[1]
    rows = slice(k * n, (k + 1) * n)
    n_found = 0
    for m in range(m_total):
        n_found += mine_finder[k, m] >= 0
    coverage = np.full(n, counts[k, 0] / n_free[k])  # n_free (K,): each world's free cells
    found = np.full(n, n_found / m_total if m_total else 0.0)
    time_left = max(0.0, 1.0 - counts[k, 1] / max_steps)
    fill_state(positions[k], headings[k], width, height, coverage, time_left, found, state[rows])
    g = gplanes.shape[2]
    labels = K.voronoi_labels(positions[k], g, g, float(factor))
    _global_world(positions[k], gplanes[k], labels, factor, glob[rows])
    lo = np.empty(size, np.int64)
    hi = np.empty(size, np.int64)
    fine = np.zeros((size, size) if cell > 1 else (1, 1), np.uint8)
    pooled_rows = np.empty(size, np.uint8)
    n_mines = size * size if mines.shape[0] else 0
    walls_free = n_free[k] == width * height
    mx = np.empty(n_mines)
    my = np.empty(n_mines)
    for i in range(n):
        r = k * n + i
        ox = _crop_origin(positions[k, i, 0], width, size)
        oy = _crop_origin(positions[k, i, 1], height, size)
        _crop_planes(planes[k], ox + pad, oy + pad, size, cell, pooled_rows, local[r])
        K.own_intervals(positions[k], i, ox, oy, size, size, lo, hi)
        _draw_robots(positions[k], i, ox, oy, width, height, size, cell, fine, local[r, ROBOTS])
        _draw_own(lo, hi, size, cell, local[r, OWN_CELL])
        if frontier.shape[0]:
            _frontier_world(planes[k], gplanes[k], labels, i, ox + pad, oy + pad, size, lo, hi,
                            state[r], float(width), float(height), float(factor),
                            frontier[r])  # fmt: skip
        if mines.shape[0]:
            _mines_world(planes[k], ox + pad, oy + pad, size, lo, hi, state[r], float(width),
                         float(height), mx, my, mines[r])  # fmt: skip
        if paths.shape[0] and walls_free:  # the straight line is the shortest path
            if frontier.shape[0]:
                paths[r, :] = frontier[r]
            else:
                _frontier_world(planes[k], gplanes[k], labels, i, ox + pad, oy + pad, size, lo,
                                hi, state[r], float(width), float(height), float(factor),
                                paths[r])  # fmt: skip
    if paths.shape[0] and not walls_free:
        frontier_paths(planes[k, K.OBSTACLE], planes[k, K.FRONTIER], pad, positions[k],
                       np.arange(n), paths[rows], scratch)  # fmt: skip


def _observe_worlds(
    worlds, positions, headings, planes, gplanes, counts, mine_finder, n_free, max_steps, factor,
    size, local, glob, state, frontier, mines, paths, scratch,
):  # fmt: skip
    """:func:`observe_world` for each world index in ``worlds`` (``observe_worlds`` on numba's
    threads; ``observe_worlds_serial`` in the calling thread, for a single env or a few worlds,
    whose observation is too short to pay for waking the threads). The worlds go in as many
    chunks as ``scratch`` (``core.paths.path_scratch``) has rows, contiguous as numba's own
    split of a prange, chunk c with row c: the chunks run at once, each on its own row."""
    chunks, k = scratch[0].shape[0], len(worlds)
    for c in prange(chunks):
        row = scratch_row(scratch, c)
        for j in range(c * k // chunks, (c + 1) * k // chunks):
            observe_world(
                worlds[j], positions, headings, planes, gplanes, counts, mine_finder, n_free,
                max_steps, factor, size, local, glob, state, frontier, mines, paths, row,
            )  # fmt: skip


observe_worlds, observe_worlds_serial = parallel_and_serial(_observe_worlds)


_WORLD_0 = np.zeros(1, np.int64)  # a single world is world 0 of a batch of one


class ObservationBuilder:
    """Builds every robot's observation from the world after a step, at the scenario's cells
    and with its frontier keys."""

    def __init__(self, world: World, scratch: tuple[np.ndarray, ...] | None = None):
        s = world.scenario
        if world.pad != s.obs_local_size // 2:
            raise ValueError(f"world.pad = {world.pad} must be obs_local_size / 2")
        self.world = world
        self.n = world.n
        self.local_size = s.obs_local_size
        self.global_size = world.global_size
        self.cells = (s.obs_local_cell, s.obs_global_cell)
        self.extra = extra_keys(s)
        self.scratch = scratch  # the floods' work arrays (core.paths.path_scratch), or made here

    def _scratch(self) -> tuple[np.ndarray, ...]:
        if FRONTIER_PATH_KEY not in self.extra:
            return _NO_SCRATCH
        if self.scratch is None:
            self.scratch = path_scratch(self.world.planes[0].size, self.n)
        return self.scratch

    def build(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(local (N, C, S', S'), global (N, C, G', G'), state (N, F)) as fresh arrays."""
        parts = self.parts()
        return parts[LOCAL_KEY], parts[GLOBAL_KEY], parts[STATE_KEY]

    def parts(self) -> dict[str, np.ndarray]:
        """Every key of the dict observation (the frontier keys included), as fresh arrays."""
        w = self.world
        n, n_ch = self.n, len(CHANNELS)
        (cl, cg), size, g = self.cells, self.local_size, self.global_size
        state = np.empty((n, len(STATE_FIELDS)), np.float32)
        frontier, mines, paths = (
            np.empty((n if key in self.extra else 0, *space.shape), np.float32)
            for key, space in ((FRONTIER_KEY, FRONTIER_SPACE), (MINE_KEY, MINE_SPACE),
                               (FRONTIER_PATH_KEY, FRONTIER_SPACE))
        )  # fmt: skip
        if w.knowledge is None:  # the batch kernel on this world alone (K = 1)
            local = np.empty((n, n_ch, size // cl, size // cl), np.uint8)
            glob = np.empty((n, n_ch, g // cg, g // cg), np.uint8)
            observe_worlds_serial(
                _WORLD_0, w.positions[None], w.headings[None], w.planes[None], w.gplanes[None],
                w._counts[None], w.mine_finder[None], w._n_free, w.scenario.max_steps, w.factor,
                size, local, glob, state, frontier, mines, paths, self._scratch(),
            )  # fmt: skip
        else:  # each robot's own knowledge: its 1 m images, then the keys and the pooling
            local = np.empty((n, n_ch, size, size), np.uint8)
            glob = np.empty((n, n_ch, g, g), np.uint8)
            self._build_known(local, glob, state)
            geom = frontier_geometry(w.scenario)
            if len(frontier):
                frontier[:] = frontier_features(local, glob, state, geom)
            if len(mines):
                mines[:] = mine_features(local, state, geom)
            if len(paths):
                self._known_paths(local, glob, state, geom, frontier, paths)
            local, glob = block_max(local, cl), block_max(glob, cg)
        parts = {LOCAL_KEY: local, GLOBAL_KEY: glob, STATE_KEY: state}
        if FRONTIER_KEY in self.extra:
            parts[FRONTIER_KEY] = frontier
        if MINE_KEY in self.extra:
            parts[MINE_KEY] = mines
        if FRONTIER_PATH_KEY in self.extra:
            parts[FRONTIER_PATH_KEY] = paths
        if CONTACT_KEY in self.extra:
            parts[CONTACT_KEY] = w.blocked.astype(np.float32)[:, None]
        return parts

    def _known_paths(self, local, glob, state, geom, frontier, out) -> None:
        """The frontier_path key of each robot from its own knowledge: its frontier plane and
        the positions it knows (the straight-line key's values where the map has no wall:
        ``frontier``, where it has rows)."""
        w = self.world
        if w.n_free == w.width * w.height:
            out[:] = frontier if len(frontier) else frontier_features(local, glob, state, geom)
            return
        k, scratch = w.knowledge, self._scratch()
        for i in range(self.n):
            frontier_paths(w.planes[K.OBSTACLE], k.planes[i, K.FRONTIER], w.pad, k.positions[i],
                           np.array([i]), out[i : i + 1], scratch_row(scratch, 0))  # fmt: skip

    def _build_known(self, local, glob, state) -> None:
        """Each robot from its own knowledge (``comm_range``), at 1 m."""
        w = self.world
        s = w.scenario
        k, n, size = w.knowledge, self.n, self.local_size
        origins = crop_origins(w.positions, w.width, w.height, size)
        corners = origins + w.pad
        for i in range(n):  # each robot's own planes: numpy's strided copy is faster here
            x, y = corners[i]
            local[i, :MAP_PLANES] = k.planes[i, :, x : x + size, y : y + size]
        _robots_and_own_cells(k.positions, origins, w.width, w.height, local)
        _global(k.positions, k.gplanes, w.factor, glob)
        found = k.mine_n / s.n_mines if s.n_mines else np.zeros(n)
        time_left = max(0.0, 1.0 - w.step_count / s.max_steps)
        fill_state(w.positions, w.headings, w.width, w.height, k.count / w.n_free, time_left,
                   found.astype(np.float64), state)  # fmt: skip
