"""The named scenarios, and the one entry point from a scenario's source to its Scenario.

:data:`SCENARIOS` maps each name to its frozen :class:`~mrcov_env.scenario.Scenario` (the
thesis's chapter-5 experiments, Turanli 2011, and a few harder settings) and
:data:`PRESET_SOURCES` says where each comes from. The presets of :data:`GENERATED_PRESETS`
(``rooms-5``, ``caves-5``, ``fields-5``) draw a new floor plan every episode from its seed
(``Scenario.map_generator``); to evaluate on maps no training run has seen, use the seeds of
:data:`HELD_OUT_SEEDS`, ``[2**31, 2**31 + 10000)``: training's env seeds are :data:`TRAIN_SEEDS`,
``[0, 2**31)`` (:func:`is_held_out` tells them apart; ``docs/scenarios.md``, "Generated maps").

:func:`resolve_source` is the one place a scenario's source, a preset name, a TOML scenario file or
a Scenario, plus overrides becomes the Scenario everything downstream reads; :func:`get_scenario`
and :func:`resolve_scenario` are its two spellings (keywords or a mapping), and every front end
(``parallel_env``, ``batched_env``, ``agents.make_vec_env``, ``TrainConfig``, ``evaluate.py``)
goes through it. Its rules, decided here once:

- **What is a TOML file** (:func:`is_scenario_file`): any ``os.PathLike`` (a ``Path``); a ``str``
  that ends in ``.toml``; or a ``str`` that is no preset's name and names an existing file. A
  preset's name is never read as a file, and a missing ``*.toml`` is "not found", not an unknown
  preset. A relative path is relative to the working directory; a file is read through
  :func:`mrcov_env.scenario.load_toml` (regular files of at most 1 MiB, one-line errors).
- **start_jitter**, highest first: an explicit ``start_jitter`` in the overrides; then the TOML
  file's own ``start_jitter`` key; then ``default_start_jitter`` (a caller's protocol default:
  ``evaluate.py`` passes :data:`DEFAULT_START_JITTER`; None, the default, passes none); then the
  base's own value (a preset's 0, a Scenario's field, the dataclass default 0 for a file without
  the key). ``TrainConfig`` passes its ``start_jitter`` (default :data:`DEFAULT_START_JITTER`) as
  an explicit override, so a training run's jitter wins over a file's.
- **max_cycles**: PettingZoo's name for the episode limit, accepted as an override and stored as
  ``max_steps`` (it wins over a ``max_steps`` given beside it, as PettingZoo's ``max_cycles_test``
  expects).
- Overrides are applied with :meth:`Scenario.replace` to the base, which is valid on its own (a
  file that is not valid alone is refused even if the overrides would fix it).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

from mrcov_env.maps import example_map
from mrcov_env.maps.generate import HELD_OUT_SEEDS, TRAIN_SEEDS, is_held_out
from mrcov_env.scenario import Scenario, load_toml
from mrcov_env.untrusted import shorten

__all__ = [
    "DEFAULT_START_JITTER",
    "GENERATED_PRESETS",
    "HELD_OUT_SEEDS",
    "PRESET_SOURCES",
    "SCENARIOS",
    "TRAIN_SEEDS",
    "ResolvedScenario",
    "ScenarioSource",
    "get_scenario",
    "is_held_out",
    "is_scenario_file",
    "resolve_scenario",
    "resolve_source",
    "scenario_label",
]

# The evaluation protocol (docs/controllers.md §7): seeds vary the mines and jitter each start by
# up to ±5 m per axis. The default start_jitter of evaluate.py, train.py and the thesis suite; the
# presets themselves start exactly where their source says (start_jitter 0).
DEFAULT_START_JITTER = 5.0  # metres

# Six circular obstacles, radius 12-25 m, in the top and bottom thirds: at least 40 m clear of the
# y = 150 start line (docs/controllers.md §4 has no reference layout; these are this project's choice).
_OBSTACLES_5 = (
    (60.0, 60.0, 20.0),
    (150.0, 45.0, 25.0),
    (245.0, 75.0, 15.0),
    (65.0, 240.0, 18.0),
    (155.0, 250.0, 12.0),
    (235.0, 225.0, 22.0),
)

MAP_MAX_STEPS = 2000

SCENARIOS: dict[str, Scenario] = {
    "thesis-single": Scenario(n_robots=1, start_positions="line", n_mines=100, max_steps=3000),
    "thesis-multi5": Scenario(n_robots=5, start_positions="line", n_mines=150, max_steps=1000),
    "thesis-collision6": Scenario(
        n_robots=6, start_positions="line", n_mines=150, collision_distance=20.0, max_steps=1000
    ),
    "thesis-vig4": Scenario(n_robots=4, start_positions="grid", n_mines=150, max_steps=1000),
    "clustered-5": Scenario(
        n_robots=5,
        start_positions="line",
        n_mines=150,
        mine_layout="clustered",
        mine_clusters=4,
        mine_cluster_sigma=20.0,
        max_steps=1000,
    ),
    "obstacles-5": Scenario(
        n_robots=5, start_positions="line", n_mines=150, obstacles=_OBSTACLES_5, max_steps=1000
    ),
    "swarm-20": Scenario(n_robots=20, start_positions="line", n_mines=300, max_steps=500),
    "large-10": Scenario(
        width=600,
        height=600,
        n_robots=10,
        start_positions="grid",
        n_mines=600,
        gain_mu=None,
        gain_sigma=100.0,
        max_steps=2000,
    ),
    "sector-5": Scenario(
        n_robots=5, start_positions="line", sensor="sector", n_mines=150, max_steps=1500
    ),
    # Occupancy maps (mrcov_env/maps, made by make_examples.py): the thesis's mine density,
    # 1 per 600 m^2 of free space, and the line start in the corridor, the field, the chamber.
    "office-5": Scenario(
        map_file=example_map("office-5"),
        n_robots=5,
        start_positions="line",
        n_mines=60,
        max_steps=MAP_MAX_STEPS,
    ),
    "field-5": Scenario(
        map_file=example_map("field-5"),
        n_robots=5,
        start_positions="line",
        n_mines=136,
        max_steps=MAP_MAX_STEPS,
    ),
    "cave-5": Scenario(
        map_file=example_map("cave-5"),
        n_robots=5,
        start_positions="line",
        n_mines=40,
        max_steps=MAP_MAX_STEPS,
    ),
    # Generated maps (mrcov_env.maps.generate): a new floor plan every episode, drawn from its
    # seed, at the example maps' sizes and mine density (1 per 600 m^2 of the mean free space).
    # Evaluate on HELD_OUT_SEEDS (docs/scenarios.md, "Generated maps"); training never uses them.
    "rooms-5": Scenario(
        map_generator="rooms",
        width=240,
        height=160,
        n_robots=5,
        start_positions="line",
        n_mines=60,
        max_steps=MAP_MAX_STEPS,
    ),
    "caves-5": Scenario(
        map_generator="cave",
        width=240,
        height=240,
        n_robots=5,
        start_positions="line",
        n_mines=45,
        max_steps=MAP_MAX_STEPS,
    ),
    "fields-5": Scenario(
        map_generator="field",
        width=300,
        height=300,
        n_robots=5,
        start_positions="line",
        n_mines=130,
        max_steps=MAP_MAX_STEPS,
    ),
    # Limited communication (mrcov_env.core.knowledge): each robot keeps its own map.
    "comm-5": Scenario(
        n_robots=5, start_positions="line", n_mines=150, max_steps=1000, comm_range=75.0
    ),
}

PRESET_SOURCES: dict[str, str] = {
    "thesis-single": "thesis §5.2: one robot at the centre (150, 150), 100 mines, 910 iterations "
    "reported (docs/controllers.md §8b prototype: 917)",
    "thesis-multi5": "thesis §5.3: 5 robots, 150 mines, 267 iterations reported; starts unknown, "
    "line x = 130..170 from docs/controllers.md §8b",
    "thesis-collision6": "thesis §5.4: 6 robots 10 m apart with R_c = 20 m (docs/controllers.md §3)",
    "thesis-vig4": "thesis §5.5: 4 robots, VIG vs DISC, 150 mines; ±10 m square (docs/controllers.md §8b)",
    "clustered-5": "docs/controllers.md §2: VIG needs clustered mines (4 Gaussian clusters, sigma 20 m)",
    "obstacles-5": "docs/controllers.md §4: circular-obstacle avoidance; obstacle layout is this project's",
    "swarm-20": "harder: many robots (thesis §5.5 mentions 20-robot runs)",
    "large-10": "harder: 600 x 600 map, 10 robots, Φ centred with sigma 100 m",
    "sector-5": "thesis ch. 4: anisotropic (sector) sensor, Θ = pi/4",
    "office-5": "map file: 240 x 160 m office, rooms off a 10 m corridor, 4 m doors (this project's)",
    "field-5": "map file: 300 x 300 m field, no-go zones, a river with two bridges (this project's)",
    "cave-5": "map file: 240 x 240 m cave, cellular-automaton passages (this project's)",
    "comm-5": "limited communication: thesis-multi5 with a 75 m radio, per-robot maps (this "
    "project's; the thesis shares one map)",
    "rooms-5": "generated per episode: 240 x 160 m office floors, rooms off corridors, 3 m doors "
    "(this project's, mrcov_env.maps.generate)",
    "caves-5": "generated per episode: 240 x 240 m cellular-automaton caves off a main gallery "
    "(this project's, mrcov_env.maps.generate)",
    "fields-5": "generated per episode: 300 x 300 m open fields, scattered discs, blocks and "
    "ellipses over 12 % of the ground (this project's, mrcov_env.maps.generate)",
}

# The presets whose map is drawn per episode (Scenario.map_generator).
GENERATED_PRESETS = tuple(name for name, s in SCENARIOS.items() if s.map_generator is not None)


ScenarioSource = str | os.PathLike | Scenario  # a preset name, a TOML file, a Scenario


class ResolvedScenario(NamedTuple):
    """What :func:`resolve_source` made of a source and its overrides."""

    scenario: Scenario  # the validated Scenario
    label: str  # the preset's name, the file's stem, or the preset a Scenario equals or "custom"
    overrides: dict[str, Any]  # what was applied to the base (max_cycles as max_steps, and
    # start_jitter when default_start_jitter supplied it)


def is_scenario_file(source: Any) -> bool:
    """Whether ``source`` names a TOML scenario file (module docstring): any ``os.PathLike``, a
    ``str`` ending in ``.toml``, or a ``str`` that is no preset's name and an existing file."""
    if isinstance(source, os.PathLike):
        return True
    if not isinstance(source, str):
        return False
    # os.path.isfile: False, never an exception, for a name the OS cannot look up
    return source.endswith(".toml") or (source not in SCENARIOS and os.path.isfile(source))


def scenario_label(source: ScenarioSource) -> str:
    """A source's name, without reading it: a preset's name, a TOML file's stem, or for a
    Scenario the preset it equals, else ``"custom"`` (run folders and tables are named by it)."""
    if isinstance(source, Scenario):
        return next((k for k, v in SCENARIOS.items() if v == source), "custom")
    if is_scenario_file(source):
        return Path(os.fspath(source)).stem
    if isinstance(source, str):
        return source
    raise _source_type_error(source)


def resolve_source(
    source: ScenarioSource,
    overrides: Mapping[str, Any] | None = None,
    *,
    default_start_jitter: float | None = None,
) -> ResolvedScenario:
    """The one entry point: ``source`` (a preset name, a TOML file, a Scenario) with
    ``overrides`` applied and validated, its label and the overrides applied. The rules (what
    is a file, whose ``start_jitter`` wins, ``max_cycles``) are the module docstring's.

    Raises ``ValueError`` (an unknown preset, naming the closest; a missing file, a directory, a
    malformed file or field) or ``TypeError`` (a source of another type, an unknown field), in
    one line."""
    if overrides is None:
        ov: dict[str, Any] = {}
    elif isinstance(overrides, Mapping) and all(isinstance(k, str) for k in overrides):
        ov = dict(overrides)
    else:
        raise TypeError(
            f"overrides must be a mapping of Scenario field names to values, got "
            f"{type(overrides).__name__} {shorten(overrides)}"
        )
    if "max_cycles" in ov:  # PettingZoo's name for the episode limit (max_cycles_test)
        ov["max_steps"] = ov.pop("max_cycles")
    own_jitter = False
    if isinstance(source, Scenario):
        base = source
    elif is_scenario_file(source):
        data = _read_file(source)
        base = Scenario.from_dict(data)
        own_jitter = "start_jitter" in data
    elif isinstance(source, str):
        base = _preset(source)
    else:
        raise _source_type_error(source)
    if default_start_jitter is not None and "start_jitter" not in ov and not own_jitter:
        ov["start_jitter"] = default_start_jitter
    scenario = base.replace(**ov) if ov else base
    return ResolvedScenario(scenario, scenario_label(source), ov)


def resolve_scenario(
    source: ScenarioSource,
    overrides: Mapping[str, Any] | None = None,
    *,
    default_start_jitter: float | None = None,
) -> Scenario:
    """:func:`resolve_source`'s Scenario (the overrides as a mapping: the env front ends' form)."""
    return resolve_source(source, overrides, default_start_jitter=default_start_jitter).scenario


def get_scenario(source: ScenarioSource, /, **overrides: Any) -> Scenario:
    """A preset by name, a TOML scenario file or a given Scenario, with ``overrides`` applied
    and validated (:func:`resolve_source`; a Scenario or preset without overrides is returned
    as it is)."""
    return resolve_source(source, overrides).scenario


def _preset(name: str) -> Scenario:
    base = SCENARIOS.get(name)
    if base is None:
        short = len(name) <= 100  # difflib's cost grows with the text
        close = difflib.get_close_matches(name, SCENARIOS, n=1) if short else []
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(
            f"unknown scenario {shorten(name)}{hint}: expected a .toml scenario file, a Scenario "
            f"or one of {', '.join(map(repr, SCENARIOS))}"
        )
    return base


def _read_file(source: str | os.PathLike[str]) -> dict[str, Any]:
    """The file's top-level table; a missing file or a directory as a one-line ValueError (as
    every other refusal of a scenario file is)."""
    try:
        return load_toml(source)  # refuses a FIFO, a device, a huge or malformed file
    except FileNotFoundError:
        raise ValueError(f"scenario file {_shown(source)} not found") from None
    except IsADirectoryError:
        raise ValueError(
            f"scenario file {_shown(source)} is a directory, not a TOML file"
        ) from None


def _shown(source: str | os.PathLike[str]) -> str:
    return shorten(os.fspath(source), 200)


def _source_type_error(source: Any) -> TypeError:
    return TypeError(
        "scenario must be a preset name, a .toml path or a Scenario, got "
        f"{type(source).__name__} {shorten(source)}"
    )
