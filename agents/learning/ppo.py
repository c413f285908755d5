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
team reward ~ ``reward_explore`` x new cells): ``n_steps=256`` per slot (2 copies x 5 robots:
2,560 samples a rollout; ``agents.learning.training`` runs 16 copies of 64 steps, 5,120 samples:
the copies step together and the actor runs on 80 observations a step instead of 10, a fraction
of the rollout's cost per sample); ``batch_size=256`` and ``n_epochs=1`` (issue 25: the updates
are the expensive part on a CPU -- 3 epochs of 512 were 3 passes of the network's backward over
every sample, a gradient step per 171 samples; one pass in steps of 256, 20 a 5,120-sample
rollout, keeps two thirds of the gradient steps per sample at a third of that arithmetic, and
PPO after imitation takes small steps anyway: its approximate KL stayed below 0.005 an update
with 3 epochs. With everything else as today, minibatches of 256 measured 3.0-3.2x the PPO
samples/s of before issue 25, of 320 3.3-3.5x, of 512 3.5-3.8x (benchmarks/bench_training.py);
3 instead of 4 epochs had taken PPO from 2.4x to 3.4x mrcov 0.1's samples/s); ``gamma=0.99``,
``gae_lambda=0.95``, ``clip_range=0.2``, ``lr=3e-4``, ``max_grad_norm=0.5``, ``ent_coef=0.005``,
``log_std_init=-0.5`` (sigma ~0.6 on the action; with sigma = 1 most samples are clipped); the
actor's convolutions (8, 16, 16) and the critic's map planes averaged 2 x 2 (together 2.4-2.8x ->
3.0-3.7x mrcov 0.1's samples/s, 3.2-3.3x with the frontier key, BENCHMARKS.md §5.4; the critic
on the 36 x 36 planes was as slow as the actor's whole extractor). Rewards are normalised by
``VecNormalize(norm_obs=False, norm_reward=True)`` in ``agents.learning.training``.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import DictRolloutBuffer
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.type_aliases import DictRolloutBufferSamples
from stable_baselines3.common.utils import explained_variance, obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv
from torch.nn import functional as F

from agents.envs import heading_vector
from agents.envs.critic_obs import CRITIC_KEY
from agents.learning.checkpoint_format import save_checkpoint
from agents.learning.features import SHARED_ROWS, CriticExtractor, MrcovExtractor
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
                (view.frontier_path, "frontier_path"), (view.contact, "contact"),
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
        once (the :data:`SHARED_ROWS` marking, not an observation key, passed on beside it)."""
        if not all(getattr(e, "takes_raw_observations", False)
                   for e in (self.pi_features_extractor, self.vf_features_extractor)):  # fmt: skip
            rows = obs.get(SHARED_ROWS) if isinstance(obs, dict) else None
            if rows is not None:
                obs = {k: v for k, v in obs.items() if k != SHARED_ROWS}
            obs = preprocess_obs(
                obs, self.observation_space, normalize_images=self.normalize_images
            )
            if rows is not None:
                obs[SHARED_ROWS] = rows
        if features_extractor is not None:
            return features_extractor(obs)
        return self.pi_features_extractor(obs), self.vf_features_extractor(obs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("share_features_extractor", None)
        return {**data, "critic_planes": self._critic_planes, "critic_pool": self._critic_pool,
                "view": self.view.to_json()}  # fmt: skip


def _gaussian_sample(mean: th.Tensor, log_std: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """SB3's ``DiagGaussianDistribution`` sample and its log-probability, computed as
    ``torch.distributions.Normal`` computes them (the same random draw and arithmetic, the same
    values bit for bit) without building the distribution objects, whose argument checks cost
    more than the arithmetic at a rollout step's 40 observations."""
    std = th.ones_like(mean) * log_std.exp()
    actions = mean + th.empty_like(mean).normal_() * std  # Normal.rsample
    log_prob = (
        -((actions - mean) ** 2) / (2 * std**2) - std.log() - math.log(math.sqrt(2 * math.pi))
    )
    return actions, log_prob.sum(dim=1)


def _add(buf, obs, actions, rewards, episode_starts, log_probs) -> None:
    """``DictRolloutBuffer.add`` for Box observations and actions, each array copied once (SB3
    copies every observation twice) and no value (``collect_rollouts`` fills them after the
    rollout)."""
    if not isinstance(buf, DictRolloutBuffer) or not all(
        isinstance(buf.observation_space[k], spaces.Box) for k in buf.observations
    ):
        buf.add(obs, actions, rewards, episode_starts, th.zeros(buf.n_envs), log_probs)
        return
    pos = buf.pos
    for key, array in buf.observations.items():
        array[pos] = obs[key]
    buf.actions[pos] = actions.reshape((buf.n_envs, buf.action_dim))
    buf.rewards[pos] = rewards
    buf.episode_starts[pos] = episode_starts
    buf.log_probs[pos] = log_probs.reshape(-1).cpu().numpy()
    buf.pos += 1
    if buf.pos == buf.buffer_size:
        buf.full = True


def _refill(buf) -> None:
    """``buf.reset()`` that keeps the arrays of a ``DictRolloutBuffer`` still in its
    ``(n_steps, slots)`` layout (``RegularisedPPO._minibatches`` reads it so; a rollout writes
    every row before anything reads one): SB3 allocates them afresh for each rollout, and the
    first writes to the new pages (some 70 MB with the critic's key) took a fifth of a
    rollout's time."""
    if not isinstance(buf, DictRolloutBuffer) or buf.generator_ready or not buf.observations:
        buf.reset()
        return
    buf.pos, buf.full = 0, False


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
    # Rollouts run only the actor at each step and the critic once on the whole rollout
    # (collect_rollouts); False: SB3's loop, actor and critic at every step.
    batched_values: bool = True
    values_batch: int = 2560
    # Minibatches read from the buffer as it is, sorted, shared state planes marked, and the
    # imitation batch through the actor with the minibatch (_minibatches, train); False: SB3's
    # rollout_buffer.get and a pass of its own for the imitation batch.
    fused_minibatches: bool = True
    _shared: np.ndarray | None = None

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
        # the imitation data is training input (hundreds of MB), not part of the model; how a
        # rollout and an update are computed is not part of it either
        return [*super()._excluded_save_params(), "bc_observations", "bc_targets", "_bc_rng",
                "_shared", "batched_values", "fused_minibatches", "values_batch"]  # fmt: skip

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """SB3's ``OnPolicyAlgorithm.collect_rollouts`` (stable-baselines3 2.x, written out: it has
        no hook for this) with the critic taken out of the loop: each step runs the actor alone
        (features, action distribution, the sampled action and its log-probability, drawn from
        the same random numbers as SB3's ``policy.forward``), and the values of all
        ``n_rollout_steps x num_envs`` observations come from one batched pass of the critic after
        the last step (:meth:`_values`), before the returns and advantages. The weights do not
        change within a rollout, so these are the values SB3 computes one step at a time; at
        10 observations a step (2 copies x 5 robots) the critic's pass cost as much as the
        actor's, in overhead more than arithmetic. Truncated episodes are still bootstrapped
        with the value of their last observation at once (SB3's rule). ``batched_values =
        False`` or gSDE: SB3's loop."""
        if not self.batched_values or self.use_sde:
            self._shared = None
            done = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
            if done and self.fused_minibatches:
                self._shared = self._shared_rows(rollout_buffer)
            return done
        assert self._last_obs is not None, "No previous observation was provided"
        policy = self.policy
        policy.set_training_mode(False)
        n_steps = 0
        _refill(rollout_buffer)
        callback.on_rollout_start()
        gaussian = isinstance(policy.action_dist, DiagGaussianDistribution)
        while n_steps < n_rollout_steps:
            with th.inference_mode():  # what comes out goes to numpy, never into a graph
                obs_tensor = obs_as_tensor(self._last_obs, self.device)
                features = policy.extract_features(obs_tensor, policy.pi_features_extractor)
                latent_pi = policy.mlp_extractor.forward_actor(features)
                if gaussian:
                    actions, log_probs = _gaussian_sample(policy.action_net(latent_pi),
                                                          policy.log_std)  # fmt: skip
                else:
                    distribution = policy._get_action_dist_from_latent(latent_pi)
                    actions = distribution.get_actions()
                    log_probs = distribution.log_prob(actions)
                actions = actions.reshape((-1, *self.action_space.shape))
            actions = actions.cpu().numpy()
            clipped_actions = actions
            space = self.action_space
            if isinstance(space, spaces.Box):
                if policy.squash_output:
                    clipped_actions = policy.unscale_action(clipped_actions)
                else:
                    clipped_actions = np.clip(actions, space.low, space.high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)
            for idx, done in enumerate(dones):  # timeouts: bootstrap with the value (SB3 #633)
                if (
                    done
                    and infos[idx].get("terminal_observation") is not None
                    and infos[idx].get("TimeLimit.truncated", False)
                ):
                    terminal_obs = policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                    with th.no_grad():
                        terminal_value = policy.predict_values(terminal_obs)[0]
                    rewards[idx] += self.gamma * terminal_value
            _add(rollout_buffer, self._last_obs, actions, rewards, self._last_episode_starts,
                 log_probs)  # fmt: skip
            self._last_obs = new_obs
            self._last_episode_starts = dones
        self._shared = self._shared_rows(rollout_buffer)
        shape = rollout_buffer.values.shape  # (n_steps, num_envs)
        observations = {k: v.reshape(-1, *v.shape[2:])
                        for k, v in rollout_buffer.observations.items()}  # fmt: skip
        shared = None if self._shared is None else self._shared.reshape(-1)
        rollout_buffer.values[...] = self._values(observations, shared).reshape(shape)
        with th.no_grad():
            values = policy.predict_values(obs_as_tensor(new_obs, self.device))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _values(self, observations: dict[str, np.ndarray], shared: np.ndarray | None = None
                ) -> np.ndarray:  # fmt: skip
        """The critic's values of a batch of observations (``{key: (N, ...)}``), ``values_batch``
        at a time; ``shared``: the rows' ids of shared state planes (:meth:`_shared_rows`)."""
        policy = self.policy
        n = len(next(iter(observations.values())))
        out = []
        with th.inference_mode():
            for i in range(0, n, self.values_batch):
                rows = slice(i, i + self.values_batch)
                obs = {k: th.as_tensor(v[rows], device=self.device)
                       for k, v in observations.items()}  # fmt: skip
                if shared is not None:
                    obs[SHARED_ROWS] = self._first_and_index(shared[rows])
                features = policy.extract_features(obs, policy.vf_features_extractor)
                out.append(policy.value_net(policy.mlp_extractor.forward_critic(features)))
        return th.cat(out).flatten().cpu().numpy()

    def _shared_rows(self, buf) -> np.ndarray | None:
        """``(n_steps, slots)`` ids of the rollout's rows with the same state planes (one world's
        robots at one step: ``CriticExtractor.shared_rows``), or None where the critic is
        another extractor."""
        critic = self.policy.vf_features_extractor
        if not isinstance(critic, CriticExtractor) or not isinstance(buf, DictRolloutBuffer):
            return None
        return critic.shared_rows(buf.observations[CRITIC_KEY])

    def _first_and_index(self, ids: np.ndarray) -> tuple[th.Tensor, th.Tensor]:
        _, first, index = np.unique(ids, return_index=True, return_inverse=True)
        return th.as_tensor(first, device=self.device), th.as_tensor(index, device=self.device)

    def current_bc_coef(self) -> float:
        if self.bc_targets is None:
            return 0.0
        return self.bc_coef * max(0.0, 1.0 - self.num_timesteps / self.bc_anneal)

    def _imitation_batch(self) -> tuple[dict[str, th.Tensor], th.Tensor]:
        idx = self._bc_rng.integers(0, len(self.bc_targets), self.bc_batch_size)
        obs = {k: th.as_tensor(v[idx], device=self.device) for k, v in self.bc_observations.items()}
        return obs, th.as_tensor(self.bc_targets[idx], device=self.device)

    def _imitation_loss(self) -> th.Tensor:
        obs, target = self._imitation_batch()
        return F.mse_loss(actor_mean(self.policy, obs), target)

    def _fusable(self) -> bool:
        """The imitation batch can go through the actor with the minibatch: a Gaussian policy
        (the action head's output is the mean) whose extractors take the observations as they
        are (no preprocessing to apply to two batches)."""
        p = self.policy
        return (
            self.fused_minibatches
            and isinstance(p, MappoPolicy)
            and isinstance(p.action_dist, DiagGaussianDistribution)
            and all(
                getattr(e, "takes_raw_observations", False)
                for e in (p.pi_features_extractor, p.vf_features_extractor)
            )  # fmt: skip
        )

    def _evaluate_with_imitation(self, obs: dict[str, th.Tensor], actions: th.Tensor):
        """``policy.evaluate_actions(obs, actions)`` and the imitation term, the minibatch and
        the imitation batch (the same random draws as :meth:`_imitation_loss`) in one pass of the
        actor: ``(values, log_prob, entropy, imitation loss)``."""
        p = self.policy
        bc_obs, target = self._imitation_batch()
        n = len(actions)
        both = {k: th.cat([obs[k], v]) for k, v in bc_obs.items()}
        latent_pi = p.mlp_extractor.forward_actor(p.pi_features_extractor(both))
        mean = p.action_net(latent_pi)
        distribution = p.action_dist.proba_distribution(mean[:n], p.log_std)
        latent_vf = p.mlp_extractor.forward_critic(p.vf_features_extractor(obs))
        values = p.value_net(latent_vf)
        bc_loss = F.mse_loss(mean[n:], target)
        return values, distribution.log_prob(actions), distribution.entropy(), bc_loss

    def _minibatches(self):
        """The minibatches of ``self.rollout_buffer.get(self.batch_size)``: SB3's shuffle (the
        same random draws), each minibatch read from the buffer's ``(n_steps, slots)`` arrays
        as they are (SB3 first copies every array into slot-major order), its rows sorted by
        step, then slot, and the rows with shared state planes marked (:meth:`_shared_rows`:
        the critic's CNN runs once for a world's robots). The loss is a mean over the
        minibatch: the order changes no gradient but by rounding."""
        buf = self.rollout_buffer
        if (not self.fused_minibatches or not isinstance(buf, DictRolloutBuffer)
                or buf.generator_ready):  # fmt: skip
            yield from buf.get(self.batch_size)
            return
        assert buf.full, "the rollout buffer is not full"
        steps = buf.buffer_size
        indices = np.random.permutation(steps * buf.n_envs)  # SB3's: slot * n_steps + step
        shared = self._shared

        def tensor(array):
            return th.as_tensor(array, device=self.device)

        for start in range(0, len(indices), self.batch_size):
            batch = indices[start : start + self.batch_size]
            step, slot = batch % steps, batch // steps
            order = np.lexsort((slot, step))
            step, slot = step[order], slot[order]
            obs = {k: tensor(v[step, slot]) for k, v in buf.observations.items()}
            if shared is not None:
                obs[SHARED_ROWS] = self._first_and_index(shared[step, slot])
            yield DictRolloutBufferSamples(
                observations=obs,
                actions=tensor(buf.actions[step, slot].astype(np.float32, copy=False)),
                old_values=tensor(buf.values[step, slot]),
                old_log_prob=tensor(buf.log_probs[step, slot]),
                advantages=tensor(buf.advantages[step, slot]),
                returns=tensor(buf.returns[step, slot]),
            )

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
        params = list(self.policy.parameters())  # walking the modules each step cost 2 ms
        continue_training = True
        for _ in range(self.n_epochs):
            kls = []
            for data in self._minibatches():
                actions = data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = actions.long().flatten()
                bc_loss = None
                if bc_coef > 0.0 and self._fusable():
                    values, log_prob, entropy, bc_loss = self._evaluate_with_imitation(
                        data.observations, actions
                    )
                else:
                    values, log_prob, entropy = self.policy.evaluate_actions(
                        data.observations, actions
                    )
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
                    if bc_loss is None:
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
                th.nn.utils.clip_grad_norm_(params, self.max_grad_norm)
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
        "batch_size": 256,
        "n_epochs": 1,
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
