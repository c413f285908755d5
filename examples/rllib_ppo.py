"""Multi-agent PPO on mrcov with RLlib (Ray): one policy shared by every robot.

    pip install -e ".[rllib]"
    python examples/rllib_ppo.py --small --iterations 2   # local smoke run, ~20 s on 2 cores
    python examples/rllib_ppo.py --iterations 200 --set n_robots=10 --num-env-runners 4

On a Ray cluster (mrcov[rllib] installed on every node): `ray start --head` on the head node,
`ray start --address HEAD_IP:6379` on the others, then on the head node

    python examples/rllib_ppo.py --address auto --num-env-runners 32 --iterations 500 --out /mnt/ckpt

The same script: only where the env runners (and learners) run changes. Prints one row per
iteration (env steps, mean episode return summed over robots, team coverage at episode end) and
saves an RLlib checkpoint under --out. To resume or evaluate it: `register_env(ENV_NAME,
env_creator)` (from this file), then `ray.rllib.algorithms.algorithm.Algorithm.from_checkpoint(out)`;
the policy alone: `RLModule.from_checkpoint(out / "learner_group/learner/rl_module/shared")`.

Stack: RLlib's new API stack (RLModule + Learner + EnvRunner, the default since Ray 2.40). Its
default encoders (the PPO catalog) take a 1-D Box or a single image Box, not mrcov's
``Dict(local=uint8 image, global=uint8 image, state=float32 vector)``, and RLlib's
FlattenObservations connector would feed raw 0..255 pixels (35,847 of them at the default sizes)
to an MLP. So this script ships a small custom ``TorchRLModule`` (``SharedCoverageModule``): a
three-conv CNN per image key (pixels / 255 inside the module, so env runners send uint8),
an MLP for ``state``, a shared trunk, a diagonal-Gaussian policy head and a value head. The
environment is PettingZoo's ParallelEnv wrapped with RLlib's ``ParallelPettingZooEnv``, unchanged.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Any

ENV_NAME = "mrcov_rllib"
POLICY_ID = "shared"

# --small: a map and observations small enough for a smoke run on a laptop (a few seconds per
# iteration); --set KEY=VALUE still applies on top.
SMALL_OVERRIDES: dict[str, Any] = {
    "width": 80,
    "height": 80,
    "n_robots": 3,
    "n_mines": 40,
    "obs_local_size": 16,
    "obs_global_size": 8,
    "max_steps": 50,
}
SMALL_TRAINING = {"train_batch_size": 300, "minibatch_size": 150, "num_epochs": 2}
FULL_TRAINING = {"train_batch_size": 4000, "minibatch_size": 1000, "num_epochs": 5}


def _assignment(text: str) -> tuple[str, Any]:
    from mrcov_cli.args import parse_assignment

    try:
        return parse_assignment(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rllib_ppo.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenario",
        default="thesis-multi5",
        help="mrcov scenario preset (mrcov_env.SCENARIOS) (default: %(default)s)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        type=_assignment,
        default=[],
        metavar="KEY=VALUE",
        help="override a Scenario field, e.g. --set n_robots=10 --set max_steps=500; "
        "repeatable, applied after --small",
    )
    p.add_argument(
        "--small",
        action="store_true",
        help="smoke-run sizes: "
        + ", ".join(f"{k}={v}" for k, v in SMALL_OVERRIDES.items())
        + "; train batch {train_batch_size} env steps, minibatch {minibatch_size}, "
        "{num_epochs} epochs".format(**SMALL_TRAINING),
    )
    p.add_argument(
        "--iterations", type=int, default=10, help="training iterations (default: %(default)s)"
    )
    p.add_argument(
        "--num-env-runners",
        type=int,
        default=0,
        help="remote env-runner actors that collect samples in parallel; 0 samples in the "
        "driver process (default: %(default)s; on a cluster use about one per CPU)",
    )
    p.add_argument(
        "--num-envs-per-env-runner",
        type=int,
        default=1,
        help="environment copies stepped together by each env runner (default: %(default)s)",
    )
    p.add_argument(
        "--num-learners",
        type=int,
        default=0,
        help="remote learner actors (data-parallel SGD); 0 updates in the driver process "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--num-gpus-per-learner",
        type=float,
        default=0.0,
        help="GPUs for each learner (with --num-learners 0: for the local learner) "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--train-batch-size",
        type=int,
        default=None,
        help="env steps per iteration and learner (each env step gives one sample per robot) "
        f"(default: {FULL_TRAINING['train_batch_size']}, "
        f"{SMALL_TRAINING['train_batch_size']} with --small)",
    )
    p.add_argument(
        "--minibatch-size",
        type=int,
        default=None,
        help=f"SGD minibatch (default: {FULL_TRAINING['minibatch_size']}, "
        f"{SMALL_TRAINING['minibatch_size']} with --small)",
    )
    p.add_argument(
        "--num-epochs",
        type=int,
        default=None,
        help=f"SGD passes over each train batch (default: {FULL_TRAINING['num_epochs']}, "
        f"{SMALL_TRAINING['num_epochs']} with --small)",
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch threads in the driver process, which runs the local env runner (with "
        "--num-env-runners 0) and the local learner (with --num-learners 0); 0 keeps torch's "
        "default (one per core). 1 is fastest for per-step inference of this small CNN and on a "
        "busy machine (measured 1 s against 45 s per --small iteration on 2 loaded cores); raise "
        "it when a local learner trains big batches on an idle many-core machine. Remote actors "
        "get one thread per CPU that Ray assigns them (default: %(default)s)",
    )
    p.add_argument("--lr", type=float, default=3e-4, help="learning rate (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="RLlib seed (default: %(default)s)")
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join: 'auto' on a node of a cluster started with `ray start`, or "
        "'ray://HOST:10001' for Ray Client; default: start a local Ray instance",
    )
    p.add_argument(
        "--num-cpus",
        type=int,
        default=None,
        help="CPUs for the local Ray instance (ignored with --address) (default: all)",
    )
    p.add_argument(
        "--out",
        default="runs/rllib_ppo",
        help="directory for the final RLlib checkpoint (default: %(default)s); on a multi-node "
        "cluster give a path on the head node or shared storage",
    )
    return p


# ---------------------------------------------------------------------------------------------
# Environment


def env_creator(env_config: dict) -> Any:
    """RLlib env factory: ``{"scenario": name, "overrides": {...}}`` -> MultiAgentEnv."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import mrcov_env

    cfg = dict(env_config)
    return ParallelPettingZooEnv(
        mrcov_env.parallel_env(cfg.get("scenario", "thesis-multi5"), **cfg.get("overrides", {}))
    )


def policy_mapping_fn(agent_id, episode=None, **kwargs) -> str:
    """Every robot acts with (and trains) the same policy."""
    return POLICY_ID


# ---------------------------------------------------------------------------------------------
# RLlib pieces (defined lazily so that `--help` and importing this file need no Ray).


def _rllib_classes():
    import torch
    from ray.rllib.callbacks.callbacks import RLlibCallback
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.distribution.torch.torch_distribution import TorchDiagGaussian
    from ray.rllib.core.rl_module.apis import ValueFunctionAPI
    from ray.rllib.core.rl_module.torch import TorchRLModule
    from torch import nn

    def image_cnn(channels: int, size: int, out: int) -> nn.Sequential:
        """3x3 convs (16, 32, 32), stride 2 while the side stays >= 4, pool to 4x4, linear."""
        n_down = max(0, min(3, int(math.floor(math.log2(max(size, 1) / 4)))))
        layers: list[nn.Module] = []
        c = channels
        for j, width in enumerate((16, 32, 32)):
            layers += [nn.Conv2d(c, width, 3, stride=2 if j < n_down else 1, padding=1), nn.ReLU()]
            c = width
        layers += [nn.AdaptiveAvgPool2d(4), nn.Flatten(), nn.Linear(c * 16, out), nn.ReLU()]
        return nn.Sequential(*layers)

    class SharedCoverageModule(TorchRLModule, ValueFunctionAPI):
        """CNN per image key + MLP for ``state`` -> shared trunk -> Gaussian policy and value.

        ``model_config``: ``image_features`` (128), ``state_features`` (64), ``hidden`` (128).
        """

        def setup(self):
            cfg = self.model_config or {}
            spaces = self.observation_space.spaces
            branches, total = {}, 0
            self.image_keys = []
            for key, space in spaces.items():
                if len(space.shape) == 3:
                    c, h, w = space.shape
                    feat = int(cfg.get("image_features", 128))
                    branches[key] = image_cnn(c, min(h, w), feat)
                    self.image_keys.append(key)
                else:
                    feat = int(cfg.get("state_features", 64))
                    branches[key] = nn.Sequential(nn.Linear(space.shape[0], feat), nn.ReLU())
                total += feat
            self.branches = nn.ModuleDict(branches)
            hidden = int(cfg.get("hidden", 128))
            self.trunk = nn.Sequential(nn.Linear(total, hidden), nn.ReLU())
            act_dim = int(math.prod(self.action_space.shape))
            self.pi = nn.Linear(hidden, 2 * act_dim)  # mean and log-std per action dimension
            self.vf = nn.Linear(hidden, 1)
            nn.init.orthogonal_(self.pi.weight, 0.01)
            nn.init.zeros_(self.pi.bias)
            self.action_dist_cls = TorchDiagGaussian

        def _embed(self, obs: dict) -> torch.Tensor:
            parts = []
            for key, branch in self.branches.items():
                x = obs[key].float()
                if key in self.image_keys:
                    x = x / 255.0
                parts.append(branch(x))
            return self.trunk(torch.cat(parts, dim=-1))

        def _forward(self, batch, **kwargs):
            return {Columns.ACTION_DIST_INPUTS: self.pi(self._embed(batch[Columns.OBS]))}

        def _forward_train(self, batch, **kwargs):
            emb = self._embed(batch[Columns.OBS])
            return {Columns.ACTION_DIST_INPUTS: self.pi(emb), Columns.EMBEDDINGS: emb}

        def compute_values(self, batch, embeddings=None):
            if embeddings is None:
                embeddings = self._embed(batch[Columns.OBS])
            return self.vf(embeddings).squeeze(-1)

    class CoverageCallback(RLlibCallback):
        """Logs team coverage and mines found at each episode's end (from the env's infos),
        smoothed over the same last-episodes window as RLlib's ``episode_return_mean``."""

        def on_episode_end(self, *, episode, env_runner=None, metrics_logger=None, **kwargs):
            if metrics_logger is None:
                return
            info = next((v for v in episode.get_infos(-1).values() if v), None)
            if not isinstance(info, dict) or "coverage" not in info:
                return
            window = 100
            if env_runner is not None:  # RLlib splits its window across the env runners
                cfg = env_runner.config
                window = max(
                    1,
                    math.ceil(cfg.metrics_num_episodes_for_smoothing / (cfg.num_env_runners or 1)),
                )
            for key, value in (
                ("team_coverage", info["coverage"]),
                ("mines_found", info["mines_found"]),
            ):
                metrics_logger.log_value(key, float(value), reduce="mean", window=window)

    return SharedCoverageModule, CoverageCallback


def build_config(args: argparse.Namespace):
    """The PPOConfig this script trains (exposed for tests and for tuning with Ray Tune)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    module_cls, callback_cls = _rllib_classes()
    overrides = {**(SMALL_OVERRIDES if args.small else {}), **dict(args.overrides)}
    defaults = SMALL_TRAINING if args.small else FULL_TRAINING
    train_batch = args.train_batch_size or defaults["train_batch_size"]
    minibatch = min(args.minibatch_size or defaults["minibatch_size"], train_batch)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": args.scenario, "overrides": overrides})
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=policy_mapping_fn)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={POLICY_ID: RLModuleSpec(module_class=module_cls)}
            )
        )
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_env_runner,
        )
        .learners(num_learners=args.num_learners, num_gpus_per_learner=args.num_gpus_per_learner)
        .training(
            train_batch_size_per_learner=train_batch,
            minibatch_size=minibatch,
            num_epochs=args.num_epochs or defaults["num_epochs"],
            lr=args.lr,
            gamma=0.99,
            lambda_=0.95,
            clip_param=0.2,
            entropy_coeff=0.0,
        )
        .callbacks(callback_cls)
        .debugging(seed=args.seed)
    )


def _row(it: int, result: dict) -> dict:
    from ray.rllib.utils.metrics import (
        ENV_RUNNER_RESULTS,
        EPISODE_RETURN_MEAN,
        NUM_ENV_STEPS_SAMPLED_LIFETIME,
        NUM_EPISODES_LIFETIME,
    )

    runners = result.get(ENV_RUNNER_RESULTS, {})
    steps = result.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, runners.get(NUM_ENV_STEPS_SAMPLED_LIFETIME))

    def num(v):
        return float(v) if v is not None and not (isinstance(v, float) and math.isnan(v)) else None

    return {
        "iteration": it,
        "env_steps": int(steps) if steps is not None else None,
        "episodes": int(runners.get(NUM_EPISODES_LIFETIME, 0) or 0),
        "episode_return_mean": num(runners.get(EPISODE_RETURN_MEAN)),
        "team_coverage": num(runners.get("team_coverage")),
        "mines_found": num(runners.get("mines_found")),
        "time_s": float(result.get("time_this_iter_s", 0.0)),
    }


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> dict:
    """Train and checkpoint; returns ``{"rows": [...], "checkpoint": path, "config": ...}``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.iterations < 1:
        parser.error("--iterations must be >= 1")
    import mrcov_env

    overrides = {**(SMALL_OVERRIDES if args.small else {}), **dict(args.overrides)}
    try:  # fail fast, before Ray starts, on a bad scenario name or override
        mrcov_env.parallel_env(args.scenario, **overrides).close()
    except (ValueError, TypeError) as exc:
        parser.error(str(exc))
    try:
        import ray
        from ray.tune.registry import register_env
    except ImportError:
        parser.exit(2, f"{parser.prog}: error: needs Ray RLlib: pip install -e '.[rllib]'\n")

    if args.torch_threads > 0:
        import torch

        torch.set_num_threads(args.torch_threads)
    if __name__ != "__main__" and __name__ in sys.modules:
        # Imported (tests, notebooks): ship this module's functions and classes to remote actors
        # by value, as for a script run directly, so workers need not import it by name.
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])

    started = not ray.is_initialized()
    if started:
        init_kwargs: dict[str, Any] = {"address": args.address}
        if args.address is None:  # a fresh local instance: keep it light
            init_kwargs.update(num_cpus=args.num_cpus, include_dashboard=False)
        ray.init(**init_kwargs)
    algo = None
    rows: list[dict] = []
    try:
        register_env(ENV_NAME, env_creator)
        algo = build_config(args).build_algo()
        print(
            f"{'iter':>4} {'env steps':>10} {'episodes':>8} {'return mean':>12} "
            f"{'coverage':>9} {'mines':>7} {'s/iter':>7}",
            flush=True,
        )
        t0 = time.perf_counter()
        for it in range(1, args.iterations + 1):
            row = _row(it, algo.train())
            rows.append(row)
            print(
                f"{it:>4} {_fmt(row['env_steps'], 'd'):>10} {row['episodes']:>8} "
                f"{_fmt(row['episode_return_mean'], '.3f'):>12} "
                f"{_fmt(row['team_coverage'], '.3f'):>9} {_fmt(row['mines_found'], '.1f'):>7} "
                f"{row['time_s']:>7.1f}",
                flush=True,
            )
        checkpoint = algo.save_to_path(os.path.abspath(args.out))
        print(f"checkpoint: {checkpoint}  ({time.perf_counter() - t0:.0f} s training)", flush=True)
    finally:
        if algo is not None:
            algo.stop()
        if started:
            ray.shutdown()
    return {"rows": rows, "checkpoint": str(checkpoint), "config": vars(args)}


if __name__ == "__main__":
    main(sys.argv[1:])
