"""What a checkpoint's description (``mrcov.json``) holds, and how a model is saved with it.

This is the writing half of ``agents.learning.checkpoint`` (which reads, checks and loads), apart so
that ``agents.learning.ppo`` can save (``RegularisedPPO.save``) without importing the loader, which
imports it: the classes a description may name are listed here by name (:data:`ROLES`), and the
loader resolves those same names. Nothing here imports ``agents.learning.ppo``.
"""

from __future__ import annotations

import io
import json
import pathlib
import sys
import zipfile
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import open_path

__all__ = ["ALGORITHMS", "DESCRIPTION", "FORMAT", "ROLES", "save_checkpoint"]

DESCRIPTION = "mrcov.json"
FORMAT = 1
# rollout state: not needed to act, rebuilt by learn()'s reset
_ROLLOUT_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
                  "ep_success_buffer")  # fmt: skip
_SCHEDULES = ("learning_rate", "lr_schedule", "clip_range", "clip_range_vf")
# The classes a description may name, by the role they play in a model: (module, class names);
# a class is named "module.Class". Nothing else is ever written or built.
ROLES: dict[str, tuple[str, tuple[str, ...]]] = {
    "policy_class": ("agents.ppo", ("MappoPolicy",)),
    "features_extractor_class": ("agents.features", ("MrcovExtractor", "CriticExtractor")),
    "activation_fn": ("torch.nn", ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU")),
    "optimizer_class": ("torch.optim", ("Adam", "AdamW", "SGD", "RMSprop")),
    "rollout_buffer_class": (
        "stable_baselines3.common.buffers",
        ("RolloutBuffer", "DictRolloutBuffer"),
    ),
}
ALGORITHMS: dict[str, str] = {"PPO": "stable_baselines3", "RegularisedPPO": "agents.ppo"}


# The file format names mrcov's classes by their public import paths, which stay when the
# modules move: where each of those modules lives now.
_FORMAT_MODULES = {
    "agents.ppo": "agents.learning.ppo",
    "agents.features": "agents.learning.features",
}


def _loaded(module: str, name: str) -> type | None:
    """``module.name`` if that module is loaded (a class of a module not loaded is not in any
    model of this process)."""
    return getattr(sys.modules.get(_FORMAT_MODULES.get(module, module)), name, None)


def _names() -> dict[type, str]:
    """The loaded classes a description may name, to their names."""
    out = {}
    for module, names in ROLES.values():
        for name in names:
            cls = _loaded(module, name)
            if cls is not None:
                out[cls] = f"{module}.{name}"
    return out


def _encode_space(space: spaces.Space, key: str) -> dict[str, Any]:
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: _encode_space(s, key) for k, s in space.items()}}
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.Box):
        bounds = {}
        for name in ("low", "high"):
            a = getattr(space, name)
            bounds[name] = a.flat[0].item() if a.size and (a == a.flat[0]).all() else a.tolist()
        return {"type": "Box", "shape": list(space.shape), "dtype": space.dtype.name, **bounds}
    raise TypeError(f"{key!r}: cannot describe {space} (Box, Discrete and Dict spaces only)")


def _encode(value: Any, key: str, names: dict[type, str]) -> Any:
    """``value`` as plain JSON: classes as ``{":class:": name}``, spaces as ``{":space:": ...}``;
    a ``TypeError`` for anything else, so no checkpoint is written that could not load."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_encode(v, key, names) for v in value]
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {k: _encode(v, key, names) for k, v in value.items()}
    if isinstance(value, type) and value in names:
        return {":class:": names[value]}
    if isinstance(value, spaces.Space):
        return {":space:": _encode_space(value, key)}
    raise TypeError(
        f"{key!r}: {value!r} cannot be described in plain JSON (classes mrcov loads: "
        f"{sorted(names.values())})"
    )


def _pickled(data: dict[str, Any]) -> list[str]:
    """The ``data`` keys SB3's ``json_to_data`` would unpickle."""
    return [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]


def save_checkpoint(model: BaseAlgorithm, path: Any, exclude=None, include=None) -> None:
    """SB3's ``model.save(path, exclude, include)`` plus the description ``load_checkpoint``
    rebuilds the pickled entries from (the same path rules: ``.zip`` added to a bare name)."""
    if not any(type(model) is _loaded(module, name) for name, module in ALGORITHMS.items()):
        raise TypeError(f"{type(model).__name__}: mrcov saves {sorted(ALGORITHMS)} models only")
    names = _names()
    buffer = io.BytesIO()
    BaseAlgorithm.save(model, buffer, exclude, include)
    with zipfile.ZipFile(buffer) as archive:
        data = json.loads(archive.read("data"))
    objects = {}
    for key in _pickled(data):
        if key in _ROLLOUT_STATE:
            continue
        value = getattr(model, key)
        if key in _SCHEDULES and callable(value):
            value = float(value(model._current_progress_remaining))
        objects[key] = _encode(value, key, names)
    description = {"format": FORMAT, "algorithm": type(model).__name__, "objects": objects}
    with zipfile.ZipFile(buffer, "a") as archive:
        archive.writestr(DESCRIPTION, json.dumps(description, indent=1))
    file = open_path(path, "w", verbose=0, suffix="zip")
    try:
        file.write(buffer.getvalue())
    finally:
        if isinstance(path, (str, pathlib.Path)):
            file.close()
