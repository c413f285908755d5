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

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from agents.envs.critic_obs import CRITIC_KEY

__all__ = ["CRITIC_KEY", "CriticExtractor", "MrcovExtractor", "image_cnn"]

_POOLED = 4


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
        layers.append(nn.AdaptiveAvgPool2d(_POOLED))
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
        self.cnn = nn.Sequential(nn.AvgPool2d(pool, ceil_mode=True), cnn) if pool > 1 else cnn
        self.mlp = _mlp(rest, features_dim - image)

    takes_raw_observations = True

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        x = observations[CRITIC_KEY].float()  # already float32: no copy
        img = x[:, : self.n_planes].reshape(-1, *self.planes)
        return th.cat([self.cnn(img), self.mlp(x[:, self.n_planes :])], dim=1)
