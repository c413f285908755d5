"""Checkpoints that load without running code from the file.

SB3's ``load`` unpickles (cloudpickle) every ``data`` entry it could not write as JSON: the
policy class, its kwargs, the spaces, the schedules, the last rollout's observations. Unpickling
runs whatever the file says, so a crafted ``.zip`` runs code on load. A checkpoint written by
:func:`save_checkpoint` is SB3's zip plus ``mrcov.json``, a plain-JSON description of each of
those entries: spaces as shapes, dtypes and bounds, classes by name from an allow-list of the
classes mrcov builds models from, kwargs as JSON values, schedules as their current (constant)
value. :func:`load_checkpoint` rebuilds every pickled entry from that description and hands it
to SB3 as ``custom_objects``, so SB3 unpickles nothing (its ``.pth`` parts are read with
``torch.load(weights_only=True)``); a pickled entry the description does not cover, or a class
name off the list, is refused with a ``ValueError``. The last rollout's state (observations,
episode-info buffers) is not kept: ``learn`` starts from a fresh reset, as SB3 does on a new env.
"""

from __future__ import annotations

import io
import json
import pathlib
import zipfile
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.save_util import open_path

__all__ = ["DESCRIPTION", "load_checkpoint", "save_checkpoint"]

DESCRIPTION = "mrcov.json"
FORMAT = 1
# rollout state: not needed to act, rebuilt by learn()'s reset
_ROLLOUT_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer",
                  "ep_success_buffer")  # fmt: skip
_SCHEDULES = ("learning_rate", "lr_schedule", "clip_range", "clip_range_vf")


def _allowed() -> tuple[dict[str, type], dict[str, type]]:
    """(algorithms, classes) by the names the description uses; nothing else is ever built."""
    from agents.features import CriticExtractor, MrcovExtractor
    from agents.ppo import MappoPolicy, RegularisedPPO

    groups = {
        "agents.ppo": (MappoPolicy,),
        "agents.features": (MrcovExtractor, CriticExtractor),
        "torch.nn": (th.nn.ReLU, th.nn.Tanh, th.nn.ELU, th.nn.LeakyReLU, th.nn.GELU, th.nn.SiLU),
        "torch.optim": (th.optim.Adam, th.optim.AdamW, th.optim.SGD, th.optim.RMSprop),
        "stable_baselines3.common.buffers": (RolloutBuffer, DictRolloutBuffer),
    }
    classes = {f"{prefix}.{c.__name__}": c for prefix, cs in groups.items() for c in cs}
    return {"PPO": PPO, "RegularisedPPO": RegularisedPPO}, classes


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


def _decode_space(d: Any, where: str) -> spaces.Space:
    kind = d.get("type") if isinstance(d, dict) else None
    if kind == "Dict":
        return spaces.Dict({k: _decode_space(s, where) for k, s in d["spaces"].items()})
    if kind == "Discrete":
        return spaces.Discrete(int(d["n"]), start=int(d["start"]))
    if kind == "Box":
        dtype = np.dtype(d["dtype"])
        if dtype.kind not in "biuf":
            raise ValueError(f"{where}: a Box of dtype {dtype} is not a numeric space")
        shape = tuple(int(n) for n in d["shape"])
        low, high = (np.broadcast_to(np.asarray(d[b], dtype), shape) for b in ("low", "high"))
        return spaces.Box(low.copy(), high.copy(), shape=shape, dtype=dtype)
    raise ValueError(f"{where}: {kind!r} is not a space mrcov describes (Box, Discrete, Dict)")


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


def _decode(value: Any, where: str, classes: dict[str, type]) -> Any:
    if isinstance(value, list):
        return [_decode(v, where, classes) for v in value]
    if not isinstance(value, dict):
        return value
    if ":class:" in value:
        name = value[":class:"]
        if name not in classes:
            raise ValueError(
                f"{where} names the class {name!r}, which is not one mrcov loads "
                f"({sorted(classes)})"
            )
        return classes[name]
    if ":space:" in value:
        return _decode_space(value[":space:"], where)
    return {k: _decode(v, f"{where}[{k!r}]", classes) for k, v in value.items()}


def _pickled(data: dict[str, Any]) -> list[str]:
    """The ``data`` keys SB3's ``json_to_data`` would unpickle."""
    return [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]


def save_checkpoint(model: BaseAlgorithm, path: Any, exclude=None, include=None) -> None:
    """SB3's ``model.save(path, exclude, include)`` plus the description ``load_checkpoint``
    rebuilds the pickled entries from (the same path rules: ``.zip`` added to a bare name)."""
    algorithms, classes = _allowed()
    if type(model) not in algorithms.values():
        raise TypeError(f"{type(model).__name__}: mrcov saves {sorted(algorithms)} models only")
    names = {c: n for n, c in classes.items()}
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


def load_checkpoint(path: str | pathlib.Path, device: str = "cpu", algorithm: Any = None):
    """The model :func:`save_checkpoint` wrote to ``path``, built without unpickling anything.

    ``algorithm``: the class to build, ``"PPO"`` or ``"RegularisedPPO"`` (or the class);
    default: the one that saved it. A ``ValueError`` names the file and the entry for a file
    that would need unpickling: one without the description (saved by SB3 itself, another
    program or mrcov before checkpoints carried it) or with a pickled entry it does not cover.
    """
    algorithms, classes = _allowed()
    with open_path(path, "r", verbose=0, suffix="zip") as f:
        raw = f.read()  # read once: what is checked is what SB3 loads
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            members = archive.namelist()
            found = {m: json.loads(archive.read(m)) for m in ("data", DESCRIPTION) if m in members}
    except zipfile.BadZipFile:
        raise ValueError(f"{path}: not a zip file (an SB3 checkpoint is one)") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: a member is not JSON ({e})") from None
    data, description = found.get("data"), found.get(DESCRIPTION)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: no 'data' entry: not an SB3 checkpoint")
    pickled = _pickled(data)
    if description is None:
        raise ValueError(
            f"{path}: no {DESCRIPTION} in it, so its entries {pickled} could only be restored "
            "by unpickling them, which can run any code and which mrcov does not do. It was "
            "saved by SB3's own save, another program or an older mrcov. If you trust the file, "
            "convert it once: agents.checkpoint.save_checkpoint(agents.ppo.RegularisedPPO."
            "load(path), path); otherwise retrain."
        )
    if not isinstance(description, dict) or description.get("format") != FORMAT:
        raise ValueError(f"{path}: {DESCRIPTION} is not format {FORMAT} of mrcov's description")
    name = description.get("algorithm") if algorithm is None else algorithm
    cls = algorithms.get(name) if isinstance(name, str) else name
    if cls not in algorithms.values():
        raise ValueError(
            f"{path}: algorithm {name!r} is not one mrcov loads ({sorted(algorithms)})"
        )
    objects = description.get("objects")
    if not isinstance(objects, dict):
        raise ValueError(f"{path}: {DESCRIPTION} has no 'objects'")
    try:
        custom = {k: _decode(v, f"{path}: {k!r}", classes) for k, v in objects.items()}
    except (KeyError, TypeError) as e:
        raise ValueError(f"{path}: {DESCRIPTION} is malformed ({e!r})") from None
    for key in pickled:
        if key in _ROLLOUT_STATE:
            custom[key] = None
        elif key not in custom:
            raise ValueError(
                f"{path}: data entry {key!r} is pickled and {DESCRIPTION} does not describe "
                "it; refusing to unpickle it (it can run any code)"
            )
    return cls.load(io.BytesIO(raw), device=device, custom_objects=custom)
