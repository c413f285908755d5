"""The thesis's chapter-5 experiments, rerun with the scripted controllers (``evaluate.py --thesis``).

Each experiment names what the thesis reports and what the calibration prototype of
``docs/controllers.md`` §8b gave, runs every configuration over the same seeds through the env API,
and writes one section of the report (the tracked ``EXPERIMENTS.md``) with a table and the
figures. Reproduction settings (docs/controllers.md §0): v = 4.5 m, instant turns, 72 headings,
static Φ for DisCoverage, idle robots stop — which needs ``speed_control`` (a constant-speed
unicycle cannot stand still).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

from baselines import make_policy
from mrcov_env.evaluation import EpisodeResult, evaluate, format_mean_sd, summarise
from mrcov_env.presets import DEFAULT_START_JITTER

# Idle robots stop, as in the thesis; everything else is the preset's.
REPRODUCTION = {"speed_control": True}


@dataclasses.dataclass(frozen=True)
class Run:
    """One configuration: a controller on a scenario, over every seed."""

    label: str
    policy: str
    scenario: str
    params: dict = dataclasses.field(default_factory=dict)
    overrides: dict = dataclasses.field(default_factory=dict)
    prototype_t100: float | None = None  # docs/controllers.md §8b
    thesis_t100: float | None = None  # thesis ch. 5


@dataclasses.dataclass(frozen=True)
class Experiment:
    key: str
    title: str
    thesis: str  # what the thesis reports
    account: str  # a plain account of the differences, read against the table
    runs: tuple[Run, ...]


def _runs_dis_vs_vig() -> tuple[Run, ...]:
    runs = []
    for layout in ("uniform", "clustered"):
        for n_robots in (4, 5, 10, 20):
            for n_mines in (150, 300, 450):
                base = "thesis-vig4" if n_robots == 4 else "thesis-multi5"
                ov = {"n_robots": n_robots, "n_mines": n_mines, "mine_layout": layout,
                      "start_jitter": DEFAULT_START_JITTER}  # fmt: skip
                for policy in ("discoverage", "vig"):
                    label = f"{policy} N={n_robots} M={n_mines} {layout}"
                    runs.append(Run(label, policy, base, overrides=ov))
    return tuple(runs)


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment(
        "single",
        "One robot at the centre (thesis §5.2)",
        "VIG with 100 mines: full coverage after **910** iterations; the robot heads for dense mine "
        "areas first.",
        "The prototype (static Φ, same start) needs 917 iterations; our DisCoverage reproduces its "
        "trajectory move by move (tests/test_reference_trajectories.py), so the exact-start "
        "DisCoverage row is the prototype's number. VIG's extra Gaussians on found mines pull the "
        "robot off the static spiral; with uniform mines that costs a few percent, which is why "
        "the VIG row (about 952) sits 5 % above 910. The thesis reports one run; we report 10 mine "
        "layouts with the start fixed at (150, 150) as in the thesis.",
        (
            Run("vig", "vig", "thesis-single", thesis_t100=910, prototype_t100=917),
            Run("discoverage", "discoverage", "thesis-single", prototype_t100=917),
        ),
    ),
    Experiment(
        "starts",
        "DisCoverage with the start layouts of docs/controllers.md §8b (thesis §5.3)",
        "5 robots, static Φ, 150 mines: **267** iterations; robots stop once their Voronoi cell is "
        "explored (start positions not given; figures missing).",
        "With exact starts DisCoverage is deterministic (static Φ does not depend on the mines), so "
        "the sd is 0 and the row must equal the prototype's figure; the ±5 m jittered rows show how "
        "much the start alone moves the result. The thesis's 267 for 5 robots matches the "
        "prototype's 4-robot ±10 m square (267), not its 5-robot line (248): the thesis's 5-robot "
        'start is unknown. "5 robots spread" is our "spread" layout (centres of a 3 × 3 '
        "partition, first five), which need not be the prototype's. The 10-robot line is the one setup "
        "off by more than 15 %: docs/controllers.md §8b does not say how its 10-robot line was laid out; ours "
        "is 10 m spacing (x = 105..195) and no natural variant we tried (20 m spacing, evenly "
        "spread over the map, x = 130..170) gets near 96 iterations (113 / 178 / 112 / 126), while "
        "every setup whose starts are specified matches the prototype to the iteration.",
        tuple(
            Run(
                f"{name} {'exact' if j == 0 else '±5 m'}",
                "discoverage",
                base,
                overrides={**ov, "start_jitter": j},
                prototype_t100=proto,
                thesis_t100=267 if name == "5 robots line" else None,
            )
            for name, base, ov, proto in (
                ("4 robots ±10 m square", "thesis-vig4", {}, 267),
                ("4 robots quadrant centres", "thesis-vig4", {"start_positions": "spread"}, 266),
                ("5 robots line", "thesis-multi5", {}, 248),
                ("5 robots spread", "thesis-multi5", {"start_positions": "spread"}, 226),
                ("10 robots line", "thesis-multi5", {"n_robots": 10}, 96),
            )
            for j in (0.0, DEFAULT_START_JITTER)
        ),  # fmt: skip
    ),
    Experiment(
        "collision",
        "Six robots, collision avoidance on and off (thesis §5.4)",
        "R_c = 20 m: with avoidance the robots never come closer than 20 m; without it they enter "
        "each other's vision disks. No iteration counts given.",
        "Avoidance is the lexicographic rule of docs/controllers.md §3 (least predicted violation first, then "
        "the largest gain). The prototype gave 225 / 202 iterations and a minimum spacing after "
        "step 10 of 22.9 / 2.3 m (exact starts), which we reproduce to the iteration and the "
        "decimetre: from exact starts avoidance costs 23 iterations (+11 %) and keeps every pair "
        "apart by at least 22.9 m, while without it two robots come within 2.3 m. With ±5 m "
        "jittered starts the robots separate on their own in most seeds, so avoidance costs only "
        "a few iterations on average and both settings keep about 23–24 m apart.",
        tuple(
            Run(
                f"avoidance {'on' if ca else 'off'} {'exact' if j == 0 else '±5 m'}",
                "discoverage",
                "thesis-collision6",
                params={"collision_avoidance": ca},
                overrides={"start_jitter": j},
                prototype_t100=225 if ca else 202,
            )
            for j in (0.0, DEFAULT_START_JITTER)
            for ca in (True, False)
        ),  # fmt: skip
    ),
    Experiment(
        "vig",
        "DisCoverage vs VIG: 4, 5, 10, 20 robots × 150, 300, 450 mines, uniform and clustered "
        "(thesis §5.5, Figs 5.21–5.29)",
        "4 robots: VIGA ends after **161** iterations (mine count not stated), reaches a high "
        "explored ratio sooner and travels less; 5 robots: VIG better at 150 and 300 mines, DISC "
        "at 450; 10 and 20 robots: contradictory statements. Conclusion: VIG helps for ≤ 5 robots "
        "and ≤ 150 mines.",
        "161 iterations cannot be reproduced at the step length that matches 910 and 267: "
        "DisCoverage covers ~4,100 m of path whatever N, so 4 robots need ≈ 4100 / (4 · 4.5) ≈ 228 "
        "iterations at best (docs/controllers.md §8b); the thesis's 4-robot run was configured differently. "
        "DisCoverage rows repeat across mine counts because its static Φ ignores the mines. "
        "Uniform mines: VIG needs 3–9 % more iterations than DisCoverage with 4 and 5 robots and "
        "finds fewer mines by iteration 100, but 2–16 % fewer iterations with 10 and 20 robots. "
        "Clustered mines: with 4 robots VIG finds clearly more mines by iteration 100 at every mine "
        "count (about 111 vs 93 of 150, 218 vs 190 of 300, 346 vs 280 of 450) and pays with "
        "8–11 % more iterations to full coverage; with 5 or more robots the mines found differ by "
        "less than a seed's spread. So the thesis's claim holds in the direction it was made (VIG "
        "helps few robots find mines early) where mines are clustered, and not for iterations to "
        "full coverage; its single-run orderings by mine count (VIG better at 150 and 300, worse "
        "at 450) are within the sd we measure. The mines@100 column is the one to read: the final "
        "count is the same for every controller that covers the map.",
        _runs_dis_vs_vig(),
    ),
    Experiment(
        "sanity",
        "Sanity baselines (docs/controllers.md §6)",
        "Not in the thesis.",
        "The prototype's figures for lawnmower (641 / 179), nearest-frontier (996 / 206) and "
        "random-bounce (4062 / 1269), with 1 / 5 robots, exact starts. Lawnmower and "
        "nearest-frontier are deterministic and match (nearest-frontier with 5 robots: 207 vs "
        "206, a tie broken differently). Random-bounce is one draw of a heavy-tailed "
        "distribution in the prototype (one run each); over our 10 seeds its T100 spreads by "
        "±1,200 (1 robot) and ±210 (5 robots) iterations, so the prototype's 4062 is within one "
        "sd and 1269 within two.",
        tuple(
            Run(
                f"{p} {n} robot{'s' if n > 1 else ''}",
                p,
                "thesis-single" if n == 1 else "thesis-multi5",
                overrides={"n_robots": n, "max_steps": 8000},
                prototype_t100=proto,
            )
            for p, protos in (
                ("lawnmower", (641, 179)),
                ("nearest-frontier", (996, 206)),
                ("random", (4062, 1269)),
            )
            for n, proto in zip((1, 5), protos, strict=True)
        ),  # fmt: skip
    ),
)


def select(only: Sequence[str] | None = None) -> list[Experiment]:
    """The experiments keyed in ``only`` (all if empty); ``ValueError`` naming an unknown key."""
    keys = {e.key for e in EXPERIMENTS}
    unknown = sorted(set(only or ()) - keys)
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}: expected some of {sorted(keys)}")
    return [e for e in EXPERIMENTS if not only or e.key in only]


def run_experiments(
    seeds: Sequence[int],
    only: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, list[EpisodeResult]]:
    """Run every experiment (or those keyed in ``only``) and return their results by key."""
    chosen = select(only)
    from tqdm.auto import tqdm

    bar = tqdm(total=sum(len(e.runs) for e in chosen) * len(seeds), unit="episode",
               disable=progress is None)  # fmt: skip
    results = {}
    for e in chosen:
        results[e.key] = []
        for run in e.runs:
            bar.set_description(f"{e.key}: {run.label}")
            eps = evaluate(make_policy(run.policy, **run.params), run.scenario, seeds,
                           overrides={**REPRODUCTION, **run.overrides}, policy_name=run.label,
                           scenario_name=run.scenario)  # fmt: skip
            results[e.key].extend(eps)
            bar.update(len(seeds))
    bar.close()
    return results


def _delta(ours: float | None, ref: float | None) -> str:
    if ours is None or ref is None:
        return "–"
    return f"{100.0 * (ours - ref) / ref:+.1f} %"


def experiment_table(e: Experiment, results: list[EpisodeResult]) -> str:
    """The markdown table of one experiment: our mean ± sd next to the prototype and thesis."""
    rows = {r["policy"]: r for r in summarise(results)}  # policy labels are the run labels
    head = (
        "| run | seeds | T90 | T99 | T100 (reached) | prototype T100 | Δ prototype | thesis "
        "T100 | coverage@200 (%) | mines@100 | mines found | distance (m) | min spacing after step 10 "
        "(m) |"
    )
    lines = [head, "|---|" + "---:|" * 12]
    for run in e.runs:
        r = rows[run.label]
        t100 = r["T100_mean"]
        lines.append(
            f"| {run.label} | {r['seeds']} | {format_mean_sd(r['T90_mean'], r['T90_sd'])} | "
            f"{format_mean_sd(r['T99_mean'], r['T99_sd'])} | {format_mean_sd(t100, r['T100_sd'])} "
            f"({r['T100_n']}/{r['seeds']}) | {run.prototype_t100 or '–'} | "
            f"{_delta(t100, run.prototype_t100)} | {run.thesis_t100 or '–'} | "
            f"{format_mean_sd(r['coverage_200_mean'], r['coverage_200_sd'], 1, 100.0)} | "
            f"{format_mean_sd(r['mines_100_mean'], r['mines_100_sd'])} | "
            f"{format_mean_sd(r['mines_found_mean'], r['mines_found_sd'])} | "
            f"{format_mean_sd(r['distance_mean'], r['distance_sd'], 0)} | "
            f"{format_mean_sd(r['min_spacing_after_mean'], r['min_spacing_after_sd'])} |"
        )
    return "\n".join(lines) + "\n"


def _figures(e: Experiment, results: list[EpisodeResult], fig_dir: Path) -> list[Path]:
    """The figure set of one experiment; DisCoverage vs VIG gets the thesis's layout: curves for
    4 robots at 150 and 300 mines (Figs 5.21-5.25) and iterations by robots x mines (5.27-5.29)."""
    from mrcov_env.evaluation import plots

    if e.key != "vig":
        return plots.save_figures(results, fig_dir)
    paths = []
    for layout in ("uniform", "clustered"):
        # labels are "<policy> N=.. M=.. <layout>": plot by policy, split by configuration
        mine = [dataclasses.replace(r, policy=r.policy.split()[0], scenario=r.policy)
                for r in results if r.policy.endswith(layout)]  # fmt: skip
        paths.append(plots.plot_full_coverage(mine, fig_dir / f"full_coverage_{layout}.png"))
        for m in (150, 300):
            subset = [dataclasses.replace(r, scenario="thesis-vig4") for r in mine
                      if r.config.n_robots == 4 and r.config.n_mines == m]  # fmt: skip
            paths += plots.save_figures(subset, fig_dir / f"{layout}_4robots_{m}mines")
    return paths


def write_report(
    results: dict[str, list[EpisodeResult]],
    out_dir: str | Path,
    path: str | Path,
    command: str,
    seeds: Sequence[int],
) -> Path:
    """Figures for each experiment under ``out_dir`` and the report at ``path`` (``evaluate.py
    --thesis`` puts it in ``out_dir`` unless ``--report`` names a path)."""
    out, path = Path(out_dir), Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    parts = [
        "# The thesis's experiments, reproduced\n",
        f"Made by `{command}` ({len(seeds)} seeds: {seeds[0]}..{seeds[-1]}). Every episode runs "
        "through the PettingZoo env API with the scripted controllers of `baselines/`. Settings: "
        "docs/controllers.md §0 (v = 4.5 m per iteration, instant turns, 72 headings, σθ = 0.5, ρ = 10, "
        "Φ centred at (150, 150) with σ = 50), idle robots stop (`speed_control=True`). Seeds "
        "vary the mine layout and, where the row says ±5 m, jitter the start positions "
        "(docs/controllers.md §7). Tables give mean ± sd over the seeds; T-values are over the seeds that "
        'reached the level, "(k/n)" says how many did. Δ prototype compares our mean T100 with '
        "the calibration prototype of docs/controllers.md §8b.\n",
    ]
    for e in EXPERIMENTS:
        if e.key not in results:
            continue
        res = results[e.key]
        figures = _figures(e, res, out / e.key)
        rel = [p.relative_to(path.parent) if p.is_relative_to(path.parent) else p for p in figures]
        parts.append(f"\n## {e.title}\n\n**Thesis:** {e.thesis}\n\n**Measured:**\n\n")
        parts.append(experiment_table(e, res))
        parts.append(f"\n**Account of the differences:** {e.account}\n\n")
        parts.append("Figures: " + ", ".join(f"[{p.stem}]({p})" for p in rel) + "\n")
    parts += _other_sections(path)
    path.write_text("".join(parts))
    return path


def _other_sections(path: Path) -> list[str]:
    """The sections of an existing report that this suite does not write (hand-written ones,
    ``experiments.maps``'), kept in their order so a rerun replaces only the thesis's."""
    if not path.exists():
        return []
    ours = {e.title for e in EXPERIMENTS}
    sections = path.read_text(encoding="utf-8").split("\n## ")[1:]
    return ["\n## " + s for s in sections if s.split("\n", 1)[0].strip() not in ours]
