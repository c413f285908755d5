"""What an episode measures: :class:`EpisodeResult` (the curves step by step and the scalar metrics
of ``docs/controllers.md`` §7: steps to 50/90/99/100 % coverage, distance per robot, minimum
spacing, collisions, ...), the per-step recorder the rollout feeds, :func:`summarise` (mean ± sd
rows per (policy, scenario)) and :func:`paired_differences` (one policy minus another on the same
seeds). The rollout is :mod:`mrcov_env.evaluation.rollout`, the tables
:mod:`mrcov_env.evaluation.tables`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from mrcov_env.core import WorldView
from mrcov_env.scenario import Scenario

__all__ = [
    "COVERAGE_AT",
    "COVERAGE_LEVELS",
    "METRICS",
    "MINES_AT",
    "PAIRED_METRICS",
    "SEPARATION_STEPS",
    "EpisodeRecorder",
    "EpisodeResult",
    "paired_differences",
    "paired_value",
    "summarise",
]

#: Coverage levels whose first-reaching step is reported as T50, T90, T99, T100.
COVERAGE_LEVELS: tuple[tuple[str, float], ...] = (
    ("t50", 0.5), ("t90", 0.9), ("t99", 0.99), ("t100", 1.0),
)  # fmt: skip
#: Step after which robots count as "separated" for ``min_spacing_after`` (starts may be close).
SEPARATION_STEPS = 10
#: ``coverage_at_200`` is the coverage after this many steps.
COVERAGE_AT = 200
#: ``mines_at_100`` is the number of mines found after this many steps: mines found at equal
#: time, where the final count is the same for every policy that covers the whole map.
MINES_AT = 100


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class EpisodeResult:
    """One episode of one policy on one scenario and seed.

    Curves have ``steps + 1`` entries: index 0 is the state right after ``reset`` (the robots have
    already sensed from their start poses), index t the state after the t-th ``step``. Arrays are
    read-only. ``None`` marks a metric that is undefined for this episode (a coverage level never
    reached, spacing with a single robot, ``coverage_at_200`` of an episode truncated earlier).
    """

    policy: str
    scenario: str  # label: the preset name (or file stem), as given to ``evaluate``
    seed: int | None
    config: Scenario = dataclasses.field(repr=False)  # the resolved scenario, overrides applied
    steps: int
    terminated: bool  # True: ended by the goal (coverage / all mines); False: truncated
    # --- curves, (steps + 1,) unless noted
    coverage: np.ndarray = dataclasses.field(repr=False)  # explored free fraction, in [0, 1]
    mines_found_curve: np.ndarray = dataclasses.field(repr=False)  # int, mines found so far
    idle: np.ndarray = dataclasses.field(repr=False)  # int, robots with no frontier in their cell
    spacing: np.ndarray = dataclasses.field(repr=False)  # min pairwise distance (inf for 1 robot)
    positions: np.ndarray = dataclasses.field(repr=False)  # (steps + 1, N, 2) metres
    # --- scalars
    t50: int | None
    t90: int | None
    t99: int | None
    t100: int | None
    coverage_at_200: float | None
    mines_at_100: int | None
    final_coverage: float
    mines_found: int
    n_mines: int
    distance: np.ndarray = dataclasses.field(repr=False)  # (N,) metres per robot
    total_distance: float
    min_spacing: float | None  # over the whole episode (None: one robot)
    min_spacing_after: float | None  # from step SEPARATION_STEPS on (None: one robot / too short)
    collisions: int  # robot-steps closer than collision_distance to another robot
    collisions_per_robot: np.ndarray = dataclasses.field(repr=False)  # (N,)
    idle_mean: float  # mean idle robots per step
    # --- extras for figures
    mines: np.ndarray = dataclasses.field(repr=False)  # (M, 2) mine positions, metres
    mine_found_step: np.ndarray = dataclasses.field(repr=False)  # (M,) step found, -1: never
    gain_gaussians: tuple = dataclasses.field(repr=False)  # final Phi_dynamic (x, y, sigma, amp)
    wall_time: float = dataclasses.field(repr=False)  # seconds for the episode
    frames: tuple[np.ndarray, ...] | None = dataclasses.field(default=None, repr=False)
    frame_steps: tuple[int, ...] | None = dataclasses.field(default=None, repr=False)
    # the episode's own free cells where its map was generated (Scenario.map_generator), else None
    free: np.ndarray | None = dataclasses.field(default=None, repr=False)

    def scalars(self) -> dict[str, Any]:
        """The scalar metrics as a plain dict (identifiers included)."""
        skip = {"config", "coverage", "mines_found_curve", "idle", "spacing", "positions",
                "distance", "collisions_per_robot", "mines", "mine_found_step", "gain_gaussians",
                "frames", "frame_steps", "free"}  # fmt: skip
        return {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in skip
        }


# ---------------------------------------------------------------------- curves


def _min_spacing(pos: np.ndarray) -> float:
    n = len(pos)
    if n < 2:
        return math.inf
    d = pos[:, None, :] - pos[None, :, :]
    d2 = np.einsum("ijk,ijk->ij", d, d)
    d2[np.diag_indices(n)] = np.inf
    return float(math.sqrt(d2.min()))


def _idle_robots(world: WorldView, n: int) -> int:
    """Robots whose own Voronoi cell holds no frontier cell (Haumann's "unemployed")."""
    cells = world.frontier_cells()
    if len(cells) == 0:
        return n
    if n == 1:
        return 0
    owners = np.bincount(world.voronoi_labels_of(cells), minlength=n)
    return int(np.count_nonzero(owners == 0))


def _first(curve: np.ndarray, level: float) -> int | None:
    hit = np.flatnonzero(curve >= level)
    return int(hit[0]) if len(hit) else None


class EpisodeRecorder:
    """The curves of one episode: :meth:`record` right after ``reset`` and after every step, then
    :meth:`result` computes the scalar metrics from them and from the world's own counters."""

    def __init__(self, world: WorldView, n_robots: int):
        self.world, self.n = world, n_robots
        self.coverage: list[float] = []
        self.mines: list[int] = []
        self.idle: list[int] = []
        self.spacing: list[float] = []
        self.positions: list[np.ndarray] = []

    def record(self) -> None:
        world = self.world
        pos = world.positions
        self.positions.append(pos)
        self.spacing.append(_min_spacing(pos))
        self.coverage.append(world.coverage)
        self.mines.append(int(np.count_nonzero(world.mines_found)))
        self.idle.append(_idle_robots(world, self.n))

    def result(
        self,
        *,
        policy: str,
        scenario: str,
        seed: int | None,
        config: Scenario,
        steps: int,
        terminated: bool,
        wall_time: float,
        frames: tuple[np.ndarray, ...] | None = None,
        frame_steps: tuple[int, ...] | None = None,
    ) -> EpisodeResult:
        """The episode's :class:`EpisodeResult` after ``steps`` steps (``terminated``: by the goal)."""
        world, n, t, mines, idle = self.world, self.n, steps, self.mines, self.idle
        cov = _frozen(np.array(self.coverage))
        sp = _frozen(np.array(self.spacing))
        dist = _frozen(world.distance)
        coll = _frozen(world.collision_steps)
        found_step = _frozen(world.mine_found_step)
        levels = {name: _first(cov, level) for name, level in COVERAGE_LEVELS}
        if t >= COVERAGE_AT:
            cov_200 = float(cov[COVERAGE_AT])
        elif terminated:  # the goal was reached earlier, and explored cells stay explored
            cov_200 = float(cov[-1])
        else:
            cov_200 = None
        # after the goal no mine is found any more, so an earlier end counts its final number
        mines_100 = int(mines[min(MINES_AT, t)]) if t >= MINES_AT or terminated else None
        after = sp[SEPARATION_STEPS:]
        return EpisodeResult(
            policy=policy,
            scenario=scenario,
            seed=seed,
            config=config,
            steps=t,
            terminated=terminated,
            coverage=cov,
            mines_found_curve=_frozen(np.array(mines, np.int64)),
            idle=_frozen(np.array(idle, np.int64)),
            spacing=sp,
            positions=_frozen(np.stack(self.positions)),
            **levels,
            coverage_at_200=cov_200,
            mines_at_100=mines_100,
            final_coverage=float(cov[-1]),
            mines_found=int(mines[-1]),
            n_mines=len(found_step),
            distance=dist,
            total_distance=float(dist.sum()),
            min_spacing=float(sp.min()) if n > 1 else None,
            min_spacing_after=float(after.min()) if n > 1 and len(after) else None,
            collisions=int(coll.sum()),
            collisions_per_robot=coll,
            idle_mean=float(np.mean(idle)),
            mines=_frozen(world.mines),
            mine_found_step=found_step,
            gain_gaussians=world.gain_gaussians,
            wall_time=wall_time,
            frames=frames,
            frame_steps=frame_steps,
            free=None if world.map_seed is None else _frozen(world.free),
        )


# ---------------------------------------------------------------------- summaries

#: (key, EpisodeResult attribute) of every metric summarised.
METRICS: tuple[tuple[str, str], ...] = (
    ("T50", "t50"), ("T90", "t90"), ("T99", "t99"), ("T100", "t100"),
    ("coverage_200", "coverage_at_200"), ("final_coverage", "final_coverage"),
    ("mines_100", "mines_at_100"), ("mines_found", "mines_found"), ("mines_total", "n_mines"),
    ("distance", "total_distance"), ("min_spacing", "min_spacing"),
    ("min_spacing_after", "min_spacing_after"), ("collisions", "collisions"),
    ("idle_mean", "idle_mean"), ("steps", "steps"),
)  # fmt: skip


def summarise(results: Iterable[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per (policy, scenario), in first-seen order: ``seeds`` (episodes) and, for each
    metric key in :data:`METRICS`, ``<key>_mean``, ``<key>_sd`` (sample sd; NaN below 2 values)
    and ``<key>_n`` (episodes where it is defined: for T50..T100, those that reached the level).
    Means and sds are over the defined values only; with none, both are None."""
    groups: dict[tuple[str, str], list[EpisodeResult]] = {}
    for r in results:
        groups.setdefault((r.policy, r.scenario), []).append(r)
    rows = []
    for (policy, scenario), rs in groups.items():
        row: dict[str, Any] = {"policy": policy, "scenario": scenario, "seeds": len(rs)}
        for key, attr in METRICS:
            vals = np.array([v for v in (getattr(r, attr) for r in rs) if v is not None], float)
            if len(vals) == 0:
                mean = sd = None
            else:
                mean = float(vals.mean())
                sd = float(vals.std(ddof=1)) if len(vals) > 1 else math.nan
            row[f"{key}_mean"], row[f"{key}_sd"], row[f"{key}_n"] = mean, sd, len(vals)
        rows.append(row)
    return rows


#: Metrics of :func:`paired_differences`: (key, header, EpisodeResult attribute, scale).
PAIRED_METRICS: tuple[tuple[str, str, str, float], ...] = (
    ("coverage_200", f"Δ coverage@{COVERAGE_AT} (points)", "coverage_at_200", 100.0),
    ("T90", "Δ T90 (steps)", "t90", 1.0),
    ("mines_100", f"Δ mines@{MINES_AT}", "mines_at_100", 1.0),
)


def paired_value(r: EpisodeResult, attr: str) -> float | None:
    """A metric for pairing; a coverage level never reached counts as the episode's length (a
    lower bound of the true value, so the policy that missed it is not favoured)."""
    v = getattr(r, attr)
    if v is None and attr.startswith("t"):
        return float(r.steps)
    return None if v is None else float(v)


def paired_differences(
    results: Iterable[EpisodeResult], policy: str, against: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """``policy`` minus each other policy, episode by episode on the same (scenario, seed).

    One row per (other policy, scenario): for each metric of :data:`PAIRED_METRICS`,
    ``<key>_diff`` (mean of the paired differences, scaled), ``<key>_se`` (their standard error,
    sd / sqrt(n)) and ``<key>_n`` (pairs where both are defined). A negative T90 difference and a
    positive coverage or mines difference favour ``policy``.
    """
    results = list(results)
    mine = {(r.scenario, r.seed): r for r in results if r.policy == policy}
    if not mine:
        raise ValueError(f"no episodes of policy {policy!r} in the results")
    others = list(dict.fromkeys(r.policy for r in results if r.policy != policy))
    if against is not None:
        others = [o for o in others if o in against]
    rows = []
    for other in others:
        by_scenario: dict[str, list[tuple[EpisodeResult, EpisodeResult]]] = {}
        for r in results:
            if r.policy == other and (r.scenario, r.seed) in mine:
                by_scenario.setdefault(r.scenario, []).append((mine[(r.scenario, r.seed)], r))
        for scenario, pairs in by_scenario.items():
            row: dict[str, Any] = {"policy": policy, "against": other, "scenario": scenario,
                                   "pairs": len(pairs)}  # fmt: skip
            for key, _, attr, scale in PAIRED_METRICS:
                d = [
                    (a - b) * scale
                    for a, b in ((paired_value(x, attr), paired_value(y, attr)) for x, y in pairs)
                    if a is not None and b is not None
                ]
                n = len(d)
                row[f"{key}_diff"] = float(np.mean(d)) if n else None
                row[f"{key}_se"] = float(np.std(d, ddof=1) / math.sqrt(n)) if n > 1 else None
                row[f"{key}_n"] = n
            rows.append(row)
    return rows
