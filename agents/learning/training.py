"""One training run: DAgger from a scripted teacher, then PPO with a centralised critic and an
annealed imitation term, a learning curve through the same harness as the scripted controllers,
and the final learned-vs-scripted table with paired differences.

``train.py`` is the command line over :func:`train`; everything it writes lands in one run folder
(``TrainConfig.out``, by default a fresh ``runs/<scenario>__<exp_name>__<seed>__<unix time>``;
listed in the returned ``files``). The scenario is resolved once (:meth:`TrainConfig.validate`)
and that frozen Scenario is what every env, DAgger and the tables run on.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

from agents.envs.mixture import make_mixture_vec_env
from agents.envs.vec_env import make_vec_env
from agents.learning.callbacks import TeamMetricsCallback
from agents.learning.checkpoint import save_checkpoint
from agents.learning.dagger import dagger, default_teacher
from agents.learning.jobs import ControllerSpec, EvaluationJob, run_job
from agents.learning.ppo import actor_parameters, make_ppo
from agents.learning.worlds import TrainingPart, allot, part_label, read_mixture
from agents.observation.view import DEFAULT_POOLS, LearnerView
from mrcov_env.evaluation import (
    paired_differences,
    paired_markdown,
    paired_value,
    summarise,
    to_csv,
    to_markdown,
)
from mrcov_env.evaluation.processes import Workers
from mrcov_env.presets import (
    DEFAULT_START_JITTER,
    HELD_OUT_SEEDS,
    resolve_scenario,
    scenario_label,
)
from mrcov_env.scenario import MAX_BATCH_BYTES, MAX_STEPS, Scenario, check_memory
from mrcov_env.scenario import memory_estimate as world_memory
from mrcov_env.untrusted import MAX_SEED, new_folder_path, physical_memory, shorten

# Seeds apart from training's (seed + k): DAgger's rollouts, the learning curve and the final
# table each have their own, so nothing is chosen or fitted on the table's seeds.
DAGGER_SEED_BASE = 5_000
EVAL_SEED_BASE = 10_000
CURVE_SEED_BASE = 20_000
LEARNED = "learned"
LEARNED_CHUNK = 5  # the final table's seeds per job of a learned policy (each loads it again)
# The curve's columns a run may select its reported policy by, and how each ranks the points.
SELECTION_RULES = {
    "T90": "the lowest mean T90 (then the highest coverage after 200 steps)",
    "coverage_200": "the highest mean coverage after 200 steps (then the lowest T90)",
    "mines_100": "the most mines found in 100 steps, on average (then the lowest T90)",
}
SELECTION_METRICS = tuple(SELECTION_RULES)
FINETUNE_TARGET_KL = 0.02
# The ranges TrainConfig.validate holds each number to: (lo, hi) of ints means an integer in
# [lo, hi], of floats a number in (lo, hi]. The episode counts keep each seed range below the next
# (DAgger's below the table's, the table's below the curve's); the rest bound what a run can ask
# of the machine (10**10 timesteps: months at the default job's ~3k samples/s).
MAX_TIMESTEPS = 10**10
ROLLOUT_WORLD_STEPS = 512  # a PPO rollout: world steps over all copies (TrainConfig.ppo_steps)
MAX_N_ENVS = 1024  # env copies (and worker processes); their memory is checked besides
# A worker process of --processes beside its env: measured 0.25 GB (a scripted controller on
# fields-5) to 0.52 GB (the default job's policy, torch loaded), rounded up.
WORKER_BYTES = 640 << 20
SINGLE_COPIES = 16  # env copies of a run on one scenario (TrainConfig.copies)
LIMITS: dict[str, tuple[int, int] | tuple[float, float]] = {
    "dagger_rounds": (0, 1000),
    "dagger_episodes": (1, EVAL_SEED_BASE - DAGGER_SEED_BASE),
    "dagger_epochs": (1, 10_000),
    "dagger_max_steps": (1, MAX_STEPS),
    "total_timesteps": (1, MAX_TIMESTEPS),
    "imitation_anneal": (0.0, 100.0),
    "finetune_std": (0.0, 2.0),
    "finetune_lr": (0.0, 1.0),
    "critic_warmup": (0, MAX_TIMESTEPS),
    "train_max_steps": (1, MAX_STEPS),
    "n_envs": (1, MAX_N_ENVS),
    "n_workers": (0, MAX_N_ENVS),
    "torch_threads": (1, 256),
    "processes": (1, 64),
    "crop_cell": (1, 64),
    "eval_episodes": (1, CURVE_SEED_BASE - EVAL_SEED_BASE),
    "eval_every": (1, MAX_TIMESTEPS),
    "curve_episodes": (1, 10_000),
}
MAX_IMITATION_COEF = 1e6
MAX_EXP_NAME = 100  # characters; the run folder's name holds it
# What a run writes into its folder: a folder holding any of them is a previous run's.
RUN_FILES = ("model.zip", "last_model.zip", "dagger_model.zip", "results.md", "results.csv",
             "paired.csv", "learning_curve.csv", "learning_curve.png", "report.json",
             "tb/")  # fmt: skip


def _field(default, help_text: str, **meta):
    metadata = {"help": help_text, **meta}
    if isinstance(default, dict):  # a fresh mapping per config
        return dataclasses.field(default_factory=dict, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


@dataclasses.dataclass
class TrainConfig:
    """Options of a training run; each field's ``help`` is its ``--help`` text."""

    scenario: str | os.PathLike | Scenario = _field(
        "mixture",
        "what to train on: 'mixture' (agents.learning.worlds.DEFAULT_MIXTURE: teams of 3-10, "
        "obstacles, limited communication, generated floor plans, caves and fields with line of "
        "sight), "
        "a mixture file (.toml of [[part]] tables, agents/learning/worlds.py), a preset name "
        "(mrcov_env.SCENARIOS) or a .toml scenario file (or a Scenario), resolved by "
        "mrcov_env.presets.resolve_source; the final table has a row group per scenario",
    )
    teacher: str | None = _field(
        None,
        "scripted controller DAgger imitates (a baselines name; in a mixture, on every part), or "
        "'none' for PPO from scratch; default: a mixture part's own teacher, else the scenario's "
        "measured best (agents.learning.dagger.DEFAULT_TEACHERS; DisCoverage with "
        "idle_mode=global and sigma_theta=1.0, geodesic with collision avoidance on maps)",
        flags=("--teacher", "--bc-from"),
    )
    teacher_param: dict[str, Any] = _field(
        {}, "KEY=VALUE parameters of the teacher (repeatable), e.g. idle_mode=global"
    )
    dagger_rounds: int = _field(6, "DAgger rounds after the demonstrations (beta 1 -> 0)")
    dagger_episodes: int = _field(
        8,
        "episodes per DAgger round (and of the demonstrations), dealt to a mixture's parts in "
        "proportion to their worlds, at least one each; (dagger_rounds + 1) x "
        "dagger_episodes <= 5000, so that DAgger's seeds stay below the final table's",
    )
    dagger_epochs: int = _field(6, "epochs of refitting on all labels after each round")
    dagger_max_steps: int = _field(300, "steps per DAgger episode (later states are not needed)")
    total_timesteps: int = _field(150_000, "PPO samples, counted per robot (slot), after DAgger")
    imitation_coef: float = _field(
        10.0,
        "weight of the imitation term in PPO's loss at its start (0: none); a number in [0, 1e6]",
    )
    imitation_anneal: float = _field(
        1.0,
        "the imitation weight falls linearly to 0 over this many times the PPO timesteps (above 1: "
        "PPO ends with part of it, 1 - 1 / anneal of the start's)",
    )
    finetune_std: float = _field(
        0.2, "PPO's action noise after imitation (std on each action component)"
    )
    finetune_lr: float = _field(5e-5, "PPO's learning rate after imitation")
    anneal_lr: bool = _field(
        True,
        "PPO's learning rate (--finetune-lr after imitation) falls linearly to 0 by the last "
        "timestep (cleanrl's --anneal-lr); --no-anneal-lr: constant",
    )
    critic_warmup: int = _field(
        10_000, "after imitation: timesteps in which only the critic learns (0: none)"
    )
    train_max_steps: int = _field(
        400, "training episodes end (truncated, value bootstrapped) after this many steps"
    )
    seed: int = _field(
        0,
        "seed of PPO, the env copies (seed + k) and the fits' shuffling; an integer in "
        "[0, 2**32 - 1] (numpy's seed range), and so are seed + n_envs - 1 and "
        "seed + dagger_rounds; the copies' seeds keep clear of the held-out evaluation seeds "
        "[2**31, 2**31 + 10000)",
    )
    n_envs: int | None = _field(
        None,
        "env copies (default: a mixture's worlds summed, the default mixture's 18; 16 for one "
        "scenario; a mixture's copies are dealt to its parts in proportion to their worlds, at "
        "least one each); each robot of each copy is one PPO slot. A rollout is 512 world steps split "
        "over the copies, 64 to 256 steps each (TrainConfig.ppo_steps; 16 copies: 64 steps, "
        "16 x 64 x 5 robots = 5,120 samples on thesis-multi5). The copies step together, in one "
        "batched call, so more of them take fewer network calls per sample. A run whose worlds "
        "and rollout buffer would not fit in this machine's memory is refused",
    )
    n_workers: int = _field(0, "worker processes for the env copies (0: in-process)")
    env_threads: bool = _field(
        False,
        "step the in-process PPO worlds on numba's threads: 1.2-1.35x PPO's samples/s alone on 2 "
        "cores, but 4x slower when another such run shares the cores (their OpenMP threads "
        "spin-wait on each other's cores; BENCHMARKS.md §9); not with --n-workers",
    )
    torch_threads: int = _field(
        1, "torch threads (1: the env and the network alternate, more threads only spin-wait)"
    )
    crop_cell: int = _field(
        DEFAULT_POOLS["local"],
        "metres per cell of the crop the policy reads (the env builds it so, block-max of the 1 m "
        "crop; the largest size up to this that divides the crop and leaves 8 cells): 4 turns "
        "the 64 m crop into 16 x 16; 2 shows 3 m doors that 4 m cells wall over (with "
        "--set obs_local_size=32, the same 16 x 16)",
    )
    heading_vector: bool = _field(
        True,
        "the learned policy acts with a target direction (cos, sin), turned into the env's "
        "heading change with the observed heading (agents/envs/heading_vector.py). "
        "--no-heading-vector: act with the heading change itself",
    )
    frontier_features: bool = _field(
        True,
        "the policy also reads where the nearest frontier of its own Voronoi cell and of the whole "
        "map are (bearing, distance), computed from its observation (agents/observation/frontier_features.py). "
        "--no-frontier-features: the images and the state only",
    )
    mine_features: bool | None = _field(
        None,
        "the policy also reads where the nearest frontier of its own Voronoi cell beside a found "
        "mine is (agents/observation/frontier_features.py's mine_frontier key). Default: on when the teacher "
        "weighs found mines (mine_gain > 0, as clustered-5's does), whose labels depend on them; "
        "--no-mine-features: off",
    )
    path_features: bool | None = _field(
        None,
        "the policy also reads where the nearest frontier cells are along free paths: the "
        "direction of the path's first straight leg and its length (the env's frontier_path key, "
        "mrcov_env/core/paths.py). Default: on when a training world has walls or obstacles (a "
        "map file, a generated map or discs), where the frontier key points through them; "
        "--no-path-features: off",
    )
    contact_features: bool | None = _field(
        None,
        "the policy also reads whether its last move was cut short by a wall, an obstacle or the "
        "map's edge (the env's contact key): at its coarse cells a robot pressed against a wall "
        "sees nearly what a free one sees. Default: as --path-features; --no-contact-features: off",
    )
    eval_episodes: int = _field(
        20, "seeds of the final learned-vs-scripted table (of each scenario of a mixture)"
    )
    processes: int = _field(
        2,
        "worker processes of DAgger's rollouts, the learning curve and the final table (1: in "
        "this process); the same numbers on any number: each (part, policy) is its own seeded "
        "episodes",
    )
    eval_every: int = _field(50_000, "PPO timesteps between learning-curve points")
    select_by: str = _field(
        "T90",
        "the curve's metric that picks the reported policy (model.zip): "
        + "; ".join(f"{k}: {v}" for k, v in SELECTION_RULES.items()),
        choices=SELECTION_METRICS,
    )
    curve_episodes: int = _field(
        20,
        "episodes (own seeds) per learning-curve point, dealt to a mixture's parts as DAgger's",
    )
    baselines: tuple[str, ...] = _field(
        ("discoverage", "vig", "lawnmower", "random"),
        "scripted controllers in the final table, on the same seeds (the teacher joins them)",
    )
    start_jitter: float = _field(
        DEFAULT_START_JITTER,
        "±metres of start jitter per seed, training and evaluation; it replaces the scenario's "
        "own (a .toml file's start_jitter included)",
    )
    overrides: dict[str, Any] = _field(
        {},
        "KEY=VALUE Scenario overrides (repeatable, they accumulate), e.g. --set n_robots=10 "
        "--set width=200; training and evaluation alike, on every part of a mixture (over the "
        "part's own)",
        flags=("--set",),
    )
    out: str | None = _field(
        None,
        "run folder (default: a fresh runs/<scenario>__<exp_name>__<seed>__<unix time>); one "
        "that holds a previous run is refused unless --overwrite",
    )
    exp_name: str = _field("mrcov_ppo", "experiment name, part of the default run folder's name")
    overwrite: bool = _field(False, "write into an --out folder that holds a previous run")
    progress: bool = _field(True, "progress bars")

    @property
    def scenario_name(self) -> str:
        """The preset's name, a .toml file's stem, or (a Scenario) the preset it equals or
        "custom": it names the run folder, the tables' scenario and the default teacher."""
        return scenario_label(self.scenario)

    @property
    def copies(self) -> int:
        """The env copies: ``n_envs``, or by default a mixture's worlds summed (each part then
        gets its own ``worlds``) and :data:`SINGLE_COPIES` for one scenario."""
        if self.n_envs is not None:
            return self.n_envs
        spec = self.mixture()
        return SINGLE_COPIES if spec is None else sum(p["worlds"] for p in spec)

    @property
    def ppo_steps(self) -> int:
        """PPO's ``n_steps`` (steps per slot a rollout): 512 world steps split over the
        ``n_envs`` copies, at least 64 and at most 256 (1 or 2 copies: 256, as before issue 25;
        8 copies: 64, the same 2,560-sample rollouts of 5 robots in a quarter of the network
        calls; 16, the default: 64, rollouts of 5,120)."""
        return min(256, max(64, ROLLOUT_WORLD_STEPS // self.copies))

    def view(self, scenario: Scenario, parts: list[TrainingPart] | None = None) -> LearnerView:
        """What the learned policy reads on ``scenario`` (``agents.observation.view.LearnerView.fit``): the
        default pools as cells, the frontier keys asked for, the critic's key, direction vectors
        where the actions allow them. The training envs, DAgger and the learned policy's
        evaluations are built at it (``LearnerView.env_scenario``). ``parts``: the run's, if
        resolved already (:meth:`reads_paths`)."""
        return LearnerView.fit(scenario, frontier=self.frontier_features,
                               mine_frontier=self.reads_mines(), critic=True,
                               heading_vector=self.heading_vector,
                               frontier_path=self.reads_paths(parts),
                               contact=self.reads_contact(parts),
                               pools={**DEFAULT_POOLS, "local": self.crop_cell})  # fmt: skip

    def parts_at_view(self, parts: list[TrainingPart]
                      ) -> tuple[LearnerView, list[tuple[TrainingPart, Scenario]]]:  # fmt: skip
        """The run's view (:meth:`view` of its first part) and each part beside its scenario at
        that view: the same worlds, observed at the resolution the learner reads, with its keys
        (no pooling after them). The PPO envs, the curve and ``benchmarks/ppo_vs_start.py`` use
        them."""
        view = self.view(parts[0].scenario, parts)
        return view, [(p, view.env_scenario(p.scenario)) for p in parts]

    def memory_estimate(self, scenario: Scenario, worlds: int | None = None,
                        episodes: int | None = None, teacher: bool | None = None,
                        parts: list[TrainingPart] | None = None) -> int:  # fmt: skip
        """Bytes the run's two big buffers take on ``scenario``, about: PPO's rollout buffer
        (``n_steps`` x ``worlds`` (default ``n_envs``) x robots observations at the learner's
        view, float32, with the critic's key) and, with a teacher, DAgger's labels (``episodes``
        a round, default ``dagger_episodes``: every round's steps x robots observations, twice
        while they are concatenated). The worlds are ``check_memory``'s; ``parts`` as
        :meth:`view`'s."""
        worlds = self.copies if worlds is None else worlds
        episodes = self.dagger_episodes if episodes is None else episodes
        teacher = bool(self.teacher_spec()) if teacher is None else teacher
        if scenario.obs_mode != "dict":
            return 0
        view = self.view(scenario, parts)
        try:
            space = view.actor_space(scenario).spaces.values()
        except ValueError:  # sizes the view does not fit: validate's own check says so
            return 0
        elements = sum(math.prod(b.shape) for b in space)
        label_bytes = sum(math.prod(b.shape) * b.dtype.itemsize for b in space)
        critic = view.observation_space(scenario)["critic"].shape[0]
        slots = worlds * scenario.n_robots
        rollout = self.ppo_steps * slots * 4 * (elements + critic)
        labels = 0
        if teacher:
            steps = min(self.dagger_max_steps, scenario.max_steps)
            episodes = (self.dagger_rounds + 1) * episodes
            labels = 2 * episodes * steps * scenario.n_robots * label_bytes
        return rollout + labels

    def _check_memory(self, parts: list[TrainingPart]) -> None:
        need = 0
        for part, n in zip(parts, self.dagger_counts(parts), strict=True):
            try:
                check_memory(part.scenario, n_envs=part.worlds)  # the part's worlds
            except ValueError as exc:
                if len(parts) == 1:
                    raise
                raise ValueError(f"{self.scenario_name} part {part.label} ({part.worlds} of "
                                 f"n_envs = {self.copies} worlds): {exc}") from None  # fmt: skip
            need += self.memory_estimate(part.scenario, part.worlds, n, bool(part.teacher), parts)
        worlds = sum(world_memory(p.scenario, p.worlds) for p in parts)
        if len(parts) > 1 and worlds > MAX_BATCH_BYTES:  # one batch's bound, over them all
            raise ValueError(
                f"n_envs = {self.copies} is invalid for {self.scenario_name}: its parts' worlds "
                f"need about {worlds / 2**30:.1f} GiB, more than MAX_BATCH_BYTES = "
                f"{MAX_BATCH_BYTES / 2**30:.1f} GiB: lower --n-envs"
            )
        if self.processes > 1:  # each worker: its interpreter, torch, one env and policy
            need += self.processes * (WORKER_BYTES + max(world_memory(p.scenario, 1)
                                                         for p in parts))  # fmt: skip
        have = physical_memory()
        slots = sum(p.worlds * p.scenario.n_robots for p in parts)
        if have is not None and need > have:
            raise ValueError(
                f"the run would need about {need / 2**30:.1f} GiB for PPO's rollout buffer "
                f"(n_envs = {self.copies} worlds, {slots} robots), DAgger's labels "
                f"(dagger_rounds + 1 = {self.dagger_rounds + 1} rounds x {self.dagger_episodes} "
                f"episodes) and processes = {self.processes} workers, more than this machine's "
                f"{have / 2**30:.1f} GiB: lower --n-envs, --dagger-episodes, --dagger-rounds, "
                "--dagger-max-steps or --processes"
            )

    def _check_seeds(self) -> None:
        seed = self.seed
        if not (_is_int(seed) and 0 <= seed <= MAX_SEED):
            raise ValueError(
                f"seed = {shorten(seed)} is invalid: expected an integer in [0, 2**32 - 1]"
            )
        top = seed + max(self.copies - 1, self.dagger_rounds)
        if top > MAX_SEED:
            raise ValueError(
                f"seed = {seed} is invalid: the run also seeds with seed + k up to {top} (env "
                f"copies k < n_envs, DAgger's refits k <= dagger_rounds), above 2**32 - 1 "
                f"(numpy's seed range): expected seed <= {MAX_SEED - (top - seed)}"
            )
        last = seed + self.copies - 1  # the env copies reset with seed .. seed + n_envs - 1
        held = HELD_OUT_SEEDS
        if seed < held.stop and last >= held.start:
            raise ValueError(
                f"seed = {seed} is invalid: the env copies reset with seeds {seed}..{last}, which "
                f"meet the held-out evaluation seeds [2**31, 2**31 + {len(held)}) "
                "(mrcov_env.presets.HELD_OUT_SEEDS: maps no training run may see): expected "
                f"seed <= {held.start - self.copies} or seed >= {held.stop}"
            )
        episodes = (self.dagger_rounds + 1) * self.dagger_episodes
        if episodes > EVAL_SEED_BASE - DAGGER_SEED_BASE:
            raise ValueError(
                f"(dagger_rounds + 1) x dagger_episodes = {episodes} is too many: DAgger's "
                f"episodes run seeds from {DAGGER_SEED_BASE} on, which must stay below the final "
                f"table's {EVAL_SEED_BASE} (at most {EVAL_SEED_BASE - DAGGER_SEED_BASE} episodes)"
            )

    def _overrides(self) -> dict[str, Any]:
        return {"start_jitter": self.start_jitter, **self.overrides}

    def label(self) -> str:
        """The tables' scenario column: the scenario's name with the overrides applied."""
        return part_label(self.scenario_name, self._overrides())

    def mixture(self) -> list[dict[str, Any]] | None:
        """The mixture's checked parts (``agents.learning.worlds.read_mixture``), or None for one
        scenario. A mixture file is read once per ``scenario`` value: every later question
        (the parts, the teachers, the view's mine key) sees the same parts."""
        key = None if isinstance(self.scenario, Scenario) else self.scenario
        cached = self.__dict__.get("_mixture")
        if cached is None or cached[0] is not key:
            self.__dict__["_mixture"] = cached = (key, None if key is None else read_mixture(key))
        return cached[1]

    def is_mixture(self) -> bool:
        """Whether the run trains on a mixture (``agents.learning.worlds``)."""
        return self.mixture() is not None

    def dagger_counts(self, parts: list[TrainingPart]) -> list[int]:
        """DAgger's episodes a round per part: ``dagger_episodes`` dealt to the parts with a
        teacher in proportion to their worlds (``allot``), 0 to the others."""
        taught = [p.worlds for p in parts if p.teacher]
        counts = iter(allot(self.dagger_episodes, taught, "dagger_episodes") if taught else [])
        return [next(counts) if p.teacher else 0 for p in parts]

    def curve_counts(self, parts: list[TrainingPart]) -> list[int]:
        """The learning curve's episodes per part: ``curve_episodes`` dealt as the worlds."""
        return allot(self.curve_episodes, [p.worlds for p in parts], "curve_episodes")

    def parts(self) -> list[TrainingPart]:
        """The scenarios the run trains on, resolved (:meth:`resolve` for one, with all
        ``n_envs`` copies; a mixture's parts with the copies dealt by ``allot``), each with its
        label and teacher."""
        if not self.is_mixture():
            return [TrainingPart(self.label(), self.resolve(), self.copies, self.teacher_spec())]
        spec = self.mixture()
        worlds = allot(self.copies, [p["worlds"] for p in spec], "n_envs")
        out = []
        for i, (p, k) in enumerate(zip(spec, worlds, strict=True)):
            settings = {"start_jitter": self.start_jitter, **p.get("set", {}), **self.overrides}
            try:
                scenario = resolve_scenario(p["scenario"], settings)
            except (ValueError, TypeError) as exc:
                raise type(exc)(f"{self.scenario_name} part {i} ({p['scenario']}): {exc}") from None
            teacher = self.teacher_spec(p["scenario"], p.get("teacher"), p.get("teacher_param"))
            out.append(TrainingPart(part_label(p["scenario"], settings), scenario, k, teacher))
        return out

    def resolve(self) -> Scenario:
        """The run's Scenario: the preset, the .toml file or the given Scenario, with start_jitter
        and the overrides applied (``mrcov_env.presets.resolve_scenario``: ``ValueError`` /
        ``TypeError`` naming the field or the file). ``start_jitter`` is passed as an explicit
        override, so it wins over a .toml file's own."""
        return resolve_scenario(self.scenario, self._overrides())

    def teacher_spec(self, preset: str | None = None, own: str | None = None,
                     own_param: dict | None = None) -> tuple[str, dict[str, Any]] | None:  # fmt: skip
        """(name, parameters) of the teacher, or None for no imitation: ``--teacher`` if given,
        else a mixture part's ``own`` teacher, else ``preset``'s (default: the scenario's)
        default teacher; ``--teacher-param`` over its parameters."""
        if self.teacher in ("none", ""):
            return None
        if self.teacher is not None:
            return self.teacher, dict(self.teacher_param)
        if own is not None:
            return own, {**(own_param or {}), **self.teacher_param}
        name, default = default_teacher(self.scenario_name if preset is None else preset)
        return name, {**default, **self.teacher_param}

    def teachers(self) -> list[tuple[str, dict[str, Any]] | None]:
        """Every part's teacher (:meth:`teacher_spec`), without resolving the scenarios."""
        if not self.is_mixture():
            return [self.teacher_spec()]
        return [self.teacher_spec(p["scenario"], p.get("teacher"), p.get("teacher_param"))
                for p in self.mixture()]  # fmt: skip

    def reads_mines(self) -> bool:
        """Whether the policy gets the ``mine_frontier`` key: ``mine_features``, or by default
        whether a teacher weighs found mines."""
        if self.mine_features is not None:
            return bool(self.mine_features)
        return any(bool(spec) and float(spec[1].get("mine_gain", 0.0)) > 0.0
                   for spec in self.teachers())  # fmt: skip

    def reads_paths(self, parts: list[TrainingPart] | None = None) -> bool:
        """Whether the policy gets the ``frontier_path`` key: ``path_features``, or by default
        whether a training world (of ``parts``, default :meth:`parts`) has walls or obstacles."""
        if self.path_features is not None:
            return bool(self.path_features)
        return any(p.scenario.has_blocked_cells for p in (self.parts() if parts is None else parts))

    def reads_contact(self, parts: list[TrainingPart] | None = None) -> bool:
        """Whether the policy gets the ``contact`` key: ``contact_features``, or by default
        where it gets the ``frontier_path`` key (:meth:`reads_paths`)."""
        if self.contact_features is not None:
            return bool(self.contact_features)
        return self.reads_paths(parts)

    def fresh_run_folder(self) -> Path:
        """``runs/<scenario>__<exp_name>__<seed>__<unix time>``, as cleanrl names its runs."""
        parts = (self.scenario_name, self.exp_name, str(self.seed), str(int(time.time())))
        return Path("runs") / "__".join(parts)

    def validate(self) -> list[TrainingPart]:
        """Check every option (each number against its range in :data:`LIMITS`, the seeds
        against :data:`MAX_SEED`, the memory the run needs against the machine's, a mixture's
        parts against each other); returns the resolved parts (:meth:`parts`). Raises a
        one-line ``ValueError`` / ``TypeError`` naming the option."""
        for name in ("overrides", "teacher_param"):
            value = getattr(self, name)
            if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
                raise TypeError(
                    f"{name} must be a dict of names to values, got {type(value).__name__} "
                    f"{shorten(value)}"
                )
        if (not isinstance(self.exp_name, str) or not self.exp_name or "/" in self.exp_name
                or "\x00" in self.exp_name or len(self.exp_name) > MAX_EXP_NAME):  # fmt: skip
            raise ValueError(
                f"exp_name = {shorten(self.exp_name)} is invalid: expected a non-empty name of at "
                f"most {MAX_EXP_NAME} characters without '/'"
            )
        for name in ("anneal_lr", "env_threads", "heading_vector", "frontier_features",
                     "overwrite", "progress"):  # fmt: skip
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name} must be True or False, got {shorten(getattr(self, name))}")
        if self.n_envs is not None and not _is_int(self.n_envs):  # before copies reads it
            raise ValueError(f"n_envs = {shorten(self.n_envs)} is invalid: expected an integer "
                             f"in [1, {MAX_N_ENVS:_}] or None (the default)")  # fmt: skip
        for name, (lo, hi) in LIMITS.items():
            value = self.copies if name == "n_envs" else getattr(self, name)
            if isinstance(lo, int):
                if not (_is_int(value) and lo <= value <= hi):
                    raise ValueError(
                        f"{name} = {shorten(value)} is invalid: expected an integer in "
                        f"[{lo:_}, {hi:_}]"
                    )
            elif not (_is_real(value) and lo < value <= hi):  # NaN fails the comparison
                raise ValueError(
                    f"{name} = {shorten(value)} is invalid: expected a number in ({lo:g}, {hi:g}]"
                )
        if self.env_threads and self.n_workers:
            raise ValueError(f"env_threads = True is invalid with n_workers = {self.n_workers}: "
                             "expected in-process worlds (n_workers = 0)")  # fmt: skip
        coef = self.imitation_coef
        if not (_is_real(coef) and 0 <= coef <= MAX_IMITATION_COEF):
            raise ValueError(
                f"imitation_coef = {shorten(coef)} is invalid: expected a number in "
                f"[0, {MAX_IMITATION_COEF:g}]"
            )
        self._check_seeds()
        if not isinstance(self.baselines, (tuple, list)) or not all(
            isinstance(b, str) for b in self.baselines
        ):
            raise TypeError(f"baselines must be a tuple of names, got {shorten(self.baselines)}")
        if self.out is not None and (not isinstance(self.out, (str, os.PathLike))
                                     or os.fspath(self.out) in ("", b"")
                                     or "\x00" in str(os.fspath(self.out))):  # fmt: skip
            raise ValueError(f"out = {shorten(self.out)} is invalid: expected a folder path")
        if self.select_by not in SELECTION_METRICS:
            raise ValueError(
                f"select_by = {shorten(self.select_by)} is invalid: expected one of "
                f"{', '.join(SELECTION_METRICS)}"
            )
        for name in ("mine_features", "path_features", "contact_features"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, bool):
                raise TypeError(f"{name} must be True, False or None, got "
                                f"{type(value).__name__} {shorten(value)}")  # fmt: skip
        import baselines

        parts = self.parts()
        if len(parts) > 1:
            self._check_mixture(parts)
        self._check_memory(parts)
        controllers = [("--teacher", *p.teacher) for p in parts if p.teacher]
        controllers += [("--baselines", name, {}) for name in self.baselines]
        for flag, name, params in controllers:
            try:  # its errors name the controller or parameter and suggest the nearest name
                baselines.make_policy(name, **params)
            except (ValueError, TypeError) as exc:
                raise type(exc)(f"{flag}: {exc}") from None
        if self.out is not None and not self.overwrite:
            previous = [f for f in RUN_FILES if (new_folder_path(self.out) / f).exists()]
            if previous:
                raise ValueError(
                    f"out = {self.out!r} holds a previous run ({', '.join(previous)}): pass "
                    "--overwrite (overwrite=True) to replace it, or choose another folder"
                )
        return parts

    def _check_mixture(self, parts: list[TrainingPart]) -> None:
        """A mixture's parts must give one policy the same observation and action: equal
        learner's spaces, and (direction vectors) the same turn rate; in one process."""
        if self.n_workers:
            raise ValueError(f"n_workers = {self.n_workers} is invalid with a mixture: its "
                             "parts step in this process; expected 0")  # fmt: skip
        self.curve_counts(parts)  # one episode each at least
        first = parts[0]
        view = self.view(first.scenario, parts)
        for part in parts[1:]:
            for what, a, b in (
                ("observation space", view.actor_space(first.scenario),
                 view.actor_space(part.scenario)),
                ("actions (action_mode, kinematics, speed_control, max_turn_rate)",
                 _actions(first.scenario), _actions(part.scenario)),
            ):  # fmt: skip
                if a != b:
                    raise ValueError(
                        f"{self.scenario_name} part {part.label}: its learner's {what} "
                        f"{shorten(b)} differs from part {first.label}'s {shorten(a)}: expected "
                        "equal (the same obs sizes and cells, action mode and turn rate)"
                    )


def _actions(s: Scenario) -> tuple:
    return (s.action_mode, s.kinematics, s.speed_control, s.max_turn_rate)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_real(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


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


CURVE_METRICS = (("coverage_200", "coverage_at_200"), ("T90", "t90"), ("mines_100", "mines_at_100"))


def curve_point(checkpoint: str | Path, config: TrainConfig,
                seen: list[tuple[TrainingPart, Scenario]], timesteps: int,
                workers: Workers | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:  # fmt: skip
    """The policy saved at ``checkpoint`` on the curve's own seeds (``curve_episodes`` dealt to
    the parts, each part's scenario at the view), one job a part on ``workers`` (None: in this
    process): mean and standard error of each metric over them all, and in ``parts`` each
    part's own (what a mixture's mean hides: one part can fall while another rises); and each
    metric's per-episode values (NaN: none), in seed order."""
    counts = config.curve_counts([part for part, _ in seen])
    jobs, first = [], CURVE_SEED_BASE
    for (part, scenario), n in zip(seen, counts, strict=True):
        jobs.append(EvaluationJob(str(checkpoint), scenario, tuple(range(first, first + n)),
                                  LEARNED, part.label, torch_threads=config.torch_threads))
        first += n
    res, parts = [], {}
    for job, part_res in zip(jobs, (workers or Workers(1)).map(run_job, jobs), strict=True):
        parts[job.scenario_name] = {"episodes": len(job.seeds),
                                    **_mean_and_se(_episode_values(part_res))}  # fmt: skip
        res += part_res
    values = _episode_values(res)
    point: dict[str, Any] = {"timesteps": timesteps, **_mean_and_se(values)}
    if len(parts) > 1:
        point["parts"] = parts
    return point, values


def _episode_values(res: list) -> dict[str, np.ndarray]:
    """Each curve metric per episode; as in the paired table, a level never reached counts as
    the episode's length (NaN where the metric has no value, mines_100 without mines)."""
    return {key: np.array([np.nan if v is None else v for v in
                           (paired_value(r, attr) for r in res)], float)
            for key, attr in CURVE_METRICS}  # fmt: skip


def paired_with_start(values: dict[str, np.ndarray], start: dict[str, np.ndarray]
                      ) -> dict[str, float | None]:  # fmt: skip
    """A curve point's coverage_200 and T90 minus the start's, episode by episode (the same
    seeds), mean and standard error: what PPO added to the post-DAgger policy."""
    return _mean_and_se({key: values[key] - start[key] for key in ("coverage_200", "T90")})


def _mean_and_se(values: dict[str, np.ndarray]) -> dict[str, float | None]:
    """Mean and standard error of each metric over its episodes with a value."""
    out: dict[str, float | None] = {}
    for key, vals in values.items():
        vals = vals[~np.isnan(vals)]
        out[key] = float(vals.mean()) if len(vals) else None
        out[f"{key}_se"] = (
            float(vals.std(ddof=1) / math.sqrt(len(vals))) if len(vals) > 1 else None
        )
    return out


def selection_key(point: dict[str, Any], metric: str = "T90") -> tuple[float, float]:
    """How curve points are ranked (lower is better) by ``metric`` (:data:`SELECTION_METRICS`):
    by default the mean T90 on the curve's seeds (a level never reached counts as the episode's
    length), then the mean coverage after 200 steps; ``"coverage_200"`` or ``"mines_100"``: the
    highest mean of that metric, then the lowest T90. T90 is the default because coverage after
    200 steps sits at its ceiling on thesis-multi5 (99.4-99.9 %, one standard error 0.1-0.2
    points), where it cannot tell policies apart that T90 separates by several steps
    (BENCHMARKS.md §5.5); mines_100 is for a mission that is about mines (clustered-5)."""
    if metric not in SELECTION_METRICS:
        raise ValueError(f"metric = {metric!r} is invalid: expected one of {SELECTION_METRICS}")
    t90 = math.inf if point["T90"] is None else point["T90"]
    if metric == "T90":
        return (t90, -(point["coverage_200"] or 0.0))
    return (-(point[metric] or 0.0), t90)


class _Curve(BaseCallback):
    """The learning curve: the current policy through the harness after the first update past
    every ``eval_every`` steps (the final policy is evaluated after ``learn``); also advances the
    PPO progress bar (capped at its total)."""

    def __init__(self, config: TrainConfig, seen: list[tuple[TrainingPart, Scenario]], bar: Any,
                 best_path: Path, workers: Workers, snapshot: Path):  # fmt: skip
        super().__init__()
        self.config = config
        self.seen = seen
        self.workers, self.snapshot = workers, snapshot  # the policy is saved there for them
        self.bar = bar
        self.best_path = best_path
        self.best: dict[str, Any] | None = None  # the curve point of the policy saved there
        self.points: list[dict[str, Any]] = []
        self._start: dict[str, np.ndarray] = {}  # the first point's per-episode values
        self.seconds = 0.0  # spent evaluating, excluded from the training throughput
        self._next = config.eval_every

    def evaluate_now(self, timesteps: int) -> None:
        t = time.perf_counter()
        save_checkpoint(self.model, self.snapshot)
        self.add(*curve_point(self.snapshot, self.config, self.seen, timesteps, self.workers))
        point = self.points[-1]
        self.seconds += time.perf_counter() - t
        if self.logger is not None:
            for key, value in point.items():
                if key not in ("timesteps", "parts", "vs_start") and value is not None:
                    self.logger.record(f"eval/{key}", value)
        if self.bar is not None:
            cov = point["coverage_200"]
            self.bar.set_postfix_str(f"curve: coverage@200 {100 * (cov or 0):.1f} %")

    def add(self, point: dict[str, Any], values: dict[str, np.ndarray]) -> None:
        """Record a point (after the first, with ``vs_start``: its paired differences from the
        first, the post-DAgger policy, on the same episodes); save the policy if it is the best
        so far (:func:`selection_key`; the first of equals)."""
        if not self.points:
            self._start = values
        else:
            point["vs_start"] = paired_with_start(values, self._start)
        self.points.append(point)
        metric = self.config.select_by
        if self.best is None or selection_key(point, metric) < selection_key(self.best, metric):
            self.best = point
            save_checkpoint(self.model, self.best_path)

    def _on_rollout_start(self) -> None:  # after an update: the points are policies PPO made
        if self.num_timesteps >= self._next:
            self.evaluate_now(self.num_timesteps)
            self._next += self.config.eval_every

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(min(self.training_env.num_envs, self.bar.total - self.bar.n))
        return True


class _CriticWarmup(BaseCallback):
    """After imitation only the critic learns for the first ``steps`` timesteps: the imitated
    actor is frozen until the value estimates, and with them the advantages, make sense."""

    def __init__(self, steps: int):
        super().__init__()
        self.steps = steps

    def _actor_parameters(self):
        return actor_parameters(self.model.policy, with_std=True)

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
    """PPO after imitation explores close to the imitated policy, more slowly and without an
    entropy bonus: with PPO's from-scratch noise (std 0.6) and step size the first updates wash
    the imitated policy out (measured in mrcov 0.1: coverage after 200 steps 82 % -> 27 % in 40k
    steps). An update also stops early once its KL divergence from the rollout's policy passes
    ``FINETUNE_TARGET_KL``: the deterministic policy's coverage swung by 5 points from one update
    to the next without it."""
    model.target_kl = FINETUNE_TARGET_KL
    if isinstance(getattr(model.policy, "log_std", None), th.nn.Parameter):  # Gaussian actions
        with th.no_grad():
            model.policy.log_std.fill_(math.log(config.finetune_std))
    model.learning_rate = config.finetune_lr
    model.ent_coef = 0.0


def _learning_rate_schedule(model: Any, config: TrainConfig) -> None:
    """Constant, or with ``anneal_lr`` falling linearly to 0 over ``learn``'s timesteps (SB3 calls
    the schedule with the fraction of them remaining)."""
    from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule

    lr = float(model.learning_rate)
    model.lr_schedule = LinearSchedule(lr, 0.0, 1.0) if config.anneal_lr else ConstantSchedule(lr)


def _scripted_rows(config: TrainConfig, part: TrainingPart) -> list[tuple[str, ControllerSpec]]:
    """The final table's scripted rows of ``part``: (row name, controller); the teacher first, as
    what imitation started from (learned - teacher on the same seeds)."""
    teacher = [(f"{_label(part.teacher)} (teacher)", part.teacher)] if part.teacher else []
    return teacher + [(name, (name, {})) for name in config.baselines]


def _label(spec: tuple[str, dict[str, Any]]) -> str:
    """A controller as ``evaluate.py --policies`` spells it (the bar, the report, the table)."""
    name, params = spec
    return name + (":" if params else "") + ",".join(f"{k}={v}" for k, v in params.items())


def _training_env(config: TrainConfig, view: LearnerView, parts: list[TrainingPart],
                  seen: list[Scenario]) -> Any:  # fmt: skip
    """The PPO VecEnv at the view: one scenario's copies, or a mixture's parts end to end
    (seeds ``seed, seed + 1, ...`` over all the worlds, the critic's key for the largest team),
    on numba's threads with ``env_threads``."""
    kwargs = dict(critic=view.critic, max_episode_steps=config.train_max_steps,
                  parallel=config.env_threads)  # fmt: skip
    if len(parts) == 1:
        venv = make_vec_env(seen[0], config.copies, config.seed, n_workers=config.n_workers,
                            **kwargs)  # fmt: skip
    else:
        venv = make_mixture_vec_env([(s, p.worlds, None) for p, s in zip(parts, seen, strict=True)],
                                    config.seed, **kwargs)  # fmt: skip
    return view.wrap(venv, parts[0].scenario)


def train(config: TrainConfig, parts: list[TrainingPart] | None = None) -> dict[str, Any]:
    """Run the whole job; returns the paths written and the figures measured.

    ``parts``: ``config.validate()``'s value, when the caller has validated already (the CLI
    does, to exit with status 2 before anything runs); otherwise ``train`` validates here.
    DAgger's rollouts, the learning curve and the final table run on ``config.processes``
    worker processes (``mrcov_env.evaluation.processes``), started once for the run.
    """
    if parts is None:
        parts = config.validate()
    with Workers(config.processes) as workers, tempfile.TemporaryDirectory() as scratch:
        return _train(config, parts, workers, Path(scratch) / "policy.zip")


def _train(config: TrainConfig, parts: list[TrainingPart], workers: Workers,
           snapshot: Path) -> dict[str, Any]:  # fmt: skip
    """:func:`train`'s work; ``snapshot``: where the policy is saved for the workers."""
    from tqdm.auto import tqdm

    th.set_num_threads(config.torch_threads)
    out = new_folder_path(config.out) if config.out is not None else config.fresh_run_folder()
    out.mkdir(parents=True, exist_ok=config.out is not None)  # a fresh folder must be new
    say = print if config.progress else (lambda *a, **k: None)
    view, on_view = config.parts_at_view(parts)
    seen = [at_view for _, at_view in on_view]
    venv = _training_env(config, view, parts, seen)
    venv = _TimedVecEnv(VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=0.99))
    model = make_ppo(venv, config.seed, view=view, n_steps=config.ppo_steps,
                     tensorboard_log=str(out / "tb"))  # fmt: skip
    report: dict[str, Any] = {"config": {**dataclasses.asdict(config), "n_envs": config.copies},
                              "mine_features": view.mine_frontier,
                              "view": view.to_json()}  # fmt: skip
    files = [f for f in RUN_FILES if f != "dagger_model.zip"]  # added once DAgger has run
    # The final table's scripted rows need nothing trained: they run in the workers' spare time
    # (while this process refits and runs PPO), one episode per job.
    seeds = tuple(EVAL_SEED_BASE + i for i in range(config.eval_episodes))
    scripted_rows = [(i, name, policy) for i, part in enumerate(parts)
                     for name, policy in _scripted_rows(config, part)]  # fmt: skip
    scripted = workers.spare(run_job, [
        EvaluationJob(policy, parts[i].scenario, (seed,), name, parts[i].label)
        for i, name, policy in scripted_rows for seed in seeds])  # fmt: skip

    taught = [(p, s, n) for p, s, n in zip(parts, seen, config.dagger_counts(parts), strict=True)
              if p.teacher]  # fmt: skip
    if taught:
        labels = list(dict.fromkeys(_label(p.teacher) for p, _, _ in taught))
        desc = f"DAgger from {labels[0]}" if len(labels) == 1 else f"DAgger ({len(labels)} teachers)"
        bar = tqdm(total=config.dagger_rounds + 1, desc=desc, unit="round",
                   disable=not config.progress)  # fmt: skip

        def progress(r) -> None:
            cov = "–" if r.coverage_200 is None else f"{100 * r.coverage_200:.1f} %"
            bar.set_postfix_str(f"beta {r.beta:.2f}, {r.total_labels} labels, rollout "
                                f"coverage@200 {cov}, loss {r.loss:.3f}")  # fmt: skip
            bar.update(1)

        turn_rate = parts[0].scenario.max_turn_rate if view.heading_vector else None
        tasks = [(p.teacher, s, None, n) for p, s, n in taught]
        data, rounds = dagger(model, tasks, rounds=config.dagger_rounds,
                              epochs=config.dagger_epochs,
                              seed_base=DAGGER_SEED_BASE, max_steps=config.dagger_max_steps,
                              turn_rate=turn_rate, seed=config.seed,
                              progress=progress, workers=workers)  # fmt: skip
        bar.close()
        save_checkpoint(model, out / "dagger_model.zip")  # what PPO starts from
        files.insert(2, "dagger_model.zip")
        report["dagger"] = {"teacher": labels[0] if len(labels) == 1 else labels,
                            "rounds": [dataclasses.asdict(r) for r in rounds]}  # fmt: skip
        if config.imitation_coef > 0:
            anneal = int(config.imitation_anneal * config.total_timesteps)
            model.set_imitation(data.observations, data.actions.reshape(len(data), -1),
                                config.imitation_coef, anneal)  # fmt: skip
        _fine_tuning(model, config)
    _learning_rate_schedule(model, config)

    say("learning curve: the imitated policy before PPO")
    save_checkpoint(model, snapshot)
    start, start_values = curve_point(snapshot, config, on_view, 0, workers)
    bar = tqdm(total=config.total_timesteps, unit="step", desc="PPO", disable=not config.progress)
    curve = _Curve(config, on_view, bar, out / "model.zip", workers, snapshot)
    curve.model = model  # SB3 sets it again in learn(); add() saves through it
    curve.add(start, start_values)
    callbacks = [TeamMetricsCallback(), curve]
    if taught and config.critic_warmup:
        callbacks.append(_CriticWarmup(config.critic_warmup))
    t_learn = time.perf_counter()
    model.learn(config.total_timesteps, callback=callbacks, tb_log_name="ppo")
    learn_seconds = time.perf_counter() - t_learn - curve.seconds
    bar.close()
    if curve.points[-1]["timesteps"] != model.num_timesteps:
        curve.evaluate_now(model.num_timesteps)
    save_checkpoint(model, out / "last_model.zip")
    venv.close()

    # Throughput: slots are robots; an env step moves every robot of one copy.
    n_robots = venv.num_envs / config.copies  # a mixture's: the mean team
    report["throughput"] = {
        "samples_per_s": model.num_timesteps / learn_seconds,
        "env_steps_per_s": model.num_timesteps / n_robots / learn_seconds,
        "env_share": venv.seconds / learn_seconds,
        "learn_seconds": learn_seconds,
        "curve_eval_seconds": curve.seconds,
    }
    report["curve"] = curve.points

    chosen = curve.best["timesteps"]
    learned = [(LEARNED, str(out / "model.zip"))]
    if chosen != model.num_timesteps:  # last_model.zip: the weights PPO ended with
        learned.append((f"{LEARNED} (PPO last, step {model.num_timesteps})",
                        str(out / "last_model.zip")))  # fmt: skip
    report["selected"] = curve.best
    # a learned policy observes the part's worlds at its view, a scripted one reads them
    chunks = [seeds[i : i + LEARNED_CHUNK] for i in range(0, len(seeds), LEARNED_CHUNK)]
    learned_jobs, keys = [], []  # keys: each job's (part index, row name)
    for i, part in enumerate(parts):
        for name, path in learned:
            for chunk in chunks:
                learned_jobs.append(EvaluationJob(path, part.scenario, chunk, name, part.label,
                                                  torch_threads=config.torch_threads))  # fmt: skip
                keys.append((i, name))
    keys += [(i, name) for i, name, _ in scripted_rows for _ in seeds]
    bar = tqdm(total=sum(len(job.seeds) for job in learned_jobs) + len(scripted.jobs),
               desc=f"final table ({len(seeds)} seeds)", unit="episode",
               disable=not config.progress)  # fmt: skip
    by_row: dict[tuple[int, str], list] = {}  # episodes in seed order
    done = scripted.results(lambda job, _: bar.update(len(job.seeds)), first=learned_jobs)
    for key, episodes in zip(keys, done, strict=True):
        by_row.setdefault(key, []).extend(episodes)
    bar.close()
    # the table's order: part by part, its learned rows first, then the teacher and baselines
    results = [r for key in sorted(by_row, key=lambda key: key[0]) for r in by_row[key]]
    rows = summarise(results)
    paired = paired_differences(results, LEARNED)
    table = to_markdown(rows)
    paired_table = paired_markdown(paired)
    (out / "results.md").write_text(
        f"# {config.scenario_name}: learned vs scripted ({config.eval_episodes} seeds)\n\n"
        f"`{LEARNED}`: the learning curve's best policy by {SELECTION_RULES[config.select_by]} "
        f"on the curve's own seeds, at PPO step {chosen} (0: right after DAgger).\n\n"
        f"{_vs_start_line(curve.points[-1], config.curve_episodes)}{table}\n"
        f"## Paired differences (mean ± standard error over the same seeds)\n\n{paired_table}"
    )
    to_csv(rows, out / "results.csv")
    to_csv(paired, out / "paired.csv")
    # the controllers' levels: their mean over the parts (those in every part of a mixture)
    by_policy: dict[str, list[float]] = {}
    for r in rows:
        if r["policy"] != LEARNED and r["coverage_200_mean"] is not None:
            by_policy.setdefault(r["policy"], []).append(r["coverage_200_mean"])
    levels = {k: float(np.mean(v)) for k, v in by_policy.items() if len(v) == len(parts)}
    if not _write_curve(curve.points, levels, out):
        files.remove("learning_curve.png")
    report["paired"] = paired
    (out / "report.json").write_text(json.dumps(report, indent=2, default=str))
    return {"table": table, "paired_table": paired_table, "model": out / "model.zip", "out": out,
            "selected_step": chosen,
            "files": [str(out / f) for f in files], **report}  # fmt: skip


def _vs_start_line(last: dict[str, Any], episodes: int) -> str:
    """What PPO added: its last policy minus its start on the curve's episodes, paired."""
    vs = last.get("vs_start") or {}
    parts = [f"{name} {scale * vs[key]:+.1f} ± {scale * vs[key + '_se']:.1f} {unit}"
             for key, name, scale, unit in (("coverage_200", "coverage@200", 100, "points"),
                                            ("T90", "T90", 1, "steps"))
             if vs.get(key) is not None and vs.get(key + "_se") is not None]  # fmt: skip
    if not parts:  # one curve episode, or episodes shorter than the metrics
        return ""
    return (f"PPO's last policy (step {last['timesteps']}) minus its start, the post-DAgger "
            f"policy, paired over the curve's {episodes} episodes: {', '.join(parts)}.\n\n")


def _write_curve(points: list[dict], levels: dict[str, float], out: Path) -> bool:
    """learning_curve.csv and .png: coverage after 200 steps (mean ± standard error over the
    curve's episodes) vs timesteps, with each scripted controller's level drawn in. Returns
    whether the figure was drawn (matplotlib is the optional plot extra)."""
    keys = [key for key in points[0] if key != "parts"]  # each part's: report.json's curve
    lines = [",".join(keys)] + [",".join("" if p[k] is None else f"{p[k]:.6g}" for k in keys)
                                for p in points]  # fmt: skip
    vs = [p.get("vs_start", {}) for p in points]  # PPO's points against the post-DAgger one
    for key in ("coverage_200", "T90"):
        for col in (key, f"{key}_se"):
            lines[0] += f",vs_start_{col}"
            for i, v in enumerate(vs, 1):
                lines[i] += "," + ("" if v.get(col) is None else f"{v[col]:.6g}")
    (out / "learning_curve.csv").write_text("\n".join(lines) + "\n")
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return False
    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot()
    xs = np.array([p["timesteps"] for p in points], float)
    ys = np.array([100 * (p["coverage_200"] or 0.0) for p in points])
    se = np.array([100 * (p["coverage_200_se"] or 0.0) for p in points])
    ax.plot(xs, ys, "o-", label="learned (mean ± s.e., curve seeds)")
    ax.fill_between(xs, ys - se, ys + se, alpha=0.25)
    # zoom on the curve: controllers far below it are named in the legend, not drawn
    bottom = max(0.0, float((ys - se).min()) - 3.0)
    for i, (name, level) in enumerate(levels.items()):
        if level is not None:
            y = 100 * level
            ax.axhline(y, ls="--", color=f"C{i + 1}", label=f"{name} ({y:.1f} %, table seeds)")
            bottom = min(bottom, y - 1.0) if y >= bottom - 5.0 else bottom
    ax.set_xlabel("PPO timesteps (robot samples; 0 = after DAgger)")
    ax.set_ylabel("coverage after 200 steps (%)")
    ax.set_ylim(bottom, 100.5)
    ax.legend(loc="lower right", fontsize="small")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "learning_curve.png", dpi=110)
    return True
