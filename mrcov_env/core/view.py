"""A read-only window on the world for scripted controllers, renderers and metrics.

Every property returns a fresh copy (or an immutable value), so nothing a caller does with it can
change the world. ``robot(i)`` is robot i's own view: the same object on the shared map, its own
knowledge under limited communication (``Scenario.comm_range``). Copies of a 300 x 300 grid cost microseconds; safety is worth more here.
"""

import numpy as np

from mrcov_env.core import kernels as K
from mrcov_env.core.world import World
from mrcov_env.scenario import Scenario


class WorldView:
    """Read-only view of a ``World``: what the thesis's robots share (map, poses, found mines)."""

    __slots__ = ("_world",)

    def __init__(self, world: World):
        self._world = world

    @property
    def scenario(self) -> Scenario:
        return self._world.scenario

    @property
    def n_robots(self) -> int:
        return self._world.n

    @property
    def step_count(self) -> int:
        return self._world.step_count

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) robot positions in metres."""
        return self._world.positions.copy()

    @property
    def headings(self) -> np.ndarray:
        """(N,) robot headings in radians, in (-pi, pi]."""
        return self._world.headings.copy()

    @property
    def explored(self) -> np.ndarray:
        """(width, height) bool, indexed [ix, iy]: explored free cells."""
        return self._world.interior(K.EXPLORED) != 0

    @property
    def frontier(self) -> np.ndarray:
        """(width, height) bool: unexplored free cells with an explored 8-neighbour."""
        return self._world.interior(K.FRONTIER) != 0

    def frontier_cells(self) -> np.ndarray:
        """(K, 2) int64 (ix, iy) of the frontier cells, in row-major order."""
        # flatnonzero on a contiguous mask: ~10x faster than argwhere on the padded plane
        idx = np.flatnonzero(self._world.interior(K.FRONTIER) != 0)
        return np.column_stack(np.divmod(idx, self._world.height))

    @property
    def free(self) -> np.ndarray:
        """(width, height) bool: cells not covered by an obstacle or a wall, this episode's map:
        a generated map (``Scenario.map_generator``) is a new one after every reset, and then
        ``map_seed`` changes with it (a fresh copy on every call)."""
        return self._world.free.copy()

    @property
    def map_seed(self) -> int | None:
        """The seed of this episode's generated map (``Scenario.map_generator``): the same seed,
        the same map; None on a fixed map. A controller that caches what it derives from
        ``free`` (a geodesic field) keeps it while this is unchanged."""
        return self._world.map_seed

    @property
    def obstacles(self) -> tuple[tuple[float, float, float], ...]:
        """Circular obstacles as (x, y, radius) in metres."""
        return self._world.scenario.obstacles

    @property
    def gain(self) -> np.ndarray:
        """(width, height) float64: Phi = Phi_static + Phi_dynamic (VIG)."""
        return self._world.gain.total.copy()

    @property
    def gain_static(self) -> np.ndarray:
        """(width, height) float64: the static Gaussian Phi_static."""
        return self._world.gain.static.copy()

    @property
    def gain_gaussians(self) -> tuple[tuple[float, float, float, float], ...]:
        """The Gaussians of Phi_dynamic as (x, y, sigma, amplitude)."""
        return tuple(self._world.gain.gaussians)

    @property
    def mines(self) -> np.ndarray:
        """(M, 2) mine positions (cell centres, metres): the ground truth, found or not."""
        return self._world.mine_cells + 0.5

    @property
    def mines_found(self) -> np.ndarray:
        """(M,) bool: which mines have been found."""
        return self._world.mine_finder >= 0

    @property
    def mine_found_step(self) -> np.ndarray:
        """(M,) int: the step at which each mine was found (-1: not yet)."""
        return self._world.mine_step.copy()

    @property
    def coverage(self) -> float:
        """Explored fraction of the free cells, in [0, 1]."""
        return self._world.coverage

    @property
    def distance(self) -> np.ndarray:
        """(N,) metres travelled by each robot this episode."""
        return self._world.distance.copy()

    @property
    def collision_steps(self) -> np.ndarray:
        """(N,) steps each robot has spent closer than collision_distance to another."""
        return self._world.collisions.copy()

    @property
    def blocked(self) -> np.ndarray:
        """(N,) bool: whose last move a wall, an obstacle or the map's edge cut short."""
        return self._world.blocked.copy()

    def voronoi_labels(self) -> np.ndarray:
        """(width, height) int32: index of the nearest robot per cell, ties to the lowest index."""
        w = self._world
        return K.voronoi_labels(w.positions, w.width, w.height, 1.0)

    def voronoi_labels_of(self, cells: np.ndarray) -> np.ndarray:
        """Voronoi label of each (ix, iy) in ``cells`` (K, 2), same rule as ``voronoi_labels``."""
        return K.voronoi_labels_of_cells(
            self._world.positions, np.asarray(cells, np.int64).reshape(-1, 2)
        )

    # ------------------------------------------------------------------ per-robot knowledge
    @property
    def shared(self) -> bool:
        """True when every robot knows the one shared map (``comm_range`` None)."""
        return self._world.knowledge is None

    @property
    def position_age(self) -> np.ndarray:
        """(N,) steps since each robot's position was known: zeros on the shared map."""
        return np.zeros(self._world.n, np.int64)

    @property
    def links(self) -> np.ndarray:
        """(N, N) bool: who exchanged maps with whom this step (every pair on the shared map)."""
        k = self._world.knowledge
        return ~np.eye(self._world.n, dtype=bool) if k is None else k.links.copy()

    @property
    def redundant_cells(self) -> int:
        """Cells a robot explored that a teammate had already explored (0 on the shared map)."""
        k = self._world.knowledge
        return 0 if k is None else k.redundant_cells

    @property
    def redundant_steps(self) -> np.ndarray:
        """(N,) robot-steps whose sensing added only cells a teammate had already explored."""
        k = self._world.knowledge
        return np.zeros(self._world.n, np.int64) if k is None else k.redundant_steps.copy()

    @property
    def knowledge_age(self) -> np.ndarray:
        """(N,) mean steps since each robot last knew the others' positions (0 when shared)."""
        w, k = self._world, self._world.knowledge
        if k is None or w.n == 1:
            return np.zeros(w.n)
        age = w.step_count - k.seen
        return (age.sum(axis=1) - np.diag(age)) / (w.n - 1)

    def robot(self, i: int) -> "WorldView":
        """What robot i knows, with the attributes a controller reads: the view itself on the
        shared map, a :class:`RobotView` under limited communication."""
        if not 0 <= i < self._world.n:
            raise IndexError(f"robot index {i} is out of range: expected 0 .. {self._world.n - 1}")
        return self if self.shared else RobotView(self._world, int(i))


class RobotView(WorldView):
    """Robot i's knowledge (``mrcov_env.core.knowledge``): its own map, frontier, mines and Phi,
    and the other robots where it last knew them; the rest (free cells, obstacles, the static
    gain, the ground-truth ``mines`` and metrics) is the world's."""

    __slots__ = ("_i",)

    def __init__(self, world: World, i: int):
        super().__init__(world)
        self._i = i

    @property
    def index(self) -> int:
        """Which robot this is."""
        return self._i

    @property
    def positions(self) -> np.ndarray:
        return self._world.knowledge.positions[self._i].copy()

    @property
    def headings(self) -> np.ndarray:
        return self._world.knowledge.headings[self._i].copy()

    @property
    def position_age(self) -> np.ndarray:
        return self._world.step_count - self._world.knowledge.seen[self._i]

    @property
    def explored(self) -> np.ndarray:
        return self._world.knowledge.interior(self._i, K.EXPLORED) != 0

    @property
    def frontier(self) -> np.ndarray:
        return self._world.knowledge.interior(self._i, K.FRONTIER) != 0

    def frontier_cells(self) -> np.ndarray:
        idx = np.flatnonzero(self._world.knowledge.interior(self._i, K.FRONTIER) != 0)
        return np.column_stack(np.divmod(idx, self._world.height))

    @property
    def gain(self) -> np.ndarray:
        return self._world.knowledge.gains[self._i].total.copy()

    @property
    def gain_gaussians(self) -> tuple[tuple[float, float, float, float], ...]:
        return tuple(self._world.knowledge.gains[self._i].gaussians)

    @property
    def mines_found(self) -> np.ndarray:
        """(M,) bool: the mines this robot knows of."""
        return self._world.knowledge.mines[self._i] >= 0

    @property
    def coverage(self) -> float:
        """The fraction of the free cells this robot knows to be explored."""
        return self._world.knowledge.coverage(self._i)

    def voronoi_labels(self) -> np.ndarray:
        w = self._world
        return K.voronoi_labels(w.knowledge.positions[self._i], w.width, w.height, 1.0)

    def voronoi_labels_of(self, cells: np.ndarray) -> np.ndarray:
        return K.voronoi_labels_of_cells(
            self._world.knowledge.positions[self._i], np.asarray(cells, np.int64).reshape(-1, 2)
        )
