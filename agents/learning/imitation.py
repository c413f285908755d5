"""Imitation: record any ``Policy`` (e.g. a scripted controller from ``baselines``) through the env
API -- alone (behaviour cloning) or mixed with a learner and relabelled by it (DAgger's data,
``collect_labelled``) -- then fit a PPO policy's actor to the (observation, action) pairs.

Only the actor is trained (features extractor, policy MLP, action head). By default the Gaussian's
``log_std`` is left alone: demonstrations from a deterministic controller would drive it towards
zero, and PPO would then start with no exploration. The loss is the negative log-likelihood of the
demonstrated actions (``loss="nll"``; with a frozen ``log_std`` that is a per-dimension weighted MSE)
or the MSE of the distribution's mean (``loss="mse"``, Box actions only). Demonstrated actions are
clipped to the action space's bounds, as the env clips them.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import zipfile
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces

from agents.learning.ppo import actor_parameters
from mrcov_env.evaluation import evaluate
from mrcov_env.untrusted import UntrustedInputError, npy_header, read_regular, shorten

__all__ = ["Demonstrations", "collect_demonstrations", "collect_labelled", "pretrain_bc"]


@dataclasses.dataclass
class Demonstrations:
    """(observation, action) pairs, one per robot and recorded step.

    ``observations``: ``{key: (M, *shape)}``; ``actions``: ``(M, *action_shape)`` (clipped, float32 for
    Box spaces, int64 for Discrete); ``episode``: ``(M,)`` index into ``episodes``, one dict per
    episode with its ``seed``, ``steps``, ``coverage``, ``mines_found``.
    """

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    episode: np.ndarray
    episodes: list[dict]

    def __len__(self) -> int:
        return len(self.actions)

    def __add__(self, other: Demonstrations) -> Demonstrations:
        """Both sets in one (DAgger's aggregation); ``other``'s episodes are numbered after ours."""
        return Demonstrations(
            {k: np.concatenate([v, other.observations[k]]) for k, v in self.observations.items()},
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.episode, other.episode + len(self.episodes)]),
            self.episodes + other.episodes,
        )

    def save(self, path) -> None:
        """``np.savez_compressed``; :meth:`load` reads it back."""
        arrays = {f"obs_{k}": v for k, v in self.observations.items()}
        np.savez_compressed(
            path,
            actions=self.actions,
            episode=self.episode,
            episodes=np.array(json.dumps(self.episodes, default=_plain)),
            **arrays,
        )

    @classmethod
    def load(cls, path) -> Demonstrations:
        """The demonstrations :meth:`save` wrote, read as untrusted input: a regular file of at
        most ``MAX_DEMONSTRATION_BYTES``, every array's header checked against its member's
        size before it is allocated, no pickles, the episodes as JSON (or, from files written
        before, a Python literal)."""
        where = f"demonstrations {shorten(str(path), 200)}"
        raw = read_regular(path, "demonstrations", MAX_DEMONSTRATION_BYTES)
        try:
            with zipfile.ZipFile(io.BytesIO(raw)) as archive:
                for info in archive.infolist():
                    with archive.open(info) as member:
                        shape, _, dtype = npy_header(member, f"{where}: {info.filename!r}")
                    if math.prod(shape) * dtype.itemsize > info.file_size:
                        raise UntrustedInputError(
                            f"{where}: {info.filename!r} claims shape {shorten(shape)} of "
                            f"{dtype}, more than its {info.file_size:,} bytes hold"
                        )
            with np.load(io.BytesIO(raw), allow_pickle=False) as f:
                obs = {k[4:]: f[k] for k in f.files if k.startswith("obs_")}
                text = str(f["episodes"])
                actions, episode = f["actions"], f["episode"]
        except (zipfile.BadZipFile, KeyError, OSError, EOFError) as exc:
            raise UntrustedInputError(
                f"{where}: not a demonstrations file ({shorten(str(exc), 100)})"
            ) from None
        return cls(obs, actions, episode, _episodes(text, where))


MAX_DEMONSTRATION_BYTES = 8 << 30  # DAgger's aggregate of a long run is a few hundred MB


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else str(value)


def _episodes(text: str, where: str) -> list[dict]:
    import ast

    if len(text) > 1 << 24:  # one small dict an episode
        raise UntrustedInputError(f"{where}: its episodes are {len(text):,} characters of text")
    try:
        episodes = json.loads(text)
    except json.JSONDecodeError:
        try:
            episodes = ast.literal_eval(text)  # files written before the episodes were JSON
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            episodes = None
    except RecursionError:
        episodes = None
    if not (isinstance(episodes, list) and all(isinstance(e, dict) for e in episodes)):
        raise UntrustedInputError(f"{where}: its episodes are not a list of dicts")
    return episodes


def _as_action(space: spaces.Space, agent: str, action: Any) -> np.ndarray:
    if isinstance(space, spaces.Box):
        a = np.asarray(action, np.float32).reshape(space.shape)
        return np.clip(a, space.low, space.high)
    if isinstance(space, spaces.Discrete):
        return np.asarray(int(np.asarray(action).item()), np.int64)
    raise TypeError(f"{agent}: demonstrations support Box and Discrete actions, not {space}")


class _Labeller:
    """The policy :func:`collect_labelled` rolls out: every robot executes the teacher's action with
    probability ``beta``, the learner's otherwise, and each ``stride``-th step's observations are
    recorded with the teacher's actions as labels."""

    def __init__(self, teacher, learner, beta: float, rng, stride: int, transform) -> None:
        self.teacher, self.learner, self.beta, self.rng = teacher, learner, beta, rng
        self.stride, self.transform = stride, transform
        self.episode, self.step = -1, 0
        self.space: spaces.Space | None = None
        self.keys: list[str] = []
        self.obs_parts: dict[str, list[np.ndarray]] = {}  # by key, filled as steps are recorded
        self.act_parts: list[np.ndarray] = []
        self.ep_parts: list[np.ndarray] = []

    def reset(self, env: Any, seed: int | None) -> None:
        if self.space is None:
            self.space = env.action_space(env.possible_agents[0])
            self.keys = list(env.observation_space(env.possible_agents[0]).spaces)
        self.teacher.reset(env, seed)
        if self.learner is not None:
            self.learner.reset(env, seed)
        self.episode += 1
        self.step = 0

    def act(self, obs: dict, world: Any) -> dict:
        labels = self.teacher.act(obs, world)
        live = list(obs)
        actions = labels
        if self.learner is not None and self.beta < 1.0:
            own = self.learner.act(obs, world)
            keep = self.rng.random(len(live)) < self.beta
            actions = {a: labels[a] if keep[i] else own[a] for i, a in enumerate(live)}
        if self.step % self.stride == 0:
            batch = {k: np.stack([obs[a][k] for a in live]) for k in self.keys}
            if self.transform is not None:
                batch = self.transform(batch)  # may add keys (the learner's view)
            for k, v in batch.items():
                self.obs_parts.setdefault(k, []).append(v)
            self.act_parts.append(np.stack([_as_action(self.space, a, labels[a]) for a in live]))
            self.ep_parts.append(np.full(len(live), self.episode, np.int64))
        self.step += 1
        return actions


def collect_labelled(
    teacher: Any,
    scenario: Any = "thesis-multi5",
    seeds: Iterable[int] = (0,),
    overrides: dict | None = None,
    *,
    learner: Any = None,
    beta: float = 1.0,
    max_steps: int | None = None,
    stride: int = 1,
    rng_seed: int = 0,
    transform: Callable[[dict], dict] | None = None,
) -> Demonstrations:
    """Roll out a mixture of ``teacher`` and ``learner`` and label every visited state with the
    teacher's action on that same state (DAgger's data; with no learner, plain demonstrations).

    At every step the teacher acts on the current observations and world; each live robot then
    executes the teacher's action with probability ``beta`` and the learner's otherwise (drawn from
    ``numpy.random.default_rng(rng_seed)``), while the recorded label is always the teacher's.
    ``max_steps`` ends an episode early (the states after it are not needed); ``stride=k`` records
    every k-th step; ``transform`` maps each recorded step's ``{key: (robots, ...)}`` batch (e.g.
    ``LearnedPolicy.view``, the learner's view of the env's batch). Each episode's record has its
    ``seed``, ``steps``, final ``coverage``,
    ``coverage_200`` (None if it ended sooner without covering the map) and ``mines_found``.
    The episodes run through ``mrcov_env.evaluation.evaluate``, the rollout of every evaluation.
    """
    if stride < 1:
        raise ValueError(f"stride = {stride!r}: expected an integer >= 1")
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta = {beta!r}: expected a probability in [0, 1]")
    if learner is None and beta < 1.0:
        raise ValueError("beta < 1 needs a learner to mix with the teacher")
    rng = np.random.default_rng(rng_seed)
    labeller = _Labeller(teacher, learner, beta, rng, stride, transform)
    results = evaluate(labeller, scenario, seeds, overrides=overrides, step_limit=max_steps)
    if not labeller.act_parts:
        raise ValueError("no demonstrations recorded: seeds is empty")
    episodes = [
        {
            "seed": r.seed,
            "steps": r.steps,
            "coverage": r.final_coverage,
            "coverage_200": r.coverage_at_200,
            "mines_found": r.mines_found,
        }
        for r in results
    ]
    return Demonstrations(
        {k: np.concatenate(v) for k, v in labeller.obs_parts.items()},
        np.concatenate(labeller.act_parts),
        np.concatenate(labeller.ep_parts),
        episodes,
    )


def collect_demonstrations(
    policy: Any,
    scenario: Any = "thesis-multi5",
    seeds: Iterable[int] = (0,),
    overrides: dict | None = None,
    stride: int = 1,
    max_steps: int | None = None,
) -> Demonstrations:
    """Run ``policy`` (``reset(env, seed)``, ``act(observations, world)``) for one episode per seed
    through ``mrcov_env.parallel_env(scenario, **overrides)`` and record every live robot's
    observation and action; ``stride=k`` keeps every k-th step (the episode still runs in full
    unless ``max_steps`` ends it)."""
    return collect_labelled(policy, scenario, seeds, overrides, stride=stride, max_steps=max_steps)


def pretrain_bc(
    model: Any,
    demos: Demonstrations,
    epochs: int = 10,
    batch_size: int = 256,
    lr: float = 1e-3,
    loss: str = "nll",
    train_std: bool = False,
    seed: int | None = 0,
    final_lr: float | None = None,
) -> list[float]:
    """Fit ``model.policy``'s actor to ``demos``; returns the mean loss of each epoch.

    ``loss``: ``"nll"`` (maximise the log-likelihood of the demonstrated actions) or ``"mse"``
    (squared error of the distribution's mean; Box actions only). ``train_std``: also fit the
    Gaussian's ``log_std`` (off by default, see the module docstring). Minibatches are shuffled
    with ``numpy.random.default_rng(seed)``. ``final_lr``: anneal the learning rate from ``lr`` to
    it (cosine) over the fit.
    """
    if loss not in ("nll", "mse"):
        raise ValueError(f"loss = {loss!r}: expected 'nll' or 'mse'")
    if len(demos) == 0:
        raise ValueError("demos is empty")
    policy = model.policy
    space = policy.action_space
    if loss == "mse" and not isinstance(space, spaces.Box):
        raise ValueError(f"loss='mse' needs Box actions, the model has {space}")
    params = actor_parameters(policy, with_std=train_std)
    optim = th.optim.Adam(params, lr=lr)
    steps = epochs * -(-len(demos) // batch_size)
    decay = None
    if final_lr is not None:  # cosine from lr to final_lr over the whole fit
        decay = th.optim.lr_scheduler.CosineAnnealingLR(optim, T_max=steps, eta_min=final_lr)
    device = policy.device
    if isinstance(space, spaces.Box):
        if demos.actions.shape[1:] != space.shape:
            raise ValueError(
                f"the demonstrations' actions have shape {demos.actions.shape[1:]}, the model acts "
                f"in {space} (direction-vector models need mrcov_env.actions.turn_to_vector labels)"
            )
        targets = np.clip(demos.actions.astype(np.float32), space.low, space.high)
        targets = targets.reshape(len(demos), -1)
    else:
        targets = demos.actions.astype(np.int64).reshape(len(demos))
    rng = np.random.default_rng(seed)
    curve: list[float] = []
    policy.set_training_mode(True)
    try:
        for _ in range(epochs):
            order = rng.permutation(len(demos))
            total, count = 0.0, 0
            for start in range(0, len(order), batch_size):
                idx = order[start : start + batch_size]
                obs = {
                    k: th.as_tensor(v[idx], device=device) for k, v in demos.observations.items()
                }
                target = th.as_tensor(targets[idx], device=device)
                dist = policy.get_distribution(obs)
                if loss == "nll":
                    value = -dist.log_prob(target).mean()
                else:
                    mean = dist.get_actions(deterministic=True).reshape(target.shape)
                    value = th.nn.functional.mse_loss(mean, target)
                optim.zero_grad()
                value.backward()
                th.nn.utils.clip_grad_norm_(params, 1.0)
                optim.step()
                if decay is not None:
                    decay.step()
                total += float(value.detach()) * len(idx)
                count += len(idx)
            curve.append(total / count)
    finally:
        policy.set_training_mode(False)
    return curve
