"""Every scripted controller on floor plans, with and without line-of-sight sensing, under one
shared map and under a 75 m radio that walls do or do not attenuate (docs/sensing.md,
docs/controllers.md §4).

Families: the example maps office-5 and cave-5 (seeds vary the starts, by the ±5 m jitter, and
the mines) and the generated presets rooms-5, caves-5 and fields-5 (each seed draws a new map;
the seeds are the first of the held-out evaluation seeds, which training never draws). Conditions:

- ``shared``: one shared map, sensing through walls (every figure before line of sight);
- ``shared, LOS``: one shared map, line-of-sight sensing;
- ``75 m disk, LOS``: per-robot maps merged within 75 m, line-of-sight sensing;
- ``75 m multi-wall, LOS``: the same, links up only while the multi-wall path loss allows.

Episodes are cut at ``--step-limit`` steps (default 600; the presets allow 2,000): a level not
reached by then counts as the cut's length. Per (family, condition, controller): T90, T100,
coverage@200, mines@100, distance and collisions (mean ± sd over the seeds), and the paired differences (mean ± standard error over the same
seeds) that isolate each mechanic: ``shared, LOS`` − ``shared`` and ``75 m multi-wall, LOS`` −
``75 m disk, LOS``.

    python -m experiments.sensing                         # 20 seeds; rewrites its EXPERIMENTS.md section
    python -m experiments.sensing --seeds 2 --families office-5 --report /tmp/sensing.md
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from baselines import make_policy
from experiments.report import replace_section
from mrcov_env.evaluation import evaluate, format_mean_sd
from mrcov_env.evaluation.processes import Workers
from mrcov_env.presets import DEFAULT_START_JITTER, HELD_OUT_SEEDS

STEP_LIMIT = 600
ACCOUNT = (
    "Sensing only what is in line of sight costs every map-aware controller time wherever "
    "walls hide cells: little on the example maps, most on the generated ones. On rooms-5 T90 "
    "rises by 27 to 38 steps (paired, SE 2-8) for all four map-aware controllers; on fields-5 "
    "by 25 to 41 (SE 4-8), with 3 to 7 points less coverage@200; on caves-5 DisCoverage and "
    "VIG missed 90 % within 600 steps on 2 and 1 of 20 maps (T90 +62 ± 33 and +40 ± 25), "
    "while nearest-frontier and the boustrophedon planner reached 100 % on all (+21 ± 4, +12 "
    "± 3). On office-5 the rise is at most 12 steps, on cave-5 within ±6. A 75 m radio on top "
    "leaves nearest-frontier and the planner within a few steps of their shared-map figures "
    "but spreads DisCoverage's and VIG's T100 over hundreds of steps (100 % reached on 2 to "
    "17 of 20 maps): stale per-robot maps send robots back over known ground, up to three "
    "times the shared map's distance. Multi-wall against disk at 75 m: every T90 and "
    "coverage@200 difference within 2 SE of zero (only rooms-5 DisCoverage's T100 moves, +122 "
    "± 50): the model's open-field range is 177 m and each wall divides it by 1.48, so at 75 "
    "m few links drop. Under line of sight with a radio, nearest-frontier is the fastest to "
    "90 % on every family (T90 89 to 189) but cave-5 with the multi-wall radio (100.5, the "
    "planner's 98.4). The planner collides most (up to 51 ± 120 "
    "robot-steps on fields-5): it keeps no spacing between robots. The lawnmower, blind to "
    "walls, covers 4-15 % by step 200 on every floor plan. The run took 39 minutes with 2 "
    "worker processes at load 2.5-3.7 (other work beside it); the figures do not depend on "
    "the load."
)
HEADING = "## Floor plans: line-of-sight sensing and wall-attenuated radio"
FIXED = ("office-5", "cave-5")  # example maps: the jitter varies the starts
GENERATED = ("rooms-5", "caves-5", "fields-5")  # a new map per seed
FAMILIES = FIXED + GENERATED
#: (label, overrides)
CONDITIONS: tuple[tuple[str, dict], ...] = (
    ("shared", {}),
    ("shared, LOS", {"line_of_sight": True}),
    ("75 m disk, LOS", {"line_of_sight": True, "comm_range": 75.0, "radio": "disk"}),
    ("75 m multi-wall, LOS", {"line_of_sight": True, "comm_range": 75.0, "radio": "multiwall"}),
)
#: (label, make_policy name, parameters): the map-aware variant of every controller.
CONTROLLERS: tuple[tuple[str, str, dict], ...] = (
    ("DisCoverage (geodesic, CA)", "discoverage",
     {"geodesic": True, "collision_avoidance": True}),
    ("VIG (geodesic, CA)", "vig", {"geodesic": True, "collision_avoidance": True}),
    ("nearest frontier (geodesic, CA)", "nearest-frontier",
     {"geodesic": True, "collision_avoidance": True}),
    ("boustrophedon planner", "boustrophedon", {}),
    ("lawnmower", "lawnmower", {}),
)  # fmt: skip
#: (key, header, EpisodeResult attribute, scale, decimals)
METRICS = (
    ("T90", "T90", "t90", 1.0, 1),
    ("T100", "T100", "t100", 1.0, 0),
    ("coverage_200", "coverage@200 (%)", "coverage_at_200", 100.0, 1),
    ("mines_100", "mines@100", "mines_at_100", 1.0, 1),
    ("distance", "distance (m)", "total_distance", 1.0, 0),
    ("collisions", "collisions", "collisions", 1.0, 1),
)
#: the paired comparisons: (label, condition, minus condition)
CONTRASTS = (
    ("LOS − through walls (shared map)", "shared, LOS", "shared"),
    ("multi-wall − disk radio (75 m, LOS)", "75 m multi-wall, LOS", "75 m disk, LOS"),
)


def seeds_for(family: str, n: int) -> list[int]:
    """Generated families: the first ``n`` held-out seeds (maps training never sees); the example
    maps: 0 .. n - 1."""
    return list(HELD_OUT_SEEDS[:n]) if family in GENERATED else list(range(n))


def _values(results, attr: str, scale: float) -> np.ndarray:
    """Per seed; a level never reached counts as the episode's length (T90/T100), as in
    ``mrcov_env.evaluation.paired_differences``."""
    out = []
    for r in results:
        v = getattr(r, attr)
        if v is None:
            v = r.steps if attr.startswith("t") else np.nan
        out.append(float(v) * scale)
    return np.array(out)


def _one(job) -> dict:
    family, (cond, overrides), (label, name, params), seeds, step_limit = job
    overrides = {"start_jitter": DEFAULT_START_JITTER, **overrides}
    results = evaluate(make_policy(name, **params), family, seeds, overrides=overrides,
                       policy_name=label, scenario_name=family, step_limit=step_limit)  # fmt: skip
    return {"family": family, "condition": cond, "controller": label,
            "results": [_Light(r) for r in results]}  # fmt: skip


class _Light:
    """The per-episode numbers this suite reports (the full curves stay in the worker)."""

    def __init__(self, r):
        self.seed, self.steps = r.seed, r.steps
        for _, _, attr, _, _ in METRICS:
            setattr(self, attr, getattr(r, attr))


def run(n_seeds: int, families=FAMILIES, processes: int = 2, progress: bool = False,
        step_limit: int = STEP_LIMIT) -> list[dict]:  # fmt: skip
    """Every family x condition x controller over ``n_seeds`` seeds."""
    jobs = [(f, c, k, seeds_for(f, n_seeds), step_limit) for f in families for c in CONDITIONS
            for k in CONTROLLERS]  # fmt: skip
    def done(job, n: int) -> None:
        if progress:
            family, (condition, _), (controller, _, _), _, _ = job
            print(f"[{n}/{len(jobs)}] {family} | {condition} | {controller}", file=sys.stderr,
                  flush=True)  # fmt: skip

    with Workers(processes) as workers:
        return workers.map(_one, jobs, done)


def _cell(v: np.ndarray, decimals: int) -> str:
    sd = float(np.nanstd(v, ddof=1)) if len(v) > 1 else float("nan")
    return format_mean_sd(float(np.nanmean(v)), sd, decimals)


def table(rows: list[dict]) -> str:
    head = " | ".join(h for _, h, *_ in METRICS)
    lines = [f"| family | condition | controller | seeds | {head} |",
             "|---|---|---|---:|" + "---:|" * len(METRICS)]  # fmt: skip
    for r in rows:
        res = r["results"]
        cells = []
        for key, _, attr, scale, dec in METRICS:
            v = _values(res, attr, scale)
            if key in ("T90", "T100"):
                n = sum(getattr(e, attr) is not None for e in res)
                cells.append(f"{_cell(v, dec)} ({n}/{len(res)})")
            else:
                cells.append(_cell(v, dec))
        lines.append(f"| {r['family']} | {r['condition']} | {r['controller']} | {len(res)} | "
                     + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def contrasts(rows: list[dict]) -> str:
    """Paired differences (mean ± standard error over the seeds) for each :data:`CONTRASTS`."""
    by = {(r["family"], r["condition"], r["controller"]): r["results"] for r in rows}
    keys = ("T90", "T100", "coverage_200", "mines_100")
    spec = {k: (h, a, s, d) for k, h, a, s, d in METRICS}
    lines = ["| contrast | family | controller | pairs | " + " | ".join(f"Δ {spec[k][0]}"
             for k in keys) + " |", "|---|---|---|---:|" + "---:|" * len(keys)]  # fmt: skip
    for label, a, b in CONTRASTS:
        for (family, cond, controller), res in by.items():
            if cond != a or (family, b, controller) not in by:
                continue
            other = {e.seed: e for e in by[(family, b, controller)]}
            pairs = [(e, other[e.seed]) for e in res if e.seed in other]
            cells = []
            for k in keys:
                _, attr, scale, dec = spec[k]
                d = _values([p[0] for p in pairs], attr, scale) - _values(
                    [p[1] for p in pairs], attr, scale
                )
                d = d[~np.isnan(d)]
                se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
                cells.append(f"{d.mean():+.{dec}f} ± {se:.{dec}f}" if len(d) else "–")
            lines.append(f"| {label} | {family} | {controller} | {len(pairs)} | "
                         + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def section(rows: list[dict], n_seeds: int, command: str, machine: str, step_limit: int) -> str:
    return (
        f"{HEADING}\n\n"
        f"Made by `{command}` on {machine}; episodes cut at {step_limit} steps. "
        f"{n_seeds} seeds per family (example maps: seeds "
        f"0..{n_seeds - 1} with the ±5 m start jitter; generated maps: the first {n_seeds} "
        "held-out seeds, `mrcov_env.presets.HELD_OUT_SEEDS`, one new map each). T-values: mean ± "
        'sd with a level never reached counted as the episode\'s length, "(k/n)" the seeds that '
        "reached it; the rest mean ± sd. Bit-identical on a rerun on the same machine.\n\n"
        + table(rows)
        + "\nPaired differences, mean ± standard error over the same seeds (negative T and "
        "positive coverage/mines favour the first condition):\n\n"
        + contrasts(rows)
        + f"\n**What it shows:** {ACCOUNT}\n"
    )


def machine() -> str:
    """The CPU model and core count (``lscpu``'s), for the report."""
    import os
    import platform

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.sensing",
                                 description=__doc__.split("\n\n")[0])  # fmt: skip
    ap.add_argument("--seeds", type=int, default=20, help="seeds per family (default: 20)")
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES,
                    help="scenario families (default: all five)")  # fmt: skip
    ap.add_argument("--processes", type=int, default=2, help="worker processes (default: 2)")
    ap.add_argument("--step-limit", type=int, default=STEP_LIMIT,
                    help=f"steps per episode at most (default: {STEP_LIMIT})")  # fmt: skip
    ap.add_argument("--report", default="EXPERIMENTS.md",
                    help="report whose section this writes (default: EXPERIMENTS.md)")  # fmt: skip
    ap.add_argument("--progress", action="store_true", help="one line per finished job on stderr")
    args = ap.parse_args(argv)
    if not 1 <= args.seeds <= len(HELD_OUT_SEEDS):
        ap.error(f"--seeds {args.seeds}: expected 1 to {len(HELD_OUT_SEEDS)}")
    if not 1 <= args.processes <= 64:
        ap.error(f"--processes {args.processes}: expected 1 to 64")
    if not 1 <= args.step_limit <= 2000:
        ap.error(f"--step-limit {args.step_limit}: expected 1 to 2000")
    rows = run(args.seeds, args.families, args.processes, args.progress, args.step_limit)
    command = "python -m experiments.sensing" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    replace_section(
        Path(args.report), HEADING, section(rows, args.seeds, command, machine(), args.step_limit)
    )
    print(table(rows))
    print(contrasts(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
