"""# mrcov_v0: multi-robot coverage and mine clearance

A team of unicycle robots with a sensing footprint explores a 2-D map of 1 m cells and finds the
mines in it, after the thesis *Multi Robot Coverage Methods* (Turanli, 2011) and DisCoverage
(Haumann et al., 2010). All robots act at once (``ParallelEnv``); ``env()`` gives the AEC version.

| | |
|---|---|
| Import | ``from mrcov_env import mrcov_v0`` |
| Actions | continuous ``Box(-1, 1, (1,))`` heading rate (x ``max_turn_rate``); ``(2,)`` with ``speed_control``; ``(3,)`` (vx, vy, yaw) when ``kinematics="holonomic"``; ``Discrete(k)`` with ``discrete_turns=k``; ``kinematics="diffdrive"``: the same heading rate (and speed), tracked through the wheel dynamics, or ``(2,)`` wheel torques (x ``max_torque``) with ``action_mode="torque"`` |
| Parallel API | yes |
| Agents | ``robot_0 ... robot_{N-1}`` (``n_robots``) |
| Observation | ``Dict(local=uint8 (7, S, S), global=uint8 (7, G, G), state=float32 (7,))``; one ``Box`` with ``obs_mode="flat"`` or ``"image"`` |
| State | ``float32 (5 G^2 + 4 N,)`` |

## Arguments
``parallel_env(scenario="thesis-multi5", render_mode=None, **overrides)``: ``scenario`` is a preset
name from ``mrcov_env.SCENARIOS`` or a ``Scenario``; every ``Scenario`` field can be overridden by
keyword (``n_robots=10``, ``n_mines=300``, ``sensor="sector"``, ...). ``max_cycles`` is accepted as
PettingZoo's name for ``max_steps``. An unknown keyword is a ``TypeError`` naming the nearest field.
``map_file`` loads an occupancy map (a ROS ``map_server`` YAML + PGM/PNG, a plain image or a
``.npy`` boolean array; ``mrcov_env.maps`` documents the rules): its occupied and unknown cells are
walls, ``width`` and ``height`` follow it, and starts, mines and moves keep to its free space. The
presets ``office-5``, ``field-5`` and ``cave-5`` use the example maps shipped in ``mrcov_env/maps``.
``comm_range`` (metres; ``None``, the default, is one shared map) limits communication: each robot
keeps its own map, frontier, mines found, Phi and the last known positions of the others
(``mrcov_env.core.knowledge``); robots within range merge every ``comm_every`` steps over connected
components (``comm_hops=None``) or ``comm_hops`` relays, each link down with probability
``comm_loss`` (drawn from the env's generator). The preset ``comm-5`` is ``thesis-multi5`` with a
75 m radio; ``radio`` picks which links in range are up (``"disk"``, the default: all;
``"line_of_sight"``; ``"multiwall"``: COST 231 path loss through the walls, docs/sensing.md).
``map_generator`` (``"rooms"``, ``"cave"``, ``"field"``) draws a new floor plan every episode from
its seed (presets ``rooms-5``, ``caves-5``, ``fields-5``; evaluate on
``mrcov_env.presets.HELD_OUT_SEEDS``); ``line_of_sight=True`` senses a cell and its mine only if
the segment from the robot to it crosses no wall (off by default: sensing sees through walls).

## Dynamics
``kinematics="unicycle"`` (the default) turns and moves at once (thesis eq. 2.6);
``"diffdrive"`` integrates the thesis's differential-drive model (§2, eq. 2.7-2.17: wheel torques,
mass matrix, Coriolis terms, viscous and static friction) over 1 s per step in 10 sub-steps, with
the ``Scenario``'s ``wheel_radius``, ``axle_half_length``, ``mass``, ``wheel_mass``, ``inertia``,
``wheel_inertia``, ``cog_offset``, ``viscous_friction``, ``static_friction`` and ``max_torque``
(defaults: a small field robot; other kinematics ignore them). The heading-rate action is tracked
by a computed-torque controller on the wheel speeds; ``mrcov_env.core.dynamics`` documents both.
The wheel speeds are not in the observation.

## Observation
Image channels: explored, frontier, gain (Phi), obstacles (outside the map included), mines found,
robots (others 255, self 128), own Voronoi cell. ``local`` is an axis-aligned crop of
``obs_local_size`` cells centred on the robot; ``global`` the whole map in ``obs_global_size`` blocks.
``state``: x / width, y / height, cos and sin of the heading, team coverage, time left, fraction of
mines found. ``obs_mode="flat"`` gives all of it as one float32 ``Box`` (images / 255, then the
state) and ``"image"`` as one uint8 channel-first ``Box`` (``mrcov_env.observations`` documents
the encoding), for wrappers and networks that take a single ``Box``. With ``comm_range`` set, every
robot's observation is its own knowledge (its planes, the others where it last knew them, its
Voronoi cell from those positions, its known coverage and mines in ``state``); ``state()`` stays
the true global state, and ``infos`` add ``known_coverage``, ``known_mines`` and ``neighbours``
(the robots it exchanged with this step). ``env.world.robot(i)`` is robot i's view.

## Rewards
``reward_explore`` per newly explored cell + ``reward_mine`` per mine found - ``penalty_collision``
per robot closer than ``collision_distance`` - ``penalty_obstacle`` when stopped by an obstacle -
``penalty_time``; per robot (``reward_mode="individual"``) or their mean (``"team"``).

## Episode end
Terminated when the explored free fraction reaches ``goal_coverage`` (and, with ``goal_all_mines``,
when every mine is found); truncated at ``max_steps``. All robots end together.

## Version history
- v0: first release. Since then: ``obs_mode`` (``"flat"``, ``"image"``; ``"dict"`` stays the
  default), ``obs_global_size`` defaults to 36 (32 before: SB3's stock CNN needs 36), the env's
  ``np_random``, bounds on ``discrete_turns`` and ``max_steps``, ``map_file`` (occupancy maps;
  ``None``, the default, keeps the open rectangle) with the presets ``office-5``, ``field-5`` and
  ``cave-5``, ``kinematics="diffdrive"`` with
  ``action_mode`` (``"heading"``, the default, or ``"torque"``) and the model's parameters,
  ``comm_range``, ``comm_every``, ``comm_loss`` and ``comm_hops`` (limited communication; ``None``
  keeps one shared map) with the preset ``comm-5``, the ``observation_spaces`` and
  ``action_spaces`` dicts that PettingZoo's ``ParallelEnv`` declares (skrl's wrapper reads them),
  ``line_of_sight``, ``radio`` and its ``radio_*`` parameters, ``map_generator`` and its ``map_*``
  parameters with the presets ``rooms-5``, ``caves-5`` and ``fields-5``.
"""

from mrcov_env.env import MrcovParallelEnv
from mrcov_env.scenario import Scenario


def parallel_env(
    scenario: str | Scenario = "thesis-multi5", render_mode: str | None = None, **overrides
) -> MrcovParallelEnv:
    """The ``ParallelEnv``."""
    return MrcovParallelEnv(scenario, render_mode=render_mode, **overrides)


def raw_env(
    scenario: str | Scenario = "thesis-multi5", render_mode: str | None = None, **overrides
):
    """The AEC version without PettingZoo's order-enforcing wrapper."""
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper

    return parallel_to_aec_wrapper(parallel_env(scenario, render_mode, **overrides))


def env(scenario: str | Scenario = "thesis-multi5", render_mode: str | None = None, **overrides):
    """The AEC version (``parallel_to_aec`` with PettingZoo's order-enforcing wrapper)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, render_mode, **overrides))
