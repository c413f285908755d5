#!/usr/bin/env python
"""Evaluate coverage policies on mrcov scenarios: a markdown/CSV table, the thesis's figures, videos.

Example::

    python evaluate.py --policies discoverage vig lawnmower --scenario thesis-vig4 --seeds 10

runs every policy on seeds 0..9 through the env API (``mrcov_env.evaluation.evaluate``) and writes
``results.md`` (the table and how it was made), ``results.csv`` (mean / sd / n per metric),
``episodes.csv`` (one row per episode) and the figures
(``mrcov_env.evaluation.plots.save_figures``) into ``--out``, by default a fresh
``runs/eval__<scenario>__<unix time>`` (``mrcov_cli.run_folder``: a non-empty ``--out`` is refused
unless ``--overwrite``); the table is printed at the end.
This file holds no logic of its own beyond parsing.
"""

from __future__ import annotations

import argparse
import csv
import os
import shlex
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from baselines import POLICIES
from mrcov_cli import run_folder
from mrcov_cli.args import (
    MAX_SEEDS,
    OneLineParser,
    check_count,
    check_number,
    check_seeds,
    error_line,
    parse_assignment,
    parse_policy_spec,
)
from mrcov_env.evaluation.policy import observed_scenario
from mrcov_env.presets import DEFAULT_START_JITTER, resolve_source
from mrcov_env.scenario import MAX_STEPS, Scenario
from mrcov_env.untrusted import new_folder_path, physical_memory, shorten

MAX_FPS = 120.0  # frames per second of a video; GIF players round a frame's delay to 10 ms

EPILOG = """\
policy specs:
  NAME or NAME:KEY=VALUE,KEY=VALUE, passed to baselines.make_policy(NAME, KEY=VALUE, ...),
  e.g. discoverage:idle_mode=global,collision_avoidance=true. The whole spec is the policy's label
  in the table. Values are Python literals (3, 4.5, [1, 2], True; true/false also work), anything
  else is a string.

metrics (mean ± sd over seeds):
  T50/T90/T99/T100  first step at which 50/90/99/100 % of the free cells are explored, over the
                    seeds that reached it, "(k/n)" = how many did;
  coverage@200      explored fraction after 200 steps; mines found (of the total);
  total distance    metres travelled by all robots; min spacing after step 10: smallest distance
                    between two robots once they have separated; collisions: robot-steps closer
                    than the scenario's collision_distance.

examples:
  python evaluate.py --policies random lawnmower --scenario thesis-multi5 --seeds 3 \\
      --set width=100 --set height=100 --set n_robots=2 --out /tmp/mrcov-eval
  python evaluate.py --policies vig discoverage --scenario my_map.toml --seed-list 3 7 --video
  python evaluate.py --policies runs/<run>/model.zip discoverage lawnmower \\
      --seed-list $(seq 10000 10019) --paired runs/<run>/model.zip --set n_robots=8
  (runs/<run>: the run folder train.py's closing line names)
  python evaluate.py --thesis --seeds 10 --out docs/thesis --overwrite --report EXPERIMENTS.md
      (regenerates the tracked EXPERIMENTS.md and its figures)
"""


# ---------------------------------------------------------------------- parsing


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        description="Run coverage policies on mrcov scenarios for several seeds, through the\n"
        "PettingZoo env API; write a results table (markdown + CSV), the thesis's figures and\n"
        "optional videos.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--policies",
        nargs="+",
        default=["discoverage", "vig", "lawnmower", "random"],
        metavar="SPEC",
        help="policies to evaluate: names for baselines.make_policy "
        f"({', '.join(POLICIES)}), each optionally with "
        "parameters as NAME:KEY=VALUE,KEY=VALUE (see below), or paths of checkpoints "
        "saved by train.py (a .zip: agents.load_policy, deterministic actions); default: "
        "discoverage vig lawnmower random",
    )
    p.add_argument(
        "--paired",
        metavar="SPEC",
        help="also report SPEC minus every other policy, seed by seed (mean ± standard error "
        "of the paired differences of coverage@200, T90 and mines@100) in results.md and "
        "paired.csv; SPEC must be one of --policies",
    )
    p.add_argument(
        "--scenario",
        nargs="+",
        default=["thesis-multi5"],
        metavar="NAME_OR_TOML",
        help="scenario preset name (mrcov_env.SCENARIOS) or path to a .toml scenario "
        "file; several give one table row per policy and scenario and a robots x mines "
        "figure (default: thesis-multi5)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="override a Scenario field in every scenario, e.g. --set n_robots=10 "
        "--set sensor=sector --set gain_mu=[100,100]; repeatable",
    )
    seeds = p.add_mutually_exclusive_group()
    seeds.add_argument(
        "--seeds",
        type=int,
        default=10,
        metavar="N",
        help=f"run seeds 0..N-1, N in [1, {MAX_SEEDS}] (default: 10, the minimum of "
        "docs/controllers.md §7)",
    )
    seeds.add_argument(
        "--seed-list",
        type=int,
        nargs="+",
        metavar="SEED",
        help="run exactly these seeds instead of 0..N-1: integers in [0, 2**32 - 1] (numpy's "
        f"seed range, as train.py's --seed), at most {MAX_SEEDS} of them",
    )
    p.add_argument(
        "--start-jitter",
        type=float,
        default=None,
        metavar="M",
        help="uniform ±M metres jitter of each start position, per seed (the "
        f"Scenario's start_jitter). Default: {DEFAULT_START_JITTER:g} (docs/controllers.md §7), "
        "unless a .toml scenario sets start_jitter itself; 0 gives the exact starts. "
        "Do not combine with --set start_jitter=...",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder for results.md, results.csv, episodes.csv, figures and videos "
        "(with --thesis: the figures and the report); created if needed. Default: a fresh "
        "runs/eval__<scenario>__<unix time> (runs/thesis__<unix time> with --thesis)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into an --out folder that is not empty (files of the same names are "
        "replaced, others stay); without it such a folder is refused",
    )
    p.add_argument(
        "--video",
        action="store_true",
        help="also record the first seed of every policy and scenario as a video "
        "(video_<policy>.gif, or .mp4 with --video-format mp4)",
    )
    p.add_argument(
        "--video-format",
        choices=("gif", "mp4"),
        default="gif",
        help="video file type (default: gif; mp4 uses imageio-ffmpeg or OpenCV)",
    )
    p.add_argument(
        "--video-every",
        type=int,
        default=5,
        metavar="K",
        help="keep every K-th frame in videos, K >= 1 (default: 5); the frames of a video are "
        "kept in memory until it is written, and a run whose videos could not fit in this "
        "machine's memory is refused",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=10.0,
        help=f"video frame rate, a number in (0, {MAX_FPS:g}] (default: 10)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures (tables only)")
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bars or messages: print only the final table",
    )
    thesis = p.add_argument_group("the thesis's experiments")
    thesis.add_argument(
        "--thesis",
        action="store_true",
        help="rerun every experiment of the thesis's chapter 5 with the scripted controllers "
        "(single robot; 5 robots; 6 robots with and without collision avoidance; DisCoverage vs "
        "VIG with 4/5/10/20 robots at 150/300/450 uniform and clustered mines; sanity baselines) "
        "over --seeds seeds, write the figures under --out and the report to --report (default: "
        "EXPERIMENTS.md in --out). "
        "--policies, --scenario, --set and --start-jitter do not apply",
    )
    thesis.add_argument(
        "--experiments",
        nargs="+",
        metavar="KEY",
        help="with --thesis: only these experiments (single, starts, collision, vig, sanity)",
    )
    thesis.add_argument(
        "--report",
        metavar="PATH",
        help="with --thesis: write the report to PATH, replacing a file there (default: "
        "EXPERIMENTS.md in --out); the tracked report is regenerated by --out docs/thesis "
        "--overwrite --report EXPERIMENTS.md",
    )
    return p


def prepare_thesis(args: argparse.Namespace) -> dict[str, Any]:
    """``--thesis``'s inputs, checked before anything runs: experiments, seeds, folder, report."""
    from experiments.thesis import select

    select(args.experiments)
    seeds = _seeds(args)
    _check_numbers(args)
    out = run_folder.check_new(args.out if args.out is not None else run_folder.fresh("thesis"),
                               args.overwrite)  # fmt: skip
    if args.report is None:
        report = out / "EXPERIMENTS.md"
    else:
        text = args.report
        named = text and "\x00" not in text and Path(text).name not in ("", ".", "..")
        report = new_folder_path(text) if named else Path()
        if not named or text.endswith(("/", os.sep)) or os.path.isdir(report):
            raise ValueError(f"--report {shorten(text)} is invalid: expected a file path")
        run_folder.check_writable(report.parent, "--report's folder")
        if len(os.fsencode(report.name)) > run_folder.NAME_MAX:
            raise ValueError(f"--report {shorten(text)}: its name is longer than 255 bytes")
        if os.path.lexists(report) and not os.access(report, os.W_OK):
            raise ValueError(f"--report {shorten(text)} cannot be written (no permission)")
    return {"seeds": seeds, "out": out, "report": report}


def _seeds(args: argparse.Namespace) -> list[int]:
    """The seeds to run, checked before any list is built (--seeds 10**12 is refused, not
    allocated)."""
    if args.seed_list is not None:
        return check_seeds("--seed-list", args.seed_list)
    return list(range(check_count("--seeds", args.seeds)))


def _check_numbers(args: argparse.Namespace) -> None:
    """The video options, whether or not --video is given (a typo is refused either way)."""
    if not isinstance(args.video_every, int) or not 1 <= args.video_every <= MAX_STEPS:
        raise ValueError(
            f"--video-every {shorten(args.video_every)} is invalid: expected an integer in "
            f"[1, {MAX_STEPS}]"
        )
    check_number("--fps", args.fps, 0.0, MAX_FPS)


def run_thesis(args: argparse.Namespace, plan: dict[str, Any], argv: Sequence[str]) -> int:
    """``--thesis``: the chapter-5 experiment suite and its report."""
    from experiments.thesis import run_experiments, write_report

    seeds, out = plan["seeds"], plan["out"]
    out.mkdir(parents=True, exist_ok=True)
    results = run_experiments(seeds, only=args.experiments,
                              progress=None if args.quiet else print)  # fmt: skip
    command = "python evaluate.py " + shlex.join(argv)
    path = write_report(results, out, plan["report"], command.strip(), seeds)
    print(path.read_text())
    if not args.quiet:
        print(f"wrote the figures to {out}/ and the report to {path}", file=sys.stderr)
    return 0


# ---------------------------------------------------------------------- running


def _load_scenarios(
    specs: Sequence[str], overrides: dict[str, Any], start_jitter: float | None
) -> list[tuple[str, Scenario, dict[str, Any]]]:
    """(label, resolved Scenario, the overrides applied incl. start_jitter) per --scenario: each
    resolved here, once, by ``mrcov_env.presets.resolve_source`` (its rules: what is a .toml
    file; --start-jitter or --set start_jitter=... wins over a file's own start_jitter, which
    wins over DEFAULT_START_JITTER), and validated before the first policy runs."""
    ov = dict(overrides)
    if start_jitter is not None:
        ov["start_jitter"] = start_jitter
    out = []
    for spec in specs:
        r = resolve_source(spec, ov, default_start_jitter=DEFAULT_START_JITTER)
        out.append((r.label, r.scenario, r.overrides))
    labels = [label for label, _, _ in out]
    if len(set(labels)) != len(labels):
        raise ValueError(f"scenario names repeat: {labels}")
    return out


def _default_make_policy() -> Callable[..., Any]:
    try:
        from baselines import make_policy
    except ImportError as exc:
        raise RuntimeError(
            f"cannot import baselines.make_policy ({exc}); run from the repository root or "
            "`pip install -e .`"
        ) from exc
    return make_policy


def _write_episodes(results, path: Path) -> None:
    rows = [r.scalars() for r in results]
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if v is None else v for k, v in row.items()})


def _describe(label: str, s: Scenario, ov: dict[str, Any]) -> str:
    settings = ", ".join(f"{k}={v!r}" for k, v in ov.items()) or "none"
    return (
        f"`{label}`: {s.width} x {s.height} m, {s.n_robots} robots "
        f"(starts {s.start_positions if isinstance(s.start_positions, str) else 'explicit'}), "
        f"{s.n_mines} {s.mine_layout} mines, {s.sensor} sensor R={s.vision_radius:g} m, "
        f"speed {s.speed:g} m/step, max_steps {s.max_steps}; overrides: {settings}"
    )


def _is_checkpoint(spec: str) -> bool:
    return spec.endswith(".zip")


def _policy_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """(name, params) of a controller spec; a checkpoint path must exist."""
    if _is_checkpoint(spec):
        if not os.path.lexists(spec):
            raise ValueError(f"checkpoint {shorten(spec)} not found")
        return spec, {}
    return parse_policy_spec(spec)


def _make(make_policy: Callable[..., Any], name: str, params: dict[str, Any]) -> Any:
    if not _is_checkpoint(name):
        return make_policy(name, **params)
    from agents import load_policy

    return load_policy(name)  # with one torch thread: one env's robots gain nothing from more


def _check_memory(scenarios: Sequence[tuple[str, Scenario, Any]], args, n_policies: int) -> None:
    """With --video, the frames kept until the videos are written: at most
    ``max_steps // K + 2`` frames per policy and scenario, of the renderer's size (its longer
    side about 600 px, at least one pixel per cell: ``mrcov_env.render``). Each world itself was
    checked when its scenario was validated (``mrcov_env.scenario.check_memory``)."""
    have = physical_memory()
    if not args.video or have is None:
        return
    need = 0
    for _, s, _ in scenarios:
        scale = max(1, round(600 / max(s.width, s.height)))
        frames = s.max_steps // args.video_every + 2
        need += n_policies * frames * (s.width * scale) * (s.height * scale) * 3
    if need > have:
        raise ValueError(
            f"--video would keep up to {need / 2**30:.1f} GiB of frames in memory (max_steps / "
            f"--video-every {args.video_every} frames per policy and scenario), more than this "
            f"machine's {have / 2**30:.1f} GiB: raise --video-every or lower max_steps"
        )


def _check_fit(runs: Sequence[tuple[str, Scenario, str, Any]]) -> None:
    """Every checkpoint against every scenario it will run on, as ``LearnedPolicy.reset`` checks
    it at the start of an episode (observation and action spaces), before any episode runs."""
    import mrcov_env

    by_scenario: dict[str, list[tuple[Scenario, str, Any]]] = {}
    for label, scenario, spec, policy in runs:
        if _is_checkpoint(spec):
            by_scenario.setdefault(label, []).append((scenario, spec, policy))
    for label, todo in by_scenario.items():
        envs: dict[Scenario, Any] = {}  # one env per scenario the checkpoints observe it as
        try:
            for scenario, spec, policy in todo:
                seen = observed_scenario(policy, scenario)
                if seen not in envs:
                    envs[seen] = mrcov_env.parallel_env(seen)
                env = envs[seen]
                try:
                    policy.reset(env, None)
                except (ValueError, TypeError, KeyError) as exc:
                    raise ValueError(
                        f"checkpoint {shorten(spec)} does not fit scenario {label!r}: "
                        f"{error_line(exc)}"
                    ) from None
        finally:
            for env in envs.values():
                env.close()


def prepare(args: argparse.Namespace, make_policy: Callable[..., Any]) -> dict[str, Any]:
    """Check every input and build the policies, before anything runs or any folder is made: a
    mistake in the command line fails here, in seconds, with a one-line message. Checked: the
    seeds and the video options (before any list is built), the scenarios (files, map files,
    fields), the memory they need, --out, the policies, and every checkpoint against every
    scenario."""
    seeds = _seeds(args)
    _check_numbers(args)
    overrides = dict(parse_assignment(a) for a in args.overrides)
    if args.start_jitter is not None and "start_jitter" in overrides:
        raise ValueError("give the start jitter once: --start-jitter or --set start_jitter=...")
    scenarios = _load_scenarios(args.scenario, overrides, args.start_jitter)
    labels = "+".join(label for label, _, _ in scenarios)
    out = run_folder.check_new(
        args.out if args.out is not None else run_folder.fresh("eval", labels), args.overwrite
    )
    specs = list(dict.fromkeys(args.policies))
    if len(specs) != len(args.policies):
        raise ValueError(f"policies repeat: {shorten(args.policies, 200)}")
    if args.paired is not None and args.paired not in specs:
        raise ValueError(
            f"--paired {shorten(args.paired)} is not one of --policies {shorten(specs, 200)}"
        )
    _check_memory(scenarios, args, len(specs))
    parsed = [(spec, *_policy_spec(spec)) for spec in specs]
    # a fresh policy object per scenario, so that no state carries over between scenarios
    runs = [
        (label, scenario, spec, _make(make_policy, name, params))
        for label, scenario, _ in scenarios
        for spec, name, params in parsed
    ]
    _check_fit(runs)
    return {"scenarios": scenarios, "specs": specs, "seeds": seeds, "runs": runs, "out": out}


def run(args: argparse.Namespace, plan: dict[str, Any], argv: Sequence[str]) -> str:
    """Evaluate, write every output file, and return the markdown table (and the paired
    differences with ``--paired``)."""
    from mrcov_env.evaluation import evaluate, summarise, to_csv, to_markdown

    scenarios, specs, seeds = plan["scenarios"], plan["specs"], plan["seeds"]
    out: Path = plan["out"]
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for label, scenario, spec, policy in plan["runs"]:
        results += evaluate(
            policy,
            scenario,
            seeds,
            progress=not args.quiet,
            record_video=[seeds[0]] if args.video else False,
            video_every=args.video_every,
            policy_name=spec,
            scenario_name=label,
        )

    rows = summarise(results)
    table = to_markdown(rows)
    to_csv(rows, out / "results.csv")
    _write_episodes(results, out / "episodes.csv")
    written = ["results.md", "results.csv", "episodes.csv"]
    paired = ""
    if args.paired is not None:
        from mrcov_env.evaluation import paired_differences, paired_markdown

        diffs = paired_differences(results, args.paired)
        to_csv(diffs, out / "paired.csv")
        written.append("paired.csv")
        paired = ("## Paired differences (mean ± standard error over the same seeds)\n\n"
                  + paired_markdown(diffs) + "\n")  # fmt: skip
    if not args.no_plots:
        from mrcov_env.evaluation.plots import save_figures

        written += [p.name for p in save_figures(results, out)]
    if args.video:
        from mrcov_env.evaluation.plots import save_video, slug

        several = len(scenarios) > 1
        for r in results:
            if r.frames:
                name = f"video_{slug(r.policy)}" + (f"_{slug(r.scenario)}" if several else "")
                path = save_video(r.frames, out / f"{name}.{args.video_format}", fps=args.fps)
                written.append(path.name)

    seed_text = (
        f"{seeds[0]}..{seeds[-1]}"
        if seeds == list(range(seeds[0], seeds[-1] + 1))
        else ", ".join(map(str, seeds))
    )
    lines = [
        "# mrcov evaluation",
        "",
        f"- command: `python evaluate.py {shlex.join(argv)}`",
        f"- policies: {', '.join(f'`{s}`' for s in specs)}",
        f"- seeds: {seed_text} ({len(seeds)} per policy and scenario)",
        *(f"- scenario {_describe(label, s, ov)}" for label, s, ov in scenarios),
        "",
        table,
        "Mean ± sd over seeds. T50..T100: first step with at least 50/90/99/100 % of the free "
        "cells explored, averaged over the seeds that reached it; (k/n): seeds that did. "
        "Collisions: robot-steps closer than `collision_distance`. Per-episode values: "
        "`episodes.csv`; mean, sd and n of every metric: `results.csv`.",
        "",
        paired,
        "Files: " + ", ".join(f"`{w}`" for w in written),
        "",
    ]
    (out / "results.md").write_text("\n".join(lines), encoding="utf-8")
    if not args.quiet:
        print(f"wrote {len(written)} files to {out}/", file=sys.stderr)
    return table + ("\n" + paired if paired else "")


def main(argv: Sequence[str] | None = None, make_policy: Callable[..., Any] | None = None) -> int:
    """CLI entry point; ``make_policy(name, **params)`` defaults to ``baselines.make_policy``.

    Bad input (an unknown scenario, field, policy or parameter; a scenario or map file that is
    missing or malformed; a checkpoint that cannot be loaded or does not fit a scenario; a seed or
    number out of its range; runs that would not fit in memory; an --out that cannot be written
    or, without --overwrite, is not empty) exits with status 2 and a one-line message, before any
    folder is made; errors while the episodes run are not caught, so they keep their traceback."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    refusals = (ValueError, TypeError, KeyError, RuntimeError, OSError)
    if args.thesis:
        try:
            plan = prepare_thesis(args)
        except refusals as exc:
            parser.exit(2, f"{parser.prog}: error: {error_line(exc)}\n")
        return run_thesis(args, plan, argv)
    try:
        plan = prepare(args, make_policy or _default_make_policy())
    except refusals as exc:
        parser.exit(2, f"{parser.prog}: error: {error_line(exc)}\n")
    print(run(args, plan, argv), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
