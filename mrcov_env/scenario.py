"""Scenario: everything that defines one coverage / mine-clearance experiment, in one frozen value.

A :class:`Scenario` is the only configuration the world (``mrcov_env.core``), the PettingZoo env and
the scripted baselines read. It is immutable and hashable, so it can be shared between processes,
used as a cache key and compared for equality (the TOML round trip gives an equal value).

Every value is checked once, when the scenario is built: an impossible value raises ``ValueError``
(or ``TypeError`` for a wrong type) naming the field, the value and what is allowed, and an unknown
keyword raises ``TypeError`` naming the closest valid field. Nothing downstream has to re-validate
and nothing is silently reinterpreted. Each field's type and range are declared once, on the field:
its annotation drives the conversion and its metadata's range the check (``_f`` below).

Limits, so that a scenario that validates never fails later with a ``MemoryError``: sizes are
bounded field by field (``MAX_MAP_SIDE`` cells per side, ``MAX_ROBOTS``, ``MAX_OBS_SIZE``, ...),
and then the whole world: :func:`memory_estimate` (bytes of one world's arrays and temporaries at
their peak, a formula of width x height, n_robots, n_mines, comm_range and the observation
sizes, computed without allocating) must be at most ``MAX_WORLD_BYTES`` = 8 GiB, a third of a
24 GiB machine (a trainer also holds its evaluation world and torch). The largest preset needs
16 MiB; a 4096 x 4096 map 0.7 GiB; what exceeds the limit is in practice ``comm_range`` with many
robots on a large map (each robot keeps its own maps: about 290 MiB per robot at 4096 x 4096).
:func:`check_memory` also bounds ``n_envs`` worlds by ``MAX_BATCH_BYTES`` = 16 GiB
(``BatchedEnv`` and ``train.py --n-envs`` call it). A TOML scenario file is read through
:func:`mrcov_env.untrusted.read_regular`, at most ``MAX_TOML_BYTES`` = 1 MiB (a FIFO or a device
is refused without reading). Every message is one line, its values shortened.

The named presets and :func:`~mrcov_env.presets.get_scenario` live in :mod:`mrcov_env.presets`.
Geometry: cells are 1 m, cell ``[ix, iy]`` has its centre at ``(ix + 0.5, iy + 0.5)`` and the map
covers ``[0, width] x [0, height]`` (``docs/controllers.md`` §0).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import os
import typing
from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from mrcov_env.maps import load_map
from mrcov_env.maps.generate import DEFAULTS as _MAP_DEFAULTS
from mrcov_env.maps.generate import GENERATORS as MAP_GENERATORS
from mrcov_env.maps.generate import RANGES as _MAP_RANGES
from mrcov_env.untrusted import check_path_text, read_regular, shorten

__all__ = [
    "ACTION_MODES",
    "KINEMATICS",
    "MAP_GENERATORS",
    "MAX_BATCH_BYTES",
    "MAX_TOML_BYTES",
    "MAX_WORLD_BYTES",
    "MINE_LAYOUTS",
    "OBS_MODES",
    "RADIOS",
    "REWARD_MODES",
    "SENSORS",
    "START_LAYOUTS",
    "VIG_MODES",
    "Scenario",
    "check_memory",
    "memory_estimate",
]

START_LAYOUTS = ("line", "grid", "spread", "random")
MINE_LAYOUTS = ("uniform", "clustered")
SENSORS = ("disk", "sector")
RADIOS = ("disk", "line_of_sight", "multiwall")  # mrcov_env.core.radio documents each model
KINEMATICS = ("unicycle", "holonomic", "diffdrive")
ACTION_MODES = ("heading", "torque")  # torque: the two wheel torques (diffdrive only)
VIG_MODES = ("density", "unit")
REWARD_MODES = ("team", "individual")
OBS_MODES = ("dict", "flat", "image")  # mrcov_env.observations documents each layout

MAX_MAP_SIDE = 4096  # cells; the world holds a few float64 grids of width x height
MAX_ROBOTS = 1024
MAX_CLUSTERS = 10_000
MAX_OBS_SIZE = 512
MAX_DISCRETE_TURNS = 1024  # turn rates in Discrete(k): 1024 already steps by 2 pi / 1023 rad
MAX_STEPS = 2**31 - 1  # fits every int32 step counter (and TOML's 64-bit integers)
MIN_LENGTH, MAX_LENGTH = 1e-3, 1e6  # metres, for radii, speeds, Gaussian widths and obstacles
MIN_ANGLE = 1e-3  # radians: the sector sensor's quality divides by its half-angle
MAX_REWARD_WEIGHT = 1e6
MAX_PHYSICAL = 1e6  # bound on masses [kg], inertias [kg m^2], frictions and torques [N m]
MAX_WORLD_BYTES = 8 * 2**30  # memory_estimate of one world: a third of a 24 GiB machine
MAX_BATCH_BYTES = 16 * 2**30  # memory_estimate of a BatchedEnv's n_envs worlds together
MAX_TOML_BYTES = 2**20  # a scenario file is a few dozen lines: 1 MiB is ample
_LINE_SPACING = 10.0  # metres between neighbours on the "line" layout (docs/controllers.md §3, §8b)
_GRID_SPACING = 20.0  # metres between neighbours on the "grid" layout (4 robots: ±10 m square)


# ---------------------------------------------------------------------- field declarations
# Each field's type is its annotation and its range its metadata, declared once, on the field:
# Scenario converts every field annotated int, float, bool or a choice str (metadata "choices"),
# or one of these or None, by its annotation (a wrong type raises TypeError), refuses a non-finite
# float, then holds it to its metadata "range" (ValueError naming the field, the value and the
# range's text). The structured fields (start_positions, start_headings, obstacles, gain_mu,
# map_file) have their own normalisation; what relates two fields is checked in validate().
# A new field declares itself alone, e.g. ``obs_local_cell: int = _f(1, _ints(1, MAX_OBS_SIZE))``.
# Upper bounds keep every allocation a machine can hold: a size that validates never fails later
# with a MemoryError or an overflow.


@dataclasses.dataclass(frozen=True)
class _Range:
    """Values ``lo <= v <= hi`` (``lo < v`` if ``open_lo``; even ones only if ``even``; never one
    of ``skip``); ``expected`` is what a refusal says is expected."""

    lo: float
    hi: float
    expected: str
    open_lo: bool = False
    even: bool = False
    skip: tuple[int, ...] = ()

    def __contains__(self, v: Any) -> bool:
        low = self.lo < v if self.open_lo else self.lo <= v
        return low and v <= self.hi and not (self.even and v % 2) and v not in self.skip


def _ints(lo: int, hi: int | None = None) -> _Range:
    if hi is None:
        return _Range(lo, math.inf, f"an integer >= {lo}")
    return _Range(lo, hi, f"an integer in [{lo}, {hi}]")


def _lengths(lo: float) -> _Range:
    """A length in metres: squared in the kernels, so bounded where float64 stays exact."""
    return _Range(lo, MAX_LENGTH, f"a length in [{lo:g}, {MAX_LENGTH:g}] metres")


def _fraction() -> _Range:
    """A number in (0, 1]: a threshold or a goal's fraction."""
    return _Range(0.0, 1.0, "a number in (0, 1]", open_lo=True)


# reward weights are summed per step: bounded so that a reward stays finite
_WEIGHT = _Range(-MAX_REWARD_WEIGHT, MAX_REWARD_WEIGHT,
                 f"a weight in [-{MAX_REWARD_WEIGHT:g}, {MAX_REWARD_WEIGHT:g}]")  # fmt: skip
_PHYSICAL = _Range(0.0, MAX_PHYSICAL, f"a number in [0, {MAX_PHYSICAL:g}]")
_POSITIVE_PHYSICAL = _Range(0.0, MAX_PHYSICAL, f"a number in (0, {MAX_PHYSICAL:g}]", open_lo=True)


def _map_field(key: str, default: Any = "rooms") -> Any:
    """A map generator parameter's field: its range from ``mrcov_env.maps.generate.RANGES``, its
    default the rooms generator's (``DEFAULTS``) or ``default``."""
    lo, hi, expected = _MAP_RANGES[key]
    value = _MAP_DEFAULTS["rooms"][key] if default == "rooms" else default
    return _f(value, _Range(lo, hi, expected))


def _f(default: Any, range: _Range | None = None, choices: tuple[str, ...] | None = None) -> Any:
    """A field's default, with its range or its choices as metadata."""
    metadata = {"range": range} if range is not None else {}
    if choices is not None:
        metadata["choices"] = choices
    return dataclasses.field(default=default, metadata=metadata)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One experiment's map, robots, mines, sensor, dynamics, rewards and limits.

    Lengths are in metres (1 cell = 1 m), angles in radians, rates per step. ``start_positions``
    is either explicit ``(x, y)`` points, one per robot, or a layout name from
    :data:`START_LAYOUTS`; the actual poses come from :func:`mrcov_env.core.generation.start_poses`.
    Lists given for tuple
    fields are stored as tuples of floats, so equal inputs give equal, hashable scenarios.

    ``map_file`` (None: the open rectangle) is stored as an absolute path; the occupancy map it
    names (:mod:`mrcov_env.maps`) blocks its occupied and unknown cells and sets ``width`` and
    ``height`` (left None, they follow it; another value is an error); ``obstacles`` add on top.
    ``map_generator`` (not with ``map_file``) draws a new map at every episode's begin from its
    seed instead (:mod:`mrcov_env.maps.generate`, ``core.generation.episode_map``), of
    ``width`` x ``height`` (300 x 300 when None), with the ``map_*`` parameters.

    Cost: a step senses every cell within ``vision_radius`` of each robot, ``n_robots x min(pi
    vision_radius^2, width x height)`` cells (about 4 ns each: 1024 robots that each see all of a
    4096 x 4096 map take about a minute a step); the sector sensor's mine draws cost the same per
    unfound mine in range.
    """

    width: int | None = _f(None, _ints(1, MAX_MAP_SIDE))  # None: 300 m, or the map file's width
    height: int | None = _f(None, _ints(1, MAX_MAP_SIDE))  # None: 300 m, or the map file's height
    n_robots: int = _f(5, _ints(1, MAX_ROBOTS))
    start_positions: str | tuple[tuple[float, float], ...] = "line"
    start_headings: float | tuple[float, ...] = 0.0
    start_jitter: float = _f(0.0, _lengths(0.0))
    n_mines: int = _f(150, _ints(0))  # and at most the free cells (validate)
    mine_layout: str = _f("uniform", choices=MINE_LAYOUTS)
    mine_clusters: int = _f(4, _ints(1, MAX_CLUSTERS))
    mine_cluster_sigma: float = _f(20.0, _lengths(MIN_LENGTH))
    vision_radius: float = _f(20.0, _lengths(MIN_LENGTH))
    sensor: str = _f("disk", choices=SENSORS)
    # the sector sensor's quality divides by its half-angle
    sensor_half_angle: float = _f(
        math.pi / 4, _Range(MIN_ANGLE, math.pi, f"an angle in [{MIN_ANGLE:g}, pi] radians")
    )
    sector_coverage_threshold: float = _f(0.5, _fraction())
    # a cell (and its mine) is sensed only if the segment from the robot to its centre touches
    # no blocked cell but the robot's own (mrcov_env.core.line_of_sight, docs/sensing.md)
    line_of_sight: bool = _f(False)
    speed: float = _f(4.5, _lengths(MIN_LENGTH))
    max_turn_rate: float = _f(math.pi, _Range(0.0, math.pi, "a number in (0, pi]", open_lo=True))
    kinematics: str = _f("unicycle", choices=KINEMATICS)
    speed_control: bool = False
    discrete_turns: int = _f(
        0,
        _Range(0, MAX_DISCRETE_TURNS, "0 (continuous Box actions) or an integer in "
               f"[2, {MAX_DISCRETE_TURNS}] (Discrete turn rates)", skip=(1,)),
    )  # fmt: skip
    # kinematics="diffdrive" (mrcov_env.core.dynamics): the env's action as a heading rate and
    # speed tracked by a wheel-torque controller ("heading"), or the two wheel torques ("torque").
    # The defaults are a small field robot (about 44 kg, wheels 0.3 m across, 0.56 m apart). The
    # model's parameters (thesis §2, eq. 2.7-2.17) are read only with kinematics="diffdrive" and
    # ignored otherwise (as sensor_half_angle is with the disk sensor), but always validated, so
    # that switching the kinematics keeps a scenario valid.
    action_mode: str = _f("heading", choices=ACTION_MODES)
    wheel_radius: float = _f(0.15, _lengths(MIN_LENGTH))  # R [m]
    axle_half_length: float = _f(0.28, _lengths(MIN_LENGTH))  # L [m]: half the wheels' distance
    mass: float = _f(40.0, _POSITIVE_PHYSICAL)  # m [kg]: the body, without its wheels
    wheel_mass: float = _f(2.0, _PHYSICAL)  # m_w [kg]: each wheel
    inertia: float = _f(2.5, _PHYSICAL)  # I_0 [kg m^2]: the body about its centre of gravity
    wheel_inertia: float = _f(0.0225, _PHYSICAL)  # I_w [kg m^2]: each wheel (m_w R^2 / 2)
    cog_offset: float = 0.0  # y_c [m] of eq. 2.9-2.14 (x_c = 0): towards the left wheel
    viscous_friction: float = _f(0.1, _PHYSICAL)  # F_v [N m s / rad]: per wheel
    static_friction: float = _f(0.3, _PHYSICAL)  # F_s [N m]: per wheel, below max_torque
    max_torque: float = _f(20.0, _POSITIVE_PHYSICAL)  # [N m]: per wheel, in both action modes
    collision_distance: float = _f(1.0, _lengths(0.0))
    map_file: str | None = None  # an occupancy map (mrcov_env.maps); obstacles add on top
    # A floor plan drawn per episode from its seed (mrcov_env.maps.generate; not with map_file):
    # "rooms", "cave" or "field"; the map_* parameters below are read by the kinds named beside
    # them (None: the kind's default) and, like comm_every, refused without a generator.
    map_generator: str | None = _f(None, choices=MAP_GENERATORS)
    map_room_size: float = _map_field("room_size")  # rooms: a room's nominal side, 24 m
    map_corridor_width: float = _map_field("corridor_width")  # rooms: 6 m
    map_door_width: float = _map_field("door_width")  # rooms: 3 m
    # cave: the automaton's initial rock fraction (0.48); field: the area covered (0.12)
    map_density: float | None = _map_field("density", None)
    # cave: the automaton's cell (3 m); field: an obstacle's mean radius (6 m)
    map_feature_size: float | None = _map_field("feature_size", None)
    obstacles: tuple[tuple[float, float, float], ...] = ()
    gain_mu: tuple[float, float] | None = None
    gain_sigma: float = _f(50.0, _lengths(MIN_LENGTH))
    vig_radius: float = _f(20.0, _lengths(MIN_LENGTH))
    vig_max_amplitude: float = _f(1.0, _Range(0.0, math.inf, "a finite number > 0", open_lo=True))
    vig_mode: str = _f("density", choices=VIG_MODES)
    reward_explore: float = _f(0.01, _WEIGHT)
    reward_mine: float = _f(1.0, _WEIGHT)
    penalty_collision: float = _f(0.5, _WEIGHT)
    penalty_obstacle: float = _f(0.5, _WEIGHT)
    penalty_time: float = _f(0.01, _WEIGHT)
    reward_mode: str = _f("team", choices=REWARD_MODES)
    goal_coverage: float = _f(1.0, _fraction())
    goal_all_mines: bool = False
    # Limited communication (mrcov_env.core.knowledge): None = one shared map, the thesis's.
    # metres: robots at most this far apart exchange maps
    comm_range: float | None = _f(
        None, _Range(0.0, MAX_LENGTH, f"a length in [0, {MAX_LENGTH:g}] m")
    )
    # steps between exchanges (at steps 0, comm_every, 2 comm_every, ...)
    comm_every: int = _f(1, _ints(1, MAX_STEPS))
    # probability that a link in range is down at an exchange
    comm_loss: float = _f(0.0, _Range(0.0, 1.0, "a probability in [0, 1]"))
    # None: merge over connected components; k: k relay rounds
    comm_hops: int | None = _f(None, _ints(1, MAX_ROBOTS))
    # which links in range are up (mrcov_env.core.radio, docs/sensing.md): "disk" all of them,
    # "line_of_sight" those no wall cuts, "multiwall" those whose power through the walls
    # (COST 231 multi-wall: free-space loss + radio_wall_loss_db per wall) clears the sensitivity
    radio: str = _f("disk", choices=RADIOS)
    radio_tx_power_dbm: float = _f(20.0, _Range(-100.0, 100.0, "a power in [-100, 100] dBm"))
    radio_frequency_ghz: float = _f(2.4, _Range(1e-3, 1e3, "a frequency in [0.001, 1000] GHz"))
    radio_wall_loss_db: float = _f(3.4, _Range(0.0, 200.0, "a loss in [0, 200] dB per wall"))
    radio_sensitivity_dbm: float = _f(-65.0, _Range(-200.0, 100.0, "a power in [-200, 100] dBm"))
    max_steps: int = _f(1000, _ints(1, MAX_STEPS))
    obs_local_size: int = _f(
        64, _Range(8, MAX_OBS_SIZE, f"an even integer in [8, {MAX_OBS_SIZE}]", even=True)
    )
    # the smallest image SB3's NatureCNN (MultiInputPolicy) takes
    obs_global_size: int = _f(36, _ints(4, MAX_OBS_SIZE))
    obs_mode: str = _f("dict", choices=OBS_MODES)
    # metres per cell of the crop (it covers obs_local_size metres: obs_local_size / obs_local_cell
    # cells, each the max over its cells' values) and map blocks per cell of the map image
    # (obs_global_size / obs_global_cell cells); 1: every observation as before they existed
    obs_local_cell: int = _f(1, _ints(1, MAX_OBS_SIZE))
    obs_global_cell: int = _f(1, _ints(1, MAX_OBS_SIZE))
    # the observation also holds the "frontier" / "mine_frontier" / "frontier_path" / "contact"
    # keys (obs_mode "dict" only)
    obs_frontier: bool = _f(False)
    obs_mine_frontier: bool = _f(False)
    obs_frontier_path: bool = _f(False)
    obs_contact: bool = _f(False)

    # ------------------------------------------------------------------ construction

    def __post_init__(self) -> None:
        """Normalise containers and numbers (so equal inputs compare equal), then validate."""
        self._normalise()
        self.validate()

    def _normalise(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        self._normalise_map(put)
        for spec in _SPECS:  # by annotation
            value = getattr(self, spec.name)
            if value is not None or not spec.optional:
                put(spec.name, spec.convert(value))

        sp = self.start_positions
        if not isinstance(sp, str):
            put("start_positions", _as_points("start_positions", sp, 2, "(x, y)"))
        sh = self.start_headings
        if isinstance(sh, (list, tuple, np.ndarray)):
            put(
                "start_headings",
                tuple(_as_float(f"start_headings[{i}]", h) for i, h in enumerate(sh)),
            )
        else:
            put(
                "start_headings",
                _as_float("start_headings", sh, "a real number or a sequence of numbers"),
            )
        put("obstacles", _as_points("obstacles", self.obstacles, 3, "(x, y, radius)"))
        if self.gain_mu is not None:
            if isinstance(self.gain_mu, str) or not isinstance(
                self.gain_mu, (list, tuple, np.ndarray)
            ):
                raise TypeError(_type_msg("gain_mu", self.gain_mu, "None or a sequence (x, y)"))
            put("gain_mu", _as_point("gain_mu", self.gain_mu, 2, "(x, y)"))

    def validate(self) -> None:
        """Raise ``ValueError`` naming the field, the value and the allowed range if any is invalid.

        Called on construction (and so by :meth:`replace`); public so callers can re-assert it.
        """
        for spec in _SPECS:  # each field alone, against its declaration, in the fields' order
            spec.check(getattr(self, spec.name))

        for cell, side in (("obs_local_cell", "obs_local_size"),
                           ("obs_global_cell", "obs_global_size")):  # fmt: skip
            if getattr(self, side) % getattr(self, cell):
                raise ValueError(
                    f"Scenario.{cell} = {getattr(self, cell)} is invalid with {side} = "
                    f"{getattr(self, side)}: expected a divisor of {side} (its image has "
                    f"{side} / {cell} cells a side)"
                )
        local_side = self.obs_local_size // self.obs_local_cell
        global_side = self.obs_global_size // self.obs_global_cell
        if self.obs_mode == "image" and global_side > local_side:
            raise ValueError(
                f"Scenario.obs_global_size = {self.obs_global_size} is invalid with "
                f"obs_mode='image': expected its image side ({global_side}) at most the crop's "
                f"({local_side}, obs_local_size = {self.obs_local_size}) (the map is padded into "
                "the crop's channels, not shrunk)"
            )
        for name in ("obs_frontier", "obs_mine_frontier", "obs_frontier_path", "obs_contact"):
            if getattr(self, name) and self.obs_mode != "dict":
                raise ValueError(
                    f"Scenario.{name} = True is invalid with obs_mode={self.obs_mode!r}: the "
                    "frontier and contact keys exist in obs_mode='dict' only"
                )

        self._validate_dynamics()
        self._validate_comm()
        self._validate_map_generator()
        if self.discrete_turns > 0 and (self.speed_control or self.kinematics != "unicycle"):
            raise ValueError(
                f"Scenario.discrete_turns = {self.discrete_turns} is invalid with "
                f"kinematics={self.kinematics!r}, speed_control={self.speed_control}: discrete "
                "actions are supported only for unicycle turn rates at constant speed (not "
                "supported: holonomic kinematics or speed_control); set discrete_turns=0 for "
                "continuous Box actions"
            )

        for i, (x, y, r) in enumerate(self.obstacles):  # squared in the mask and the kernels
            if not (abs(x) <= MAX_LENGTH and abs(y) <= MAX_LENGTH and 0 < r <= MAX_LENGTH):
                raise ValueError(
                    _bad(
                        f"obstacles[{i}]",
                        (x, y, r),
                        f"(x, y, radius) with |x|, |y| <= {MAX_LENGTH:g} and 0 < radius <= "
                        f"{MAX_LENGTH:g} metres",
                    )
                )
        if self.gain_mu is not None and not all(abs(v) <= MAX_LENGTH for v in self.gain_mu):
            raise ValueError(
                _bad("gain_mu", self.gain_mu, f"None or (x, y) with |x|, |y| <= {MAX_LENGTH:g}")
            )

        if isinstance(self.start_headings, tuple):
            if len(self.start_headings) != self.n_robots:
                raise ValueError(
                    f"Scenario.start_headings has {len(self.start_headings)} entries: expected one "
                    f"number for all robots or exactly n_robots = {self.n_robots} numbers"
                )
            for i, h in enumerate(self.start_headings):
                if not math.isfinite(h):
                    raise ValueError(_bad(f"start_headings[{i}]", h, "a finite number (radians)"))
        elif not math.isfinite(self.start_headings):
            raise ValueError(
                _bad("start_headings", self.start_headings, "a finite number (radians)")
            )

        grid = self._map_grid()
        free = self.width * self.height
        if self.obstacles or grid is not None:
            blocked = blocked_cells(self.width, self.height, self.obstacles, grid)
            free -= int(np.count_nonzero(blocked))
        if free < 1:  # a map file alone always has a free cell (mrcov_env.maps refuses it)
            size = f"{self.width} x {self.height}"
            of = (
                f"free cell of map_file {_path(self.map_file)} ({size})"
                if grid is not None
                else f"cell of the {size} map"
            )
            raise ValueError(
                f"Scenario.obstacles = {shorten(self.obstacles)} is invalid: they cover every "
                f"{of}; expected at least one free cell"
            )
        if self.n_mines > free:
            raise ValueError(
                _bad("n_mines", self.n_mines, f"at most the number of free cells ({free})")
            )

        self._validate_starts()
        _check_world_memory(self)  # last: the estimate reads every size checked above

    def _validate_dynamics(self) -> None:
        if not abs(self.cog_offset) < self.axle_half_length:
            raise ValueError(
                _bad(
                    "cog_offset",
                    self.cog_offset,
                    f"|cog_offset| < axle_half_length = {self.axle_half_length:g} m (the centre "
                    "of gravity between the wheels)",
                )
            )
        if not self.static_friction < self.max_torque:
            raise ValueError(
                _bad(
                    "static_friction",
                    self.static_friction,
                    f"less than max_torque = {self.max_torque:g} N m (or the wheels never turn)",
                )
            )
        m11, m12, m22 = diffdrive_mass_matrix(self)
        if not (m11 > 0.0 and m11 * m22 - m12 * m12 > 0.0):
            raise ValueError(
                f"Scenario.inertia = {self.inertia:g}, wheel_mass = {self.wheel_mass:g}, "
                f"wheel_inertia = {self.wheel_inertia:g}, cog_offset = {self.cog_offset:g} are "
                f"invalid: the mass matrix of thesis eq. 2.10-2.12 (M11 = {m11:g}, M12 = {m12:g}, "
                f"M22 = {m22:g}) is not positive definite; expected a larger inertia, wheel_mass "
                "or wheel_inertia, or a smaller |cog_offset|"
            )
        if self.action_mode == "torque" and (self.kinematics != "diffdrive" or self.speed_control):
            raise ValueError(
                f"Scenario.action_mode = 'torque' is invalid with kinematics={self.kinematics!r}, "
                f"speed_control={self.speed_control}: wheel torques need kinematics='diffdrive' "
                "(speed_control applies to action_mode='heading' only)"
            )

    def _validate_comm(self) -> None:
        if self.comm_range is None:  # one shared map: nothing to exchange, so nothing to set
            radio = [(f.name, f.default) for f in dataclasses.fields(self)
                     if f.name.startswith("radio")]  # fmt: skip
            for name, default in (("comm_every", 1), ("comm_loss", 0.0), ("comm_hops", None),
                                  *radio):  # fmt: skip
                if getattr(self, name) != default:
                    raise ValueError(
                        f"Scenario.{name} = {getattr(self, name)!r} is invalid with "
                        f"comm_range=None (one shared map): expected {default!r}, or set "
                        "comm_range (metres) to limit communication"
                    )

    def _validate_map_generator(self) -> None:
        if self.map_generator is not None and self.map_file is not None:
            raise ValueError(
                f"Scenario.map_generator = {self.map_generator!r} is invalid with map_file = "
                f"{_path(self.map_file)}: expected one of them (a generated map replaces the "
                "file's); set map_generator=None or map_file=None"
            )
        if self.map_generator is None:  # a fixed map: nothing to draw, so nothing to set
            for f in dataclasses.fields(self):
                if f.name.startswith("map_") and f.name not in ("map_file", "map_generator"):
                    value = getattr(self, f.name)
                    if value != f.default:
                        raise ValueError(
                            f"Scenario.{f.name} = {shorten(value)} is invalid with "
                            f"map_generator=None: expected {f.default!r}, or set map_generator "
                            f"to one of {', '.join(map(repr, MAP_GENERATORS))}"
                        )

    def _validate_starts(self) -> None:
        sp = self.start_positions
        if isinstance(sp, str):
            if sp not in START_LAYOUTS:
                _check_choice("start_positions", sp, START_LAYOUTS, "a layout name in")
            if sp == "random":
                return
            pos = layout_positions(sp, self.n_robots, self.width, self.height)
            where = f"layout {sp!r} puts"
            fix = "; pass explicit start_positions=((x, y), ...) or use the 'random' layout"
        else:
            if len(sp) != self.n_robots:
                raise ValueError(
                    f"Scenario.start_positions has {len(sp)} points: expected exactly n_robots = "
                    f"{self.n_robots} (x, y) points, or a layout name in {START_LAYOUTS}"
                )
            pos = np.asarray(sp, dtype=np.float64).reshape(-1, 2)
            where = "start_positions puts"
            fix = ""
        w, h = self.width, self.height
        for i, (x, y) in enumerate(pos):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(_bad(f"start_positions[{i}]", (x, y), "finite (x, y)"))
            if not (0.0 <= x <= w and 0.0 <= y <= h):
                raise ValueError(
                    f"Scenario.start_positions = {shorten(sp)} is invalid: {where} robot {i} at "
                    f"({x:g}, {y:g}), outside the map: expected every start in "
                    f"[0, {w}] x [0, {h}]{fix}"
                )
        inside = inside_obstacles(pos, self.obstacles)
        if inside.any():
            i = int(np.flatnonzero(inside)[0])
            x, y = pos[i]
            j = int(np.flatnonzero(inside_obstacles(pos[i : i + 1], self.obstacles, each=True))[0])
            raise ValueError(
                f"Scenario.start_positions = {shorten(sp)} is invalid: {where} robot {i} at "
                f"({x:g}, {y:g}), inside obstacles[{j}] = {self.obstacles[j]}: expected every "
                f"start at distance >= radius from each obstacle centre{fix}"
            )
        grid = self._map_grid()
        if grid is not None:
            walled = in_walls(pos, grid)
            if walled.any():
                i = int(np.flatnonzero(walled)[0])
                x, y = pos[i]
                ix, iy = cell_of(pos[i : i + 1], grid.shape)[0]
                raise ValueError(
                    f"Scenario.start_positions = {shorten(sp)} is invalid: {where} robot {i} at "
                    f"({x:g}, {y:g}), inside a wall of map_file {_path(self.map_file)} (cell "
                    f"({ix}, {iy}) is occupied or unknown): expected every start on a free "
                    f"cell{fix}"
                )

    def _map_grid(self) -> np.ndarray | None:
        """The map file's blocked cells (read-only, cached by mrcov_env.maps), or None."""
        return None if self.map_file is None else load_map(self.map_file, MAX_MAP_SIDE)

    def _normalise_map(self, put: Any) -> None:
        """Store ``map_file`` as an absolute path; None width/height: the map's size, else 300."""
        if self.map_file is None:
            grid_size = (300, 300)
        else:
            if not isinstance(self.map_file, (str, PathLike)):
                raise TypeError(_type_msg("map_file", self.map_file, "None or a file path"))
            if not os.fspath(self.map_file):
                raise ValueError(_bad("map_file", self.map_file, "None or a file path"))
            # refused here, naming the field (the OS would say "embedded null byte"); resolve()
            # only stats, so a FIFO is left to the map loader, which refuses it without opening
            check_path_text(self.map_file, "Scenario.map_file")
            put("map_file", str(_expand(self.map_file).resolve()))
            grid_size = load_map(self.map_file, MAX_MAP_SIDE).shape
        for name, size in zip(("width", "height"), grid_size, strict=True):
            value = getattr(self, name)
            if value is None:
                put(name, int(size))
            elif self.map_file is not None and _as_int(name, value) != size:
                raise ValueError(
                    f"Scenario.{name} = {shorten(value)} is invalid with map_file = "
                    f"{_path(self.map_file)}: "
                    f"expected the map's {name}, {size} cells of 1 m (width and height follow "
                    "the map file: leave them out)"
                )

    def replace(self, **overrides: Any) -> Scenario:
        """A validated copy with some fields changed; an unknown key raises ``TypeError``.

        Changing ``map_file`` without giving width or height makes them follow the new map.
        """
        if "map_file" in overrides:
            overrides = {"width": None, "height": None, **overrides}
        return dataclasses.replace(self, **overrides)

    # ------------------------------------------------------------------ derived geometry

    @property
    def has_blocked_cells(self) -> bool:
        """Whether a world can hold blocked cells (a map file, a generated map or discs): where
        the frontier_path floods run and the straight line is not the shortest path."""
        return bool(self.map_file or self.map_generator or self.obstacles)

    @property
    def gain_centre(self) -> tuple[float, float]:
        """Centre of the static information gain: ``gain_mu``, or the map centre when None."""
        if self.gain_mu is not None:
            return self.gain_mu
        return (self.width / 2.0, self.height / 2.0)

    # ------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict[str, Any]:
        """Plain ``{field: value}`` with lists for tuples (JSON/TOML-ready); gain_mu may be None."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scenario:
        """Build from a mapping of fields (missing ones take their defaults; unknown ones raise)."""
        if not isinstance(d, Mapping):
            raise TypeError(f"Scenario.from_dict expects a mapping, got {type(d).__name__}")
        return cls(**dict(d))

    def to_toml(self, path: str | PathLike[str] | None = None) -> str:
        """TOML text of the fields (None omitted: TOML has no null); written to ``path`` too,
        with ``map_file`` then relative to ``path``'s folder."""
        import tomli_w

        data = {k: v for k, v in self.to_dict().items() if v is not None}
        if path is not None and self.map_file is not None:  # relative to the file written
            data["map_file"] = _relative_to(self.map_file, Path(path).resolve().parent)
        text = tomli_w.dumps(data)
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    @classmethod
    def from_toml(cls, path: str | PathLike[str]) -> Scenario:
        """Load a scenario file: top-level keys are fields, omitted ones take their defaults; a
        relative ``map_file`` is relative to the TOML file's folder."""
        return cls.from_dict(load_toml(path))


def load_toml(path: str | PathLike[str]) -> dict[str, Any]:
    """The top-level table of a TOML file, for callers that need to know which keys it sets.

    Read through :func:`mrcov_env.untrusted.read_regular`: a FIFO, a device or a directory is
    refused before reading, and a file above ``MAX_TOML_BYTES`` from its size. A UTF-8 byte-order
    mark is skipped (editors on Windows write one); every error is one line naming the file
    (nesting too deep for the parser included). A relative ``map_file`` string is made absolute
    against the TOML file's folder.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10: the same parser, packaged as tomli
        try:
            import tomli as tomllib
        except ModuleNotFoundError as exc:
            raise ImportError(
                "reading a scenario file needs Python >= 3.11 (tomllib) or `pip install tomli`"
            ) from exc
    raw = read_regular(path, "scenario file", MAX_TOML_BYTES)
    shown = _path(str(Path(os.fspath(path))))
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"scenario file {shown} is not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
            f"{exc.start}): expected a UTF-8 TOML file"
        ) from None
    try:
        data = tomllib.loads(text)
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ValueError(
            f"scenario file {shown} is not valid TOML for a scenario: its arrays or inline tables "
            "nest too deeply to parse; expected the flat key = value lines of a scenario"
        ) from None
    except ValueError as exc:  # TOMLDecodeError, or an integer too long to convert
        raise ValueError(
            f"scenario file {shown} is not valid TOML: {_one_line(str(exc))}"
        ) from None
    mf = data.get("map_file")
    if isinstance(mf, str) and mf and "\x00" not in mf:  # with a NUL: Scenario refuses it
        data["map_file"] = str(Path(path).resolve().parent / _expand(mf))
    return data


# ---------------------------------------------------------------------- keyword checking

_FIELD_NAMES = tuple(f.name for f in dataclasses.fields(Scenario))
_generated_init = Scenario.__init__


_SHOWN_KEYS = 5  # unknown keywords named in the message; the rest are counted


def _check_keys(keys: Any) -> None:
    unknown = [k for k in keys if k not in _FIELD_NAMES]
    if not unknown:
        return
    parts = []
    for key in unknown[:_SHOWN_KEYS]:
        # a name longer than any field's is close to none (and difflib's cost grows with it)
        close = difflib.get_close_matches(str(key)[:40], _FIELD_NAMES, n=1, cutoff=0.6)
        parts.append(f"{shorten(key)} (did you mean {close[0]!r}?)" if close else shorten(key))
    if len(unknown) > _SHOWN_KEYS:
        parts.append(f"and {len(unknown) - _SHOWN_KEYS} more")
    hint = "" if all("did you mean" in p for p in parts) else f"; valid fields: {_FIELD_NAMES}"
    raise TypeError(f"Scenario got unexpected keyword argument(s): {', '.join(parts)}{hint}")


@functools.wraps(_generated_init)
def _checked_init(self: Scenario, *args: Any, **kwargs: Any) -> None:
    # The dataclass __init__'s own error ("unexpected keyword argument") gives no suggestion.
    _check_keys(kwargs)
    _generated_init(self, *args, **kwargs)


Scenario.__init__ = _checked_init  # type: ignore[method-assign]


# ---------------------------------------------------------------------- helpers


def _bad(name: str, value: Any, expected: str) -> str:
    return f"Scenario.{name} = {shorten(value)} is invalid: expected {expected}"


def _type_msg(name: str, value: Any, expected: str) -> str:
    return f"Scenario.{name} must be {expected}, got {type(value).__name__} {shorten(value)}"


def _path(path: Any) -> str:
    """A file path in a message: its repr, bounded."""
    return shorten(path, 200)


def _one_line(text: str, limit: int = 200) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _expand(path: str | PathLike[str]) -> Path:
    """``Path(path).expanduser()``, refusing a ``~user`` whose home is unknown in one line
    (pathlib raises RuntimeError, naming nothing)."""
    try:
        return Path(path).expanduser()
    except RuntimeError:
        raise ValueError(
            _bad("map_file", os.fspath(path), "a file path (its ~user has no home directory)")
        ) from None


def _as_int(name: str, value: Any, expected: str = "an integer") -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(_type_msg(name, value, expected))
    return int(value)


def _as_float(name: str, value: Any, expected: str = "a real number") -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise TypeError(_type_msg(name, value, expected))
    return float(value)


def _as_bool(name: str, value: Any, expected: str = "a bool (True or False)") -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(_type_msg(name, value, expected))
    return bool(value)


def _as_str(name: str, value: Any, expected: str = "a string") -> str:
    if not isinstance(value, str):
        raise TypeError(_type_msg(name, value, expected))
    return value


def _as_point(name: str, value: Any, dim: int, shape: str) -> tuple[float, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple, np.ndarray)):
        raise TypeError(_type_msg(name, value, f"a sequence {shape}"))
    if len(value) != dim:
        raise ValueError(_bad(name, value, f"{dim} numbers {shape}"))
    return tuple(_as_float(f"{name}[{i}]", v) for i, v in enumerate(value))


def _as_points(name: str, value: Any, dim: int, shape: str) -> tuple[tuple[float, ...], ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple, np.ndarray)):
        raise TypeError(_type_msg(name, value, f"a sequence of {shape}"))
    return tuple(_as_point(f"{name}[{i}]", p, dim, shape) for i, p in enumerate(value))


def _check_choice(name: str, value: str, choices: tuple[str, ...], what: str = "one of") -> None:
    if value in choices:
        return
    close = difflib.get_close_matches(value[:40], choices, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(_bad(name, value, f"{what} {', '.join(map(repr, choices))}{hint}"))


def _relative_to(path: str, folder: Path) -> str:
    """``path`` relative to ``folder`` (POSIX separators), or absolute on another drive."""
    try:
        return Path(os.path.relpath(path, folder)).as_posix()
    except ValueError:  # Windows: no relative path between drives
        return path


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


# ---------------------------------------------------------------------- fields by annotation

_CONVERTERS = {int: (_as_int, "an integer"), float: (_as_float, "a real number"),
               bool: (_as_bool, "a bool (True or False)"), str: (_as_str, "a string")}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class _Spec:
    """One field that Scenario converts and checks by its declaration: its annotation's type
    (``kind``, and whether None is allowed), its metadata's ``range`` or ``choices``."""

    name: str
    kind: type
    optional: bool
    range: _Range | None
    choices: tuple[str, ...] | None

    def convert(self, value: Any) -> Any:
        """The value as ``kind`` (TypeError naming the field if it is not one)."""
        convert, expected = _CONVERTERS[self.kind]
        return convert(self.name, value, ("None or " if self.optional else "") + expected)

    def check(self, value: Any) -> None:
        """ValueError naming the field if the converted value is outside its declaration."""
        if value is None:  # only an optional field's
            return
        either = "None or " if self.optional else ""
        if self.kind is float and not math.isfinite(value):
            raise ValueError(_bad(self.name, value, either + "a finite number"))
        if self.range is not None and value not in self.range:
            raise ValueError(_bad(self.name, value, either + self.range.expected))
        if self.choices is not None:
            _check_choice(self.name, value, self.choices)


def _field_specs() -> tuple[_Spec, ...]:
    """The fields annotated int, float, bool or (with ``choices``) str, or one of these or None;
    the others are structured and normalised by name. A range or choices declared on any other
    field is a mistake in this module, refused at import."""
    hints = typing.get_type_hints(Scenario)
    specs = []
    for f in dataclasses.fields(Scenario):
        args = typing.get_args(hints[f.name]) or (hints[f.name],)
        kinds = [a for a in args if a is not type(None)]
        kind = kinds[0] if len(kinds) == 1 else None
        if kind not in _CONVERTERS or (kind is str and "choices" not in f.metadata):
            if f.metadata:
                raise TypeError(f"Scenario.{f.name}: a range or choices on a {hints[f.name]} field")
            continue
        specs.append(_Spec(f.name, kind, len(kinds) < len(args), f.metadata.get("range"),
                           f.metadata.get("choices")))  # fmt: skip
    return tuple(specs)


_SPECS = _field_specs()


# ---------------------------------------------------------------------- memory
# What one world of a scenario allocates (mrcov_env.core.world, core.knowledge, core.gain, the
# observations and the batched env's buffers), as a formula of its sizes: Scenario.validate refuses
# a world above MAX_WORLD_BYTES and BatchedEnv a batch above MAX_BATCH_BYTES before allocating.
# core imports this module, so the layout's constants are repeated here (tests/test_untrusted_env.py
# checks them against core's and the whole estimate against tracemalloc's peak).

_PLANES = 5  # core.kernels.N_SHARED_PLANES: uint8 map planes, padded by obs_local_size / 2
_CHANNELS = 7  # observations.CHANNELS
_STATE = 7  # observations.STATE_FIELDS
_PATH_BYTES = 109  # core.paths.PATH_BYTES: a padded cell's share of the frontier_path floods
_WORLD_OBJECTS = 64 * 1024  # a world's Python objects (World, gain, views, generator), bytes
_PAIR_CHUNK = 1 << 22  # core.world._PAIR_CHUNK: (robot, mine) pairs of one sector draw
_PAIR_BYTES = 160  # the temporaries of one such pair (indices, offsets, qualities)
_GiB = 2**30


def _memory_parts(s: Scenario) -> tuple[int, dict[str, int], int, int, int]:
    """(bytes shared by every world of the scenario, {part: bytes} held by one world, the peak of
    building the first world, what building each later one adds for a while, and the largest
    temporary of a reset or a step), each a formula of the scenario's sizes."""
    w, h, n, m, g = s.width, s.height, s.n_robots, s.n_mines, s.obs_global_size
    size, pad = s.obs_local_size, s.obs_local_size // 2
    cells = w * h
    padded = (w + 2 * pad) * (h + 2 * pad)
    side = math.ceil(max(w, h) / g) * g  # the whole-map image's blocks cover side x side cells
    quality = 8 * cells if s.sensor == "sector" else 0  # accumulated sector coverage (float64)
    # each world's own blocked cells (a map file's or a generated map's), and a generated map's
    # free mask
    walls = (cells if s.map_file is not None else 0) + (2 * cells if s.map_generator else 0)
    # cached once per scenario: Phi_static (float64), the obstacle mask, the free cells' indices
    shared = 8 * cells + cells + (8 * cells if s.mine_layout == "uniform" else 0)
    parts = {
        # the padded planes, Phi (float64), mine_grid (int32), the free mask and Phi's image
        "maps": _PLANES * padded + quality + 14 * cells + (_PLANES + 16 + 24 + 1) * g * g + walls,
        "mines": m * (32 + 16 + 8 + 8),  # Gaussian rows, cells, finder, step
        "robots": 128 * n + _WORLD_OBJECTS,
        # two sets of buffers (an observation lives until the step after next) and state()
        "observations": 2 * n * (_CHANNELS * (size * size + g * g) + 4 * _STATE)
        + 4 * (_PLANES * g * g + 4 * n),
        "knowledge": 0,
    }
    encoded = {"dict": 0, "flat": 4 * (_CHANNELS * (size * size + g * g) + _STATE),
               "image": (2 * _CHANNELS + _STATE) * size * size}[s.obs_mode]  # fmt: skip
    parts["observations"] += 2 * n * encoded
    # parallel_env copies what it returns (the engine's buffers are reused two steps later)
    parts["observations"] += n * (encoded or _CHANNELS * (size * size + g * g) + 4 * _STATE)
    run = 0
    if s.comm_range is not None:  # each robot's own planes, log (int32), Phi and mines
        robot = _PLANES * padded + 4 * cells + 8 * cells + 21 * g * g + 56 * m + 1024
        parts["knowledge"] = n * robot + 50 * n * n
        # each world's observations are built fresh, then copied in; an exchange's copies
        run = n * (_CHANNELS * (size * size + g * g) + 4 * _STATE) + 80 * n * n
    # a world's construction: the free mask, its planes (an int64 temporary for the obstacle
    # plane) and a bool mask of the whole-map image's blocks at a time, until it is built; the
    # first world also computes Phi_static (meshgrids and temporaries: 32 bytes a cell)
    building = 2 * cells + _PLANES * padded + quality + side * side
    first = building + 32 * cells
    later = building + 8 * cells
    # a reset's mine placement (the rng's arange over the cells; the clustered layout's rounds)
    if s.mine_layout == "uniform":
        run = max(run, cells + (8 * cells if m > cells // 50 else 0) + 48 * m)
    else:
        run = max(run, 4 * cells + 340 * m)
    if s.map_generator is not None:  # a reset's map: the generator's, labels, nearest cells
        run = max(run, 48 * cells)
    if s.obs_frontier_path:  # a world's floods to the frontier (mrcov_env.core.paths)
        run = max(run, _PATH_BYTES * padded)
        if s.has_blocked_cells:  # the env keeps a row per thread
            from numba import config

            shared += _PATH_BYTES * padded * config.NUMBA_NUM_THREADS
    if s.sensor == "sector":  # a step's chance detections, one chunk of (robot, mine) pairs
        box = min(m, math.ceil(math.pi * (s.vision_radius + 1.0) ** 2))  # mines in its disk
        pairs = min(n * box, max(_PAIR_CHUNK, box))
        run = max(run, _PAIR_BYTES * pairs + 40 * m)
    return shared, parts, first, later, run


def memory_estimate(scenario: Scenario, n_envs: int = 1) -> int:
    """Bytes that ``n_envs`` worlds of ``scenario`` need at their peak (a ``BatchedEnv`` of
    ``n_envs``; 1: a ``parallel_env``), without allocating anything: the large arrays, which grow
    with width x height (padded by obs_local_size / 2), n_robots x width x height under
    ``comm_range``, n_mines and the observation sizes, and the temporaries of building the worlds,
    resetting and stepping them, plus 1/8. Measured at 1.1x to 1.3x the peak that ``tracemalloc``
    sees (1.15x for a 4096 x 4096 map); up to 1.6x with many clustered mines and 2.3x with the
    sector sensor, whose bound takes every mine in a robot's disk as undetected
    (``tests/test_untrusted_env.py``)."""
    k = _check_n_envs(n_envs)
    shared, parts, first, later, run = _memory_parts(scenario)
    world = sum(parts.values())
    peak = max(first, shared + (k - 1) * world + later, shared + k * world + run)
    return peak + peak // 8  # what the formula leaves out: allocator slack, small objects


def check_memory(scenario: Scenario, n_envs: int = 1) -> None:
    """Raise ``ValueError`` in one line if one world of ``scenario`` needs more than
    ``MAX_WORLD_BYTES`` (naming the fields that drive it) or ``n_envs`` worlds more than
    ``MAX_BATCH_BYTES`` (naming ``n_envs`` and the largest that fits), before anything is
    allocated. ``Scenario.validate`` runs the first check, ``BatchedEnv`` both."""
    k = _check_n_envs(n_envs)
    _check_world_memory(scenario)
    total = memory_estimate(scenario, k)
    if k > 1 and total > MAX_BATCH_BYTES:
        world = sum(_memory_parts(scenario)[1].values())
        fits, above = 1, k  # the largest n_envs within the limit (the estimate grows with it)
        while above - fits > 1:
            mid = (fits + above) // 2
            if memory_estimate(scenario, mid) <= MAX_BATCH_BYTES:
                fits = mid
            else:
                above = mid
        shown = shorten(k)
        raise ValueError(
            f"n_envs = {shown} is invalid for this scenario: {shown} worlds need about "
            f"{_bytes(total)} ({_bytes(world)} per world), more than MAX_BATCH_BYTES = "
            f"{_bytes(MAX_BATCH_BYTES)}: expected n_envs <= {fits}"
        )


_DRIVERS = {  # what each part of the estimate grows with, for the message
    "maps": "the map grids (width {w} x height {h}{pad}{sector})",
    "knowledge": "each robot's own maps under comm_range = {comm:g} (n_robots {n} x width {w} x "
    "height {h})",
    "observations": "the observations (n_robots {n} x obs_local_size {s}^2 and obs_global_size "
    "{g}^2, obs_mode {mode!r})",
    "mines": "the mines (n_mines {m})",
    "robots": "the robots (n_robots {n})",
}
_FIELDS = {"maps": "width, height", "knowledge": "n_robots, width, height (or comm_range=None)",
           "observations": "n_robots, obs_local_size, obs_global_size", "mines": "n_mines",
           "robots": "n_robots"}  # fmt: skip


def _check_world_memory(s: Scenario) -> None:
    total = memory_estimate(s)
    if total <= MAX_WORLD_BYTES:
        return
    parts = _memory_parts(s)[1]
    top = sorted(parts, key=parts.get, reverse=True)[:2]
    top = [p for p in top if parts[p] >= 0.1 * total] or top[:1]
    values = dict(w=s.width, h=s.height, n=s.n_robots, m=s.n_mines, s=s.obs_local_size,
                  g=s.obs_global_size, mode=s.obs_mode, comm=s.comm_range or 0.0,
                  pad=f" padded by obs_local_size {s.obs_local_size} / 2",
                  sector=", sensor 'sector'" if s.sensor == "sector" else "")  # fmt: skip
    what = ", ".join(f"{_bytes(parts[p])} for {_DRIVERS[p].format(**values)}" for p in top)
    fields = " or ".join(_FIELDS[p] for p in top)
    raise ValueError(
        f"Scenario needs about {_bytes(total)} of memory per world, more than MAX_WORLD_BYTES = "
        f"{_bytes(MAX_WORLD_BYTES)}: {what}; expected a smaller {fields}"
    )


def _check_n_envs(n_envs: Any) -> int:
    if isinstance(n_envs, (bool, np.bool_)) or not isinstance(n_envs, (int, np.integer)):
        raise TypeError(f"n_envs must be an integer >= 1, got {type(n_envs).__name__} "
                        f"{shorten(n_envs)}")  # fmt: skip
    if n_envs < 1:
        raise ValueError(f"n_envs = {shorten(n_envs)} is invalid: expected an integer >= 1")
    return int(n_envs)


def _bytes(b: int) -> str:
    if b >= 2**100:  # an absurd n_envs: too large for a float
        return "more than 2^70 GiB"
    return f"{b / _GiB:.1f} GiB" if b >= _GiB else f"{b / 2**20:.1f} MiB"


# ---------------------------------------------------------------------- geometry
# What a layout name and an obstacle mean, rng-free: validation checks the starts and the free cells
# with it, and mrcov_env.core.generation builds the world's starts and obstacle mask on it (core
# imports this module, so this module cannot import core).


def layout_positions(layout: str, n: int, width: int, height: int) -> np.ndarray:
    """Positions of a deterministic layout ("line", "grid", "spread"), float64 ``(n, 2)``."""
    cx, cy = width / 2.0, height / 2.0
    k = np.arange(n, dtype=np.float64)
    pos = np.empty((n, 2), dtype=np.float64)
    if layout == "line":
        spacing = _LINE_SPACING
        if n > 1 and (n - 1) * spacing > width - 2:  # keep the line inside [1, width - 1]
            spacing = max(0.0, (width - 2) / (n - 1))
        pos[:, 0] = cx + (k - (n - 1) / 2.0) * spacing
        pos[:, 1] = cy
    elif layout == "grid":
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        r, c = np.divmod(np.arange(n), cols)
        pos[:, 0] = cx + (c - (cols - 1) / 2.0) * _GRID_SPACING
        pos[:, 1] = cy + (r - (rows - 1) / 2.0) * _GRID_SPACING
    elif layout == "spread":
        side = math.ceil(math.sqrt(n))
        r, c = np.divmod(np.arange(n), side)
        pos[:, 0] = (c + 0.5) * (width / side)
        pos[:, 1] = (r + 0.5) * (height / side)
    else:  # pragma: no cover - guarded by validation
        raise ValueError(f"no deterministic positions for layout {layout!r}")
    return pos


def diffdrive_mass_matrix(s: Scenario) -> tuple[float, float, float]:
    """(M11, M12, M22) of thesis eq. 2.9-2.12 with x_c = 0 and y_c = ``cog_offset``, as written
    there: validation checks it is positive definite, ``mrcov_env.core.dynamics`` integrates it."""
    r2, two_l = s.wheel_radius**2, 2.0 * s.axle_half_length
    inertia = s.inertia + 2.0 * s.wheel_mass * s.axle_half_length**2 + s.mass * s.cog_offset**2
    common = r2 / 4.0 * s.mass + r2 / (two_l * two_l) * inertia + r2 * s.wheel_mass
    diag = common + s.wheel_inertia
    tilt = r2 / two_l * s.mass * s.cog_offset
    m12 = r2 / 4.0 * s.mass - r2 / (two_l * two_l) * inertia + r2 / 2.0 * s.wheel_mass
    return diag - tilt, m12, diag + tilt


def inside_obstacles(
    pos: np.ndarray, obstacles: tuple[tuple[float, float, float], ...], each: bool = False
) -> np.ndarray:
    """Points strictly inside (distance < radius) any obstacle; per obstacle if ``each``."""
    if not obstacles:
        return np.zeros(len(pos), dtype=bool)
    obs = np.asarray(obstacles, dtype=np.float64)
    d2 = ((pos[:, None, :] - obs[None, :, :2]) ** 2).sum(axis=-1)
    inside = d2 < obs[None, :, 2] ** 2
    return inside[0] if each else inside.any(axis=1)


def cell_of(pos: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """int64 ``(n, 2)`` cell ``(ix, iy)`` holding each point of the map (the far edges belong to
    the last cells)."""
    cells = np.floor(pos).astype(np.int64)
    return np.clip(cells, 0, np.array(shape, np.int64) - 1)


def in_walls(pos: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Points whose cell ``grid`` (a map file's blocked cells) blocks."""
    cells = cell_of(pos, grid.shape)
    return grid[cells[:, 0], cells[:, 1]]


def blocked_cells(
    width: int,
    height: int,
    obstacles: tuple[tuple[float, float, float], ...],
    walls: np.ndarray | None = None,
) -> np.ndarray:
    """Fresh bool ``(width, height)`` array: True where ``walls`` (a map file's blocked cells)
    blocks a cell or its centre lies within distance <= radius of an obstacle's centre."""
    mask = np.zeros((width, height), dtype=bool) if walls is None else walls.copy()
    for x, y, r in obstacles:
        # Only the obstacle's bounding box can contain blocked cell centres.
        x0, x1 = max(0, math.floor(x - r - 0.5)), min(width, math.ceil(x + r + 0.5))
        y0, y1 = max(0, math.floor(y - r - 0.5)), min(height, math.ceil(y + r + 0.5))
        if x0 >= x1 or y0 >= y1:
            continue
        gx = np.arange(x0, x1, dtype=np.float64)[:, None] + 0.5 - x
        gy = np.arange(y0, y1, dtype=np.float64)[None, :] + 0.5 - y
        mask[x0:x1, y0:y1] |= gx * gx + gy * gy <= r * r
    return mask
