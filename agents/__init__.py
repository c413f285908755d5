"""Learned policies for mrcov: the SB3 side.

* ``make_vec_env`` / ``MultiAgentVecEnv`` -- multi-agent env -> SB3 ``VecEnv``, one slot per robot
  (parameter sharing), correct ``TimeLimit.truncated`` and seeding (``agents.vec_env``);
* ``MrcovExtractor`` -- CNN per image key + MLP for ``state`` (``agents.features``);
* ``default_ppo_kwargs`` / ``make_ppo`` -- PPO for this env (``agents.ppo``);
* ``LearnedPolicy`` / ``load_policy`` -- a saved model as an ``mrcov_env.evaluation.Policy``;
* ``collect_demonstrations`` / ``pretrain_bc`` -- behaviour cloning from any ``Policy``;
* ``TeamMetricsCallback`` -- logs team coverage / mines / steps-to-90 % during training.

Names are imported lazily, so ``import agents`` (and the adapter's worker processes, which import
``agents._worker``) does not pull in torch and stable-baselines3 until they are needed.
"""

import importlib

_EXPORTS = {
    "EnvFactory": "agents.vec_env",
    "MultiAgentVecEnv": "agents.vec_env",
    "make_vec_env": "agents.vec_env",
    "MrcovExtractor": "agents.features",
    "default_ppo_kwargs": "agents.ppo",
    "make_ppo": "agents.ppo",
    "LearnedPolicy": "agents.policy",
    "load_policy": "agents.policy",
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
