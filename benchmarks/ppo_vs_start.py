"""What PPO added in a finished ``train.py`` run: its last policy (``last_model.zip``) against the
policy it started from (``dagger_model.zip``) on the learning curve's own seeds, episode by
episode, with as many curve episodes as asked (issue 25 item 3 asks for at least 40; the default
job's curve has 20).

The run's ``report.json`` gives its configuration (scenario or mixture, copies, the learner's
view); the episodes are dealt to a mixture's parts as the curve deals them. Printed: the paired
difference (last minus start) of coverage after 200 steps and of T90, mean ± standard error, the
goal of item 3 (no worse than -1 SE on either, better by more than 2 SE on one), and each part's
means.

    python benchmarks/ppo_vs_start.py runs/mix0 runs/mix1 runs/mix2 --episodes 40
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch as th

from agents.learning.training import TrainConfig, curve_point, paired_with_start
from mrcov_env.untrusted import read_regular

MAX_REPORT_BYTES = 64 << 20  # a run's report.json: its curve and tables, far below this

FIELDS = {"scenario", "n_envs", "seed", "teacher", "teacher_param", "frontier_features",
          "mine_features", "path_features", "contact_features", "heading_vector", "crop_cell",
          "start_jitter", "overrides"}  # fmt: skip


def run_config(run: Path, episodes: int) -> TrainConfig:
    """The run's TrainConfig (what decides its parts and view), with ``episodes`` curve episodes;
    the report is size-checked before it is read, the options are checked by ``validate``."""
    saved = json.loads(read_regular(run / "report.json", "run report", MAX_REPORT_BYTES))["config"]
    return TrainConfig(**{k: v for k, v in saved.items() if k in FIELDS}, curve_episodes=episodes)


def vs_start(run: Path, episodes: int) -> tuple[dict, dict, dict]:
    """(start's curve point, last's, last minus start paired) on ``episodes`` curve episodes."""
    config = run_config(run, episodes)
    _, on_view = config.parts_at_view(config.validate())
    start, start_values = curve_point(run / "dagger_model.zip", config, on_view, 0)
    last, last_values = curve_point(run / "last_model.zip", config, on_view, 0)
    return start, last, paired_with_start(last_values, start_values)


def verdict(vs: dict) -> str:
    """Item 3's goal on the paired differences: no worse than -1 SE on coverage@200 and T90,
    better by more than 2 SE on at least one (a metric without values counts as neither)."""
    gains = []  # (the difference in the better direction, its SE)
    for key, sign in (("coverage_200", 1), ("T90", -1)):
        if vs[key] is not None and vs[f"{key}_se"] is not None:
            gains.append((sign * vs[key], vs[f"{key}_se"]))
    if any(g < -se for g, se in gains):
        return "missed (worse by more than 1 SE)"
    return "met" if any(g > 2 * se for g, se in gains) else "missed (within 2 SE)"


def _level(point: dict, key: str, scale: float = 1.0) -> str:
    return "–" if point[key] is None else f"{scale * point[key]:.1f}"


def _diff(vs: dict, key: str, scale: float = 1.0) -> str:
    if vs[key] is None or vs[f"{key}_se"] is None:
        return "–"
    return f"{scale * vs[key]:+.2f} ± {scale * vs[f'{key}_se']:.2f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("runs", nargs="+", type=Path, help="train.py run folders")
    p.add_argument("--episodes", type=int, default=40, help="curve episodes (default 40)")
    args = p.parse_args(argv)
    th.set_num_threads(1)
    print("| run | episodes | coverage@200 start → last (%) | T90 start → last | Δ coverage@200 "
          "(points) | Δ T90 (steps) | goal |\n|---|---:|---|---|---:|---:|---|")  # fmt: skip
    details = []
    for run in args.runs:
        start, last, vs = vs_start(run, args.episodes)
        print(f"| {run.name} | {args.episodes} | {_level(start, 'coverage_200', 100)} → "
              f"{_level(last, 'coverage_200', 100)} | {_level(start, 'T90')} → "
              f"{_level(last, 'T90')} | {_diff(vs, 'coverage_200', 100)} | {_diff(vs, 'T90')} | "
              f"{verdict(vs)} |", flush=True)  # fmt: skip
        for label, a in start.get("parts", {}).items():
            b = last["parts"][label]
            details.append(f"| {run.name} | {label} | {a['episodes']} | "
                           f"{_level(a, 'coverage_200', 100)} → {_level(b, 'coverage_200', 100)} "
                           f"| {_level(a, 'T90')} → {_level(b, 'T90')} |")  # fmt: skip
    if details:
        print("\n| run | part | episodes | coverage@200 start → last (%) | T90 start → last |\n"
              "|---|---|---:|---|---|\n" + "\n".join(details))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
