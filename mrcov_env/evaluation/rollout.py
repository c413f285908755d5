"""The one episode loop of the project: :func:`evaluate` runs any
:class:`~mrcov_env.evaluation.policy.Policy` through ``env.reset`` / ``env.step`` only and
records each episode's metrics (:class:`~mrcov_env.evaluation.metrics.EpisodeRecorder`).

Evaluation, the thesis's experiments and the imitation data (``agents.learning.imitation``: demonstrations
and DAgger's relabelled states, recorded by a policy that wraps the teacher) all go through it, so
seeding, the episode's end and the metrics are the same for every use.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from tqdm.auto import tqdm

from mrcov_env.evaluation.metrics import EpisodeRecorder, EpisodeResult
from mrcov_env.evaluation.policy import Policy, observed_scenario
from mrcov_env.presets import scenario_label
from mrcov_env.scenario import Scenario

__all__ = ["evaluate"]


def _policy_name(policy: Any) -> str:
    name = getattr(policy, "name", None)
    return name if isinstance(name, str) and name else type(policy).__name__


def _scenario_name(scenario: str | Scenario, overrides: Mapping[str, Any]) -> str:
    base = scenario_label(scenario)
    if overrides:
        base += "[" + ",".join(f"{k}={v}" for k, v in overrides.items()) + "]"
    return base


def evaluate(
    policy: Policy,
    scenario: str | Scenario,
    seeds: Iterable[int | None],
    *,
    overrides: Mapping[str, Any] | None = None,
    progress: bool = False,
    record_video: bool | Iterable[int] = False,
    video_every: int = 5,
    policy_name: str | None = None,
    scenario_name: str | None = None,
    step_limit: int | None = None,
) -> list[EpisodeResult]:
    """Run ``policy`` on ``scenario`` once per seed, through ``env.reset`` / ``env.step`` only.

    ``scenario`` is a preset name or a :class:`~mrcov_env.Scenario`; ``overrides`` are Scenario
    fields passed to :func:`mrcov_env.parallel_env`. Per seed: ``obs, _ = env.reset(seed=seed)``,
    ``policy.reset(env, seed)``, then ``env.step(policy.act(obs, env.unwrapped.world))`` until no
    agent is left (goal reached or ``max_steps``) or ``step_limit`` steps are done (a cut of the
    rollout, not of the scenario: the robots still observe the scenario's time left; such an
    episode is not ``terminated``).

    ``record_video``: True keeps ``rgb_array`` frames of every episode, or give the seeds to
    record; frames are kept at step 0, every ``video_every``-th step and the last step
    (a 300 x 300 map gives ~1 MB frames: keep ``video_every`` large for long episodes).
    ``policy_name`` defaults to ``policy.name`` or the class name; ``scenario_name`` to the preset
    name (with the overrides in brackets), which is how :func:`summarise` groups results.
    ``progress``: tqdm bars over the episodes and each episode's steps (on stderr).
    """
    from mrcov_env.mrcov_v0 import parallel_env

    overrides = dict(overrides or {})
    seeds = list(seeds)
    if video_every < 1:
        raise ValueError(f"video_every = {video_every!r} is invalid: expected an integer >= 1")
    if isinstance(record_video, bool):
        video_seeds = set(seeds) if record_video else set()
    else:
        video_seeds = set(record_video)
    pname = policy_name or _policy_name(policy)
    sname = scenario_name or _scenario_name(scenario, overrides)
    env = parallel_env(observed_scenario(policy, scenario, overrides),
                       render_mode="rgb_array" if video_seeds else None)  # fmt: skip
    cfg = env.unwrapped.scenario
    limit = cfg.max_steps if step_limit is None else min(step_limit, cfg.max_steps)
    bar = tqdm(
        total=len(seeds),
        desc=f"{pname} on {sname}",
        unit="ep",
        position=0,
        leave=True,
        disable=not progress,
    )
    results = []
    try:
        for seed in seeds:
            with tqdm(
                total=limit,
                desc=f"seed {seed}",
                unit="step",
                position=1,
                leave=False,
                disable=not progress,
            ) as steps:
                result = _episode(
                    env,
                    policy,
                    seed,
                    pname,
                    sname,
                    seed in video_seeds,
                    video_every,
                    step_limit,
                    steps.update,
                )
            results.append(result)
            bar.set_postfix(coverage=f"{result.final_coverage:.3f}")
            bar.update()
    finally:
        bar.close()
        env.close()
    return results


def _episode(
    env,
    policy: Policy,
    seed: int | None,
    pname: str,
    sname: str,
    video: bool,
    video_every: int,
    step_limit: int | None,
    after_step: Callable[[], Any],
) -> EpisodeResult:
    t0 = time.perf_counter()
    world = env.unwrapped.world
    cfg = env.unwrapped.scenario
    obs, _ = env.reset(seed=seed)
    policy.reset(env, seed)
    recorder = EpisodeRecorder(world, cfg.n_robots)
    recorder.record()
    frames, frame_steps = [], []
    if video:
        frames.append(env.render())
        frame_steps.append(0)
    limit = float("inf") if step_limit is None else step_limit
    terminated = False
    t = 0
    while env.agents and t < limit:
        obs, _, terms, _, _ = env.step(policy.act(obs, world))
        t += 1
        terminated = any(terms.values())
        recorder.record()
        after_step()
        if video and (t % video_every == 0 or not env.agents or t >= limit):
            frames.append(env.render())
            frame_steps.append(t)
    return recorder.result(
        policy=pname,
        scenario=sname,
        seed=seed,
        config=cfg,
        steps=t,
        terminated=terminated,
        wall_time=time.perf_counter() - t0,
        frames=tuple(frames) if video else None,
        frame_steps=tuple(frame_steps) if video else None,
    )
