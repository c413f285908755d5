"""SB3 features extractors for mrcov: the actor's (the robot's own ``Dict`` observation) and the
centralised critic's (the env's ``state()`` plus the robot's identity, MAPPO-style).

SB3's ``NatureCNN`` (its default for image keys) wants >= 36x36 images with 1, 3 or 4 channels;
ours are 7-channel, channel-first, and as small as 8x8. Each image key gets an optional max-pool
(``pools``: the local crop's 1 m cells become ``pool`` metres wide; a max keeps a single frontier
or robot cell visible), then three 3x3 convolutions, as many of them with stride 2 as the size
allows (the map shrinks towards 4x4), an adaptive average pool to 4x4, flatten and a linear layer.
Any image side >= 4 works. 1-D keys (``state``) go through a two-layer MLP.

Training reads the images at coarse cells built by the env (``agents.observation.view.LearnerView``: the
64 m crop at 4 m, 16x16; the 36x36 map at 2 blocks, 18x18), so by default no pooling happens here; channels
default to (16, 16, 32), and training's actor uses (8, 16, 16) (``agents.learning.ppo.default_ppo_kwargs``).
``python benchmarks/bench_training.py`` measures the options (BENCHMARKS.md §5).

The pooling layers compute torch's values with cheaper kernels (issue 25): a 5 x 5 map's adaptive
pool to 4 x 4 as four strided slices (torch's adaptive kernel and its backward took longer than the
convolutions), the critic's 2 x 2 average as four strided views; bit for bit the same values, so
networks built before act as they did. The critic's CNN runs once per distinct state in a batch
when it is told which rows share one (:data:`SHARED_ROWS`: a world's robots at one step).

Inputs arrive preprocessed by SB3 (``preprocess_obs``). With the policy's ``normalize_images=True``
(SB3's default) uint8 images are cast to float and divided by 255 there and this module does not
divide again, like ``NatureCNN``. ``agents.learning.ppo``'s ``MappoPolicy`` skips that preprocessing and
passes the uint8 images as they are, with ``scale_images=True``: the max-pool runs on the bytes and
the conversion to float comes after it, on 1/16 of the local crop's values (SB3's preprocessing of
the full-size images was a third of PPO's time).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from agents.envs.critic_obs import CRITIC_KEY

__all__ = ["CRITIC_KEY", "SHARED_ROWS", "CriticExtractor", "MrcovExtractor", "image_cnn"]

_POOLED = 4
# Not an observation key: ``(first, index)`` row bookkeeping that ``CriticExtractor.forward``
# reads beside the observation (rows with the same state planes, computed once).
SHARED_ROWS = "_shared_rows"


class _BlockMax(nn.Module):
    """Max over ``pool`` x ``pool`` blocks, in the input's own dtype: on the uint8 images this
    reads a quarter of the bytes a float max-pool would (sides that ``pool`` does not divide:
    float ``max_pool2d`` with ``ceil_mode``)."""

    def __init__(self, pool: int):
        super().__init__()
        self.pool = pool

    def forward(self, x: th.Tensor) -> th.Tensor:
        n, c, h, w = x.shape
        p = self.pool
        if h % p or w % p:
            return nn.functional.max_pool2d(x.float(), p, ceil_mode=True)
        return x.reshape(n, c, h // p, p, w // p, p).amax(dim=(3, 5))


class _BlockMean(nn.Module):
    """Mean over ``pool`` x ``pool`` blocks: ``nn.AvgPool2d(pool, ceil_mode=True)``'s values
    (the critic's state planes). For 2 x 2 blocks of even sides it is the sum of the four strided
    views, in ``avg_pool2d``'s order, divided by 4 (the same values bit for bit) -- a third of
    ``avg_pool2d``'s time on the critic's 5 x 36 x 36 planes, which arrive as a strided view of
    the flat ``critic`` vector; otherwise ``avg_pool2d`` itself."""

    def __init__(self, pool: int):
        super().__init__()
        self.pool = pool

    def forward(self, x: th.Tensor) -> th.Tensor:
        n, c, h, w = x.shape
        if self.pool != 2 or h % 2 or w % 2:
            return nn.functional.avg_pool2d(x, self.pool, ceil_mode=True)
        v = x.reshape(n, c, h // 2, 2, w // 2, 2)
        return (v[:, :, :, 0, :, 0] + v[:, :, :, 0, :, 1] + v[:, :, :, 1, :, 0]
                + v[:, :, :, 1, :, 1]) / 4  # fmt: skip


class _AdaptiveMean(nn.Module):
    """``nn.AdaptiveAvgPool2d(side)``'s values on a ``size`` x ``size`` input. Where its windows are
    all 2 x 2 (a 5 x 5 map to 4 x 4: windows at every cell; an 8 x 8 one: 2 x 2 blocks) it is the
    sum of four strided slices divided by 4 -- torch's adaptive-pool kernel and its backward took
    longer than the convolution before them; other sizes: ``adaptive_avg_pool2d`` itself. The
    same values bit for bit (a sum of four floats in the kernel's order, and a division by a
    power of two), so the networks built before it act exactly as they did."""

    def __init__(self, side: int, size: int):
        super().__init__()
        self.side = side
        self.size = size
        # adaptive pooling's windows: [floor(i * size / side), ceil((i + 1) * size / side))
        starts = [(i * size) // side for i in range(side)]
        ends = [-(-((i + 1) * size) // side) for i in range(side)]
        strides = {b - a for a, b in zip(starts[:-1], starts[1:], strict=True)}
        widths = {e - s for s, e in zip(starts, ends, strict=True)}
        self.stride = strides.pop() if len(strides) == 1 and widths == {2} else 0  # 0: torch's

    def forward(self, x: th.Tensor) -> th.Tensor:
        s, k = self.stride, self.side
        if not s or x.shape[-1] != self.size or x.shape[-2] != self.size:
            return nn.functional.adaptive_avg_pool2d(x, k)
        span = s * (k - 1) + 1
        a, b = x[..., :span:s, :span:s], x[..., :span:s, 1 : span + 1 : s]
        c, d = x[..., 1 : span + 1 : s, :span:s], x[..., 1 : span + 1 : s, 1 : span + 1 : s]
        return (a + b + c + d) / 4


class _ToFloat(nn.Module):
    def __init__(self, scale: float | None):
        super().__init__()
        self.scale = scale

    def forward(self, x: th.Tensor) -> th.Tensor:
        x = x.float()
        return x if self.scale is None else x * self.scale


def image_cnn(
    in_channels: int,
    size: int,
    out_features: int,
    channels: tuple[int, ...] = (16, 16, 32),
    pool: int = 1,
    scale: float | None = None,
) -> nn.Sequential:
    """Max over ``pool`` x ``pool`` blocks, to float (times ``scale``), three 3x3 convs (stride 2
    while the output side stays >= 4), adaptive pool to 4x4, flatten, linear, ReLU."""
    layers: list[nn.Module] = []
    if pool > 1:
        layers.append(_BlockMax(pool))
        size = -(-size // pool)
    layers.append(_ToFloat(scale))
    n_down = max(0, min(len(channels), int(math.floor(math.log2(max(size, 1) / _POOLED)))))
    c = in_channels
    for j, out in enumerate(channels):
        layers += [nn.Conv2d(c, out, 3, stride=2 if j < n_down else 1, padding=1), nn.ReLU()]
        c = out
        if j < n_down:
            size = (size + 1) // 2
    if size != _POOLED:  # an identity at 4x4 still costs a pass
        layers.append(_AdaptiveMean(_POOLED, size))
    layers += [
        nn.Flatten(),
        nn.Linear(c * _POOLED * _POOLED, out_features),
        nn.ReLU(),
    ]
    return nn.Sequential(*layers)


def _mlp(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, n_out), nn.ReLU(), nn.Linear(n_out, n_out), nn.ReLU())


class MrcovExtractor(BaseFeaturesExtractor):
    """CNN per image key (3-D Box), MLP per vector key (1-D Box), concatenated.

    :param keys: the observation keys to read (default: every key but the critic's, so the actor
        never sees the centralised state and acts the same in evaluation, where there is none).
    :param image_features: output size per image key (a dict by key; keys not named get 128).
    :param state_features: output size of each vector key's MLP.
    :param cnn_channels: output channels of the three convolutions.
    :param pools: max-pool factor per image key inside the network (default: none; training
        reads the env's coarse images instead, ``agents.observation.view``); never below a 4x4 result.
    :param scale_images: divide image inputs by 255 here, after pooling (only with the policy's
        ``normalize_images=False``).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        keys: Sequence[str] | None = None,
        image_features: int | dict[str, int] | None = None,
        state_features: int = 64,
        cnn_channels: tuple[int, ...] = (16, 16, 32),
        pools: dict[str, int] | None = None,
        scale_images: bool = False,
    ):
        if not isinstance(observation_space, spaces.Dict):
            raise ValueError(
                f"MrcovExtractor needs the Dict observation of obs_mode='dict', got "
                f"{observation_space}: for obs_mode='flat' / 'image' use SB3's MlpPolicy / CnnPolicy"
            )
        if keys is None:
            keys = [k for k in observation_space.spaces if k != CRITIC_KEY]
        missing = [k for k in keys if k not in observation_space.spaces]
        if missing:
            raise ValueError(
                f"observation keys {missing} are not in the observation space "
                f"(keys: {list(observation_space.spaces)})"
            )
        if image_features is None:
            image_features = {"local": 256, "global": 128}
        pools = dict(pools or {})
        branches: dict[str, nn.Module] = {}
        total = 0
        for key in keys:
            space = observation_space.spaces[key]
            if not isinstance(space, spaces.Box) or len(space.shape) not in (1, 3):
                raise ValueError(
                    f"observation key {key!r}: expected a 1-D or channel-first 3-D Box, got {space}"
                )
            if len(space.shape) == 3:
                c, h, w = space.shape
                if min(h, w) < _POOLED:
                    raise ValueError(
                        f"observation key {key!r} has shape {space.shape}: images need sides >= "
                        f"{_POOLED} (channel-first C x H x W)"
                    )
                pool = pools.get(key, 1)
                if not isinstance(pool, int) or pool < 1:
                    raise ValueError(f"pools[{key!r}] = {pool!r}: expected an integer >= 1")
                pool = min(pool, min(h, w) // _POOLED)  # a small image is pooled less
                feat = (
                    image_features.get(key, 128)
                    if isinstance(image_features, dict)
                    else int(image_features)
                )
                scale = 1.0 / 255.0 if scale_images else None
                branches[key] = image_cnn(c, min(h, w), feat, tuple(cnn_channels), pool, scale)
            else:
                feat = state_features
                branches[key] = _mlp(space.shape[0], feat)
            total += feat
        super().__init__(observation_space, features_dim=total)
        self.branches = nn.ModuleDict(branches)
        # uint8 images as they are, scaled here (MappoPolicy.extract_features skips SB3's step)
        self.takes_raw_observations = scale_images

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return th.cat([branch(observations[k]) for k, branch in self.branches.items()], dim=1)


class CriticExtractor(BaseFeaturesExtractor):
    """The centralised critic's features from the ``critic`` key: the env's ``state()`` (the
    whole map's planes, flattened, then every robot's pose) followed by the robot's one-hot index
    (see ``agents.envs.critic_obs``). The planes go through a small CNN, poses and index through an
    MLP.

    :param planes: the planes' shape (C, G, G) inside the flat vector.
    :param features_dim: output size (the actor's, so SB3's MLP heads fit both).
    :param pool: average over ``pool`` x ``pool`` blocks of the planes first (less where the
        result would be below 4 x 4). The planes hold fractions (explored, frontier, gain, ...),
        which an average keeps; on the unpooled 36 x 36 planes the critic was as slow as the
        actor's whole extractor (BENCHMARKS.md §5.4).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        planes: tuple[int, int, int],
        features_dim: int,
        cnn_channels: tuple[int, ...] = (8, 16, 16),
        pool: int = 1,
    ):
        space = observation_space.spaces.get(CRITIC_KEY)
        if space is None or len(space.shape) != 1:
            raise ValueError(f"CriticExtractor needs a 1-D {CRITIC_KEY!r} key, got {space}")
        c, g, _ = planes
        self.n_planes = c * g * g
        rest = space.shape[0] - self.n_planes
        if rest < 1:
            raise ValueError(f"{CRITIC_KEY!r} has {space.shape[0]} values, fewer than the planes "
                             f"{planes}")  # fmt: skip
        if not isinstance(pool, int) or pool < 1:
            raise ValueError(f"critic pool = {pool!r}: expected an integer >= 1")
        pool = min(pool, max(1, g // _POOLED))  # small planes are pooled less, as the actor's
        self.pool = pool
        super().__init__(observation_space, features_dim=features_dim)
        self.planes = planes
        image = features_dim // 2
        cnn = image_cnn(c, -(-g // pool), image, tuple(cnn_channels))
        self.cnn = nn.Sequential(_BlockMean(pool), cnn) if pool > 1 else cnn
        self.mlp = _mlp(rest, features_dim - image)

    takes_raw_observations = True

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        """With :data:`SHARED_ROWS` in ``observations`` (``(first, index)``: rows ``first`` hold
        every distinct set of planes in the batch, row ``i`` has those of row
        ``first[index[i]]``), the planes' CNN runs on the distinct ones only: the state is the
        team's, so the robots of one world and step share it (:meth:`shared_rows` finds them;
        ``RegularisedPPO`` passes them); the same features as a CNN pass per row."""
        x = observations[CRITIC_KEY].float()  # already float32: no copy
        rest = self.mlp(x[:, self.n_planes :])
        rows = observations.get(SHARED_ROWS)
        if rows is None:
            img = self.cnn(x[:, : self.n_planes].reshape(-1, *self.planes))
        else:
            first, index = rows
            img = self.cnn(x[first, : self.n_planes].reshape(-1, *self.planes))[index]
        return th.cat([img, rest], dim=1)

    def shared_rows(self, critic: np.ndarray) -> np.ndarray:
        """Run ids of ``critic`` (``(steps, slots, n)``, a rollout's ``critic`` key): slot ``s``
        of a step gets the id of slot ``s - 1`` where their planes are equal, the next id
        otherwise (the slots of one world are side by side: a world's robots share an id)."""
        planes = critic[..., : self.n_planes]
        new = np.ones(critic.shape[:2], bool)
        new[:, 1:] = (planes[:, 1:] != planes[:, :-1]).any(axis=-1)
        return np.cumsum(new).reshape(new.shape) - 1
