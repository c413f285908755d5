"""SB3 features extractor for mrcov's ``Dict`` observation: a small CNN per image, an MLP for ``state``.

SB3's ``NatureCNN`` (its default for image keys) wants >= 36x36 images with 1, 3 or 4 channels;
ours are 7-channel, channel-first, and as small as 8x8. Each image key (``local`` 7xSxS, ``global``
7xGxG) gets three 3x3 convolutions; as many of them as the size allows (up to three) have stride 2,
so the map shrinks towards 4x4, then an adaptive average pool to 4x4, flatten and a linear layer.
Any image side >= 4 works (S=64 / G=32 defaults, S=16 / G=8 small, odd sizes too). 1-D keys
(``state``) go through a two-layer MLP. The features are concatenated (256 + 128 + 64 by default).

Channels default to (16, 32, 32): measured on this 2-core machine, one torch thread, batch 256 at
S=64 / G=32, forward+backward runs at ~1,150 samples/s (231k parameters) against ~400 samples/s for
NatureCNN-like (32, 64, 64) (513k); the convolutions are nearly all of PPO's cost on a CPU.

Inputs arrive preprocessed by SB3 (``preprocess_obs``): uint8 image spaces are cast to float and
divided by 255 there (``normalize_images=True``, the policy default), so this module does not divide
again -- like ``NatureCNN``. With ``normalize_images=False`` pass ``scale_images=True``.
"""

from __future__ import annotations

import math

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["MrcovExtractor", "image_cnn"]

_POOLED = 4


def image_cnn(
    in_channels: int, size: int, out_features: int, channels: tuple[int, ...] = (16, 32, 32)
) -> nn.Sequential:
    """Three 3x3 convs (stride 2 while the output side stays >= 4), adaptive pool to 4x4, flatten,
    linear, ReLU."""
    n_down = max(0, min(len(channels), int(math.floor(math.log2(max(size, 1) / _POOLED)))))
    layers: list[nn.Module] = []
    c = in_channels
    for j, out in enumerate(channels):
        layers += [nn.Conv2d(c, out, 3, stride=2 if j < n_down else 1, padding=1), nn.ReLU()]
        c = out
    layers += [
        nn.AdaptiveAvgPool2d(_POOLED),
        nn.Flatten(),
        nn.Linear(c * _POOLED * _POOLED, out_features),
        nn.ReLU(),
    ]
    return nn.Sequential(*layers)


class MrcovExtractor(BaseFeaturesExtractor):
    """CNN per image key (3-D Box), MLP per vector key (1-D Box), concatenated.

    :param image_features: output size per image key (a dict by key; keys not named get 128).
    :param state_features: output size of each vector key's MLP.
    :param cnn_channels: output channels of the three convolutions.
    :param scale_images: divide image inputs by 255 here (only with ``normalize_images=False``).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        image_features: int | dict[str, int] | None = None,
        state_features: int = 64,
        cnn_channels: tuple[int, ...] = (16, 32, 32),
        scale_images: bool = False,
    ):
        if not isinstance(observation_space, spaces.Dict):
            raise TypeError(
                f"MrcovExtractor needs a Dict observation space, got {observation_space}"
            )
        if image_features is None:
            image_features = {"local": 256, "global": 128}
        branches: dict[str, nn.Module] = {}
        total = 0
        for key, space in observation_space.spaces.items():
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
                feat = (
                    image_features.get(key, 128)
                    if isinstance(image_features, dict)
                    else int(image_features)
                )
                branches[key] = image_cnn(c, min(h, w), feat, tuple(cnn_channels))
            else:
                feat = state_features
                branches[key] = nn.Sequential(
                    nn.Linear(space.shape[0], feat), nn.ReLU(), nn.Linear(feat, feat), nn.ReLU()
                )
            total += feat
        super().__init__(observation_space, features_dim=total)
        self.branches = nn.ModuleDict(branches)
        self.image_keys = [k for k, s in observation_space.spaces.items() if len(s.shape) == 3]
        self.scale_images = scale_images

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        parts = []
        for key, branch in self.branches.items():
            x = observations[key].float()
            if self.scale_images and key in self.image_keys:
                x = x / 255.0
            parts.append(branch(x))
        return th.cat(parts, dim=1)
