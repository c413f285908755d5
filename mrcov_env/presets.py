"""The named scenarios: the thesis's chapter-5 experiments (Turanli 2011) and a few harder settings.

:data:`SCENARIOS` maps each name to its frozen :class:`~mrcov_env.scenario.Scenario`,
:data:`PRESET_SOURCES` says where each comes from, and :func:`get_scenario` is the one place a
name (or a Scenario) plus overrides becomes the Scenario everything downstream reads.
"""

from __future__ import annotations

import difflib
from typing import Any

from mrcov_env.maps import example_map
from mrcov_env.scenario import Scenario
from mrcov_env.untrusted import shorten

__all__ = ["DEFAULT_START_JITTER", "PRESET_SOURCES", "SCENARIOS", "get_scenario"]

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
}


def get_scenario(name_or_scenario: str | Scenario, **overrides: Any) -> Scenario:
    """A preset by name (or a given Scenario), with ``overrides`` applied and validated."""
    if isinstance(name_or_scenario, Scenario):
        base = name_or_scenario
    elif isinstance(name_or_scenario, str):
        base = SCENARIOS.get(name_or_scenario)
        if base is None:
            short = len(name_or_scenario) <= 100  # difflib's cost grows with the text
            close = difflib.get_close_matches(name_or_scenario, SCENARIOS, n=1) if short else []
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(
                f"unknown scenario {shorten(name_or_scenario)}{hint}: expected a Scenario or one of "
                f"{', '.join(map(repr, SCENARIOS))}"
            )
    else:
        raise TypeError(
            "get_scenario expects a preset name or a Scenario, got "
            f"{type(name_or_scenario).__name__} {shorten(name_or_scenario)}"
        )
    return base.replace(**overrides) if overrides else base
