"""One training run: optional behaviour cloning, PPO with parameter sharing, periodic evaluation
through the same harness as the scripted controllers, and the final learned-vs-scripted table.

``train.py`` is the command line over :func:`train`; everything it writes lands under
``TrainConfig.out``: ``model.zip``, ``results.md`` / ``results.csv``, ``learning_curve.png``,
``learning_curve.csv``, ``throughput.md`` and TensorBoard logs in ``tb/``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents import heading_vector
from agents.callbacks import TeamMetricsCallback
from agents.imitation import collect_demonstrations, pretrain_bc
from agents.policy import LearnedPolicy
from agents.ppo import make_ppo
from agents.vec_env import make_vec_env
from mrcov_env.cli_args import parse_assignment
from mrcov_env.evaluation import evaluate, summarise, to_csv, to_markdown
from mrcov_env.scenario import get_scenario

# Seeds apart from training's (seed + k): demonstrations, the learning curve (which also picks the
# best checkpoint) and the final table each have their own, so no choice is made on the table's.
BC_SEED_BASE = 5_000
EVAL_SEED_BASE = 10_000
CURVE_SEED_BASE = 20_000


@dataclasses.dataclass
class TrainConfig:
    """Options of a training run; each field's ``help`` is its ``--help`` text."""

    scenario: str = dataclasses.field(
        default="thesis-multi5", metadata={"help": "preset name (mrcov_env.SCENARIOS)"}
    )
    total_timesteps: int = dataclasses.field(
        default=60_000, metadata={"help": "PPO samples, counted per robot (slot), after BC"}
    )
    seed: int = dataclasses.field(
        default=0, metadata={"help": "seed of PPO, the env copies (seed + k) and BC's shuffling"}
    )
    n_envs: int = dataclasses.field(
        default=2, metadata={"help": "env copies; each robot of each copy is one PPO slot"}
    )
    n_workers: int = dataclasses.field(
        default=0,
        metadata={
            "help": "worker processes for the env copies (0: in-process, fastest on 2 cores)"
        },
    )
    eval_episodes: int = dataclasses.field(
        default=10, metadata={"help": "seeds of the final learned-vs-scripted table"}
    )
    eval_every: int = dataclasses.field(
        default=20_000, metadata={"help": "timesteps between learning-curve evaluations"}
    )
    curve_episodes: int = dataclasses.field(
        default=3, metadata={"help": "episodes per learning-curve evaluation"}
    )
    bc_from: str | None = dataclasses.field(
        default="discoverage",
        metadata={
            "help": "scripted controller to imitate before PPO (a baselines name), or 'none'"
        },
    )
    bc_episodes: int = dataclasses.field(
        default=8, metadata={"help": "demonstration episodes for behaviour cloning"}
    )
    bc_epochs: int = dataclasses.field(
        default=16, metadata={"help": "behaviour-cloning epochs over the demonstrations"}
    )
    finetune_std: float = dataclasses.field(
        default=0.25,
        metadata={
            "help": "after behaviour cloning: PPO's action noise (std on the [-1, 1] turn "
            "rate), small so that PPO explores around the cloned policy, not away from it"
        },
    )
    finetune_lr: float = dataclasses.field(
        default=1e-4, metadata={"help": "after behaviour cloning: PPO's learning rate"}
    )
    heading_vector: bool = dataclasses.field(
        default=True,
        metadata={
            "help": "the learned policy acts with a target direction (cos, sin), turned "
            "into the env's heading change with the observed heading (agents/"
            "heading_vector.py); behaviour cloning fits it much better. --no-heading-vector: "
            "act with the heading change itself"
        },
    )
    critic_warmup: int = dataclasses.field(
        default=10_000,
        metadata={
            "help": "after behaviour cloning: timesteps in which only the critic learns (0: none)"
        },
    )
    baselines: tuple[str, ...] = dataclasses.field(
        default=("discoverage", "vig", "lawnmower", "random"),
        metadata={"help": "scripted controllers in the final table, on the same seeds"},
    )
    start_jitter: float = dataclasses.field(
        default=5.0,
        metadata={
            "help": "±metres of start jitter per seed (BASELINES §7), in training and evaluation"
        },
    )
    scenario_set: tuple[str, ...] = dataclasses.field(
        default=(),
        metadata={
            "flag": "--set",
            "help": "KEY=VALUE Scenario overrides, e.g. "
            "n_robots=10 width=200 (training and evaluation alike)",
        },
    )
    out: str = dataclasses.field(default="runs/default", metadata={"help": "output folder"})
    progress: bool = dataclasses.field(default=True, metadata={"help": "progress bars"})

    def overrides(self) -> dict[str, Any]:
        """Scenario overrides of every env this run makes (checked by ``validate``)."""
        return {"start_jitter": self.start_jitter,
                **dict(parse_assignment(a) for a in self.scenario_set)}  # fmt: skip

    def validate(self) -> None:
        for name in ("total_timesteps", "n_envs", "eval_episodes", "eval_every", "curve_episodes",
                     "bc_episodes", "bc_epochs"):  # fmt: skip
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} = {value!r} is invalid: expected an integer >= 1")
        if not 0.0 < self.finetune_std <= 2.0 or not 0.0 < self.finetune_lr < 1.0:
            raise ValueError(
                f"finetune_std = {self.finetune_std!r}, finetune_lr = "
                f"{self.finetune_lr!r}: expected values in (0, 2] and (0, 1)"
            )
        if self.critic_warmup < 0:
            raise ValueError(f"critic_warmup = {self.critic_warmup!r} is invalid: expected >= 0")
        if self.n_workers < 0:
            raise ValueError(f"n_workers = {self.n_workers!r} is invalid: expected >= 0")
        import baselines

        get_scenario(self.scenario, **self.overrides())  # ValueError / TypeError naming the field
        for name in (self.bc_from, *self.baselines):
            if name is not None and name not in baselines.POLICIES:
                raise ValueError(f"unknown controller {name!r}: expected one of "
                                 f"{sorted(baselines.POLICIES)}")  # fmt: skip


class _TimedVecEnv(VecEnvWrapper):
    """Counts the seconds spent inside the env, to split training time into env vs network."""

    def __init__(self, venv):
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self):
        t = time.perf_counter()
        obs = self.venv.reset()
        self.seconds += time.perf_counter() - t
        return obs

    def step_wait(self):
        t = time.perf_counter()
        out = self.venv.step_wait()
        self.seconds += time.perf_counter() - t
        return out


class _Curve(BaseCallback):
    """Evaluates the current policy through the harness every ``eval_every`` steps (the learning
    curve) and keeps the best checkpoint, as SB3's ``EvalCallback`` does."""

    def __init__(self, config: TrainConfig, bar: Any, best_path: Path):
        super().__init__()
        self.config = config
        self.bar = bar
        self.best_path = best_path  # the checkpoint with the best coverage after 200 steps
        self.best: dict[str, Any] | None = None
        self.points: list[dict[str, Any]] = []
        self.seconds = 0.0  # spent evaluating, excluded from the training throughput
        self._next = 0

    def evaluate_now(self, timesteps: int) -> None:
        t = time.perf_counter()
        c = self.config
        seeds = [CURVE_SEED_BASE + i for i in range(c.curve_episodes)]
        res = evaluate(LearnedPolicy(self.model), c.scenario, seeds, overrides=c.overrides(),
                       policy_name="learned")  # fmt: skip
        row = summarise(res)[0]
        point = {"timesteps": timesteps, "coverage_200": row["coverage_200_mean"],
                 "final_coverage": float(np.mean([r.final_coverage for r in res])),
                 "T90": row["T90_mean"], "mines_found": row["mines_found_mean"]}  # fmt: skip
        self.points.append(point)
        score = point["coverage_200"] or 0.0
        if self.best is None or score > self.best["coverage_200"]:
            self.best = {**point, "coverage_200": score}
            self.model.save(self.best_path)
        self.seconds += time.perf_counter() - t
        if self.logger is not None:
            for key, value in point.items():
                if key != "timesteps" and value is not None:
                    self.logger.record(f"eval/{key}", value)

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        if self.num_timesteps >= self._next:
            self.evaluate_now(self.num_timesteps)
            self._next = self.num_timesteps + self.config.eval_every
        return True


def train(config: TrainConfig) -> dict[str, Any]:
    """Run the whole job; returns the paths written and the figures measured."""
    from tqdm.auto import tqdm

    import baselines

    config.validate()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    say = print if config.progress else (lambda *a, **k: None)
    inner = make_vec_env(config.scenario, config.n_envs, config.seed, config.overrides(),
                         n_workers=config.n_workers)  # fmt: skip
    turn_rate = get_scenario(config.scenario, **config.overrides()).max_turn_rate
    vector = config.heading_vector and heading_vector.supports(inner.action_space)
    venv = _TimedVecEnv(heading_vector.HeadingVectorVecEnv(inner, turn_rate) if vector else inner)
    model = make_ppo(venv, config.seed, tensorboard_log=str(out / "tb"))
    report: dict[str, Any] = {"config": dataclasses.asdict(config)}

    if config.bc_from:
        say(f"behaviour cloning from {config.bc_from}: {config.bc_episodes} episodes")
        t = time.perf_counter()
        demos = collect_demonstrations(
            baselines.make_policy(config.bc_from),
            config.scenario,
            [BC_SEED_BASE + i for i in range(config.bc_episodes)],
            config.overrides(),
        )
        if vector:  # the demonstrations hold env actions: heading changes
            demos = dataclasses.replace(demos, actions=heading_vector.to_vector(
                demos.actions, demos.observations["state"], turn_rate))  # fmt: skip
        losses = pretrain_bc(model, demos, epochs=config.bc_epochs, seed=config.seed)
        report["bc"] = {"samples": len(demos), "loss": losses, "seconds": time.perf_counter() - t}
        say(f"  {len(demos)} samples, loss {losses[0]:.3f} -> {losses[-1]:.3f}")
        _fine_tuning(model, config)

    bar = tqdm(total=config.total_timesteps, unit="step", desc="PPO", disable=not config.progress)
    curve = _Curve(config, bar, out / "best_model.zip")
    callbacks = [TeamMetricsCallback(), curve]
    if config.bc_from and config.critic_warmup:
        callbacks.append(_CriticWarmup(config.critic_warmup))
    t_learn = time.perf_counter()
    model.learn(config.total_timesteps, callback=callbacks, tb_log_name="ppo")
    learn_seconds = time.perf_counter() - t_learn - curve.seconds
    bar.close()
    curve.evaluate_now(model.num_timesteps)
    model_path = out / "model.zip"
    model.save(model_path)
    venv.close()

    # Throughput: slots are robots; an env step moves every robot of one copy.
    n_robots = venv.num_envs // config.n_envs
    report["throughput"] = {
        "samples_per_s": model.num_timesteps / learn_seconds,
        "env_steps_per_s": model.num_timesteps / n_robots / learn_seconds,
        "env_share": venv.seconds / learn_seconds,
        "learn_seconds": learn_seconds,
        "curve_eval_seconds": curve.seconds,
    }

    say("final evaluation: learned vs scripted, same seeds")
    seeds = [EVAL_SEED_BASE + i for i in range(config.eval_episodes)]
    results = evaluate(LearnedPolicy(model), config.scenario, seeds,
                       overrides=config.overrides(), policy_name="learned (PPO, last)",
                       progress=config.progress)  # fmt: skip
    best = PPO.load(curve.best_path, device="cpu")
    results += evaluate(LearnedPolicy(best), config.scenario, seeds, overrides=config.overrides(),
                        policy_name=f"learned (best, step {curve.best['timesteps']})")  # fmt: skip
    report["best_checkpoint"] = curve.best
    levels = {}
    for name in config.baselines:
        res = evaluate(baselines.make_policy(name), config.scenario, seeds,
                       overrides=config.overrides(), policy_name=name)  # fmt: skip
        levels[name] = summarise(res)[0]["coverage_200_mean"]
        results += res
    rows = summarise(results)
    table = to_markdown(rows)
    (out / "results.md").write_text(
        f"# {config.scenario}: learned vs scripted ({config.eval_episodes} seeds)\n\n{table}"
    )
    to_csv(rows, out / "results.csv")
    _write_curve(curve.points, levels, out)
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str))
    return {"table": table, "model": model_path, "out": out, **report}


class _CriticWarmup(BaseCallback):
    """After behaviour cloning only the critic learns for the first ``steps`` timesteps: the
    cloned actor is frozen until the value estimates, and with them the advantages, make sense."""

    def __init__(self, steps: int):
        super().__init__()
        self.steps = steps

    def _actor_parameters(self):
        p = self.model.policy
        modules = [p.features_extractor, p.pi_features_extractor, p.mlp_extractor.policy_net,
                   p.action_net]  # fmt: skip
        params = [q for m in modules for q in m.parameters()]
        if isinstance(getattr(p, "log_std", None), th.nn.Parameter):
            params.append(p.log_std)
        return params

    def _on_training_start(self) -> None:
        for q in self._actor_parameters():
            q.requires_grad_(False)

    def _on_rollout_end(self) -> None:  # the update after this rollout trains the actor again
        if self.num_timesteps > self.steps:
            for q in self._actor_parameters():
                q.requires_grad_(True)

    def _on_step(self) -> bool:
        return True


def _fine_tuning(model: Any, config: TrainConfig) -> None:
    """PPO after behaviour cloning: with its from-scratch noise (std 0.6) and step size, the first
    updates wash the cloned policy out (measured: coverage after 200 steps fell from 82 % to
    27 % in 40k steps); explore close to it, more slowly, and without an entropy bonus instead."""
    import math

    from stable_baselines3.common.utils import ConstantSchedule

    if isinstance(getattr(model.policy, "log_std", None), th.nn.Parameter):  # Gaussian actions
        with th.no_grad():
            model.policy.log_std.fill_(math.log(config.finetune_std))
    model.learning_rate = config.finetune_lr
    model.lr_schedule = ConstantSchedule(config.finetune_lr)
    model.ent_coef = 0.0


def _write_curve(points: list[dict], levels: dict[str, float], out: Path) -> None:
    """learning_curve.csv and .png: coverage after 200 steps vs timesteps, with each scripted
    controller's level drawn in."""
    keys = list(points[0])
    lines = [",".join(keys)] + [",".join("" if p[k] is None else f"{p[k]:.6g}" for k in keys)
                                for p in points]  # fmt: skip
    (out / "learning_curve.csv").write_text("\n".join(lines) + "\n")
    try:
        from matplotlib.figure import Figure
    except ImportError:  # the plot extra is optional; the CSV has the numbers
        return
    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot()
    xs = [p["timesteps"] for p in points]
    ax.plot(xs, [100 * (p["coverage_200"] or 0.0) for p in points], "o-", label="learned (PPO)")
    for i, (name, level) in enumerate(levels.items()):
        if level is not None:
            ax.axhline(100 * level, ls="--", color=f"C{i + 1}", label=name)
    ax.set_xlabel("PPO timesteps (robot samples)")
    ax.set_ylabel("coverage after 200 steps (%)")
    ax.set_ylim(0, 105)
    ax.legend(loc="lower right", fontsize="small")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=110)
