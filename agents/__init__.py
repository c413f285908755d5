"""Learned policies for mrcov: the SB3 side.

* ``make_vec_env`` / ``MultiAgentVecEnv`` -- multi-agent env -> SB3 ``VecEnv``, one slot per robot
  (parameter sharing), correct ``TimeLimit.truncated`` and seeding (``agents.vec_env``);
  ``BatchedVecEnv`` -- the same over the batched env, ``make_vec_env``'s default
  (``agents.batched_vec_env``);
* ``MrcovTorchRLEnv`` -- the batched env as a TorchRL ``EnvBase`` (``agents.torchrl_env``);
* ``MrcovExtractor`` / ``CriticExtractor`` -- the actor's CNN per image key + MLP for ``state``, and
  the centralised critic's (``agents.features``; its input: ``agents.critic_obs``);
* ``default_ppo_kwargs`` / ``make_ppo`` / ``MappoPolicy`` / ``RegularisedPPO`` -- PPO with separate
  actor and centralised critic and an annealed imitation term (``agents.ppo``);
* ``LearnerView`` -- what the learned policy reads (cell sizes of its crop and map, the frontier
  and mine keys, the critic key, the heading vector), one object that builds the env's scenario
  and the spaces and is saved whole with the checkpoint (``agents.view``);
* ``WorldSlots`` -- K worlds of the engine as SB3's slots, what ``BatchedVecEnv`` and every worker
  process step (``agents.slots``, torch-free);
* ``PooledObservationVecEnv`` -- images block-max-pooled once for the network (``agents.obs_pool``),
  with the ``frontier`` key: where the nearest frontier of the robot's own cell and of the map is,
  from its observation (``frontier_features``, ``agents.frontier_features``);
* ``LearnedPolicy`` / ``load_policy`` -- a saved model as an ``mrcov_env.evaluation.Policy``;
* ``save_checkpoint`` / ``load_checkpoint`` -- SB3's zip plus a JSON description, loaded without
  unpickling anything from the file (``agents.checkpoint``);
* ``collect_demonstrations`` / ``collect_labelled`` / ``pretrain_bc`` -- imitation data from any
  ``Policy`` (alone, or mixed with a learner and relabelled) and the fit (``agents.imitation``);
* ``dagger`` / ``default_teacher`` -- DAgger from a scripted teacher (``agents.dagger``);
* ``TeamMetricsCallback`` -- logs team coverage / mines / steps-to-90 % during training.

Names are imported lazily, so ``import agents`` (and the adapter's worker processes, which import
``agents._worker``) does not pull in torch and stable-baselines3 until they are needed.
"""

import importlib

_EXPORTS = {
    "EnvFactory": "agents.vec_env",
    "MultiAgentVecEnv": "agents.vec_env",
    "make_vec_env": "agents.vec_env",
    "BatchedVecEnv": "agents.batched_vec_env",
    "MrcovTorchRLEnv": "agents.torchrl_env",
    "MrcovExtractor": "agents.features",
    "CriticExtractor": "agents.features",
    "CriticObservation": "agents.critic_obs",
    "default_ppo_kwargs": "agents.ppo",
    "make_ppo": "agents.ppo",
    "MappoPolicy": "agents.ppo",
    "RegularisedPPO": "agents.ppo",
    "PooledObservationVecEnv": "agents.obs_pool",
    "LearnerView": "agents.view",
    "WorldSlots": "agents.slots",
    "frontier_features": "agents.frontier_features",
    "dagger": "agents.dagger",
    "default_teacher": "agents.dagger",
    "collect_labelled": "agents.imitation",
    "LearnedPolicy": "agents.policy",
    "load_policy": "agents.policy",
    "save_checkpoint": "agents.checkpoint",
    "load_checkpoint": "agents.checkpoint",
    "Demonstrations": "agents.imitation",
    "collect_demonstrations": "agents.imitation",
    "pretrain_bc": "agents.imitation",
    "TeamMetricsCallback": "agents.callbacks",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'agents' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
