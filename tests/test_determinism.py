"""Same seed, same episode, in any process: a rollout digest computed here and in a fresh
interpreter with another ``PYTHONHASHSEED`` must agree. Run this file as a script with
``--digest`` to print the digest (the subprocess half of the test)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import mrcov_env
from mrcov_env.wrappers.centralised import CentralisedCoverageEnv

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(width=40, height=40, n_mines=5, max_steps=20, obs_local_size=16, obs_global_size=8)

DIGEST_CASES = [
    dict(
        n_robots=3,
        width=64,
        height=48,
        start_positions="random",
        start_jitter=2.0,
        n_mines=30,
        mine_layout="clustered",
        sensor="sector",
        reward_mode="individual",
        obstacles=((20.0, 20.0, 5.0), (50.0, 30.0, 4.0)),
        collision_distance=6.0,
        max_steps=40,
        obs_local_size=16,
        obs_global_size=16,
    ),
    dict(n_robots=2, kinematics="holonomic", **TINY),
    dict(n_robots=2, speed_control=True, goal_coverage=0.3, **TINY),
]


def rollout_digest() -> str:
    """sha256 of everything seeded rollouts produce: observations (bytes), rewards (repr), flags,
    infos and a rendered frame, for the ParallelEnv on a few scenarios and the Gymnasium env."""
    h = hashlib.sha256()
    for kw in DIGEST_CASES:
        env = mrcov_env.parallel_env("thesis-multi5", render_mode="rgb_array", **kw)
        rng = np.random.default_rng(1234)
        for episode in range(2):
            # The second episode continues the generator: reset() without a seed is covered too.
            obs, infos = env.reset(seed=7) if episode == 0 else env.reset()
            _feed(h, obs, infos)
            for _ in range(60):
                if not env.agents:
                    break
                acts = {
                    a: rng.uniform(-1.2, 1.2, env.action_space(a).shape).astype(np.float32)
                    for a in env.agents
                }
                obs, rew, term, trunc, infos = env.step(acts)
                _feed(h, obs, infos)
                h.update(repr(sorted(rew.items())).encode())
                h.update(repr((sorted(term.items()), sorted(trunc.items()))).encode())
        h.update(env.render().tobytes())
        h.update(env.state().tobytes())
        env.close()
    genv = CentralisedCoverageEnv(n_robots=3, **TINY)
    genv.action_space.seed(5)
    obs, info = genv.reset(seed=3)
    for _ in range(30):
        obs, r, term, trunc, info = genv.step(genv.action_space.sample())
        h.update(b"".join(obs[k].tobytes() for k in sorted(obs)))
        h.update(repr((r, term, trunc, sorted(info.items()))).encode())
        if term or trunc:
            obs, info = genv.reset()
    return h.hexdigest()


def _feed(h, obs: dict, infos: dict) -> None:
    for agent in sorted(obs):
        for key in sorted(obs[agent]):
            h.update(agent.encode() + key.encode() + obs[agent][key].tobytes())
    h.update(repr(sorted((a, sorted(i.items())) for a, i in infos.items())).encode())


def test_rollout_identical_across_processes_and_hash_seeds():
    procs = []
    for hash_seed in ("0", "12345"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--digest"]
        procs.append(
            subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        )
    here = rollout_digest()  # while the subprocesses run
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err.decode()[-2000:]
        outs.append(out.decode().strip().splitlines()[-1])
    assert outs[0] == outs[1] == here
    assert rollout_digest() == here  # and again in this process: no hidden global state


if __name__ == "__main__" and "--digest" in sys.argv:
    print(rollout_digest())


def test_reward_weights_change_the_rewards_and_never_the_world():
    """Training may weight the rewards differently (``--set reward_mine=10``) and still be compared
    with the controllers on the same worlds: the weights enter no draw of the seeded generator and
    no step of the world, so a controller's episode is the same under any weights."""
    import baselines
    from mrcov_env.evaluation import evaluate

    base = dict(mrcov_env.get_scenario("clustered-5").to_dict(), max_steps=120, start_jitter=5.0)
    plain = mrcov_env.Scenario(**base)
    weighted = plain.replace(reward_mine=10.0, reward_explore=0.5, penalty_time=0.2)
    runs = []
    for scenario in (plain, weighted):
        res = evaluate(baselines.make_policy("vig"), scenario, [3, 4], policy_name="vig")
        runs.append([(r.steps, r.t50, r.mines_at_100, r.coverage_at_200, r.total_distance,
                      r.final_coverage) for r in res])  # fmt: skip
    assert runs[0] == runs[1]
    env = mrcov_env.parallel_env(weighted)
    obs, _ = env.reset(seed=3)
    twin = mrcov_env.parallel_env(plain)
    twin_obs, _ = twin.reset(seed=3)
    rewards = []
    for _ in range(30):
        actions = {a: np.float32([0.3]) for a in env.agents}
        obs, rew, *_ = env.step(actions)
        twin_obs, twin_rew, *_ = twin.step(actions)
        assert all(np.array_equal(obs[a]["global"], twin_obs[a]["global"]) for a in env.agents)
        rewards.append((rew["robot_0"], twin_rew["robot_0"]))
    assert any(a != b for a, b in rewards)  # the weights do reach the rewards
