"""Learned policies for mrcov: the SB3 side, in three rooms that import downward.

* ``agents.envs`` -- env adapters: the engine as SB3 ``VecEnv``s (in-process and over worker
  processes), as a TorchRL env, the critic's key and the direction-vector action;
* ``agents.observation`` -- the learner's view of the observation (``LearnerView``) and the
  pooling that checkpoints trained before views read through;
* ``agents.learning`` -- the algorithm: extractors, PPO with a centralised critic, imitation,
  DAgger, callbacks, checkpoints, ``load_policy`` and the whole training run.

The modules' old paths (``agents.ppo``, ``agents.vec_env``, ...) still import: they are the same
module objects as their new ones (:data:`MOVED`).

What the package exports:

* ``make_vec_env`` / ``MultiAgentVecEnv`` -- multi-agent env -> SB3 ``VecEnv``, one slot per robot
  (parameter sharing), correct ``TimeLimit.truncated`` and seeding (``agents.envs.vec_env``);
  ``BatchedVecEnv`` -- the same over the batched env, ``make_vec_env``'s default
  (``agents.envs.batched_vec_env``);
* ``MrcovTorchRLEnv`` -- the batched env as a TorchRL ``EnvBase`` (``agents.envs.torchrl_env``);
* ``MrcovExtractor`` / ``CriticExtractor`` -- the actor's CNN per image key + MLP for ``state``, and
  the centralised critic's (``agents.learning.features``; its input: ``agents.envs.critic_obs``);
* ``default_ppo_kwargs`` / ``make_ppo`` / ``MappoPolicy`` / ``RegularisedPPO`` -- PPO with separate
  actor and centralised critic and an annealed imitation term (``agents.learning.ppo``);
* ``LearnerView`` -- what the learned policy reads (cell sizes of its crop and map, the frontier
  and mine keys, the critic key, the heading vector), one object that builds the env's scenario
  and the spaces and is saved whole with the checkpoint (``agents.observation.view``);
* ``WorldSlots`` -- K worlds of the engine as SB3's slots, what ``BatchedVecEnv`` and every worker
  process step (``agents.envs.slots``, torch-free);
* ``PooledObservationVecEnv`` -- images block-max-pooled once for the network (``agents.observation.obs_pool``),
  with the ``frontier`` key: where the nearest frontier of the robot's own cell and of the map is,
  from its observation (``frontier_features``, ``agents.observation.frontier_features``);
* ``LearnedPolicy`` / ``load_policy`` -- a saved model as an ``mrcov_env.evaluation.Policy``;
* ``save_checkpoint`` / ``load_checkpoint`` -- SB3's zip plus a JSON description, loaded without
  unpickling anything from the file (``agents.learning.checkpoint``);
* ``collect_demonstrations`` / ``collect_labelled`` / ``pretrain_bc`` -- imitation data from any
  ``Policy`` (alone, or mixed with a learner and relabelled) and the fit (``agents.learning.imitation``);
* ``dagger`` / ``default_teacher`` -- DAgger from a scripted teacher (``agents.learning.dagger``);
* ``TeamMetricsCallback`` -- logs team coverage / mines / steps-to-90 % during training.

Names are imported lazily, so ``import agents`` (and the adapter's worker processes, which import
``agents.envs._worker``) does not pull in torch and stable-baselines3 until they are needed.
"""

import importlib
import importlib.abc
import importlib.util
import sys

_EXPORTS = {
    "EnvFactory": "agents.envs.vec_env",
    "MultiAgentVecEnv": "agents.envs.vec_env",
    "make_vec_env": "agents.envs.vec_env",
    "BatchedVecEnv": "agents.envs.batched_vec_env",
    "MrcovTorchRLEnv": "agents.envs.torchrl_env",
    "MrcovExtractor": "agents.learning.features",
    "CriticExtractor": "agents.learning.features",
    "CriticObservation": "agents.envs.critic_obs",
    "default_ppo_kwargs": "agents.learning.ppo",
    "make_ppo": "agents.learning.ppo",
    "MappoPolicy": "agents.learning.ppo",
    "RegularisedPPO": "agents.learning.ppo",
    "PooledObservationVecEnv": "agents.observation.obs_pool",
    "LearnerView": "agents.observation.view",
    "WorldSlots": "agents.envs.slots",
    "frontier_features": "agents.observation.frontier_features",
    "dagger": "agents.learning.dagger",
    "default_teacher": "agents.learning.dagger",
    "collect_labelled": "agents.learning.imitation",
    "LearnedPolicy": "agents.learning.policy",
    "load_policy": "agents.learning.policy",
    "save_checkpoint": "agents.learning.checkpoint",
    "load_checkpoint": "agents.learning.checkpoint",
    "Demonstrations": "agents.learning.imitation",
    "collect_demonstrations": "agents.learning.imitation",
    "pretrain_bc": "agents.learning.imitation",
    "TeamMetricsCallback": "agents.learning.callbacks",
}

__all__ = sorted(_EXPORTS)

# Old import path -> the module it now is (public import paths stay when modules move).
MOVED = {f"agents.{name}": f"agents.{room}.{name}" for room, names in {
    "envs": ("_worker", "slots", "batched_vec_env", "vec_env", "torchrl_env", "critic_obs",
             "heading_vector"),
    "observation": ("view", "obs_pool", "frontier_features"),
    "learning": ("features", "ppo", "policy", "checkpoint_format", "checkpoint", "imitation",
                 "dagger", "callbacks", "training"),
}.items() for name in names}  # fmt: skip


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old path as the module it moved to: one object under both names, so
    monkeypatching, ``isinstance`` and pickles agree whichever name a caller uses."""

    def find_spec(self, name, path=None, target=None):
        return importlib.util.spec_from_loader(name, self) if name in MOVED else None

    def create_module(self, spec):
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module):
        pass  # already executed under its new name


if not any(isinstance(f, _MovedModules) for f in sys.meta_path):
    sys.meta_path.append(_MovedModules())


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'agents' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
