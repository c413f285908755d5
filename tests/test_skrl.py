"""skrl's stock PettingZoo wrapper and its MAPPO and IPPO on the parallel env (the ``skrl`` extra,
part of ``all``): a few hundred steps each, the recipe of docs/integrations.md."""

import pytest

pytest.importorskip("skrl")

import torch  # noqa: E402
from skrl.envs.wrappers.torch import wrap_env  # noqa: E402
from skrl.memories.torch import RandomMemory  # noqa: E402
from skrl.models.torch import DeterministicMixin, GaussianMixin, Model  # noqa: E402
from skrl.multi_agents.torch.ippo import IPPO  # noqa: E402
from skrl.multi_agents.torch.mappo import MAPPO  # noqa: E402
from skrl.trainers.torch import SequentialTrainer  # noqa: E402
from torch import nn  # noqa: E402

import mrcov_env  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = dict(
    n_robots=2,
    width=40,
    height=40,
    n_mines=10,
    max_steps=40,
    obs_mode="flat",
    obs_local_size=8,
    obs_global_size=4,
)
STEPS = 200  # five episodes of 40 steps: resets inside the run
ROLLOUTS = 50
KWARGS = (
    "learning_rate_scheduler_kwargs",
    "observation_preprocessor_kwargs",
    "state_preprocessor_kwargs",
    "value_preprocessor_kwargs",
)


class Policy(GaussianMixin, Model):
    def __init__(self, observation_space, action_space, device):
        Model.__init__(
            self, observation_space=observation_space, action_space=action_space, device=device
        )
        GaussianMixin.__init__(self, clip_actions=True)
        self.net = nn.Sequential(nn.Linear(self.num_observations, 32), nn.Tanh())
        self.mean = nn.Linear(32, self.num_actions)
        self.log_std = nn.Parameter(torch.zeros(self.num_actions))

    def compute(self, inputs, role=""):
        return self.mean(self.net(inputs["observations"])), {"log_std": self.log_std}


class Value(DeterministicMixin, Model):
    """A critic of the robot's observation (IPPO) or of the env's global state (MAPPO)."""

    def __init__(self, space, key, device):
        Model.__init__(self, observation_space=space, state_space=space, device=device)
        DeterministicMixin.__init__(self)
        self.key = key
        self.net = nn.Sequential(nn.Linear(self.num_observations, 32), nn.Tanh(), nn.Linear(32, 1))

    def compute(self, inputs, role=""):
        return self.net(inputs[self.key]), {}


def _train(algorithm, tmp_path):
    env = wrap_env(mrcov_env.parallel_env("thesis-multi5", **SMALL), wrapper="pettingzoo")
    assert env.max_num_agents == SMALL["n_robots"] and env.num_envs == 1
    device = env.device
    central = algorithm is MAPPO
    models = {
        a: {
            "policy": Policy(env.observation_space(a), env.action_space(a), device),
            "value": Value(
                env.state_space(a) if central else env.observation_space(a),
                "states" if central else "observations",
                device,
            ),
        }
        for a in env.possible_agents
    }
    cfg = dict(rollouts=ROLLOUTS, learning_epochs=2, mini_batches=2)
    # skrl 2.1.1 expands each {} default of these per agent and rejects it as naming no agent
    for key in KWARGS:
        cfg[key] = {a: {} for a in env.possible_agents}
    cfg["experiment"] = dict(directory=str(tmp_path), write_interval=0, checkpoint_interval=0)
    agent = algorithm(
        possible_agents=env.possible_agents,
        models=models,
        memories={
            a: RandomMemory(memory_size=ROLLOUTS, device=device) for a in env.possible_agents
        },
        observation_spaces=env.observation_spaces,
        state_spaces=env.state_spaces,
        action_spaces=env.action_spaces,
        device=device,
        cfg=cfg,
    )
    before = [p.detach().clone() for p in models["robot_0"]["policy"].parameters()]
    SequentialTrainer(
        env=env,
        agents=agent,
        cfg=dict(
            timesteps=STEPS,
            headless=True,
            disable_progressbar=True,
            close_environment_at_exit=False,  # closed below, not at exit after pytest's streams
        ),
    ).train()
    after = list(models["robot_0"]["policy"].parameters())
    assert any(not torch.equal(b, a) for b, a in zip(before, after, strict=True))
    assert all(torch.isfinite(p).all() for p in after)
    env.close()


def test_the_stock_wrapper_reads_the_space_dicts():
    env = wrap_env(mrcov_env.parallel_env("thesis-multi5", **SMALL), wrapper="pettingzoo")
    obs, infos = env.reset()
    assert set(obs) == set(env.possible_agents)
    assert obs["robot_0"].shape == (1, env.observation_space("robot_0").shape[0])
    state = env.state()["robot_0"]
    assert state.shape == (1, env.state_space("robot_0").shape[0])


@pytest.mark.parametrize("algorithm", [MAPPO, IPPO], ids=["mappo", "ippo"])
def test_skrl_trains_on_the_parallel_env(algorithm, tmp_path):
    _train(algorithm, tmp_path)
