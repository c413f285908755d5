"""Rollouts of any policy through the env API, with the thesis's team metrics.

A ``Policy`` is what scripted controllers (``baselines``) and learned agents (``agents``) share:
``reset(env, seed)`` at the start of an episode, then ``act(observations, world)`` every step,
returning ``{agent: action}`` in the env's action space. Scripted controllers read ``world``
(``env.unwrapped.world``, the map the thesis's robots share); learned ones read ``observations``.

:func:`evaluate` runs a policy for a list of seeds, only through ``env.reset`` / ``env.step``, and
returns one :class:`EpisodeResult` per seed: the curves (coverage, mines found, idle robots,
minimum spacing, positions) step by step and the scalar metrics of ``docs/controllers.md`` §7
(steps to 50/90/99/100 % coverage, distance per robot, minimum spacing, collisions, ...).
:func:`summarise` turns results into mean ± sd rows per (policy, scenario);
:func:`to_markdown` and :func:`to_csv` write them. Figures are in :mod:`mrcov_env.plots`.

Example::

    from mrcov_env.evaluation import evaluate, summarise, to_markdown
    results = evaluate(policy, "thesis-vig4", range(10), overrides={"start_jitter": 5.0})
    print(to_markdown(summarise(results)))
"""

from __future__ import annotations

import csv
import dataclasses
import math
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mrcov_env.core import WorldView
from mrcov_env.presets import SCENARIOS
from mrcov_env.scenario import Scenario

__all__ = [
    "COVERAGE_AT",
    "MINES_AT",
    "COVERAGE_LEVELS",
    "MARKDOWN_COLUMNS",
    "METRICS",
    "PAIRED_METRICS",
    "SEPARATION_STEPS",
    "EpisodeResult",
    "Policy",
    "evaluate",
    "paired_differences",
    "paired_markdown",
    "paired_value",
    "summarise",
    "to_csv",
    "to_markdown",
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


@runtime_checkable
class Policy(Protocol):
    """Anything that acts in ``mrcov_v0`` through ``env.step``."""

    def reset(self, env: Any, seed: int | None) -> None:
        """Called after ``env.reset(seed=seed)``, before the first ``act``."""

    def act(self, observations: dict, world: WorldView) -> dict:
        """Actions for every live agent, in ``env.action_space(agent)``."""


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

    def scalars(self) -> dict[str, Any]:
        """The scalar metrics as a plain dict (identifiers included)."""
        skip = {"config", "coverage", "mines_found_curve", "idle", "spacing", "positions",
                "distance", "collisions_per_robot", "mines", "mine_found_step", "gain_gaussians",
                "frames", "frame_steps"}  # fmt: skip
        return {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in skip
        }


# ---------------------------------------------------------------------- rollouts


def _policy_name(policy: Any) -> str:
    name = getattr(policy, "name", None)
    return name if isinstance(name, str) and name else type(policy).__name__


def _scenario_name(scenario: str | Scenario, overrides: Mapping[str, Any]) -> str:
    if isinstance(scenario, str):
        base = scenario
    else:
        base = next((k for k, v in SCENARIOS.items() if v == scenario), "custom")
    if overrides:
        base += "[" + ",".join(f"{k}={v}" for k, v in overrides.items()) + "]"
    return base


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


class _Progress:
    """tqdm bars over episodes and steps, or nothing (tqdm is optional)."""

    def __init__(self, enabled: bool, total: int, desc: str):
        self._tqdm = None
        self.episodes = self.steps = None
        if not enabled:
            return
        try:
            from tqdm.auto import tqdm
        except ModuleNotFoundError:
            print(
                "mrcov: progress bars need tqdm (pip install tqdm); running without them",
                file=sys.stderr,
            )
            return
        self._tqdm = tqdm
        self.episodes = tqdm(total=total, desc=desc, unit="ep", position=0, leave=True)

    def start_episode(self, seed, max_steps: int) -> None:
        if self._tqdm is not None:
            self.steps = self._tqdm(
                total=max_steps, desc=f"seed {seed}", unit="step", position=1, leave=False
            )

    def step(self) -> None:
        if self.steps is not None:
            self.steps.update()

    def end_episode(self, coverage: float) -> None:
        if self.steps is not None:
            self.steps.close()
            self.steps = None
        if self.episodes is not None:
            self.episodes.set_postfix(coverage=f"{coverage:.3f}")
            self.episodes.update()

    def close(self) -> None:
        if self.steps is not None:
            self.steps.close()
        if self.episodes is not None:
            self.episodes.close()


def evaluate(
    policy: Policy,
    scenario: str | Scenario,
    seeds: Iterable[int | None],
    *,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = False,
    record_video: bool | Iterable[int] = False,
    video_every: int = 5,
    policy_name: str | None = None,
    scenario_name: str | None = None,
) -> list[EpisodeResult]:
    """Run ``policy`` on ``scenario`` once per seed, through ``env.reset`` / ``env.step`` only.

    ``scenario`` is a preset name or a :class:`~mrcov_env.Scenario`; ``overrides`` are Scenario
    fields passed to :func:`mrcov_env.parallel_env`. Per seed: ``obs, _ = env.reset(seed=seed)``,
    ``policy.reset(env, seed)``, then ``env.step(policy.act(obs, env.unwrapped.world))`` until no
    agent is left (goal reached or ``max_steps``).

    ``record_video``: True keeps ``rgb_array`` frames of every episode, or give the seeds to
    record; frames are kept at step 0, every ``video_every``-th step and the last step
    (a 300 x 300 map gives ~1 MB frames: keep ``video_every`` large for long episodes).
    ``policy_name`` defaults to ``policy.name`` or the class name; ``scenario_name`` to the preset
    name (with the overrides in brackets), which is how :func:`summarise` groups results.
    """
    from mrcov_env.mrcov_v0 import parallel_env

    overrides = dict(overrides or {})
    seeds = list(seeds)
    if video_every < 1:
        raise ValueError(f"video_every = {video_every!r} is invalid: expected an integer >= 1")
    if isinstance(record_video, bool):
        video_seeds = set(seeds) if record_video else set()
    else:
        video_seeds = set(record_video)
    pname = policy_name or _policy_name(policy)
    sname = scenario_name or _scenario_name(scenario, overrides)
    env = parallel_env(scenario, render_mode="rgb_array" if video_seeds else None, **overrides)
    world = env.unwrapped.world
    cfg = env.unwrapped.scenario
    n = cfg.n_robots
    bar = _Progress(progress, len(seeds), f"{pname} on {sname}")
    results = []
    try:
        for seed in seeds:
            bar.start_episode(seed, cfg.max_steps)
            results.append(
                _episode(
                    env,
                    world,
                    cfg,
                    n,
                    policy,
                    seed,
                    pname,
                    sname,
                    seed in video_seeds,
                    video_every,
                    bar,
                )
            )
            bar.end_episode(results[-1].final_coverage)
    finally:
        bar.close()
        env.close()
    return results


def _episode(
    env,
    world: WorldView,
    cfg: Scenario,
    n: int,
    policy: Policy,
    seed,
    pname: str,
    sname: str,
    video: bool,
    video_every: int,
    bar: _Progress,
) -> EpisodeResult:
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    coverage, mines, idle, spacing, positions = [], [], [], [], []
    frames, frame_steps = [], []

    def record() -> None:
        pos = world.positions
        positions.append(pos)
        spacing.append(_min_spacing(pos))
        coverage.append(world.coverage)
        mines.append(int(np.count_nonzero(world.mines_found)))
        idle.append(_idle_robots(world, n))

    record()
    if video:
        frames.append(env.render())
        frame_steps.append(0)
    terminated = False
    t = 0
    while env.agents:
        obs, _, terms, _, _ = env.step(policy.act(obs, world))
        t += 1
        terminated = any(terms.values())
        record()
        bar.step()
        if video and (t % video_every == 0 or not env.agents):
            frames.append(env.render())
            frame_steps.append(t)

    cov = _frozen(np.array(coverage))
    sp = _frozen(np.array(spacing))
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
        policy=pname,
        scenario=sname,
        seed=seed,
        config=cfg,
        steps=t,
        terminated=terminated,
        coverage=cov,
        mines_found_curve=_frozen(np.array(mines, np.int64)),
        idle=_frozen(np.array(idle, np.int64)),
        spacing=sp,
        positions=_frozen(np.stack(positions)),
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
        wall_time=time.perf_counter() - t0,
        frames=tuple(frames) if video else None,
        frame_steps=tuple(frame_steps) if video else None,
    )


# ---------------------------------------------------------------------- tables

#: (key, EpisodeResult attribute) of every metric summarised.
METRICS: tuple[tuple[str, str], ...] = (
    ("T50", "t50"), ("T90", "t90"), ("T99", "t99"), ("T100", "t100"),
    ("coverage_200", "coverage_at_200"), ("final_coverage", "final_coverage"),
    ("mines_100", "mines_at_100"), ("mines_found", "mines_found"), ("mines_total", "n_mines"),
    ("distance", "total_distance"), ("min_spacing", "min_spacing"),
    ("min_spacing_after", "min_spacing_after"), ("collisions", "collisions"),
    ("idle_mean", "idle_mean"), ("steps", "steps"),
)  # fmt: skip

#: Columns of :func:`to_markdown` by default: (row key, header).
MARKDOWN_COLUMNS: tuple[tuple[str, str], ...] = (
    ("policy", "policy"), ("scenario", "scenario"), ("seeds", "seeds"),
    ("T50", "T50"), ("T90", "T90"), ("T99", "T99"), ("T100", "T100"),
    ("coverage_200", f"coverage@{COVERAGE_AT} (%)"), ("mines_100", f"mines@{MINES_AT}"),
    ("mines_found", "mines found"),
    ("distance", "total distance (m)"),
    ("min_spacing_after", f"min spacing after step {SEPARATION_STEPS} (m)"),
    ("collisions", "collisions (robot-steps)"),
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


def paired_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The rows of :func:`paired_differences` as a markdown table (mean ± standard error)."""
    head = ["difference", "scenario", "pairs"] + [h for _, h, _, _ in PAIRED_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 3 + "---:|" * len(PAIRED_METRICS)]
    for row in rows:
        cells = [f"{row['policy']} − {row['against']}", row["scenario"], str(row["pairs"])]
        for key, _, _, _ in PAIRED_METRICS:
            diff, se = row[f"{key}_diff"], row[f"{key}_se"]
            cells.append("–" if diff is None else f"{diff:+.1f} ± {se or 0.0:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_mean_sd(mean, sd, digits: int = 1, scale: float = 1.0) -> str:
    """``mean ± sd`` (scaled, rounded); "–" for no value, no "± sd" for a single one."""
    if mean is None:
        return "–"
    text = f"{mean * scale:.{digits}f}"
    if sd is not None and not math.isnan(sd):
        text += f" ± {sd * scale:.{digits}f}"
    return text


def _cell(row: Mapping[str, Any], key: str) -> str:
    if key in ("policy", "scenario", "seeds"):
        return str(row[key])
    mean, sd, n = row[f"{key}_mean"], row[f"{key}_sd"], row[f"{key}_n"]
    if key.startswith("T"):
        return f"{format_mean_sd(mean, sd, 1)} ({n}/{row['seeds']})"
    text = _value(key, mean, sd, row)
    return text if n == row["seeds"] or mean is None else f"{text} ({n}/{row['seeds']})"


def _value(key: str, mean, sd, row: Mapping[str, Any]) -> str:
    if key in ("coverage_200", "final_coverage"):
        return format_mean_sd(mean, sd, 1, 100.0)
    if key == "mines_found":
        total = row.get("mines_total_mean")
        return format_mean_sd(mean, sd, 1) + (f" / {total:g}" if total is not None else "")
    if key in ("distance", "steps"):
        return format_mean_sd(mean, sd, 0)
    if key == "idle_mean":
        return format_mean_sd(mean, sd, 2)
    return format_mean_sd(mean, sd, 1)


def to_markdown(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[tuple[str, str]] = MARKDOWN_COLUMNS
) -> str:
    """A GitHub-markdown table of :func:`summarise` rows: mean ± sd; "(k/n)": the seeds that
    reached each coverage level (always shown for T50..T100) or, for other metrics, where it is
    defined (shown only when not all); "–" where undefined. ``columns``: (row key, header)."""
    head = [h for _, h in columns]
    lines = [
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---" if k in ("policy", "scenario") else "---:" for k, _ in columns) + "|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row, k) for k, _ in columns) + " |")
    return "\n".join(lines) + "\n"


def to_csv(rows: Sequence[Mapping[str, Any]], path: str | PathLike[str]) -> Path:
    """Write :func:`summarise` rows to ``path`` (every key a column; None and NaN empty)."""
    path = Path(path)
    keys: list[str] = []
    for row in rows:
        keys.extend(k for k in row if k not in keys)
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in keys})
    return path


def _csv_value(v: Any) -> Any:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return v
