"""PPO for mrcov: separate actor and centralised critic, and an imitation term that keeps PPO near
the policy it starts from.

* :class:`MappoPolicy` -- SB3's ``MultiInputActorCriticPolicy`` with two features extractors: the
  actor's (:class:`~agents.learning.features.MrcovExtractor`, the robot's own observation) and, when the
  observation carries the ``critic`` key (``make_vec_env(..., critic=True)``), a centralised
  critic's (:class:`~agents.learning.features.CriticExtractor`: ``state()`` + the robot's index). Value-loss
  gradients never reach the actor's features, so the cloned features survive PPO.
* :class:`RegularisedPPO` -- PPO whose loss adds ``bc_coef * MSE(actor mean, teacher action)`` on a
  minibatch of the imitation data at every gradient step; ``bc_coef`` falls linearly to 0 over
  ``bc_anneal`` timesteps. Early updates, made with a critic that is still learning, cannot drag
  the policy far from the teacher's; later PPO is free to improve on it.
* :func:`default_ppo_kwargs` / :func:`make_ppo` -- the defaults and a one-call constructor.

Reasoning behind the defaults (``thesis-multi5``: 5 robots, episodes of a few hundred steps, dense
team reward ~ ``reward_explore`` x new cells): ``n_steps=256`` per slot; ``batch_size=512``;
``n_epochs=3`` (the updates are the expensive part on a CPU: 3 instead of 4 epochs took PPO from
2.4x to 3.4x mrcov 0.1's samples/s, and PPO after imitation takes small steps anyway); ``gamma=0.99``,
``gae_lambda=0.95``, ``clip_range=0.2``, ``lr=3e-4``, ``max_grad_norm=0.5``, ``ent_coef=0.005``,
``log_std_init=-0.5`` (sigma ~0.6 on the action; with sigma = 1 most samples are clipped); the
actor's convolutions (8, 16, 16) and the critic's map planes averaged 2 x 2 (together 2.4-2.8x ->
3.0-3.7x mrcov 0.1's samples/s, 3.2-3.3x with the frontier key, BENCHMARKS.md §5.4; the critic
on the 36 x 36 planes was as slow as the actor's whole extractor). Rewards are normalised by
``VecNormalize(norm_obs=False, norm_reward=True)`` in ``agents.learning.training``.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv
from torch.nn import functional as F

from agents.envs import heading_vector
from agents.envs.critic_obs import CRITIC_KEY
from agents.learning.checkpoint_format import save_checkpoint
from agents.learning.features import CriticExtractor, MrcovExtractor
from agents.observation.view import LearnerView
from mrcov_env.observations import GLOBAL_KEY, MAP_PLANES

__all__ = [
    "MappoPolicy",
    "RegularisedPPO",
    "actor_mean",
    "actor_parameters",
    "default_ppo_kwargs",
    "make_ppo",
]


class MappoPolicy(MultiInputActorCriticPolicy):
    """Actor and critic with their own features extractors; a centralised critic when the
    observation has the ``critic`` key (``critic_planes`` gives the map planes' shape in it).
    ``view``: what the policy reads and how (``agents.observation.view.LearnerView``, as its plain JSON),
    saved with it; ``LearnedPolicy`` makes an env's observations into it. Checkpoints written
    before views existed give ``observation_pools``, ``frontier_features`` and ``mine_features``
    instead (``LearnerView.legacy``). ``critic_pool``: the critic averages its map planes over
    blocks of this side (1, the default here, for checkpoints written before it existed;
    :func:`default_ppo_kwargs` trains with 2)."""

    def __init__(
        self,
        *args,
        critic_planes: tuple[int, int, int] | None = None,
        critic_pool: int = 1,
        view: dict[str, Any] | LearnerView | None = None,
        observation_pools: dict[str, int] | None = None,
        frontier_features: bool = False,
        mine_features: bool = False,
        **kwargs,
    ):
        kwargs["share_features_extractor"] = False
        self._critic_planes = critic_planes  # read by _build, which SB3 calls from __init__
        self._critic_pool = critic_pool
        super().__init__(*args, **kwargs)
        space = self.observation_space.spaces
        if view is None:
            view = LearnerView.legacy(
                observation_pools, bool(frontier_features), bool(mine_features),
                critic=CRITIC_KEY in space,
                heading_vector=self.action_space == heading_vector.VECTOR_SPACE,
            )  # fmt: skip
        elif observation_pools or frontier_features or mine_features:
            raise ValueError(
                "give the view or the pre-view observation_pools / frontier_features / "
                "mine_features, not both"
            )
        elif not isinstance(view, LearnerView):
            view = LearnerView.from_json(view)
        keys = ((view.frontier, "frontier"), (view.mine_frontier, "mine_frontier"),
                (view.critic, CRITIC_KEY))  # fmt: skip
        wrong = [key for wanted, key in keys if wanted != (key in space)]
        if wrong:
            raise ValueError(
                f"the view {view} does not match the observation space's keys "
                f"{sorted(space)} (keys {wrong})"
            )
        self.view = view  # saved with the policy (its plain JSON, _get_constructor_parameters)

    @property
    def observation_pools(self) -> dict[str, int]:
        """The view's cells: how a 1 m env's images are pooled for it (``LearnerView.pools``)."""
        return self.view.pools

    @property
    def frontier_features(self) -> bool:
        return self.view.frontier

    @property
    def mine_features(self) -> bool:
        return self.view.mine_frontier

    def _build(self, lr_schedule) -> None:
        if CRITIC_KEY in self.observation_space.spaces:
            if self._critic_planes is None:
                raise ValueError(f"the observation has a {CRITIC_KEY!r} key: give critic_planes")
            self.vf_features_extractor = CriticExtractor(
                self.observation_space,
                tuple(self._critic_planes),
                self.features_dim,
                pool=self._critic_pool,
            )
        super()._build(lr_schedule)

    def extract_features(self, obs, features_extractor=None):
        """``(actor features, critic features)``, or the given extractor's features. The
        observation goes in as it is (uint8 images) when both extractors take it so (mrcov's do:
        they pool and convert it themselves), where SB3's own version converts the whole
        observation to float once for each network; other extractors get SB3's preprocessing,
        once."""
        if not all(getattr(e, "takes_raw_observations", False)
                   for e in (self.pi_features_extractor, self.vf_features_extractor)):  # fmt: skip
            obs = preprocess_obs(
                obs, self.observation_space, normalize_images=self.normalize_images
            )
        if features_extractor is not None:
            return features_extractor(obs)
        return self.pi_features_extractor(obs), self.vf_features_extractor(obs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("share_features_extractor", None)
        return {**data, "critic_planes": self._critic_planes, "critic_pool": self._critic_pool,
                "view": self.view.to_json()}  # fmt: skip


def actor_parameters(policy, with_std: bool = False) -> list[th.nn.Parameter]:
    """The actor's parameters (features extractor, policy MLP, action head; the Gaussian's
    ``log_std`` too with ``with_std``): what imitation fits and the critic warm-up freezes."""
    modules = [policy.pi_features_extractor, policy.mlp_extractor.policy_net, policy.action_net]
    params = list(dict.fromkeys(p for m in modules for p in m.parameters()))
    if with_std and isinstance(getattr(policy, "log_std", None), th.nn.Parameter):
        params.append(policy.log_std)
    return params


def actor_mean(policy: MappoPolicy, obs: dict[str, th.Tensor]) -> th.Tensor:
    """The actor's deterministic action (the Gaussian's mean), before clipping."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


class RegularisedPPO(PPO):
    """PPO with an annealed imitation term; without imitation data it is SB3's PPO.

    ``set_imitation(observations, targets, coef, anneal)`` sets the data (``{key: (M, ...)}``
    without the critic key, and the teacher's actions ``(M, action_dim)``), the initial
    coefficient and the timesteps over which it falls to 0.
    """

    bc_observations: dict[str, np.ndarray] | None = None
    bc_targets: np.ndarray | None = None
    bc_coef: float = 0.0
    bc_anneal: int = 1
    bc_batch_size: int = 128

    def set_imitation(self, observations, targets, coef: float, anneal: int) -> None:
        self.bc_observations = observations
        self.bc_targets = np.asarray(targets, np.float32)
        self.bc_coef = float(coef)
        self.bc_anneal = max(1, int(anneal))
        self._bc_rng = np.random.default_rng(self.seed)

    def save(self, path, exclude=None, include=None) -> None:
        """SB3's zip plus the plain-JSON description ``agents.learning.checkpoint`` loads it from
        without unpickling anything (``agents.load_policy`` refuses files without it)."""
        save_checkpoint(self, path, exclude, include)

    def _excluded_save_params(self) -> list[str]:
        # the imitation data is training input (hundreds of MB), not part of the model
        return [*super()._excluded_save_params(), "bc_observations", "bc_targets", "_bc_rng"]

    def current_bc_coef(self) -> float:
        if self.bc_targets is None:
            return 0.0
        return self.bc_coef * max(0.0, 1.0 - self.num_timesteps / self.bc_anneal)

    def _imitation_loss(self) -> th.Tensor:
        idx = self._bc_rng.integers(0, len(self.bc_targets), self.bc_batch_size)
        obs = {k: th.as_tensor(v[idx], device=self.device) for k, v in self.bc_observations.items()}
        target = th.as_tensor(self.bc_targets[idx], device=self.device)
        return F.mse_loss(actor_mean(self.policy, obs), target)

    def train(self) -> None:
        """SB3's ``PPO.train`` (clipped surrogate, value loss, entropy bonus, target-KL early stop)
        with the imitation term added to each minibatch's loss. SB3 has no hook for an extra loss
        term, so the loop is written out here; it follows stable-baselines3 2.x's ``PPO.train``."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        clip_vf = None
        if self.clip_range_vf is not None:
            clip_vf = self.clip_range_vf(self._current_progress_remaining)
        bc_coef = self.current_bc_coef()
        logs: dict[str, list[float]] = {k: [] for k in ("pg", "vf", "ent", "clip", "bc", "kl")}
        continue_training = True
        for _ in range(self.n_epochs):
            kls = []
            for data in self.rollout_buffer.get(self.batch_size):
                actions = data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = actions.long().flatten()
                values, log_prob, entropy = self.policy.evaluate_actions(data.observations, actions)
                values = values.flatten()
                adv = data.advantages
                if self.normalize_advantage and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                ratio = th.exp(log_prob - data.old_log_prob)
                pg = -th.min(adv * ratio, adv * th.clamp(ratio, 1 - clip_range, 1 + clip_range))
                pg_loss = pg.mean()
                if clip_vf is not None:
                    values = data.old_values + th.clamp(values - data.old_values, -clip_vf, clip_vf)
                vf_loss = F.mse_loss(data.returns, values)
                ent_loss = -th.mean(-log_prob) if entropy is None else -th.mean(entropy)
                loss = pg_loss + self.ent_coef * ent_loss + self.vf_coef * vf_loss
                if bc_coef > 0.0:
                    bc_loss = self._imitation_loss()
                    loss = loss + bc_coef * bc_loss
                    logs["bc"].append(bc_loss.item())
                with th.no_grad():
                    log_ratio = log_prob - data.old_log_prob
                    kl = th.mean((th.exp(log_ratio) - 1) - log_ratio).cpu().numpy()
                kls.append(kl)
                logs["pg"].append(pg_loss.item())
                logs["vf"].append(vf_loss.item())
                logs["ent"].append(ent_loss.item())
                logs["clip"].append(th.mean((th.abs(ratio - 1) > clip_range).float()).item())
                if self.target_kl is not None and kl > 1.5 * self.target_kl:
                    continue_training = False
                    break
                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            logs["kl"].extend(kls)
            self._n_updates += 1
            if not continue_training:
                break
        ev = explained_variance(
            self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten()
        )
        for name, key in (("policy_gradient_loss", "pg"), ("value_loss", "vf"),
                          ("entropy_loss", "ent"), ("clip_fraction", "clip"),
                          ("approx_kl", "kl"), ("imitation_loss", "bc")):  # fmt: skip
            if logs[key]:
                self.logger.record(f"train/{name}", float(np.mean(logs[key])))
        self.logger.record("train/imitation_coef", bc_coef)
        self.logger.record("train/explained_variance", ev)
        self.logger.record("train/clip_range", clip_range)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())


def default_ppo_kwargs() -> dict[str, Any]:
    """Keyword arguments for ``RegularisedPPO(MappoPolicy, env, **kwargs)``; a fresh dict each
    call. ``policy_kwargs["critic_planes"]`` is filled in by :func:`make_ppo`."""
    return {
        "learning_rate": 3e-4,
        "n_steps": 256,
        "batch_size": 512,
        "n_epochs": 3,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.005,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "device": "cpu",
        "policy_kwargs": {
            "features_extractor_class": MrcovExtractor,
            "features_extractor_kwargs": {"scale_images": True, "cnn_channels": (8, 16, 16)},
            "normalize_images": False,  # the extractor scales after pooling
            "net_arch": {"pi": [128, 128], "vf": [128, 128]},
            "log_std_init": -0.5,
            "critic_pool": 2,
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


def make_ppo(
    vec_env: VecEnv, seed: int | None = None, view: LearnerView | None = None, **overrides
) -> RegularisedPPO:
    """``RegularisedPPO(MappoPolicy, vec_env, seed=seed, **(default_ppo_kwargs() | overrides))``.

    ``policy_kwargs`` in ``overrides`` update the default ones key by key (so
    ``policy_kwargs={"net_arch": [64]}`` keeps the extractor, and ``features_extractor_kwargs``
    update the default extractor's); another ``features_extractor_class`` gets SB3's image
    scaling (``normalize_images=True``) unless told otherwise. Everything else replaces. Unless
    ``batch_size`` is given, the default one shrinks to the largest divisor of the rollout size
    (``n_steps * num_envs``) not above it, so no minibatch is truncated (if that divisor is not
    below a quarter of it). ``view``: what the observations are (``agents.observation.view.LearnerView``),
    saved with the model; default: what ``vec_env``'s spaces are relative to its scenario
    (``LearnerView.of``: image cells, the keys it holds, direction-vector actions). With a
    ``critic`` key in the observation, the critic's map planes are the first ``5 x G x G``
    values of it (``G`` = the scenario's ``obs_global_size``).
    """
    space = vec_env.observation_space
    _check_images(space)
    if view is None:
        view = LearnerView.of(space, vec_env.action_space, _scenario_of(vec_env))
    kwargs = default_ppo_kwargs()
    pk = copy.deepcopy(overrides.pop("policy_kwargs", None) or {})
    fx = pk.pop("features_extractor_kwargs", {})
    kwargs["policy_kwargs"].update(pk)
    if "features_extractor_class" in pk:  # another extractor: its own arguments, SB3's scaling
        kwargs["policy_kwargs"]["features_extractor_kwargs"] = fx
        if "normalize_images" not in pk:
            kwargs["policy_kwargs"]["normalize_images"] = True
    else:
        kwargs["policy_kwargs"]["features_extractor_kwargs"].update(fx)
    if isinstance(space, spaces.Dict) and CRITIC_KEY in space.spaces:
        g = view.global_cell * space[GLOBAL_KEY].shape[-1]
        kwargs["policy_kwargs"].setdefault("critic_planes", (MAP_PLANES, g, g))
    kwargs["policy_kwargs"].setdefault("view", view.to_json())
    kwargs.update(overrides)
    if "batch_size" not in overrides:
        rollout = kwargs["n_steps"] * vec_env.num_envs
        batch = min(kwargs["batch_size"], rollout)
        while rollout % batch:
            batch -= 1
        if batch >= min(kwargs["batch_size"], rollout) // 4:  # else keep it (SB3 warns)
            kwargs["batch_size"] = batch
    return RegularisedPPO(MappoPolicy, vec_env, seed=seed, **kwargs)


def _scenario_of(vec_env: VecEnv) -> Any:
    """The scenario of ``vec_env``'s worlds (mrcov's VecEnvs have one), or None."""
    try:
        scenario = vec_env.get_attr("scenario", indices=[0])[0]
    except (AttributeError, IndexError, TypeError):
        return None
    from mrcov_env.scenario import Scenario

    return scenario if isinstance(scenario, Scenario) else None
