"""Checkpoints that load without running code from the file, and without exhausting memory.

SB3's ``load`` unpickles (cloudpickle) every ``data`` entry it could not write as JSON: the
policy class, its kwargs, the spaces, the schedules, the last rollout's observations. Unpickling
runs whatever the file says, so a crafted ``.zip`` runs code on load; and a plain-JSON ``data``
entry is no safer, since SB3 hands some keys on (an ``"env"`` string goes to ``gym.make``, which
imports the module it names) and copies all of them onto the model. A checkpoint written by
:func:`save_checkpoint` is SB3's zip plus ``mrcov.json``, a plain-JSON description of each
pickled entry: spaces as shapes, dtypes and bounds, classes by name from an allow-list of the
classes mrcov builds models from, kwargs as JSON values, schedules as their current (constant)
value.

:func:`load_checkpoint` trusts nothing in the file. Before it allocates or builds anything it
checks, with the caps below: the file is a regular file of at most ``MAX_CHECKPOINT_BYTES``; the
zip holds only SB3's and mrcov's own members, each at most ``MAX_MEMBER_BYTES`` uncompressed;
every key of ``data`` is either one of SB3's plain hyper-parameters (``_PLAIN``: type and range
checked) or described by ``mrcov.json`` (rebuilt from the allow-list, each class in its role), and
anything else (``env`` included) is refused; the spaces are at most ``MAX_SPACE_ELEMENTS``; the
rollout buffer the hyper-parameters ask for is at most ``MAX_ROLLOUT_BYTES``; the network the
description asks for, built on PyTorch's ``meta`` device (no memory), has exactly the parameters
``policy.pth`` holds. The ``.pth`` members are read with ``torch.load(weights_only=True)``. SB3's
``load`` then gets a rebuilt archive (the checked members only) and every ``data`` key as a
``custom_object``, so it reads no value of the file's it was not handed. Every refusal is one
``ValueError`` line naming the file, the member or key, the value (shortened) and what was
expected. The last rollout's state (observations, episode-info buffers) is not kept: ``learn``
starts from a fresh reset, as SB3 does on a new env; ``tensorboard_log`` is not kept either (a
file never chooses where anything is written). ``docs/loaders.md`` lists every cap.
"""

from __future__ import annotations

import inspect
import io
import json
import math
import os
import pathlib
import struct
import zipfile
from typing import Any

import numpy as np
import stable_baselines3
import torch as th
from gymnasium import spaces
from stable_baselines3.common import buffers

from agents.learning import features, ppo
from agents.learning.checkpoint_format import (  # the writing half, re-exported here
    _ROLLOUT_STATE,
    _SCHEDULES,
    ALGORITHMS,
    DESCRIPTION,
    FORMAT,
    ROLES,
    _encode_space,  # noqa: F401 -- re-exported (tests round-trip spaces through it)
    _pickled,
    save_checkpoint,
)
from agents.observation.view import LearnerView
from mrcov_env.untrusted import check_path_text, read_regular, shorten

__all__ = [
    "DESCRIPTION",
    "MAX_CHECKPOINT_BYTES",
    "MAX_JSON_BYTES",
    "MAX_MEMBER_BYTES",
    "MAX_ROLLOUT_BYTES",
    "MAX_SPACE_ELEMENTS",
    "load_checkpoint",
    "save_checkpoint",
]

# Caps on what a checkpoint may make this process read or allocate (docs/loaders.md). mrcov's
# default model is about 5 MB on disk; the caps leave room for much larger networks.
MAX_CHECKPOINT_BYTES = 256 << 20  # the .zip file
MAX_MEMBER_BYTES = 256 << 20  # one member, uncompressed
MAX_TOTAL_BYTES = 512 << 20  # all members, uncompressed
MAX_JSON_BYTES = 32 << 20  # data and mrcov.json (the last rollout's observations are in data)
MAX_DIRECTORY_BYTES = 64 << 10  # the zip's central directory: a few dozen members at most
MAX_SPACE_ELEMENTS = 1 << 22  # elements of one observation or action space (all its keys)
MAX_ROLLOUT_BYTES = 2 << 30  # the rollout buffer SB3 allocates from n_steps x n_envs x spaces
MAX_JSON_DEPTH = 32  # nesting of data and mrcov.json (deeper: a RecursionError in json)
# The members SB3 writes for PPO, and mrcov's description; nothing else is read.
_MEMBERS = {"data", DESCRIPTION, "policy.pth", "policy.optimizer.pth", "pytorch_variables.pth",
            "_stable_baselines3_version", "system_info.txt"}  # fmt: skip
_WEIGHTS = ("policy", "policy.optimizer")  # PPO's state dicts; pytorch_variables.pth is empty


def _integer(lo: int, hi: int, none: bool = False):
    def check(v: Any) -> str | None:
        if v is None and none:
            return None
        if isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi:
            return None
        return f"an integer in [{lo}, {hi}]" + (" or null" if none else "")

    return check


def _real(lo: float, hi: float, none: bool = False):
    def check(v: Any) -> str | None:
        if v is None and none:
            return None
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if ok and lo <= v <= hi:
            return None
        return f"a finite number in [{lo:g}, {hi:g}]" + (" or null" if none else "")

    return check


def _exactly(*values: Any):
    def check(v: Any) -> str | None:
        ok = any(v == x and type(v) is type(x) for x in values)
        return None if ok else " or ".join(json.dumps(x) for x in values)

    return check


def _boolean(v: Any) -> str | None:
    return None if isinstance(v, bool) else "true or false"


def _text_or_null(v: Any) -> str | None:
    return None if v is None or (isinstance(v, str) and len(v) <= 4096) else "a string or null"


_BIG = 1 << 62
# Every plain (JSON) key SB3's PPO and RegularisedPPO save, with what it may hold. A key of
# ``data`` that is neither here nor described by mrcov.json is refused: SB3 would copy it onto
# the model (and hand ``env`` to gym.make).
_PLAIN = {
    "verbose": _integer(0, 2),
    "num_timesteps": _integer(0, _BIG),
    "_total_timesteps": _integer(0, _BIG),
    "_num_timesteps_at_start": _integer(0, _BIG),
    "seed": _integer(0, 2**32 - 1, none=True),
    "action_noise": _exactly(None),
    "start_time": _real(0, 1e30),
    "learning_rate": _real(0, 1e3),
    "tensorboard_log": _text_or_null,
    "_episode_num": _integer(0, _BIG),
    "use_sde": _exactly(False),
    "sde_sample_freq": _integer(-1, _BIG),
    "_current_progress_remaining": _real(-1e9, 1e9),
    "_stats_window_size": _integer(1, 1 << 20),
    "_n_updates": _integer(0, _BIG),
    "n_envs": _integer(1, 1 << 20),
    "n_steps": _integer(1, 1 << 24),
    "gamma": _real(0, 1),
    "gae_lambda": _real(0, 1),
    "ent_coef": _real(-1e6, 1e6),
    "vf_coef": _real(-1e6, 1e6),
    "max_grad_norm": _real(0, 1e30),
    "rollout_buffer_kwargs": _exactly({}),
    "batch_size": _integer(1, 1 << 30),
    "n_epochs": _integer(1, 1 << 20),
    "clip_range": _real(0, 1e6),
    "clip_range_vf": _real(0, 1e6, none=True),
    "normalize_advantage": _boolean,
    "target_kl": _real(0, 1e30, none=True),
    "bc_coef": _real(0, 1e30),
    "bc_anneal": _integer(1, _BIG),
    "bc_batch_size": _integer(1, 1 << 30),
}


def _roles() -> tuple[dict[str, type], dict[str, dict[str, type]]]:
    """The algorithms, and the allowed classes by the role they may play in a model (the names
    of ``agents.learning.checkpoint_format.ROLES``, resolved)."""
    modules = {"agents.ppo": ppo, "agents.features": features, "torch.nn": th.nn,
               "torch.optim": th.optim, "stable_baselines3.common.buffers": buffers,
               "stable_baselines3": stable_baselines3}  # fmt: skip
    roles = {
        role: {f"{module}.{name}": getattr(modules[module], name) for name in names}
        for role, (module, names) in ROLES.items()
    }
    algorithms = {name: getattr(modules[module], name) for name, module in ALGORITHMS.items()}
    return algorithms, roles


def _decode_space(d: Any, where: str, depth: int = 0) -> spaces.Space:
    """A space from its description, refusing one of more than ``MAX_SPACE_ELEMENTS``
    elements before its bounds are allocated."""
    kind = d.get("type") if isinstance(d, dict) else None
    if kind == "Dict":
        items = d.get("spaces")
        if depth >= 2 or not isinstance(items, dict) or not items or len(items) > 64:
            raise ValueError(f"{where}: a Dict space holds 1 to 64 Box or Discrete spaces")
        out = spaces.Dict({k: _decode_space(s, f"{where}[{k!r}]", depth + 1)
                           for k, s in items.items()})  # fmt: skip
        if sum(_elements(s) for s in out.spaces.values()) > MAX_SPACE_ELEMENTS:
            raise ValueError(f"{where}: more than {MAX_SPACE_ELEMENTS:,} elements in all")
        return out
    if kind == "Discrete":
        n, start = d.get("n"), d.get("start")
        if _integer(1, 1 << 31)(n) or _integer(-(1 << 31), 1 << 31)(start):
            raise ValueError(f"{where}: Discrete(n={shorten(n)}, start={shorten(start)}), "
                             "expected integers with 1 <= n <= 2**31")  # fmt: skip
        return spaces.Discrete(n, start=start)
    if kind == "Box":
        try:
            dtype = np.dtype(d["dtype"])
        except (TypeError, ValueError, KeyError):
            raise ValueError(
                f"{where}: dtype {shorten(d.get('dtype'))} is not a numpy dtype"
            ) from None
        if dtype.kind not in "biuf":
            raise ValueError(f"{where}: a Box of dtype {dtype} is not a numeric space")
        shape = d.get("shape")
        if not (isinstance(shape, list) and len(shape) <= 4 and
                all(not _integer(1, MAX_SPACE_ELEMENTS)(n) for n in shape)):  # fmt: skip
            raise ValueError(f"{where}: shape {shorten(shape)}, expected up to 4 positive sizes")
        if math.prod(shape) > MAX_SPACE_ELEMENTS:
            raise ValueError(
                f"{where}: shape {shape} has {math.prod(shape):,} elements, expected at most "
                f"{MAX_SPACE_ELEMENTS:,}"
            )
        try:
            low, high = (np.broadcast_to(np.asarray(d[b], dtype), shape) for b in ("low", "high"))
        except (KeyError, TypeError, ValueError, OverflowError):
            raise ValueError(f"{where}: its low/high bounds do not fit shape {shape}") from None
        return spaces.Box(low.copy(), high.copy(), shape=tuple(shape), dtype=dtype)
    raise ValueError(
        f"{where}: {shorten(kind)} is not a space mrcov describes (Box, Discrete, Dict)"
    )


def _elements(space: spaces.Space) -> int:
    return math.prod(space.shape) if isinstance(space, spaces.Box) else 1


def _decode(value: Any, where: str, classes: dict[str, type]) -> Any:
    if isinstance(value, list):
        return [_decode(v, f"{where}[{i}]", classes) for i, v in enumerate(value)]
    if not isinstance(value, dict):
        return value
    if ":class:" in value:
        name = value[":class:"]
        if name not in classes:
            raise ValueError(
                f"{where} names the class {shorten(name)}, which is not one mrcov loads "
                f"({sorted(classes)})"
            )
        return classes[name]
    if ":space:" in value:
        return _decode_space(value[":space:"], where)
    return {k: _decode(v, f"{where}[{k!r}]", classes) for k, v in value.items()}


def load_checkpoint(path: str | pathlib.Path, device: str = "cpu", algorithm: Any = None):
    """The model :func:`save_checkpoint` wrote to ``path``, built without unpickling anything.

    ``algorithm``: the class to build, ``"PPO"`` or ``"RegularisedPPO"`` (or the class);
    default: the one that saved it. ``path`` as SB3 takes it (``.zip`` added to a name that does
    not exist without it). Raises ``FileNotFoundError`` / ``IsADirectoryError`` for a missing
    file or a folder, and a one-line ``ValueError`` naming the file and the member or key for
    anything else: a file that is not a regular file or is too large, a zip with members mrcov
    does not write, one without the description (saved by SB3 itself, another program or mrcov
    before checkpoints carried it), a key the description does not cover, a class off the
    allow-list, a value out of range, or a network that does not match its weights.
    """
    algorithms, roles = _roles()
    file = _checkpoint_path(path)
    where = f"checkpoint {shorten(file, 200)}"
    raw = read_regular(file, "checkpoint", MAX_CHECKPOINT_BYTES)
    members = _members(raw, where)
    data, description = (_json(members, m, where) for m in ("data", DESCRIPTION))
    if not isinstance(data, dict):
        raise ValueError(f"{where}: no 'data' entry: not an SB3 checkpoint")
    pickled = _pickled(data)
    if description is None:
        raise ValueError(
            f"{where}: no {DESCRIPTION} in it, so its entries {pickled} could only be restored "
            "by unpickling them, which can run any code and which mrcov does not do. It was "
            "saved by SB3's own save, another program or an older mrcov. If you trust the file, "
            "convert it once: agents.save_checkpoint(agents.RegularisedPPO."
            "load(path), path); otherwise retrain."
        )
    if not isinstance(description, dict) or description.get("format") != FORMAT:
        raise ValueError(f"{where}: {DESCRIPTION} is not format {FORMAT} of mrcov's description")
    name = description.get("algorithm") if algorithm is None else algorithm
    cls = algorithms.get(name) if isinstance(name, str) else name
    if cls not in algorithms.values():
        raise ValueError(
            f"{where}: algorithm {shorten(name)} is not one mrcov loads ({sorted(algorithms)})"
        )
    objects = description.get("objects")
    if not isinstance(objects, dict):
        raise ValueError(f"{where}: {DESCRIPTION} has no 'objects'")
    custom = _described(objects, where, roles)
    for key, value in data.items():
        if key in custom:
            continue
        if key in _ROLLOUT_STATE:
            custom[key] = None
        elif key in pickled:
            raise ValueError(
                f"{where}: data entry {key!r} is pickled and {DESCRIPTION} does not describe "
                "it; refusing to unpickle it (it can run any code)"
            )
        elif key not in _PLAIN:
            raise ValueError(
                f"{where}: data key {shorten(key)} is not one mrcov's checkpoints hold: "
                f"expected one of PPO's plain hyper-parameters or a key {DESCRIPTION} describes"
                + (
                    " (SB3 would hand it to gym.make, which imports the module it names)"
                    if key == "env"
                    else ""
                )  # fmt: skip
            )
        elif (expected := _PLAIN[key](value)) is not None:
            raise ValueError(f"{where}: data[{key!r}] = {shorten(value)}, expected {expected}")
        else:
            custom[key] = value
    for key in ("policy_class", "observation_space", "action_space"):
        if key not in custom:
            raise ValueError(f"{where}: no {key!r} in data or {DESCRIPTION}")
    if "tensorboard_log" in custom:
        custom["tensorboard_log"] = None  # a file never chooses where files are written
    weights = {m: _weights(members, m, where) for m in members if m.endswith(".pth")}
    _check_weights(weights, where)
    _check_rollout_buffer(custom, where)
    _check_network(custom, weights["policy.pth"], where)
    clean = io.BytesIO()  # what SB3 reads: only the checked members, data with checked keys
    with zipfile.ZipFile(clean, "w") as archive:
        archive.writestr("data", json.dumps({k: None for k in data}))
        for member in weights:
            archive.writestr(member, members[member])
    clean.seek(0)
    try:
        return cls.load(clean, device=device, custom_objects=custom)
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(
            f"{where}: SB3 could not build the model ({shorten(str(exc), 200)})"
        ) from None


def _checkpoint_path(path: Any) -> str:
    """SB3's rule (``.zip`` added to a bare name that does not exist), naming the path given."""
    text = check_path_text(path, "checkpoint")
    if not os.path.lexists(text) and not text.endswith(".zip") and os.path.lexists(text + ".zip"):
        return text + ".zip"
    if not os.path.lexists(text):
        raise FileNotFoundError(f"checkpoint {shorten(text, 200)} not found")
    return text


def _members(raw: bytes, where: str) -> dict[str, bytes]:
    """The zip's members by name, after checking the central directory's size (a zip of
    millions of tiny members would allocate gigabytes of entries), the names and every
    member's uncompressed size, before anything is decompressed."""
    tail = raw[-(MAX_DIRECTORY_BYTES + 22) :]
    eocd = tail.rfind(b"PK\x05\x06")
    if eocd < 0 or len(tail) - eocd < 22:
        raise ValueError(f"{where}: not a zip file (an SB3 checkpoint is one)")
    directory = struct.unpack("<I", tail[eocd + 12 : eocd + 16])[0]
    if directory > MAX_DIRECTORY_BYTES:
        raise ValueError(
            f"{where}: its zip directory is {directory:,} bytes, expected at most "
            f"{MAX_DIRECTORY_BYTES:,} (an SB3 checkpoint has a handful of members)"
        )
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            infos = archive.infolist()
            names = [i.filename for i in infos]
            unknown = sorted(set(names) - _MEMBERS)
            if unknown or len(set(names)) != len(names):
                what = f"members {shorten(unknown)}" if unknown else "a member twice"
                raise ValueError(
                    f"{where}: it holds {what}, expected only SB3's and mrcov's ({sorted(_MEMBERS)})"
                )
            total = 0
            for info in infos:
                cap = MAX_JSON_BYTES if info.filename in ("data", DESCRIPTION) else MAX_MEMBER_BYTES
                total += info.file_size
                if info.file_size > cap or total > MAX_TOTAL_BYTES:
                    raise ValueError(
                        f"{where}: member {info.filename!r} is {info.file_size:,} bytes "
                        f"uncompressed, expected at most {cap:,} ({MAX_TOTAL_BYTES:,} in all)"
                    )
            return {i.filename: archive.read(i) for i in infos}
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, RuntimeError,
            EOFError, OSError) as exc:  # fmt: skip
        raise ValueError(f"{where}: not a readable zip file ({shorten(str(exc), 120)})") from None


def _json(members: dict[str, bytes], name: str, where: str) -> Any:
    if name not in members:
        return None
    try:
        value = json.loads(members[name])
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(
            f"{where}: member {name!r} is not JSON ({shorten(str(exc), 120)})"
        ) from None
    except RecursionError:
        raise ValueError(f"{where}: member {name!r} nests deeper than JSON can be read") from None
    if _depth(value) > MAX_JSON_DEPTH:
        raise ValueError(f"{where}: member {name!r} nests deeper than {MAX_JSON_DEPTH} levels")
    return value


def _depth(value: Any, level: int = 0) -> int:
    if level > MAX_JSON_DEPTH or not isinstance(value, (dict, list)):
        return level
    items = value.values() if isinstance(value, dict) else value
    return max((_depth(v, level + 1) for v in items), default=level + 1)


def _described(objects: dict[str, Any], where: str, roles: dict[str, dict[str, type]]):
    """``data`` values rebuilt from the description, each key to the kind of value SB3 uses
    there: classes only in their roles, spaces, small kwargs and finite schedules."""
    where_d = f"{where}: {DESCRIPTION}"
    classes = {n: c for group in roles.values() for n, c in group.items()}
    out = {}
    for key, value in objects.items():
        at = f"{where_d}[{shorten(key)}]"
        if key in ("policy_class", "rollout_buffer_class"):
            out[key] = _of_role(_decode(value, at, classes), roles[key], at)
        elif key in ("observation_space", "action_space"):
            space = _decode(value, at, classes)
            if not isinstance(space, spaces.Space):
                raise ValueError(f"{at} = {shorten(value)}, expected a space")
            if sum(_elements(s) for s in _leaves(space)) > MAX_SPACE_ELEMENTS:
                raise ValueError(f"{at}: more than {MAX_SPACE_ELEMENTS:,} elements")
            out[key] = space
        elif key in _SCHEDULES:
            if (expected := _real(0, 1e6, none=key == "clip_range_vf")(value)) is not None:
                raise ValueError(f"{at} = {shorten(value)}, expected {expected}")
            out[key] = value
        elif key == "policy_kwargs":
            out[key] = _policy_kwargs(_decode(value, at, classes), at, roles)
        else:
            raise ValueError(f"{at} is not an entry mrcov describes")
    return out


def _leaves(space: spaces.Space) -> list[spaces.Space]:
    return list(space.spaces.values()) if isinstance(space, spaces.Dict) else [space]


def _of_role(value: Any, allowed: dict[str, type], where: str) -> type:
    if not (isinstance(value, type) and value in allowed.values()):
        raise ValueError(f"{where} = {shorten(value)}, expected one of {sorted(allowed)}")
    return value


def _policy_kwargs(kwargs: Any, where: str, roles: dict[str, dict[str, type]]) -> dict:
    """The policy's constructor arguments: known names only, classes in their role, the view
    exactly as ``LearnerView.to_json`` writes it, and every other value small (networks larger
    than their weights are caught by ``_check_network``)."""
    MappoPolicy = ppo.MappoPolicy

    if not isinstance(kwargs, dict):
        raise ValueError(f"{where} = {shorten(kwargs)}, expected a mapping")
    accepted = set()
    for c in MappoPolicy.__mro__:
        if "__init__" in vars(c):
            accepted |= set(inspect.signature(c.__init__).parameters)
    accepted -= {"self", "args", "kwargs", "observation_space", "action_space", "lr_schedule"}
    for key, value in kwargs.items():
        at = f"{where}[{shorten(key)}]"
        if key not in accepted:
            raise ValueError(f"{at}: not an argument of MappoPolicy ({sorted(accepted)})")
        if key in roles:
            _of_role(value, roles[key], at)
        elif key == "view":
            LearnerView.from_json(value, at)
        else:
            _check_small(value, at)
    return kwargs


def _check_small(value: Any, where: str, depth: int = 0) -> None:
    if isinstance(value, (list, dict)):
        items = list(value.values() if isinstance(value, dict) else value)
        if depth >= 3 or len(items) > 32:
            raise ValueError(f"{where} = {shorten(value)}, expected at most 32 items, 3 deep")
        for i, v in enumerate(items):
            _check_small(v, f"{where}[{i}]", depth + 1)
    elif isinstance(value, bool) or value is None:
        pass
    elif isinstance(value, int):
        if abs(value) > 1 << 20:
            raise ValueError(f"{where} = {shorten(value)}, expected |value| <= {1 << 20}")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{where} = {value!r}, expected a finite number")
    elif not (isinstance(value, str) and len(value) <= 256):
        raise ValueError(f"{where} = {shorten(value)}, expected a plain JSON value")


def _weights(members: dict[str, bytes], name: str, where: str) -> Any:
    try:
        return th.load(io.BytesIO(members[name]), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 -- any failure of the file's bytes is a refusal
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(
            f"{where}: member {name!r} is not a PyTorch weights file torch loads without "
            f"unpickling code ({shorten(first, 120)})"
        ) from None


def _check_weights(weights: dict[str, Any], where: str) -> None:
    for name in _WEIGHTS:
        member = f"{name}.pth"
        if not isinstance(weights.get(member), dict):
            raise ValueError(f"{where}: no {member} state dict in it")
    policy = weights["policy.pth"]
    if not all(isinstance(k, str) and isinstance(v, th.Tensor) for k, v in policy.items()):
        raise ValueError(f"{where}: policy.pth is not a state dict of named tensors")
    extra = weights.get("pytorch_variables.pth")
    if extra not in (None, {}):
        raise ValueError(
            f"{where}: pytorch_variables.pth holds {shorten(extra)}, expected an empty dict "
            "(PPO has no PyTorch variables)"
        )


def _check_rollout_buffer(custom: dict[str, Any], where: str) -> None:
    """SB3 allocates the rollout buffer when it builds the model: n_steps x n_envs slots of
    every space, as float32, plus six scalars a slot."""
    per_slot = sum(_elements(s) for s in _leaves(custom["observation_space"]))
    per_slot += sum(_elements(s) for s in _leaves(custom["action_space"])) + 6
    steps, envs = custom.get("n_steps", 2048), custom.get("n_envs", 1)
    need = 4 * steps * envs * per_slot
    if need > MAX_ROLLOUT_BYTES:
        raise ValueError(
            f"{where}: n_steps = {steps} x n_envs = {envs} slots of {per_slot:,} elements make "
            f"a rollout buffer of {need / 2**30:.1f} GiB, expected at most "
            f"{MAX_ROLLOUT_BYTES / 2**30:.0f} GiB"
        )


def _check_network(custom: dict[str, Any], saved: dict[str, th.Tensor], where: str) -> None:
    """The policy the description asks for, built on the ``meta`` device (shapes only, no
    memory), must have exactly the parameters and shapes ``policy.pth`` holds: a network larger
    than its weights is refused before it is allocated."""
    kwargs = {k: v for k, v in custom.get("policy_kwargs", {}).items() if k != "device"}
    try:
        with th.device("meta"):
            policy = custom["policy_class"](
                custom["observation_space"], custom["action_space"], lambda _: 0.0, **kwargs
            )
    except (TypeError, ValueError, RuntimeError, KeyError, IndexError, AssertionError) as exc:
        raise ValueError(
            f"{where}: {DESCRIPTION}'s policy_kwargs do not build a policy for its spaces "
            f"({shorten(str(exc), 160)})"
        ) from None
    wanted = {k: tuple(v.shape) for k, v in policy.state_dict().items()}
    held = {k: tuple(v.shape) for k, v in saved.items()}
    if wanted != held:
        n_wanted = sum(math.prod(s) for s in wanted.values())
        n_held = sum(math.prod(s) for s in held.values())
        diff = sorted(set(wanted) ^ set(held)) or sorted(k for k in wanted if wanted[k] != held[k])
        raise ValueError(
            f"{where}: {DESCRIPTION} describes a network of {n_wanted:,} parameters that does "
            f"not match the {n_held:,} in policy.pth (first difference: {shorten(diff[0])})"
        )
