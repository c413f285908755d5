"""PPO defaults for mrcov and a one-call constructor.

Reasoning behind :func:`default_ppo_kwargs` (``thesis-multi5``: 5 robots, 300x300 map, episodes of up
to 1000 steps, dense team reward ~ ``reward_explore`` x new cells):

* ``n_steps=256`` per slot: with 4 env copies x 5 robots = 20 slots a rollout is 5120 samples
  (~180 MB of uint8 observations at S=64, G=32), about a quarter of an episode per copy; the value
  bootstrap at the rollout end (and at time limits, ``TimeLimit.truncated``) covers the rest.
* ``batch_size=512``, ``n_epochs=5``: ten minibatches per epoch; the CNN makes epochs the expensive
  part on a CPU, so fewer epochs than SB3's 10.
* ``gamma=0.99`` (a ~100-step horizon: 450 m at 4.5 m/step, more than the map's side),
  ``gae_lambda=0.95``, ``clip_range=0.2``, ``lr=3e-4``, ``max_grad_norm=0.5``.
* ``ent_coef=0.005``, ``log_std_init=-0.5`` (sigma ~0.6 on a [-1, 1] turn rate: with sigma = 1 most
  samples are clipped to a full turn and the robots spin).
* ``MrcovExtractor`` (CNN per image, MLP for ``state``), then separate ``pi`` / ``vf`` heads of 128x128.
  On a CPU (one torch thread) a full iteration of these defaults costs ~4.5 ms per sample (rollout
  forward + 5 epochs of forward/backward): ~220 samples/s, so a million samples is ~1.3 hours.

Rewards are not normalised here; for other reward weights consider ``VecNormalize(venv,
norm_obs=False, norm_reward=True)`` (images must not be normalised by it).
"""

from __future__ import annotations

import copy
from typing import Any

from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv

from agents.features import MrcovExtractor

__all__ = ["default_ppo_kwargs", "make_ppo"]


def default_ppo_kwargs() -> dict[str, Any]:
    """Keyword arguments for ``PPO("MultiInputPolicy", env, **kwargs)``; a fresh dict each call."""
    return {
        "learning_rate": 3e-4,
        "n_steps": 256,
        "batch_size": 512,
        "n_epochs": 5,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.005,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "device": "cpu",
        "policy_kwargs": {
            "features_extractor_class": MrcovExtractor,
            "features_extractor_kwargs": {},
            "net_arch": {"pi": [128, 128], "vf": [128, 128]},
            "log_std_init": -0.5,
        },
    }


def _check_images(space: spaces.Space) -> None:
    # SB3 decides "channel-first" by the smallest dimension; a 7-channel image smaller than 7x7
    # would be taken for channel-last and silently transposed (VecTransposeImage).
    if isinstance(space, spaces.Dict):
        for key, sub in space.spaces.items():
            if (
                isinstance(sub, spaces.Box)
                and len(sub.shape) == 3
                and min(sub.shape[1:]) < sub.shape[0]
            ):
                raise ValueError(
                    f"observation {key!r} has shape {sub.shape}: SB3 would take it for a "
                    f"channel-last image; use sides >= {sub.shape[0]} (obs_local_size / "
                    "obs_global_size >= 8)"
                )


def make_ppo(vec_env: VecEnv, seed: int | None = None, **overrides) -> PPO:
    """``PPO("MultiInputPolicy", vec_env, seed=seed, **(default_ppo_kwargs() | overrides))``.

    ``policy_kwargs`` in ``overrides`` update the default ones key by key (so
    ``policy_kwargs={"net_arch": [64]}`` keeps the extractor); everything else replaces. Unless
    ``batch_size`` is given, the default one shrinks to the largest divisor of the rollout size
    (``n_steps * num_envs``) not above it, so no minibatch is truncated (if that divisor is not
    below a quarter of it).
    """
    _check_images(vec_env.observation_space)
    kwargs = default_ppo_kwargs()
    pk = overrides.pop("policy_kwargs", None)
    if pk:
        kwargs["policy_kwargs"].update(copy.deepcopy(pk))
    kwargs.update(overrides)
    if "batch_size" not in overrides:
        rollout = kwargs["n_steps"] * vec_env.num_envs
        batch = min(kwargs["batch_size"], rollout)
        while rollout % batch:
            batch -= 1
        if batch >= min(kwargs["batch_size"], rollout) // 4:  # else keep it (SB3 warns)
            kwargs["batch_size"] = batch
    return PPO("MultiInputPolicy", vec_env, seed=seed, **kwargs)
