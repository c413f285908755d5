"""A learned policy on held-out worlds against the best scripted controller of each family
(issue 25, item 2).

Families: the generated floor plans, caves and fields (a new map per seed), the example maps
office-5, field-5 and cave-5 (none of them in the default training mixture), and obstacles-5,
thesis-multi5 and comm-5. Every family runs the first ``--seeds`` held-out seeds
(``mrcov_env.presets.HELD_OUT_SEEDS``, which no training run draws) with the ±5 m start jitter;
the maps are sensed with line of sight, as the default mixture trains on them. Per family every
scripted candidate runs on the same seeds, the best by mean T90 (then coverage@200) is named,
and the learned policy is compared with it: paired differences of coverage@200 and T90, mean ±
standard error, a level never reached counted as the episode's length (episodes cut at
``--step-limit``). The goal: on every family coverage@200 and T90 within 2 SE of the best or
better; on at least two, T90 better by more than 2 SE.

``--start`` also runs a second checkpoint, the policy PPO started from (a run's
``dagger_model.zip``), and compares the learned policy with it the same way: what RL added to
imitation (issue 25, item 3: T90 better by more than 2 SE on at least two families).

    python -m experiments.held_out runs/<run>/model.zip             # 40 seeds, every family
    python -m experiments.held_out runs/<run>/model.zip --seeds 4 --families office-5
    python -m experiments.held_out runs/<run>/last_model.zip --start runs/<run>/dagger_model.zip \
        --no-scripted                                               # what PPO added
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from experiments.sensing import machine
from mrcov_env.evaluation import paired_value
from mrcov_env.presets import DEFAULT_START_JITTER, HELD_OUT_SEEDS, resolve_scenario

STEP_LIMIT = 600
LINE_OF_SIGHT = {"line_of_sight": True}
#: family -> overrides (besides the start jitter)
FAMILIES: dict[str, dict] = {
    "rooms-5": LINE_OF_SIGHT, "caves-5": LINE_OF_SIGHT, "fields-5": LINE_OF_SIGHT,
    "office-5": LINE_OF_SIGHT, "field-5": LINE_OF_SIGHT, "cave-5": LINE_OF_SIGHT,
    "obstacles-5": {}, "thesis-multi5": {}, "comm-5": {},
}  # fmt: skip
GEODESIC = {"geodesic": True, "collision_avoidance": True}
#: (label, make_policy name, parameters): the candidates for "best scripted"
CANDIDATES: tuple[tuple[str, str, dict], ...] = (
    ("DisCoverage", "discoverage", {"idle_mode": "global", "sigma_theta": 1.0}),
    ("DisCoverage (geodesic, CA)", "discoverage", {"idle_mode": "global", **GEODESIC}),
    ("nearest frontier (geodesic, CA)", "nearest-frontier", GEODESIC),
    ("boustrophedon planner", "boustrophedon", {}),
    ("lawnmower", "lawnmower", {}),
)
LEARNED, START = "learned", "start"
METRICS = (("coverage_200", "coverage_at_200", 100.0), ("T90", "t90", 1.0))


def run(model: str, n_seeds: int, families: Sequence[str], processes: int = 2,
        step_limit: int = STEP_LIMIT, progress: bool = False, start: str | None = None,
        scripted: bool = True) -> list[dict]:  # fmt: skip
    """Every (family, policy) job: the learned policy, the ``start`` checkpoint if given, and
    the scripted candidates if ``scripted``; one row each, per seed (coverage@200 %, T90)."""
    from agents.learning.jobs import EvaluationJob, run_jobs

    seeds = tuple(HELD_OUT_SEEDS[:n_seeds])
    policies = [(LEARNED, model)] + ([(START, start)] if start is not None else [])
    if scripted:
        policies += [(label, (name, params)) for label, name, params in CANDIDATES]
    jobs = [EvaluationJob(policy, resolve_scenario(f, {"start_jitter": DEFAULT_START_JITTER,
                                                       **FAMILIES[f]}),
                          seeds, label, f, step_limit=step_limit)
            for label, policy in policies for f in families]  # fmt: skip

    def done(job, n: int) -> None:
        if progress:
            print(f"[{n}/{len(jobs)}] {job.scenario_name} | {job.policy_name}", file=sys.stderr,
                  flush=True)  # fmt: skip

    rows = []
    for job, results in zip(jobs, run_jobs(jobs, processes, done), strict=True):
        values = {key: [float(paired_value(r, attr)) * scale for r in results]
                  for key, attr, scale in METRICS}  # fmt: skip
        rows.append({"family": job.scenario_name, "policy": job.policy_name, **values})
    return rows


def _mean_se(v: np.ndarray) -> tuple[float, float]:
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan


def compare(rows: list[dict], against: str | None = None) -> list[dict]:
    """Per family: the best candidate (lowest mean T90, then highest coverage@200; or the
    policy named ``against``), the learned policy's and its means, and learned − it, paired,
    mean ± SE, with the goal's verdicts."""
    out = []
    for family in dict.fromkeys(r["family"] for r in rows):
        mine = {r["policy"]: r for r in rows if r["family"] == family}
        scripted = [r for p, r in mine.items() if p not in (LEARNED, START)]
        best = (mine[against] if against is not None else
                min(scripted, key=lambda r: (np.mean(r["T90"]), -np.mean(r["coverage_200"]))))
        row = {"family": family, "best": best["policy"], "seeds": len(best["T90"])}
        for key, _, _ in METRICS:
            a, b = np.array(mine[LEARNED][key]), np.array(best[key])
            row[f"{key}_learned"], row[f"{key}_best"] = float(a.mean()), float(b.mean())
            row[f"{key}_diff"], row[f"{key}_se"] = _mean_se(a - b)
        cov_ok = row["coverage_200_diff"] >= -2 * row["coverage_200_se"]
        t90_ok = row["T90_diff"] <= 2 * row["T90_se"]
        row["within"] = bool(cov_ok and t90_ok)
        row["t90_better"] = bool(row["T90_diff"] < -2 * row["T90_se"])
        out.append(row)
    return out


def table(rows: list[dict], against: str | None = None) -> str:
    """The learned policy against the best scripted controller of each family (``against``:
    against that policy instead, the best column then names it)."""
    lines = ["| family | best scripted | seeds | coverage@200 learned / best (%) | "
             "Δ coverage@200 (points) | T90 learned / best | Δ T90 (steps) | goal |",
             "|---|---|---:|---:|---:|---:|---:|---|"]  # fmt: skip
    if against is not None:
        lines[0] = lines[0].replace("best scripted", "against").replace(" / best", f" / {against}")
    for r in compare(rows, against):
        verdict = ("T90 better by > 2 SE" if r["t90_better"] else
                   "within 2 SE" if r["within"] else "missed")  # fmt: skip
        lines.append(
            f"| {r['family']} | {r['best']} | {r['seeds']} | {r['coverage_200_learned']:.1f} / "
            f"{r['coverage_200_best']:.1f} | {r['coverage_200_diff']:+.1f} ± "
            f"{r['coverage_200_se']:.1f} | {r['T90_learned']:.1f} / {r['T90_best']:.1f} | "
            f"{r['T90_diff']:+.1f} ± {r['T90_se']:.1f} | {verdict} |"
        )
    return "\n".join(lines) + "\n"


def scripted_table(rows: list[dict]) -> str:
    """Every candidate and the learned policy per family: mean coverage@200 and T90."""
    present = {r["policy"] for r in rows}
    policies = [p for p in (LEARNED, START, *(c[0] for c in CANDIDATES)) if p in present]
    lines = ["| family | " + " | ".join(policies) + " |", "|---|" + "---:|" * len(policies)]
    for family in dict.fromkeys(r["family"] for r in rows):
        mine = {r["policy"]: r for r in rows if r["family"] == family}
        cells = [f"{np.mean(mine[p]['coverage_200']):.1f} % / {np.mean(mine[p]['T90']):.0f}"
                 for p in policies]  # fmt: skip
        lines.append(f"| {family} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.held_out",
                                 description=__doc__.split("\n\n")[0])  # fmt: skip
    ap.add_argument("model", help="the learned policy's checkpoint (train.py's model.zip)")
    ap.add_argument("--seeds", type=int, default=40, help="held-out seeds per family (default: 40)")
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES,
                    help="families (default: all nine)")  # fmt: skip
    ap.add_argument("--processes", type=int, default=2, help="worker processes (default: 2)")
    ap.add_argument("--step-limit", type=int, default=STEP_LIMIT,
                    help=f"steps per episode at most, 200 to 2000 (default: {STEP_LIMIT})")  # fmt: skip
    ap.add_argument("--out", help="also write the tables to this markdown file")
    ap.add_argument("--progress", action="store_true", help="one line per finished job on stderr")
    ap.add_argument("--start", help="also run this checkpoint (a run's dagger_model.zip, what PPO "
                    "started from) and compare the model with it")  # fmt: skip
    ap.add_argument("--no-scripted", action="store_true",
                    help="skip the scripted controllers (with --start: only model − start)")
    args = ap.parse_args(argv)
    if args.no_scripted and args.start is None:
        ap.error("--no-scripted leaves nothing to compare with: give --start as well")
    if not 2 <= args.seeds <= len(HELD_OUT_SEEDS):
        ap.error(f"--seeds {args.seeds}: expected 2 to {len(HELD_OUT_SEEDS)}")
    if not 1 <= args.processes <= 64:
        ap.error(f"--processes {args.processes}: expected 1 to 64")
    if not 200 <= args.step_limit <= 2000:  # coverage@200 needs 200 steps
        ap.error(f"--step-limit {args.step_limit}: expected 200 to 2000")
    from agents.learning.policy import load_policy

    for what, path in (("model", args.model), ("--start", args.start)):
        if path is None:
            continue
        try:  # a checkpoint is untrusted input: checked (refused in one line) before any work
            load_policy(path)
        except (ValueError, TypeError, OSError) as exc:
            ap.error(f"{what} {path!r}: {exc}")
    if args.out is not None and Path(args.out).is_dir():
        ap.error(f"--out {args.out!r} is a directory: expected a file path")
    rows = run(args.model, args.seeds, args.families, args.processes, args.step_limit,
               args.progress, args.start, not args.no_scripted)  # fmt: skip
    text = (f"Held-out evaluation of {args.model} on {machine()}: {args.seeds} seeds per family, "
            f"episodes cut at {args.step_limit} steps.\n\n")
    if not args.no_scripted:
        text += f"{table(rows)}\n"
    if args.start is not None:
        text += f"Against {START} = {args.start}:\n\n{table(rows, START)}\n"
    text += f"coverage@200 / T90 (means) of every policy:\n\n{scripted_table(rows)}"
    print(text)
    if args.out is not None:
        Path(args.out).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
