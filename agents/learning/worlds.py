"""The worlds a training run learns on: one scenario, or a mixture of several.

A mixture is a list of parts, each a scenario (a preset and its overrides), its share of the env
copies and, optionally, its own teacher. ``train.py``'s default, :data:`DEFAULT_MIXTURE`
(``--scenario mixture``), spans what issue 25 asks one policy to handle: teams of 3 to 10 robots,
the open field, obstacles, limited communication, and generated floor plans, caves and fields
with line-of-sight sensing, every world drawn per episode from its own seed (``map_generator``). A
mixture file is a TOML file of ``[[part]]`` tables::

    [[part]]
    scenario = "thesis-multi5"   # a preset name (or a scenario file, as --scenario takes it)
    worlds = 4                   # env copies (--n-envs, if given, splits in proportion)
    set = { n_robots = 8 }       # Scenario overrides of this part (optional)
    teacher = "discoverage"      # DAgger's teacher here (optional; --teacher overrides it)
    teacher_param = { idle_mode = "global" }

The file is untrusted input: size-checked before parsing (``mrcov_env.untrusted``), every key and
value checked, one-line errors naming the file, the part and the field.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import Any

from mrcov_env.presets import is_scenario_file
from mrcov_env.scenario import Scenario, load_toml
from mrcov_env.untrusted import shorten

__all__ = ["DEFAULT_MIXTURE", "MIXTURES", "TrainingPart", "allot", "is_mixture", "mixture_spec",
           "part_label", "read_mixture"]

MAX_PARTS = 64
PART_KEYS = ("scenario", "worlds", "set", "teacher", "teacher_param")
MAP_SET = {"line_of_sight": True, "max_steps": 600}  # episodes cut where every controller is done
# train.py's default worlds: 18 copies, one generated map of each kind (rooms, caves, fields)
# among them; thesis-multi5 keeps 4, so its row stays comparable with the single-scenario runs
# before it; office-5, field-5 and cave-5 are left out of training, to be evaluated as maps the
# policy never saw.
DEFAULT_MIXTURE: tuple[dict[str, Any], ...] = (
    {"scenario": "thesis-multi5", "worlds": 4},
    {"scenario": "thesis-multi5", "worlds": 2, "set": {"n_robots": 3}},
    {"scenario": "thesis-multi5", "worlds": 2, "set": {"n_robots": 10}},
    {"scenario": "obstacles-5", "worlds": 2},
    {"scenario": "comm-5", "worlds": 2},
    {"scenario": "rooms-5", "worlds": 2, "set": MAP_SET},
    {"scenario": "caves-5", "worlds": 2, "set": MAP_SET},
    {"scenario": "fields-5", "worlds": 2, "set": MAP_SET},
)
MIXTURES: dict[str, tuple[dict[str, Any], ...]] = {"mixture": DEFAULT_MIXTURE}


@dataclasses.dataclass(frozen=True)
class TrainingPart:
    """One scenario of a run: its table label, the resolved Scenario, its env copies and its
    teacher ((name, parameters), or None: PPO without imitation)."""

    label: str
    scenario: Scenario
    worlds: int
    teacher: tuple[str, dict[str, Any]] | None


def _read(source: Any) -> dict[str, Any] | None:
    """A file's top-level table if ``source`` names a TOML file that holds ``[[part]]`` tables,
    else None (read once, size-checked; a file that cannot be read is left to the scenario
    resolution, whose error names it)."""
    if not is_scenario_file(source):  # the one rule of what names a file
        return None
    try:
        data = load_toml(source)
    except (OSError, ValueError):
        return None
    return data if "part" in data else None


def is_mixture(source: Any) -> bool:
    """Whether ``source`` names a mixture: a name in :data:`MIXTURES`, or a TOML file whose
    top level holds ``[[part]]`` tables."""
    return (isinstance(source, str) and source in MIXTURES) or _read(source) is not None


def read_mixture(source: Any) -> list[dict[str, Any]] | None:
    """:func:`mixture_spec` of a mixture, None for anything else; a file is read once."""
    if isinstance(source, str) and source in MIXTURES:
        return mixture_spec(source)
    data = _read(source)
    return None if data is None else _checked(data, source)


def mixture_spec(source: str | os.PathLike) -> list[dict[str, Any]]:
    """The parts of a mixture (:data:`MIXTURES` name or file), checked: ``ValueError`` /
    ``TypeError`` in one line naming the file, the part and the field."""
    if isinstance(source, str) and source in MIXTURES:
        return [dict(p) for p in MIXTURES[source]]
    return _checked(load_toml(source), source)


def _checked(data: dict[str, Any], source: str | os.PathLike) -> list[dict[str, Any]]:
    shown = shorten(os.fspath(source), 200)
    extra = sorted(set(data) - {"part"})
    if extra:
        raise ValueError(f"mixture file {shown}: unknown top-level key {shorten(extra[0])}: "
                         "expected only [[part]] tables")  # fmt: skip
    parts = data.get("part")
    if not isinstance(parts, list) or not 1 <= len(parts) <= MAX_PARTS:
        raise ValueError(f"mixture file {shown}: 'part' must be 1 to {MAX_PARTS} [[part]] tables, "
                         f"got {shorten(parts)}")  # fmt: skip
    out = []
    for i, part in enumerate(parts):
        where = f"mixture file {shown}, part {i}"
        if not isinstance(part, dict):
            raise ValueError(f"{where}: expected a [[part]] table, got {shorten(part)}")
        unknown = sorted(set(part) - set(PART_KEYS))
        if unknown:
            raise ValueError(f"{where}: unknown key {shorten(unknown[0])}: expected "
                             f"{', '.join(PART_KEYS)}")  # fmt: skip
        if not isinstance(part.get("scenario"), str):
            raise ValueError(f"{where}: scenario = {shorten(part.get('scenario'))}: expected a "
                             "preset name or a .toml scenario file, as --scenario takes it")  # fmt: skip
        worlds = part.get("worlds", 1)
        if not (isinstance(worlds, int) and not isinstance(worlds, bool) and 1 <= worlds <= 1024):
            raise ValueError(f"{where}: worlds = {shorten(worlds)}: expected an integer in "
                             "[1, 1024]")  # fmt: skip
        for key in ("set", "teacher_param"):
            if not isinstance(part.get(key, {}), dict):
                raise ValueError(f"{where}: {key} = {shorten(part[key])}: expected a table")
        if "teacher" in part and not isinstance(part["teacher"], str):
            raise ValueError(f"{where}: teacher = {shorten(part['teacher'])}: expected a "
                             "controller name")  # fmt: skip
        out.append({**part, "worlds": worlds})
    return out


def allot(total: int, weights: Sequence[int], what: str) -> list[int]:
    """``total`` split over the parts in proportion to ``weights``, at least one each (largest
    remainders first, then the earlier part): how the env copies, DAgger's episodes and the
    curve's episodes are dealt to a mixture's parts."""
    if total < len(weights):
        raise ValueError(f"{what} = {total} is too few for the mixture's {len(weights)} parts: "
                         f"expected at least {len(weights)} (one per part)")  # fmt: skip
    spare, whole = total - len(weights), sum(weights)
    exact = [spare * w / whole for w in weights]
    counts = [1 + int(x) for x in exact]
    order = sorted(range(len(weights)), key=lambda i: (-(exact[i] - int(exact[i])), i))
    for i in order[: total - sum(counts)]:
        counts[i] += 1
    return counts


def part_label(preset: str, settings: Mapping[str, Any]) -> str:
    """The tables' scenario column: the preset's name with the settings applied to it."""
    return f"{preset}[{','.join(f'{k}={v}' for k, v in settings.items())}]"
