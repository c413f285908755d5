"""MARL algorithms beside the scripted controllers on mrcov's tasks: MAPPO, IPPO and MASAC trained
with BenchMARL (``agents.integrations.benchmarl``, the ``benchmarl`` extra) and mrcov's own DAgger +
PPO (``train.py``'s pipeline, the ``train`` extra; ``--no-mrcov`` leaves it out) on the same frame
budget, then every learner and controller evaluated through the one rollout (``mrcov_env.evaluation.evaluate``) on the same
held-out seeds, with coverage@200, T90 and mines@100 and their 95 % confidence intervals, and the
episodes written in marl-eval's JSON format (``environment / task / algorithm / seed_k /
step_j``, as BenchMARL's own JSON files name them, so both merge for marl-eval).

    python benchmarks/bench_algorithms.py --small                        # smoke run, ~25 s
    python benchmarks/bench_algorithms.py --frames 30_000 --seeds 3 --episodes 20 --threads 1 \\
        --tasks thesis-multi5 clustered-5 office-5 --minibatch-iters 3 --optimizer-steps 100 \\
        --out runs/bench_algorithms
    # the same on two cores, a process per group of tasks, then one table of both:
    python benchmarks/bench_algorithms.py ... --tasks office-5 --out runs/ba_office &
    python benchmarks/bench_algorithms.py ... --tasks thesis-multi5 clustered-5 --out runs/ba_open
    python benchmarks/bench_algorithms.py --merge runs/ba_*/marl_eval.json --out runs/bench_algorithms

Memory: a process reaches ~9 GB resident once MASAC has run (BenchMARL's 20,000-frame replay of
4,067-value observations and the rest of its state), so on a 24 GiB machine run at most two at once
(three were killed by the kernel's OOM killer here).

Both venvs' extras at once: the second venv of docs/integrations.md with ``train`` added
(``pip install -e ".[benchmarl,rllib,train,test]"``). A task's table is written as soon as it is
done (a run cut short keeps the tasks it finished).

Budget (measured on two cores busy with another run, load ~3, one torch thread, thesis-multi5):
BenchMARL's updates dominate, and they are the MLPs' matrix products, at the core's speed: the first
layer takes each robot's 4,067 values (the tasks' YAMLs: the resolution mrcov's own learner reads)
into 256 cells, MAPPO's critic all five robots' 20,335. At BenchMARL's experiment settings MAPPO and
IPPO make 45 passes over each 6,000-frame batch in minibatches of 400 (675 gradient steps a batch,
~0.26-0.34 s each) and MASAC 1,000 of 128 (~0.36 s each): MAPPO ~26 frames/s, IPPO ~34, MASAC ~17,
while collecting alone runs ~1,200 (the 1 m observation, 37,751 values, would give MAPPO ~2). So one
learner takes F / 26 s etc., and the 27 of the command above (without its two update options) ~10 h
at F = 30,000 (~20 h at 60,000, ~39 h at 120,000). Those two update counts are BenchMARL's choice
for its GPU runs; on two CPU cores they are ~97 % of the time, hence ``--minibatch-iters``
(on_policy_n_minibatch_iters) and ``--optimizer-steps`` (off_policy_n_optimizer_steps), options
rather than changed defaults so that the default stays BenchMARL's and a change shows in the command
and in table.md's note. With 3 passes (as mrcov's own PPO, agents/learning/ppo.py) and 100 steps a
batch: MAPPO ~310 frames/s, IPPO ~310, MASAC ~160, and the command above ~1.2 h at F = 30,000 (~2.2
h at 60,000, ~4 h at 120,000). Evaluating a learner on 20 held-out episodes takes ~25 s (office-5's
2,000-step episodes ~50 s), the controllers a few seconds a task. A second torch thread pays only on
an idle core (on the busy two, ``--threads 2`` cut MAPPO to ~110).

The confidence intervals are Student-t intervals of the mean: for a learner over its training
seeds' means (so they hold the spread between training runs; one seed gives none), for a
controller (deterministic given the seed) over the episodes. A coverage level never reached counts
as the episode's length (``mrcov_env.evaluation.paired_value``: a lower bound). Training uses
BenchMARL's default algorithm, model (MLP) and experiment configs (``make_experiment``'s replay
memory; ``--minibatch-iters``, ``--optimizer-steps`` and ``--memory`` where given) on each task's
YAML (flat observation), BenchMARL's own evaluation off (the held-out one here replaces it); its
logs stay under ``--out/benchmarl``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

#: Held-out evaluation seeds start here; BenchMARL's worlds are seeded from the training seed up.
EVAL_SEED_BASE = 10_000
#: (JSON key, table header, EpisodeResult attribute, scale in the table)
METRICS = (
    ("coverage_200", "coverage@200 (%)", "coverage_at_200", 100.0),
    ("T90", "T90 (steps)", "t90", 1.0),
    ("mines_100", "mines@100", "mines_at_100", 1.0),
)
SMALL_OVERRIDES: dict[str, Any] = dict(width=60, height=60, n_robots=3, n_mines=20, max_steps=200)
SMALL_EXPERIMENT: dict[str, Any] = dict(
    on_policy_collected_frames_per_batch=200,
    on_policy_n_envs_per_worker=2,
    on_policy_minibatch_size=100,
    on_policy_n_minibatch_iters=2,
    off_policy_collected_frames_per_batch=200,
    off_policy_n_envs_per_worker=2,
    off_policy_train_batch_size=100,
    off_policy_n_optimizer_steps=2,
    off_policy_memory_size=1_000,
)


def build_parser() -> argparse.ArgumentParser:
    from mrcov_cli.args import OneLineParser  # refusals in one line, exit 2

    p = OneLineParser(
        prog="bench_algorithms.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--tasks", nargs="+", default=["thesis-multi5"], help="mrcov tasks (default: %(default)s)"
    )
    p.add_argument(
        "--algorithms",
        nargs="*",
        default=["mappo", "ippo", "masac"],
        help="BenchMARL algorithms, none for a run of controllers alone (default: %(default)s)",
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        default=["discoverage", "lawnmower"],
        help="scripted controllers, NAME or NAME:KEY=VALUE,... as evaluate.py's --policies "
        "(baselines.POLICIES) (default: %(default)s)",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=400,
        help="env steps of training per learner, the same for every one (default: %(default)s)",
    )
    p.add_argument(
        "--seeds", type=int, default=1, help="training seeds per algorithm (default: %(default)s)"
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="held-out episodes per policy and task (default: 2 with --small, else 10)",
    )
    p.add_argument(
        "--memory",
        type=int,
        default=None,
        help="off-policy replay frames (default: agents.integrations.benchmarl.OFF_POLICY_MEMORY)",
    )
    p.add_argument(
        "--minibatch-iters",
        type=int,
        default=None,
        metavar="N",
        help="on-policy (MAPPO, IPPO) passes over each collected batch, BenchMARL's "
        "on_policy_n_minibatch_iters: the updates' cost per frame is proportional to it "
        "(default: BenchMARL's, 45; 2 with --small)",
    )
    p.add_argument(
        "--optimizer-steps",
        type=int,
        default=None,
        metavar="N",
        help="off-policy (MASAC) gradient steps per collected batch of 6,000 frames, BenchMARL's "
        "off_policy_n_optimizer_steps (default: BenchMARL's, 1000; 2 with --small)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for the updates, which dominate a run: more help only on idle cores "
        "(on 2 cores busy with another run, 2 threads took MAPPO with --minibatch-iters 3 from "
        "~310 to ~110 frames/s) (default: %(default)s)",
    )
    p.add_argument(
        "--mrcov",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also train mrcov's own pipeline (train.py's DAgger from its scripted teacher, then "
        "PPO) with the same frame budget: --frames x robots PPO samples, the teacher-labelled "
        "DAgger episodes on top; needs the train extra (default: on)",
    )
    p.add_argument(
        "--merge",
        nargs="+",
        metavar="JSON",
        default=None,
        help="train nothing: merge the marl_eval.json files of earlier runs (say, one per task "
        "run in its own process) into one table.md and marl_eval.json under --out",
    )
    p.add_argument(
        "--small", action="store_true", help="smoke-run map (60 x 60 m, 3 robots) and batches"
    )
    p.add_argument(
        "--out",
        default="runs/bench_algorithms",
        help="table.md, marl_eval.json and BenchMARL's logs go here (default: %(default)s)",
    )
    return p


class BenchMARLPolicy:
    """A trained BenchMARL experiment as an ``mrcov_env.evaluation.Policy``: the deterministic
    action of its policy (as BenchMARL's evaluation takes it) for every robot's flat observation."""

    def __init__(self, experiment, name: str):
        self.experiment, self.name = experiment, name

    def reset(self, env, seed) -> None:
        self._agents = list(env.possible_agents)

    def act(self, observations: dict, world) -> dict:
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        agents = [a for a in self._agents if a in observations]
        obs = torch.as_tensor(np.stack([observations[a] for a in agents]))[None]
        td = TensorDict({"agents": TensorDict({"observation": obs}, [1, len(agents)])}, [1])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.experiment.policy(td).get(("agents", "action"))[0].numpy()
        return dict(zip(agents, action, strict=True))


def ci95(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95 % Student-t interval (NaN below two values)."""
    from scipy import stats

    a = np.asarray(values, float)
    if len(a) < 2:
        return float(a.mean()), math.nan
    return float(a.mean()), float(stats.t.ppf(0.975, len(a) - 1) * a.std(ddof=1) / len(a) ** 0.5)


def _metrics(results) -> dict[str, list[float]]:
    from mrcov_env.evaluation import paired_value

    return {
        key: [v for v in (paired_value(r, attr) for r in results) if v is not None]
        for key, _, attr, _ in METRICS
    }


def experiment_options(args) -> dict[str, Any]:
    """The ``ExperimentConfig`` fields given on the command line (BenchMARL's defaults
    otherwise)."""
    given = {
        "off_policy_memory_size": args.memory,
        "on_policy_n_minibatch_iters": args.minibatch_iters,
        "off_policy_n_optimizer_steps": args.optimizer_steps,
    }
    return {k: v for k, v in given.items() if v is not None}


def train(task: str, algorithm: str, seed: int, args, overrides, folder: Path):
    from agents.integrations.benchmarl import make_experiment

    experiment = dict(SMALL_EXPERIMENT) if args.small else {}
    experiment.update(experiment_options(args))
    folder.mkdir(parents=True, exist_ok=True)
    run = make_experiment(
        task,
        algorithm,
        seed=seed,
        overrides=overrides,
        max_n_frames=args.frames,
        evaluation=False,
        checkpoint_at_end=True,  # to evaluate or resume it later
        exclude_buffer_from_checkpoint=True,
        save_folder=str(folder),
        **experiment,
    )
    run.run()
    return run


MAX_MERGE_BYTES = 64 << 20  # a marl_eval.json of this suite is a few hundred kB
#: the row of mrcov's own pipeline
MRCOV_LEARNER = "dagger+ppo"
#: --small's DAgger and curve (the smoke run's budget)
SMALL_MRCOV: dict[str, Any] = dict(dagger_rounds=1, dagger_episodes=2, dagger_max_steps=50,
                                   dagger_epochs=1, critic_warmup=0, n_envs=2,
                                   curve_episodes=1, eval_every=10**9)  # fmt: skip


def train_mrcov(scenario: str, seed: int, args, overrides: dict, folder: Path):
    """``train.py``'s job on the task's scenario with PPO samples = ``--frames`` x robots (a
    BenchMARL frame is one step of every robot; an SB3 sample one robot's), its final table cut
    to one seed (the held-out evaluation here replaces it): the policy it reports, as a
    ``LearnedPolicy``."""
    from agents.learning.checkpoint import load_checkpoint
    from agents.learning.policy import LearnedPolicy
    from agents.learning.training import TrainConfig
    from agents.learning.training import train as train_job
    from mrcov_env.presets import get_scenario

    n_robots = get_scenario(scenario, **overrides).n_robots
    config = TrainConfig(scenario=scenario, seed=seed, total_timesteps=args.frames * n_robots,
                         overrides=overrides, baselines=(), eval_episodes=1, progress=False,
                         torch_threads=args.threads, out=str(folder / f"{scenario}__{seed}"),
                         overwrite=True, **(SMALL_MRCOV if args.small else {}))  # fmt: skip
    result = train_job(config)
    return LearnedPolicy(load_checkpoint(result["model"], device="cpu"))


def rows_from_report(report: dict) -> list[dict]:
    """The table's rows from a marl-eval dict: per task and policy, the mean of each metric with
    its 95 % interval, for a learner (``step_count`` > 0) over its training seeds' means, for a
    controller over its episodes."""
    rows = []
    for env in report.values():
        for task_name, policies in env.items():
            for policy_name, by_seed in policies.items():
                per_run = [run["absolute_metrics"] for run in by_seed.values()]
                learned = any(run["step_0"]["step_count"] > 0 for run in by_seed.values())
                row = {"task": task_name, "policy": policy_name, "runs": len(per_run),
                       "episodes": len(next(iter(per_run[0].values()))),
                       "frames": max(run["step_0"]["step_count"] for run in by_seed.values())}  # fmt: skip
                for key, _, _, scale in METRICS:
                    if learned:
                        samples = [float(np.mean(v[key])) for v in per_run if v[key]]
                    else:
                        samples = per_run[0][key]
                    mean, half = ci95(samples) if samples else (math.nan, math.nan)
                    row[key] = (scale * mean, scale * half)
                rows.append(row)
    return rows


def _nested_dicts(value, depth: int) -> bool:
    """Whether ``value`` is a dict whose values are such dicts ``depth`` levels down."""
    return isinstance(value, dict) and (
        depth == 0 or all(_nested_dicts(v, depth - 1) for v in value.values())
    )


def _is_run(run: dict) -> bool:
    """Whether ``run`` is one seed's entry as :func:`main` writes it."""
    step, metrics = run.get("step_0"), run.get("absolute_metrics")
    return (isinstance(step, dict) and isinstance(step.get("step_count"), int)
            and _nested_dicts(metrics, 0) and all(
                isinstance(metrics.get(key), list)
                and all(isinstance(v, (int, float)) for v in metrics[key])
                for key, *_ in METRICS))  # fmt: skip


def merge(paths: list[str]) -> dict:
    """The union of marl-eval dicts (``environment / task / algorithm / seed_k``). Raises a
    one-line ``ValueError`` naming the file for one that is not a regular file of at most
    :data:`MAX_MERGE_BYTES`, not JSON of that layout, or repeats a task's policy."""
    from mrcov_env.untrusted import read_regular

    out: dict = {}
    for path in paths:
        try:  # the size is checked before anything is read
            data = read_regular(path, "--merge file", MAX_MERGE_BYTES)
        except OSError as exc:
            raise ValueError(str(exc)) from None
        try:
            report = json.loads(data)
        except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
            raise ValueError(f"--merge file {path!r}: not JSON ({exc})") from None
        if not _nested_dicts(report, 3) or not all(
            _is_run(run) for tasks in report.values() for policies in tasks.values()
            for runs in policies.values() for run in runs.values()
        ):  # fmt: skip
            raise ValueError(f"--merge file {path!r}: expected marl-eval's JSON, "
                             "{environment: {task: {policy: {seed_k: ...}}}}")  # fmt: skip
        for env, tasks in report.items():
            for task, policies in tasks.items():
                mine = out.setdefault(env, {}).setdefault(task, {})
                for name, runs in policies.items():
                    if name in mine:
                        raise ValueError(f"--merge file {path!r}: {task} / {name} is in an "
                                         "earlier file too")  # fmt: skip
                    mine[name] = runs
    return out


def write(report: dict, args, out: Path) -> str:
    table = to_markdown(rows_from_report(report), args)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table, encoding="utf-8")
    (out / "marl_eval.json").write_text(json.dumps(report, indent=1), encoding="utf-8")
    print(table)
    print(f"wrote {out / 'table.md'} and {out / 'marl_eval.json'}")
    return table


def main(argv: list[str] | None = None) -> dict:
    """Train, evaluate and write; returns the marl-eval dict."""
    parser = build_parser()
    args = parser.parse_args(argv)
    for flag in ("minibatch_iters", "optimizer_steps"):
        value = getattr(args, flag)
        if value is not None and not 1 <= value <= 10_000:
            parser.error(f"--{flag.replace('_', '-')} {value}: expected an integer in [1, 10000]")
    out = Path(args.out)
    if args.merge:
        try:
            report = merge(args.merge)
        except ValueError as exc:
            parser.error(str(exc))
        write(report, args, out)
        return report
    import torch

    from agents.integrations import benchmarl as mb
    from baselines import make_policy
    from mrcov_cli.args import parse_policy_spec
    from mrcov_env.evaluation import evaluate

    torch.set_num_threads(args.threads)
    episodes = args.episodes or (2 if args.small else 10)
    seeds = [EVAL_SEED_BASE + i for i in range(episodes)]
    out.mkdir(parents=True, exist_ok=True)
    report: dict = {mb.ENV_NAME: {}}
    for name in args.tasks:
        member = mb.task(name)
        config = member.get_from_yaml().config
        scenario, task_name = config["scenario"], member.name.lower()
        overrides = {**config["overrides"], **(SMALL_OVERRIDES if args.small else {})}
        # mrcov's learner reads its own view of the same worlds (the flat keys are BenchMARL's)
        worlds = {k: v for k, v in overrides.items() if not k.startswith("obs_")}
        runs: dict[str, dict[int, list]] = {}
        frames: dict[str, int] = {}
        for spec in args.controllers:
            controller, params = parse_policy_spec(spec)
            policy = make_policy(controller, **params)
            runs[spec] = {0: evaluate(policy, scenario, seeds, overrides=overrides)}
        learners = [*args.algorithms, *([MRCOV_LEARNER] if args.mrcov else [])]
        for algorithm in learners:
            runs[algorithm], frames[algorithm] = {}, args.frames
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                if algorithm == MRCOV_LEARNER:
                    policy = train_mrcov(scenario, seed, args, worlds, out / "mrcov")
                    results = evaluate(policy, scenario, seeds, overrides=worlds)
                else:
                    run = train(name, algorithm, seed, args, overrides, out / "benchmarl")
                    policy = BenchMARLPolicy(run, algorithm)
                    results = evaluate(policy, scenario, seeds, overrides=overrides)
                runs[algorithm][seed] = results
                print(f"{task_name} {algorithm} seed {seed}: {time.perf_counter() - t0:.0f} s",
                      flush=True)  # fmt: skip
        tables = report[mb.ENV_NAME].setdefault(task_name, {})
        for policy_name, by_seed in runs.items():
            tables[policy_name] = {}
            for seed, results in by_seed.items():
                values = _metrics(results)
                step = {"step_count": frames.get(policy_name, 0), **values}
                tables[policy_name][f"seed_{seed}"] = {"step_0": step, "absolute_metrics": values}
        write(report, args, out)  # after each task: a run cut short keeps the tasks it finished
    return report


def to_markdown(rows: list[dict], args) -> str:
    head = (
        "| task | policy | training frames | runs x episodes | "
        + " | ".join(h for _, h, _, _ in METRICS)
        + " |"
    )
    lines = [head, "|" + "---|" * (4 + len(METRICS))]
    for r in rows:
        cells = []
        for key, _, _, _ in METRICS:
            mean, half = r[key]
            cells.append(f"{mean:.1f}" + ("" if math.isnan(half) else f" ± {half:.1f}"))
        lines.append(
            f"| {r['task']} | {r['policy']} | {r['frames'] or '–'} | {r['runs']} x {r['episodes']} | "
            + " | ".join(cells)
            + " |"
        )
    note = (
        "\nLearners: 95 % CI over training seeds' means; controllers: over episodes. "
        f"{MRCOV_LEARNER}: mrcov's train.py pipeline, frames x robots PPO samples after its "
        "DAgger phase (the teacher-labelled episodes on top). Held-out seeds "
        f"{EVAL_SEED_BASE}..{EVAL_SEED_BASE + rows[0]['episodes'] - 1}.\n"
    )
    changed = [f"{k}={v}" for k, v in experiment_options(args).items()]
    if args.small:
        changed.insert(0, "--small's batches")
    note += "Training: BenchMARL's experiment settings"
    note += (f" except {', '.join(changed)}" if changed else "") + ".\n"
    return "\n".join(lines) + "\n" + note


if __name__ == "__main__":
    main()
