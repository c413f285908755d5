"""One table over several ``train.py`` runs (e.g. training seeds 0, 1, 2): the paired differences
of the learned policy against each controller, the learning curve and the time of each phase.

    for s in 0 1 2; do python train.py --seed $s --out runs/seed$s; done
    python benchmarks/summarise_runs.py runs/seed0 runs/seed1 runs/seed2 --against teacher \
        discoverage --only-against      # a mixture's rows: per part, against these two

A goal is met when the learned policy is not worse than the controller by more than two standard
errors: coverage difference + 2 SE >= 0 and T90 difference - 2 SE <= 0 (``--goal at-least``),
or with ``--goal more-mines`` when it finds more mines in 100 steps by more than two standard
errors. PPO improves on its start when, on the learning curve, no point's coverage after 200
steps is more than 1 point below the start's (the post-DAgger policy's) and the final point's is
above it.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

# name: (what the goal column says, whether a paired row meets it)
GOALS = {
    "at-least": ("cov + 2 SE >= 0, T90 - 2 SE <= 0",
                 lambda c, cse, t, tse, m, mse: c + 2 * cse >= 0 and t - 2 * tse <= 0),
    "more-mines": ("mines@100 - 2 SE > 0", lambda c, cse, t, tse, m, mse: m - 2 * mse > 0),
}  # fmt: skip


def _f(x: str) -> float | None:
    return float(x) if x not in ("", None) else None


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("runs", nargs="+", type=Path, help="output folders of train.py")
    p.add_argument("--against", nargs="+", default=["discoverage"],
                   help="controllers the goal is checked on ('teacher': each part's teacher)")  # fmt: skip
    p.add_argument("--goal", choices=tuple(GOALS), default="at-least",
                   help="at-least: coverage + 2 SE >= 0 and T90 - 2 SE <= 0 (issue 8's goal (a)); "
                        "more-mines: mines@100 - 2 SE > 0 (goal (b) on clustered-5)")  # fmt: skip
    p.add_argument("--only-against", action="store_true",
                   help="print only the rows against the --against controllers")  # fmt: skip
    args = p.parse_args(argv)
    text, check = GOALS[args.goal]

    print("| run | seed | scenario | vs | pairs | Δ coverage@200 (points) | Δ T90 (steps) | "
          f"Δ mines@100 | goal ({text}) |")  # fmt: skip
    print("|---|---:|---|---|---:|---:|---:|---:|---|")
    for run in args.runs:
        seed = json.loads((run / "report.json").read_text())["config"]["seed"]
        with (run / "paired.csv").open() as fh:
            for row in csv.DictReader(fh):
                c, cse = _f(row["coverage_200_diff"]), _f(row["coverage_200_se"])
                t, tse = _f(row["T90_diff"]), _f(row["T90_se"])
                m, mse = _f(row["mines_100_diff"]), _f(row["mines_100_se"])
                ok = None not in (c, t, m, cse, tse, mse) and check(c, cse, t, tse, m, mse)
                name = "teacher" if row["against"].endswith(" (teacher)") else row["against"]
                goal = ("met" if ok else "missed") if name in args.against else ""
                if args.only_against and not goal:
                    continue
                print(f"| {run.name} | {seed} | {short_label(row['scenario'])} | "
                      f"{row['against']} | {row['pairs']} | {_pm(c, cse)} | {_pm(t, tse)} | "
                      f"{_pm(m, mse)} | {goal} |")  # fmt: skip

    print("\nlearned vs its teacher, per scenario: coverage@200 / T90 (seeds that reached 90 %), "
          "means over the table's seeds\n")  # fmt: skip
    print(parts_table(args.runs))

    episodes = {json.loads((r / "report.json").read_text())["config"]["curve_episodes"]
                for r in args.runs}  # fmt: skip
    print(f"\n| run | curve: coverage@200 % (mean ± s.e., {'/'.join(map(str, sorted(episodes)))} "
          "episodes) at PPO step | curve: T90 | curve: mines@100 | PPO improves on its start? "
          "| selected step | DAgger s | PPO s | PPO samples/s |")  # fmt: skip
    print("|---|---|---|---|---|---:|---:|---:|---:|")
    for run in args.runs:
        rep = json.loads((run / "report.json").read_text())
        curve = ", ".join(f"{p['timesteps'] // 1000}k: {100 * p['coverage_200']:.1f} ± "
                          f"{100 * (p['coverage_200_se'] or 0):.1f}" for p in rep["curve"])  # fmt: skip
        t90 = " → ".join("–" if p["T90"] is None else f"{p['T90']:.1f}" for p in rep["curve"])
        mines = " → ".join(f"{p['mines_100']:.1f}" for p in rep["curve"])
        dagger_s = sum(r["seconds"] for r in rep.get("dagger", {}).get("rounds", []))
        t = rep["throughput"]
        print(f"| {run.name} | {curve} | {t90} | {mines} | {ppo_improves(rep['curve'])} | "
              f"{rep['selected']['timesteps']} | {dagger_s:.0f} | "
              f"{t['learn_seconds']:.0f} | {t['samples_per_s']:.0f} |")  # fmt: skip


def _pm(value: float | None, se: float | None) -> str:
    return "–" if value is None else f"{value:+.1f} ± {se or 0:.1f}"


def short_label(label: str) -> str:
    """A table's scenario label without the settings every row shares (the ±5 m jitter)."""
    name, _, settings = label.partition("[")
    kept = [kv for kv in settings.rstrip("]").split(",") if kv and not kv.startswith("start_jitter=")]
    return name + (f" ({', '.join(kept)})" if kept else "")


def parts_table(runs: list[Path]) -> str:
    """Per scenario (a mixture's parts), the learned policy's and its teacher's coverage@200 and
    T90 (means over the table's seeds) in each run, side by side."""
    cells: dict[str, dict[str, str]] = {}
    for run in runs:
        with (run / "results.csv").open() as fh:
            rows = list(csv.DictReader(fh))
        for part in dict.fromkeys(r["scenario"] for r in rows):
            mine = {r["policy"]: r for r in rows if r["scenario"] == part}
            teacher = next((r for p, r in mine.items() if p.endswith(" (teacher)")), None)
            shown = [_cov_t90(mine.get("learned")), _cov_t90(teacher)]
            cells.setdefault(short_label(part), {})[run.name] = " vs ".join(shown)
    head = " | ".join(r.name for r in runs)
    lines = [f"| scenario | {head} |", "|---|" + "---|" * len(runs)]
    for part, by_run in cells.items():
        lines.append(f"| {part} | " + " | ".join(by_run.get(r.name, "–") for r in runs) + " |")
    return "\n".join(lines)


def _cov_t90(row: dict | None) -> str:
    if row is None:
        return "–"
    cov, t90 = _f(row["coverage_200_mean"]), _f(row["T90_mean"])
    cov_s = "–" if cov is None else f"{100 * cov:.1f} %"
    t90_s = "–" if t90 is None else f"{t90:.0f}"
    return f"{cov_s} / {t90_s} ({row['T90_n']}/{row['seeds']})"


def ppo_improves(curve: list[dict]) -> str:
    """Yes or no, with the figures: no point more than 1 point of coverage@200 below the start,
    and the final point above it."""
    cov = [100 * p["coverage_200"] for p in curve]
    lowest = min(cov[1:]) - cov[0]
    ok = lowest >= -1.0 and cov[-1] > cov[0]
    return (f"{'yes' if ok else 'no'}: lowest point {lowest:+.2f}, final {cov[-1] - cov[0]:+.2f} "
            "points vs the start")  # fmt: skip


if __name__ == "__main__":
    main()
