"""Straight-line against obstacle-aware (geodesic) controllers on the example maps
(docs/controllers.md §4a): DisCoverage, VIG and nearest-frontier, each with ``geodesic`` False and
True, on office-5, field-5 and cave-5 over the same seeds, through the env API.

Settings as in the thesis reproduction (``speed_control``: idle robots stop) with the ±5 m start
jitter, so that seeds vary the starts and the mines. Besides the metrics of ``summarise``, each
episode counts *pressing* robot-steps: a robot told to move at least half a metre that moved less
than 5 cm, which is a robot driving into a wall.

    python -m experiments.maps                       # 10 seeds; appends to EXPERIMENTS.md
    python -m experiments.maps --seeds 2 --report /tmp/maps.md --figures /tmp/maps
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
from mrcov_env.evaluation import evaluate, format_mean_sd, summarise
from mrcov_env.presets import DEFAULT_START_JITTER

MAPS = ("office-5", "field-5", "cave-5")
CONTROLLERS = ("discoverage", "vig", "nearest-frontier")
OVERRIDES = {"speed_control": True, "start_jitter": DEFAULT_START_JITTER}
HEADING = "## Obstacle-aware controllers on the example maps (docs/controllers.md §4a)"
PRESS_MIN, PRESS_MOVED = 0.5, 0.05  # metres: told to move at least this, moved less than that

ACCOUNT = (
    "A straight-line robot heads for the frontier of its Euclidean Voronoi cell through whatever "
    "lies between, and map walls, unlike circular obstacles, are not filtered by B4, so it drives "
    "into the wall and stays there: the pressing column is close to 5 robots x 2000 steps. On "
    "office-5 the robots start in the corridor and their cells' frontier lies in the rooms "
    "beside it: within a few steps every robot is pressed against a corridor wall, no room is "
    "ever entered, and the 9-12 % explored is what they sensed through the walls from there. On "
    "field-5 they spread over the open ground (about 60 %) until each one's frontier lies across "
    "a no-go zone or the river; they then press against its edge and the far bank stays "
    "unexplored. On cave-5 they cover the starting chamber (about 25 %) and press against its "
    "walls towards the passages. Straight-line VIG and nearest-frontier do the same. The "
    "geodesic variants partition and score by path length, head where the path starts and "
    "follow it: no robot-step pressed against anything, and every seed reached full coverage."
)


class PressCounter:
    """Wraps a policy and counts, per episode, robot-steps that pressed against something."""

    def __init__(self, policy):
        self.policy = policy
        self.name = policy.name
        self.pressed: list[int] = []

    def reset(self, env, seed):
        self.policy.reset(env, seed)
        self.speed = env.unwrapped.scenario.speed
        self.last = None
        self.pressed.append(0)

    def act(self, observations, world):
        dist = world.distance
        if self.last is not None:
            told, before = self.last
            moved = dist - before
            self.pressed[-1] += int(np.count_nonzero((told >= PRESS_MIN) & (moved < PRESS_MOVED)))
        actions = self.policy.act(observations, world)
        told = np.zeros(len(dist))
        for agent, a in actions.items():
            told[self.policy.index[agent]] = (float(np.asarray(a)[1]) + 1.0) / 2.0 * self.speed
        self.last = (told, dist)
        return actions


def run(seeds: Sequence[int], maps=MAPS, progress: bool = False) -> list[dict]:
    """Every map x controller x variant over ``seeds``: summary rows with the pressing counts."""
    rows = []
    for name in maps:
        for controller in CONTROLLERS:
            for geodesic in (False, True):
                label = f"{controller} {'geodesic' if geodesic else 'straight-line'}"
                pol = PressCounter(make_policy(controller, geodesic=geodesic))
                res = evaluate(pol, name, seeds, overrides=OVERRIDES, policy_name=label,
                               scenario_name=name, progress=progress)  # fmt: skip
                (row,) = summarise(res)
                row.update(map=name, label=label, results=res, pressed=np.array(pol.pressed))
                rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    lines = [
        "| map | controller | seeds | T90 | T99 | T100 (reached) | final coverage (%) | "
        "distance (m) | pressing robot-steps |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        cov = np.array([e.final_coverage for e in r["results"]])
        lines.append(
            f"| {r['map']} | {r['label']} | {r['seeds']} | "
            f"{format_mean_sd(r['T90_mean'], r['T90_sd'])} | "
            f"{format_mean_sd(r['T99_mean'], r['T99_sd'])} | "
            f"{format_mean_sd(r['T100_mean'], r['T100_sd'])} ({r['T100_n']}/{r['seeds']}) | "
            f"{format_mean_sd(100 * cov.mean(), 100 * cov.std(), 2)} | "
            f"{format_mean_sd(r['distance_mean'], r['distance_sd'], 0)} | "
            f"{format_mean_sd(r['pressed'].mean(), r['pressed'].std(), 0)} |"
        )
    return "\n".join(lines) + "\n"


def verdict(rows: list[dict]) -> str:
    """Goal: T100 on every seed with the geodesic DisCoverage on every map."""
    parts = []
    for r in rows:
        if r["label"] == "discoverage geodesic":
            ok = r["T100_n"] == r["seeds"]
            parts.append(f"{r['map']} {r['T100_n']}/{r['seeds']}{'' if ok else ' (missed)'}")
    met = all(r["T100_n"] == r["seeds"] for r in rows if r["label"] == "discoverage geodesic")
    return (
        f"**Goal** (T100 on every seed with geodesic DisCoverage): **{'met' if met else 'missed'}** "
        f"— {', '.join(parts)}."
    )


def section(rows: list[dict], seeds: Sequence[int], command: str, figures: list[Path],
            base: Path) -> str:  # fmt: skip
    rel = [
        p.resolve().relative_to(base) if p.resolve().is_relative_to(base) else p for p in figures
    ]
    return (
        f"{HEADING}\n\n"
        f"Made by `{command}` ({len(seeds)} seeds: {seeds[0]}..{seeds[-1]}). Settings: the "
        "presets' maps and starts, `speed_control=True`, ±5 m start jitter; T-values over the "
        'seeds that reached the level, "(k/n)" how many did; *pressing*: robot-steps told to '
        f"move at least {PRESS_MIN} m that moved less than {PRESS_MOVED} m.\n\n"
        + table(rows)
        + f"\n{verdict(rows)}\n\n**What the straight-line controllers do:** {ACCOUNT}\n\n"
        + ("Figures: " + ", ".join(f"[{p.stem}]({p})" for p in rel) + "\n" if rel else "")
    )


def figures(rows: list[dict], out: Path) -> list[Path]:
    """Coverage curves per map, and seed 0's trajectories of both DisCoverage variants."""
    from mrcov_env.evaluation import plots

    paths = []
    for name in dict.fromkeys(r["map"] for r in rows):
        mine = [e for r in rows if r["map"] == name for e in r["results"]]
        paths.append(plots.plot_coverage(mine, out / f"{name}_coverage.png"))
        for r in rows:
            if r["map"] == name and r["label"].startswith("discoverage"):
                e = r["results"][0]
                slug = r["label"].replace(" ", "_")
                paths.append(plots.plot_trajectories(e, out / f"{name}_{slug}_trajectories.png"))
    return paths


def write_section(path: Path, text: str) -> None:
    """Replace this module's section of the report at ``path``, or append it."""
    replace_section(path, HEADING, text)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.maps", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default: 10)")
    ap.add_argument("--maps", nargs="+", default=list(MAPS), choices=MAPS)
    ap.add_argument("--report", default="EXPERIMENTS.md",
                    help="report whose section this writes (default: EXPERIMENTS.md)")  # fmt: skip
    ap.add_argument("--figures", default="docs/maps", help="figure folder (default: docs/maps)")
    ap.add_argument("--no-plots", action="store_true", help="skip the figures")
    ap.add_argument("--progress", action="store_true", help="progress bars on stderr")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds {args.seeds}: expected at least 1")
    seeds = list(range(args.seeds))
    rows = run(seeds, args.maps, args.progress)
    report = Path(args.report)
    figs = [] if args.no_plots else figures(rows, Path(args.figures))
    command = "python -m experiments.maps" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    write_section(report, section(rows, seeds, command, figs, report.resolve().parent))
    print(table(rows))
    print(verdict(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
