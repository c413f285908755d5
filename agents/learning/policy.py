"""A trained SB3 model as an ``mrcov_env.evaluation.Policy``, so it is evaluated through the same
``env.step`` loop, seeds and metrics as the scripted controllers.

The model acts for every live robot at once (parameter sharing): ``act`` stacks the robots'
observations into one batch and runs the actor on it. It reads ``observations`` only, never
``world``. With ``deterministic=False`` the sampling uses a private torch generator state seeded in
``reset(env, seed)``, so stochastic evaluations repeat for the same seed without touching torch's
global random state (which a training run may be using).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution

from agents.envs import heading_vector
from agents.envs.critic_obs import CRITIC_KEY
from agents.learning.checkpoint import load_checkpoint
from agents.learning.ppo import actor_mean
from agents.observation.view import LearnerView
from mrcov_env.actions import vector_to_turn

__all__ = ["LearnedPolicy", "load_policy"]


class LearnedPolicy:
    """Wraps an SB3 actor-critic model as a ``Policy``: one batched actor forward for all live
    robots per step. Only the actor runs, on the keys it reads, so a model trained with the
    centralised critic's ``critic`` key acts on the plain env's observation. What it reads is
    the model's view (``model.policy.view``, ``agents.observation.view.LearnerView``; a model without one is
    read by its spaces, ``LearnerView.of``): an env that gives that view already (its
    ``Scenario.obs_local_cell`` ... set so, as training's) is read as it is, a finer one (the
    plain scenario at 1 m) is pooled and gets the frontier keys computed from its crop, the same
    values."""

    def __init__(self, model: Any, deterministic: bool = True):
        self.model = model
        self.deterministic = deterministic
        self._rng_state: th.Tensor | None = None
        self._turn_rate: float | None = None  # set when the model acts with direction vectors
        self.keys = [k for k in model.observation_space.spaces if k != CRITIC_KEY]
        view = getattr(model.policy, "view", None)
        self.learner_view = (
            view
            if isinstance(view, LearnerView)
            else LearnerView.of(model.observation_space, model.action_space)
        )
        self._source = None  # the env's scenario, set in reset: what its observations are
        self._spaces: dict = {}  # the last env's scenario -> the model's view of it

    def reset(self, env: Any, seed: int | None) -> None:
        env = getattr(env, "unwrapped", env)
        agents = getattr(env, "possible_agents", None)
        if agents:
            scenario = env.scenario
            self._source = None
            mine = spaces.Dict({k: self.model.observation_space[k] for k in self.keys})
            theirs = env.observation_space(agents[0])
            if not isinstance(theirs, spaces.Dict):
                raise ValueError(
                    f"mrcov's learned policies act on obs_mode='dict' observations, the env has "
                    f"obs_mode={scenario.obs_mode!r} ({theirs})"
                )
            view = self.learner_view
            theirs = self._spaces.get(scenario) or self._actor_space(scenario, theirs)
            if mine != theirs:
                raise ValueError(
                    f"the model was trained on observations {mine}, the env gives {theirs} "
                    "(check obs_local_size / obs_global_size)"
                )
            self._spaces = {scenario: theirs}  # an evaluation resets the same env many times
            self._source = scenario
            act = env.action_space(agents[0])
            self._turn_rate = None
            if view.heading_vector and heading_vector.supports(act):
                self._turn_rate = scenario.max_turn_rate  # trained with direction vectors
            elif act != self.model.action_space:
                raise ValueError(
                    f"the model acts in {self.model.action_space}, the env expects {act}"
                )
        if not self.deterministic:
            gen = th.Generator()
            if seed is None:
                gen.seed()
            else:
                gen.manual_seed(int(seed))
            self._rng_state = gen.get_state()

    def env_scenario(self, scenario: Any) -> Any:
        """The scenario to build this policy's env with (``mrcov_env.evaluation.
        observed_scenario``): ``scenario`` with the ``frontier_path`` and ``contact`` keys where the
        view reads them (only the env computes them), else ``scenario`` itself (a finer
        observation is made into the view, the same values)."""
        view = self.learner_view
        if view.frontier_path or view.contact:
            return dataclasses.replace(
                scenario, obs_frontier_path=scenario.obs_frontier_path or view.frontier_path,
                obs_contact=scenario.obs_contact or view.contact,
            )  # fmt: skip
        return scenario

    def _actor_space(self, scenario: Any, given: spaces.Space) -> spaces.Space | str:
        """What the model's view makes of ``scenario``'s observations, or why it cannot."""
        try:
            self.learner_view.check_source(scenario)
            return self.learner_view.actor_space(scenario)
        except ValueError as exc:
            return f"{given} ({exc})"

    def view(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch of the env's observations as the model reads them
        (``LearnerView.transform``: pooled to its cells, with its frontier keys); before
        :meth:`reset`, the batch is taken for a 1 m env's."""
        return self.learner_view.transform(batch, self._source)

    def _forward(self, batch: dict[str, np.ndarray]) -> np.ndarray:
        policy = self.model.policy
        obs = {k: th.as_tensor(batch[k], device=policy.device) for k in self.keys}
        with th.inference_mode():
            if self.deterministic and isinstance(policy.action_dist, DiagGaussianDistribution):
                # the Gaussian's mode is its mean: the same values without building the
                # distribution, which was 40 % of a 5-robot forward (tests/test_agents.py)
                actions = actor_mean(policy, obs)
            else:
                actions = policy.get_distribution(obs).get_actions(deterministic=self.deterministic)
        return actions.cpu().numpy()

    def act(self, observations: dict, world: Any = None) -> dict:
        agents = list(observations)
        if not agents:
            return {}
        first = observations[agents[0]]
        batch = self.view({k: np.stack([observations[a][k] for a in agents]) for k in first})
        if self.deterministic or self._rng_state is None:
            actions = self._forward(batch)
        else:
            with th.random.fork_rng(devices=[]):
                th.set_rng_state(self._rng_state)
                actions = self._forward(batch)
                self._rng_state = th.get_rng_state()
        space = self.model.action_space
        if isinstance(space, spaces.Box):  # as SB3's predict: clipped to the bounds
            actions = np.clip(actions.reshape(len(agents), *space.shape), space.low, space.high)
        if self._turn_rate is not None:
            turns = vector_to_turn(actions, batch["state"], self._turn_rate)
            return {a: turns[i] for i, a in enumerate(agents)}
        if isinstance(space, spaces.Box):
            actions = actions.astype(np.float32)
            return {a: actions[i].copy() for i, a in enumerate(agents)}
        actions = np.asarray(actions).reshape(len(agents), -1)
        if isinstance(space, spaces.Discrete):
            return {a: int(actions[i, 0]) for i, a in enumerate(agents)}
        return {a: actions[i].copy() for i, a in enumerate(agents)}


def load_policy(
    path: str,
    deterministic: bool = True,
    algorithm: Any = "PPO",
    device: str = "cpu",
    torch_threads: int | None = 1,
) -> LearnedPolicy:
    """Load a checkpoint saved by mrcov (``model.save`` / ``agents.learning.checkpoint.save_checkpoint``)
    as a ``Policy``.

    A checkpoint is SB3's zip (network weights, optimiser state, hyper-parameters as JSON) plus
    ``mrcov.json``, a plain-JSON description of what SB3 would otherwise unpickle: the spaces,
    the policy and extractor classes by name, the policy kwargs (net_arch, observation pools...)
    and the schedules. Loading executes nothing from the file (``agents.learning.checkpoint``): a file
    without the description, or one that names a class mrcov does not build, is refused with a
    ``ValueError``.

    ``algorithm``: the class to build, ``"PPO"`` or ``"RegularisedPPO"`` (they act the same).
    ``torch_threads``: sets torch's process-wide thread count (None: leave it). One thread is
    right for one env's handful of robots: on a 2-core machine torch's default threads spin-wait
    against the env and evaluation ran ~18x slower (measured: 162 s vs 8.8 s an episode).
    """
    if torch_threads is not None:
        th.set_num_threads(int(torch_threads))
    model = load_checkpoint(path, device=device, algorithm=algorithm)
    return LearnedPolicy(model, deterministic=deterministic)
