"""Issue 25's fast paths in agents/learning (features.py, ppo.py) against the stock SB3 / torch
computations they replace: each is claimed to give the same values (bit for bit, or up to float32
rounding where its docstring says so), so each test fails if an equivalence breaks."""

import copy
from types import SimpleNamespace

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import DiagGaussianDistribution
from torch import nn
from torch.nn import functional as F

import mrcov_env
from agents.learning.features import (
    CRITIC_KEY,
    SHARED_ROWS,
    CriticExtractor,
    _AdaptiveMean,
    _BlockMean,
    image_cnn,
)
from agents.learning.ppo import RegularisedPPO, _gaussian_sample, make_ppo
from agents.observation.view import LearnerView

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# 3 robots x 2 copies = 6 slots, 32 steps: 192 samples a rollout; truncated every 12 steps. The
# 20 x 20 map makes both networks' last maps 5 x 5 (the adaptive pool's strided-slice path)
# and the critic's planes 20 x 20 (its 2 x 2 average).
SMALL = dict(width=60, height=50, n_robots=3, n_mines=20, obs_local_size=16, obs_global_size=20,
             max_steps=12)  # fmt: skip
N_STEPS = 32
# values: one batched critic pass vs one per step -- matmuls of other sizes, float32 rounding
# (measured <= 6e-8 on values of ~0.3); GAE sums 32 of them (measured <= 3e-7 on ~4)
VALUES_TOL = dict(rtol=1e-5, atol=1e-6)
GAE_TOL = dict(rtol=1e-5, atol=1e-5)


def _scenario():
    s = mrcov_env.get_scenario("thesis-multi5", **SMALL)
    return s, LearnerView.fit(s, frontier=True, critic=True, heading_vector=True)


class _Truncations(BaseCallback):
    """Counts timeouts, so a rollout test knows SB3's bootstrapping (#633) was exercised."""

    def __init__(self):
        super().__init__()
        self.truncated = 0

    def _on_step(self) -> bool:
        self.truncated += sum(bool(i.get("TimeLimit.truncated")) for i in self.locals["infos"])
        return True


def _model(batched=True, fused=True, bc=False, rollouts=1, **ppo):
    """make_ppo on the tiny critic env (seed 3) with ``rollouts`` rollouts collected; with
    ``bc`` an imitation set (the first rollout's actor observations, random targets)."""
    s, view = _scenario()
    model = make_ppo(view.make_vec_env(s, 2, None), 3, n_steps=N_STEPS, batch_size=64, **ppo)
    model.batched_values, model.fused_minibatches = batched, fused
    model.values_batch = 50  # chunks that cut through a world's rows (192 = 3 x 50 + 42)
    _, callback = model._setup_learn(10**6, _Truncations())
    callback.on_training_start(locals(), globals())
    model.truncations = callback
    model.rollouts = []
    for _ in range(rollouts):
        assert model.collect_rollouts(model.env, callback, model.rollout_buffer, N_STEPS)
        model.rollouts.append(_snapshot(model))
    if bc:
        buf = model.rollout_buffer
        obs = {k: v.reshape(-1, *v.shape[2:]).copy()
               for k, v in buf.observations.items() if k != CRITIC_KEY}  # fmt: skip
        targets = np.random.default_rng(0).uniform(-1, 1, (len(obs["state"]), 2))
        model.set_imitation(obs, targets, 0.5, 10**9)
    return model


def _snapshot(model):
    buf = model.rollout_buffer
    names = ("actions", "rewards", "log_probs", "episode_starts", "values", "advantages",
             "returns")  # fmt: skip
    out = {n: getattr(buf, n).copy() for n in names}
    out.update({f"obs:{k}": v.copy() for k, v in buf.observations.items()})
    out["torch_rng"] = th.random.get_rng_state()
    out["last_obs"] = {k: v.copy() for k, v in model._last_obs.items()}
    out["last_starts"] = model._last_episode_starts.copy()
    return out


# ---------------------------------------------------------------------- the Gaussian's sample


@pytest.mark.parametrize("n, d", [(1, 1), (7, 2), (40, 2), (80, 3), (5, 6)])
def test_gaussian_sample_is_sb3s_diag_gaussian_bit_for_bit(n, d):
    """The rollout's sample and log-prob: the same draws and arithmetic as SB3's distribution,
    and the same torch RNG state after (the next step draws the same numbers)."""
    g = th.Generator().manual_seed(n * 10 + d)
    mean = th.randn(n, d, generator=g) * 3
    log_std = nn.Parameter(th.randn(d, generator=g))
    with th.inference_mode():
        th.manual_seed(123)
        actions, log_prob = _gaussian_sample(mean, log_std)
        after = th.random.get_rng_state()
        th.manual_seed(123)
        dist = DiagGaussianDistribution(d).proba_distribution(mean, log_std)
        expected = dist.get_actions()
        assert th.equal(actions, expected)
        assert th.equal(log_prob, dist.log_prob(expected))
        assert log_prob.shape == (n,)
        assert th.equal(after, th.random.get_rng_state())


# ---------------------------------------------------------------------- pooling layers


def _mixed(shape, seed, relu=False):
    """Values over six orders of magnitude (any other summation order would round differently),
    post-ReLU zeros with ``relu``."""
    g = th.Generator().manual_seed(seed)
    x = th.randn(shape, generator=g) * 10.0 ** th.randint(-3, 4, shape, generator=g)
    return x.clamp_min(0) if relu else x


def _values_and_grads(fn, ref, x, seed):
    x = x.detach().requires_grad_()
    y, r = fn(x), ref(x)
    g = _mixed(r.shape, seed + 1)
    (gy,), (gr,) = th.autograd.grad(y, x, g), th.autograd.grad(r, x, g)
    return y, r, gy, gr


# gradients: measured bit for bit on torch 2.13 CPU; only the values are promised, so rounding
GRAD_TOL = dict(rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("size, stride", [(5, 1), (8, 2), (6, 0), (7, 0), (9, 0)])
def test_adaptive_mean_is_adaptive_avg_pool2d(size, stride):
    """5 x 5 and 8 x 8 to 4 x 4 take the strided slices (stride 1 / 2), other sizes torch's own
    kernel: values bit for bit, gradients too up to rounding."""
    pool = _AdaptiveMean(4, size)
    assert pool.stride == stride
    for seed, relu in ((0, False), (1, True)):
        x = _mixed((3, 16, size, size), seed, relu)
        y, r, gy, gr = _values_and_grads(pool, lambda t: F.adaptive_avg_pool2d(t, 4), x, seed)
        assert y.shape == (3, 16, 4, 4) and th.equal(y, r)
        assert th.allclose(gy, gr, **GRAD_TOL)


@pytest.mark.parametrize("side", [36, 20, 8, 7, 9])
def test_block_mean_is_avg_pool2d_ceil_mode(side):
    """The critic's 2 x 2 average on the planes as they arrive (a strided view of the flat
    ``critic`` rows; odd sides: ``avg_pool2d`` itself): values bit for bit, gradients too up to
    rounding, with respect to the flat rows."""
    n_planes = 5 * side * side
    for seed, relu in ((0, False), (1, True)):
        flat = _mixed((4, n_planes + 11), seed, relu)

        def planes(t, pool):
            return pool(t[:, :n_planes].reshape(-1, 5, side, side))

        y, r, gy, gr = _values_and_grads(
            lambda t: planes(t, _BlockMean(2)),
            lambda t: planes(t, lambda v: F.avg_pool2d(v, 2, ceil_mode=True)),
            flat,
            seed,
        )
        assert th.equal(y, r)
        assert th.allclose(gy, gr, **GRAD_TOL)


def test_networks_act_as_with_torchs_pooling_modules():
    """An actor CNN ending on a 5 x 5 map and a critic with 2 x 2 averaged planes: with
    ``nn.AdaptiveAvgPool2d`` / ``nn.AvgPool2d(ceil_mode=True)`` put back (what they were built
    with before issue 25) the same features bit for bit."""
    th.manual_seed(0)
    cnn = image_cnn(7, 10, 64, (8, 16, 16))
    i = next(j for j, m in enumerate(cnn) if isinstance(m, _AdaptiveMean))
    assert cnn[i].stride == 1  # 10 -> 5 -> the slices
    old = copy.deepcopy(cnn)
    old[i] = nn.AdaptiveAvgPool2d(4)
    x = th.rand(9, 7, 10, 10)
    assert th.equal(cnn(x), old(x))

    n = 5 * 20 * 20 + 13
    space = spaces.Dict({CRITIC_KEY: spaces.Box(-np.inf, np.inf, (n,), np.float32)})
    critic = CriticExtractor(space, (5, 20, 20), 64, pool=2)
    assert isinstance(critic.cnn[0], _BlockMean)
    old = copy.deepcopy(critic)
    old.cnn[0] = nn.AvgPool2d(2, ceil_mode=True)
    old.cnn[1][[isinstance(m, _AdaptiveMean) for m in old.cnn[1]].index(True)] = (
        nn.AdaptiveAvgPool2d(4)
    )
    obs = {CRITIC_KEY: th.rand(9, n)}
    assert th.equal(critic(obs), old(obs))


# ---------------------------------------------------------------------- the critic's shared rows


def test_critic_shared_rows_give_the_per_row_features():
    """Rows marked as sharing their planes (the robots of one world and step) get the features of
    a CNN pass per row, gradients too up to rounding (the gathered rows' gradients are summed)."""
    planes, rest = (5, 20, 20), 13
    n_planes = 5 * 20 * 20
    space = spaces.Dict({CRITIC_KEY: spaces.Box(-np.inf, np.inf, (n_planes + rest,), np.float32)})
    th.manual_seed(0)
    critic = CriticExtractor(space, planes, 64, pool=2)
    rng = np.random.default_rng(0)
    steps, worlds, robots = 6, 3, 4
    state = rng.random((steps, worlds, 1, n_planes), dtype=np.float32)
    state[0, 1] = state[0, 0]  # two worlds in one state: neighbours, they share an id too
    state[1, 2], state[2, 1] = state[1, 1], state[2, 0]  # then one value apart: not shared
    state[1, 2, 0, -1] += 1
    state[2, 1, 0, 0] += 1
    rows = np.concatenate(
        [np.broadcast_to(state, (steps, worlds, robots, n_planes)),
         rng.standard_normal((steps, worlds, robots, rest), dtype=np.float32)], axis=-1,
    ).reshape(steps, worlds * robots, -1)  # fmt: skip
    ids = critic.shared_rows(rows)
    # an id per run of equal planes along a step's slots, a new one at each step
    expected = np.repeat(np.arange(steps * worlds), robots).reshape(steps, -1)
    expected[0, robots:] -= 1
    expected[1:] -= 1
    assert np.array_equal(ids, expected)

    flat, flat_ids = rows.reshape(-1, rows.shape[-1]), ids.reshape(-1)
    pick = rng.permutation(len(flat))[:50]  # a minibatch: any rows, any order
    x = th.as_tensor(flat[pick])
    first, index = RegularisedPPO._first_and_index(SimpleNamespace(device="cpu"), flat_ids[pick])
    assert len(first) < len(pick)
    assert th.equal(x[first[index], :n_planes], x[:, :n_planes])
    shared = critic({CRITIC_KEY: x, SHARED_ROWS: (first, index)})
    alone = critic({CRITIC_KEY: x})
    assert th.allclose(shared, alone, rtol=1e-6, atol=1e-6)  # measured bit for bit
    params = list(critic.parameters())
    for a, b in zip(th.autograd.grad(shared.square().sum(), params),
                    th.autograd.grad(alone.square().sum(), params), strict=True):  # fmt: skip
        assert th.allclose(a, b, rtol=1e-5, atol=1e-5 * b.abs().max().item())


# ---------------------------------------------------------------------- rollouts


# an actor extractor that needs SB3's preprocessing (uint8 images to float there)
PREPROCESSED = {"policy_kwargs": {"features_extractor_kwargs": {"scale_images": False},
                                  "normalize_images": True}}  # fmt: skip


@pytest.mark.parametrize("raw", [True, False], ids=["raw-obs", "sb3-preprocessed"])
def test_batched_values_rollout_is_sb3s_loop(raw):
    """Two rollouts with the critic after the loop (batched, shared rows, reused buffer arrays)
    vs SB3's loop from the same seed: the same actions, rewards, log-probs, observations and RNG
    state; values, advantages and returns equal up to float32 rounding. ``sb3-preprocessed``:
    an actor extractor that needs SB3's preprocessing (the shared-rows marking passed beside)."""
    kw = {} if raw else PREPROCESSED
    fast = _model(batched=True, rollouts=2, **kw)
    stock = _model(batched=False, rollouts=2, **kw)
    assert fast.truncations.truncated > 0  # the timeout bootstrap ran
    assert fast._shared is not None and stock._shared is not None
    for a, b in zip(fast.rollouts, stock.rollouts, strict=True):
        for key in a:
            if key.startswith("obs:") or key in ("actions", "rewards", "log_probs",
                                                 "episode_starts", "last_starts"):  # fmt: skip
                assert np.array_equal(a[key], b[key]), key
        assert th.equal(a["torch_rng"], b["torch_rng"])
        assert all(np.array_equal(a["last_obs"][k], b["last_obs"][k]) for k in a["last_obs"])
        assert np.allclose(a["values"], b["values"], **VALUES_TOL)
        for key in ("advantages", "returns"):
            assert np.allclose(a[key], b[key], **GAE_TOL), key
    assert fast.num_timesteps == stock.num_timesteps
    fast.env.close()
    stock.env.close()


# ---------------------------------------------------------------------- updates


@pytest.fixture(scope="module")
def filled(one_torch_thread):
    model = _model(bc=True)
    yield model
    model.env.close()


def _rows(samples):
    """A minibatch's rows, one matrix (every field and observation key), sorted."""
    obs = samples.observations
    cols = [obs[k].reshape(len(samples.actions), -1).double() for k in sorted(obs)
            if k != SHARED_ROWS]  # fmt: skip
    cols += [samples.actions.double()] + [
        t.reshape(-1, 1).double()
        for t in (samples.old_values, samples.old_log_prob, samples.advantages, samples.returns)
    ]
    m = th.cat(cols, dim=1).numpy()
    return m[np.lexsort(m.T[::-1])]


def test_fused_minibatches_hold_sb3s_samples(filled):
    """After the same ``np.random`` seed, each fused minibatch holds the samples of SB3's
    ``rollout_buffer.get`` (compared sorted; the last one short), its shared rows marked right."""
    model = filled
    model.batch_size = 80  # 80, 80, 32
    np.random.seed(5)
    fused = list(model._minibatches())
    np.random.seed(5)
    stock = list(copy.deepcopy(model.rollout_buffer).get(model.batch_size))
    model.batch_size = 64
    assert [len(f.actions) for f in fused] == [len(s.actions) for s in stock] == [80, 80, 32]
    for f, s in zip(fused, stock, strict=True):
        assert np.array_equal(_rows(f), _rows(s))
        first, index = f.observations[SHARED_ROWS]
        assert len(first) < len(f.actions)
        planes = f.observations[CRITIC_KEY][:, : model.policy.vf_features_extractor.n_planes]
        assert th.equal(planes[first[index]], planes)


def test_evaluate_with_imitation_is_evaluate_actions_and_imitation_loss(filled):
    """One actor pass over minibatch + imitation batch vs SB3's ``evaluate_actions`` and
    ``_imitation_loss`` from the same imitation RNG state: the same values, log-probs, entropy,
    imitation loss and gradients up to float32 rounding (batches of other sizes), the same draws."""
    model, policy = filled, filled.policy
    np.random.seed(0)
    data = next(model._minibatches())
    state = copy.deepcopy(model._bc_rng.bit_generator.state)
    fast = model._evaluate_with_imitation(data.observations, data.actions)
    after = model._bc_rng.bit_generator.state
    model._bc_rng.bit_generator.state = state
    plain = {k: v for k, v in data.observations.items() if k != SHARED_ROWS}
    stock = (*policy.evaluate_actions(plain, data.actions), model._imitation_loss())
    assert model._bc_rng.bit_generator.state == after
    params = [p for p in policy.parameters() if p.requires_grad]
    grads = []
    for out in (fast, stock):
        grads.append(th.autograd.grad(sum(t.sum() for t in out), params, allow_unused=True))
    for a, b in zip(fast, stock, strict=True):
        assert a.shape == b.shape and th.allclose(a, b, rtol=1e-5, atol=1e-6)
    for a, b in zip(*grads, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            assert th.allclose(a, b, rtol=1e-5, atol=1e-5 * b.abs().max().item())


@pytest.mark.parametrize(
    "bc, raw",
    [(False, True), (True, True), (False, False)],
    ids=["ppo", "ppo+imitation", "ppo-sb3-preprocessed"],
)
def test_train_fused_vs_sb3_minibatches(bc, raw):
    """One ``train()`` on the same rollout and ``np.random`` seed with fused minibatches (and
    the imitation batch through the actor with them) vs SB3's ``get``: parameters equal up to
    rounding (the loss is a mean; the order of rows changes only that), far closer than one
    update moves them; also with an actor that takes SB3's preprocessing."""
    params = {}
    for fused in (True, False):
        model = _model(fused=fused, bc=bc, **({} if raw else PREPROCESSED))
        before = [p.detach().clone() for p in model.policy.parameters()]
        np.random.seed(9)
        model.train()
        params[fused] = [p.detach().clone() for p in model.policy.parameters()]
        model.env.close()
    moved = max((a - b).abs().max().item() for a, b in zip(params[True], before, strict=True))
    assert moved > 1e-4
    for a, b in zip(params[True], params[False], strict=True):
        assert th.allclose(a, b, rtol=0, atol=1e-6)  # measured <= 3e-8
