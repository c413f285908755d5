"""Limited communication (``Scenario.comm_range``): DisCoverage and VIG with 5 and 10 robots on
thesis-multi5 when each robot keeps its own map and maps merge only within radio range, against
the thesis's one shared map; DisCoverage's ``idle_mode="rendezvous"`` beside its thesis "stop".

Settings as in the thesis reproduction (``speed_control``: idle robots stop) with the ±5 m start
jitter, so that seeds vary the starts and the mines. Besides the metrics of ``summarise``, each
episode records the redundancy (cells a robot explored that a teammate had already explored;
robot-steps whose sensing added only such cells) and the mean age of each robot's knowledge of
the others' positions, read from the world's view before each decision.

    python -m experiments.comm                       # 10 seeds; appends to EXPERIMENTS.md
    python -m experiments.comm --seeds 2 --report /tmp/comm.md --figures /tmp/comm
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
from mrcov_env.evaluation.processes import Workers
from mrcov_env.presets import DEFAULT_START_JITTER

HEADING = "## Limited communication: per-robot maps merged within radio range"
OVERRIDES = {"speed_control": True, "start_jitter": DEFAULT_START_JITTER}
#: (label, comm_range, comm_loss): None is the one shared map.
RADIOS = (("shared", None, 0.0), ("150 m", 150.0, 0.0), ("75 m", 75.0, 0.0),
          ("75 m, loss 0.3", 75.0, 0.3), ("40 m", 40.0, 0.0), ("20 m", 20.0, 0.0))  # fmt: skip
CONTROLLERS = (("discoverage", {}), ("vig", {}), ("discoverage", {"idle_mode": "rendezvous"}))
ROBOTS = (5, 10)
LINK_EVERY = 10  # steps between the exchange graphs drawn on the trajectories

ACCOUNT = (
    "DisCoverage's decision is local (each robot scores the frontier of its own Voronoi cell), so "
    "it runs unchanged on each robot's own knowledge; what does not survive is the performance "
    "the thesis reports, which assumes one shared map. With a 150 m radio (half the map) the "
    "team is close to the shared map (5 robots: T90 +5 %, T100 on 9/10 seeds). From 75 m down, "
    "coverage@200 falls (5 robots: 98.7 % shared, 85.5 % at 75 m, 79.5 % at 40 m, 71.3 % at "
    "20 m), redundancy grows to tens of thousands of cells explored again, and the thesis's "
    "idle rule (stop when the own cell holds no frontier) strands robots: a robot whose stale "
    "map puts a teammate's last known position next to it leaves that region to the teammate, "
    "who may be far away, so T100 is reached on only 4-5 of 10 seeds at 75 m and below (10 "
    "robots: 1/10 at 40 m, 0/10 at 20 m). VIG behaves alike. A 30 % link loss at 75 m changes "
    "little, since exchanges are attempted every step. The rendezvous idle mode (an idle robot "
    "heads for the teammate it saw most recently) restores T100 on 10/10 seeds at every range "
    "with 5 robots and on 10/10 down to 40 m (9/10 at 20 m) with 10 robots, with T90 and "
    "coverage@200 unchanged and knowledge age cut 2-13 fold, at the price of 27-155 % more "
    "distance. Distribution survives in the computation, not in the communication: the "
    "thesis's figures need a radio covering a large part of the map, or a behaviour that "
    "brings the robots back together."
)


class KnowledgeRecorder:
    """Wraps a policy; per episode, the redundancy and mean knowledge age seen before each
    decision, and the exchange graph every ``LINK_EVERY`` steps."""

    def __init__(self, policy):
        self.policy = policy
        self.name = policy.name
        self.episodes: list[dict] = []

    def reset(self, env, seed):
        self.policy.reset(env, seed)
        self.episodes.append({"age": [], "links": []})

    def act(self, observations, world):
        e = self.episodes[-1]
        e["cells"], e["steps"] = world.redundant_cells, int(world.redundant_steps.sum())
        e["age"].append(float(world.knowledge_age.mean()))
        if world.step_count % LINK_EVERY == 0:
            e["links"].append((world.positions, np.argwhere(np.triu(world.links, 1))))
        return self.policy.act(observations, world)


def _one(job):
    (name, params), n, (label, radius, loss), seeds = job
    ov = {**OVERRIDES, "n_robots": n}
    if radius is not None:
        ov.update(comm_range=radius, comm_loss=loss)
    pname = name + (f" {params['idle_mode']}" if params else "")
    rec = KnowledgeRecorder(make_policy(name, **params))
    res = evaluate(rec, "thesis-multi5", seeds, overrides=ov, policy_name=label,
                   scenario_name=f"{pname} N={n}")  # fmt: skip
    (row,) = summarise(res)
    row.update(controller=pname, n=n, radio=label, results=res, episodes=rec.episodes)
    return row


def run(seeds: Sequence[int], processes: int = 2) -> list[dict]:
    """Every controller x robot count x radio over ``seeds``: summary rows with the recordings."""
    jobs = [
        (c, n, r, list(seeds))
        for c in CONTROLLERS
        for n in ROBOTS
        for r in RADIOS
        if not (c[1] and r[1] is None)
    ]  # fmt: skip (rendezvous = global when shared)
    with Workers(processes) as workers:
        return workers.map(_one, jobs)


def table(rows: list[dict]) -> str:
    lines = [
        "| controller | robots | radio | T90 | T100 (reached) | coverage@200 (%) | "
        "redundant cells | redundant robot-steps | knowledge age (steps) | distance (m) |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        cells = np.array([e["cells"] for e in r["episodes"]], float)
        steps = np.array([e["steps"] for e in r["episodes"]], float)
        age = np.array([np.mean(e["age"]) for e in r["episodes"]])
        lines.append(
            f"| {r['controller']} | {r['n']} | {r['radio']} | "
            f"{format_mean_sd(r['T90_mean'], r['T90_sd'])} | "
            f"{format_mean_sd(r['T100_mean'], r['T100_sd'])} ({r['T100_n']}/{r['seeds']}) | "
            f"{format_mean_sd(100 * r['coverage_200_mean'], 100 * r['coverage_200_sd'], 1)} | "
            f"{format_mean_sd(cells.mean(), cells.std(ddof=1), 0)} | "
            f"{format_mean_sd(steps.mean(), steps.std(ddof=1), 0)} | "
            f"{format_mean_sd(age.mean(), age.std(ddof=1), 1)} | "
            f"{format_mean_sd(r['distance_mean'], r['distance_sd'], 0)} |"
        )
    return "\n".join(lines) + "\n"


def figures(rows: list[dict], out: Path) -> list[Path]:
    """Coverage vs step per radio for each controller and robot count; seed 0's trajectories of
    DisCoverage with 5 robots at 40 m with the exchange graph every ``LINK_EVERY`` steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mrcov_env.evaluation import plots
    from mrcov_env.render import robot_colour

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for c, n in dict.fromkeys((r["controller"], r["n"]) for r in rows):
        mine = [e for r in rows if (r["controller"], r["n"]) == (c, n) for e in r["results"]]
        slug = c.replace(" ", "_")
        paths.append(plots.plot_coverage(mine, out / f"comm_{slug}_{n}_coverage.png"))
    (r,) = [r for r in rows if (r["controller"], r["n"], r["radio"]) == ("discoverage", 5, "40 m")]
    res, ep = r["results"][0], r["episodes"][0]
    cfg = res.config
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    for pos, pairs in ep["links"]:
        for i, j in pairs:
            ax.plot(*pos[[i, j]].T, color="0.5", lw=0.6, alpha=0.5)
    for i in range(cfg.n_robots):
        ax.plot(*res.positions[:, i].T, color=np.array(robot_colour(i)) / 255.0, lw=1.0)
    ax.set(xlim=(0, cfg.width), ylim=(0, cfg.height), aspect="equal", xlabel="x (m)",
           ylabel="y (m)", title=f"DisCoverage, 5 robots, 40 m radio: links every {LINK_EVERY} steps")  # fmt: skip
    path = out / "comm_discoverage_5_40m_links.png"
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return [*paths, path]


def section(rows, seeds, command, figs, base) -> str:
    rel = [p.resolve().relative_to(base) if p.resolve().is_relative_to(base) else p for p in figs]
    return (
        f"{HEADING}\n\n"
        f"Made by `{command}` ({len(seeds)} seeds: {seeds[0]}..{seeds[-1]}). Settings: "
        "thesis-multi5 with `n_robots` 5 or 10, `speed_control=True`, ±5 m start jitter; "
        "`comm_range` as in the radio column (shared: one map, the thesis's), exchanges every "
        "step over connected components (`comm_hops=None`). T-values over the seeds that reached "
        'the level, "(k/n)" how many did; redundancy and knowledge age as of the last decision.\n\n'
        + table(rows)
        + f"\n**What survives of the thesis's claim of distribution:** {ACCOUNT}\n\n"
        + ("Figures: " + ", ".join(f"[{p.stem}]({p})" for p in rel) + "\n" if rel else "")
    )


def write_section(path: Path, text: str) -> None:
    """Replace this module's section of the report at ``path``, or append it."""
    replace_section(path, HEADING, text)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.comm", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default: 10)")
    ap.add_argument("--processes", type=int, default=2, help="worker processes (default: 2)")
    ap.add_argument("--report", default="EXPERIMENTS.md",
                    help="report whose section this writes (default: EXPERIMENTS.md)")  # fmt: skip
    ap.add_argument("--figures", default="docs/comm", help="figure folder (default: docs/comm)")
    ap.add_argument("--no-plots", action="store_true", help="skip the figures")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds {args.seeds}: expected at least 1")
    seeds = list(range(args.seeds))
    rows = run(seeds, args.processes)
    report = Path(args.report)
    figs = [] if args.no_plots else figures(rows, Path(args.figures))
    command = "python -m experiments.comm" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    write_section(report, section(rows, seeds, command, figs, report.resolve().parent))
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
