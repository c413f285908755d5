"""mrcov's scenario families as BenchMARL tasks (the ``benchmarl`` extra; docs/integrations.md).

One task per YAML file in ``conf/task/mrcov/`` of this package (``thesis_multi5``,
``clustered_5``, ``obstacles_5``, ``office_5``, ``comm_5`` and the generated floor plans
``rooms_5``, ``caves_5``, ``fields_5``): the preset, the Scenario fields set over it and the turn
bins for discrete-action algorithms. A new file is a new task: the enum is built from the files.

The env is the batched engine as a TorchRL env (``agents.envs.torchrl_env.MrcovTorchRLEnv``): BenchMARL's
``num_envs`` copies are K worlds of one env, world k seeded ``seed + k``, each new episode drawn from
its world's generator. (BenchMARL's stock PettingZoo route builds the copies with ``SerialEnv`` and
seeds none of them: every copy then plays the same world.)

From Python::

    from agents.integrations.benchmarl import make_experiment
    make_experiment("thesis-multi5", "mappo", seed=0, max_n_frames=60_000).run()

or with BenchMARL's own classes, ``Experiment(task=MrcovTask.THESIS_MULTI5.get_from_yaml(), ...)``.
From the command line, BenchMARL's ``benchmarl/run.py`` with these tasks registered::

    python -m agents.integrations.benchmarl algorithm=mappo task=mrcov/thesis_multi5

The env's metrics reach BenchMARL's loggers: ``collection/info/*`` (BenchMARL's own, a mean over
every step), ``collection/mrcov/*`` (:meth:`MrcovClass.log_info`: the episodes that ended in the
batch, at their end) and ``eval/mrcov/*`` (:class:`MrcovMetrics`, which :func:`make_experiment`
and the command line add): team coverage, mines found, distance and collisions summed over the
robots.
"""

from __future__ import annotations

import dataclasses
import sys
import warnings
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import torch
import yaml
from benchmarl.environments import Task, TaskClass, task_config_registry, tasks
from benchmarl.experiment import Callback, Experiment
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import EnvBase

from agents.envs.torchrl_env import MrcovTorchRLEnv

__all__ = [
    "CONF_DIR",
    "ENV_NAME",
    "MrcovClass",
    "MrcovMetrics",
    "MrcovTask",
    "OFF_POLICY_MEMORY",
    "TaskConfig",
    "main",
    "make_experiment",
    "task",
]

ENV_NAME = "mrcov"
#: The Hydra config root BenchMARL's command line searches: ``task/mrcov/<task>.yaml``.
CONF_DIR = Path(__file__).resolve().parent / "conf"
TASK_DIR = CONF_DIR / "task" / ENV_NAME
GROUP = "agents"  # MrcovTorchRLEnv's one group of robots
#: Replay frames for off-policy algorithms (MASAC, QMIX, ...) unless given: BenchMARL's default,
#: 1M, allocates ~160 GB for five robots' 4,067-value observations (and the next ones); 20,000
#: take ~3.3 GB.
OFF_POLICY_MEMORY = 20_000


@dataclasses.dataclass
class TaskConfig:
    """A task's YAML: the preset, Scenario fields over it, turn bins for discrete actions."""

    scenario: str
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    discrete_turns: int = 5


class MrcovClass(TaskClass):
    """BenchMARL's side of an mrcov task: its env, specs and extra logs."""

    def __init__(self, name: str, config: dict[str, Any] | None):
        # checked here rather than by BenchMARL's dataclass lookup, which looks only inside its
        # own package (and warns for every task outside it)
        super().__init__(name, dataclasses.asdict(TaskConfig(**(config or {}))))

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        overrides = dict(self.config["overrides"])
        if not continuous_actions:
            overrides["discrete_turns"] = self.config["discrete_turns"]
        scenario = self.config["scenario"]

        def make() -> EnvBase:
            env = MrcovTorchRLEnv(scenario, num_envs, group=GROUP, device=device, **overrides)
            if seed is not None:
                env.set_seed(seed)  # the first reset starts world k from seed + k
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return True

    def max_steps(self, env: EnvBase) -> int:
        return env.scenario.max_steps

    def has_render(self, env: EnvBase) -> bool:
        return False  # no frames from the batched env; videos would need torchvision too

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["info"], spec[GROUP, "info"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["info"], spec[GROUP, "observation"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        return None  # the centralised critics read every robot's observation

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return ENV_NAME

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        done = batch.get(("next", "done")).squeeze(-1)
        return _episode_metrics(batch.get("next")[done], "collection")


class _MrcovTasks(Task):
    """The tasks' enum base: BenchMARL's ``Task``, reading the YAMLs of this package."""

    @staticmethod
    def associated_class():
        return MrcovClass

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        path = Path(path) if path is not None else TASK_DIR / f"{self.name.lower()}.yaml"
        return self.get_task(yaml.safe_load(path.read_text(encoding="utf-8")))


#: One member per ``conf/task/mrcov/*.yaml``: ``MrcovTask.THESIS_MULTI5`` is ``thesis_multi5.yaml``.
MrcovTask = _MrcovTasks(
    "MrcovTask", sorted(p.stem.upper() for p in TASK_DIR.glob("*.yaml")), module=__name__
)

# BenchMARL's step for a new environment: its enum in ``benchmarl.environments.tasks`` and its
# tasks in the registry that the command line and ``load_task_config_from_hydra`` look names up in
if MrcovTask not in tasks:
    tasks.append(MrcovTask)
task_config_registry.update({f"{ENV_NAME}/{t.name.lower()}": t for t in MrcovTask})


def task(name: str | Task) -> MrcovTask:
    """The task of a preset or task name: ``"thesis-multi5"``, ``"thesis_multi5"`` or
    ``"mrcov/thesis_multi5"``."""
    if isinstance(name, MrcovTask):
        return name
    key = str(name).removeprefix(f"{ENV_NAME}/").replace("-", "_").upper()
    try:
        return MrcovTask[key]
    except KeyError:
        known = ", ".join(t.name.lower() for t in MrcovTask)
        raise KeyError(f"no mrcov task {name!r}: expected one of {known}") from None


def _episode_metrics(final: TensorDictBase, prefix: str) -> dict[str, float]:
    """Means over the episodes whose last step is ``final`` (rows: one per episode)."""
    if final.numel() == 0:
        return {}
    robots = final.get((GROUP, "info"))
    values = {
        "coverage": final.get(("info", "coverage")),
        "mines_found": final.get(("info", "mines_found")),
        "distance": robots.get("distance").sum(-2),
        "collisions": robots.get("collisions").sum(-2),
    }
    return {
        f"{prefix}/{ENV_NAME}/{k}": v.to(torch.float64).mean().item() for k, v in values.items()
    }


class MrcovMetrics(Callback):
    """Logs the evaluation episodes' coverage, mines found, distance and collisions at their end
    (BenchMARL's evaluation logs only rewards and lengths)."""

    def on_evaluation_end(self, rollouts: list[TensorDictBase]) -> None:
        # BenchMARL has cut each rollout at its episode's end before the callbacks run
        final = torch.stack([r[-1] for r in rollouts]).get("next")
        metrics = _episode_metrics(final, "eval")
        self.experiment.logger.log(metrics, step=self.experiment.n_iters_performed)


def make_experiment(
    task_name: str | Task = "thesis-multi5",
    algorithm: str = "mappo",
    *,
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    model: str = "mlp",
    critic_model: str | None = None,
    callbacks: Iterable[Callback] = (),
    **experiment: Any,
) -> Experiment:
    """A BenchMARL ``Experiment`` on an mrcov task, with BenchMARL's default YAML configs.

    ``algorithm``: a name of ``benchmarl.algorithms.algorithm_config_registry`` (``mappo``,
    ``ippo``, ``masac``, ``qmix``, ...); ``model`` / ``critic_model`` (default: ``model``) of
    ``benchmarl.models.model_config_registry``; ``overrides``: Scenario fields over the task's;
    ``experiment``: ``ExperimentConfig`` fields, e.g. ``max_n_frames=60_000``. Two defaults differ
    from BenchMARL's YAML: the loggers are CSV alone (it adds wandb, not a dependency) and
    ``off_policy_memory_size`` is :data:`OFF_POLICY_MEMORY`. :class:`MrcovMetrics` is added to
    ``callbacks``.
    """
    from benchmarl.algorithms import algorithm_config_registry
    from benchmarl.experiment import ExperimentConfig
    from benchmarl.models import model_config_registry

    chosen = globals()["task"](task_name).get_from_yaml()
    if overrides:
        chosen.config["overrides"].update(overrides)
    config = ExperimentConfig.get_from_yaml()
    experiment.setdefault("loggers", ["csv"])
    experiment.setdefault("off_policy_memory_size", OFF_POLICY_MEMORY)
    for key, value in experiment.items():
        if not hasattr(config, key):
            raise TypeError(f"ExperimentConfig has no field {key!r}")
        setattr(config, key, value)
    return Experiment(
        task=chosen,
        algorithm_config=algorithm_config_registry[algorithm].get_from_yaml(),
        model_config=model_config_registry[model].get_from_yaml(),
        critic_model_config=model_config_registry[critic_model or model].get_from_yaml(),
        seed=seed,
        config=config,
        callbacks=[*callbacks, MrcovMetrics()],
    )


def main(argv: list[str] | None = None) -> None:
    """BenchMARL's command line (its ``benchmarl/run.py``: the same Hydra config and overrides)
    with the mrcov tasks registered, :class:`MrcovMetrics` added and :func:`make_experiment`'s two
    defaults, e.g.
    ``python -m agents.integrations.benchmarl algorithm=ippo task=mrcov/office_5 seed=1``."""
    import benchmarl
    import hydra
    from benchmarl.hydra_config import load_experiment_from_hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    args = list(sys.argv[1:] if argv is None else argv)
    args.append(f"hydra.searchpath=[file://{CONF_DIR}]")
    defaults = {"loggers": "[csv]", "off_policy_memory_size": OFF_POLICY_MEMORY}  # as above
    for key, value in defaults.items():
        if not any(a.lstrip("+~").startswith(f"experiment.{key}") for a in args):
            args.append(f"experiment.{key}={value}")

    def run(cfg) -> None:
        choices = HydraConfig.get().runtime.choices
        print(f"\nAlgorithm: {choices.algorithm}, Task: {choices.task}")  # as run.py prints them
        print("\nLoaded config:\n")
        print(OmegaConf.to_yaml(cfg))
        load_experiment_from_hydra(cfg, task_name=choices.task, callbacks=[MrcovMetrics()]).run()

    conf = str(Path(benchmarl.__file__).resolve().parent / "conf")
    sys.argv = [sys.argv[0], *args]
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "TaskConfig python dataclass not found")
        hydra.main(version_base=None, config_path=conf, config_name="config")(run)()
