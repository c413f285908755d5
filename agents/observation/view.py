"""The learner's view: what a learned policy reads and how, as one object saved with its model.

:class:`LearnerView` names everything the learned policy's observation is made of beyond the
env's own contract (``mrcov_env.observations``): the cells of its crop and of its map image
(``local_cell`` metres per crop cell, ``global_cell`` map blocks per image cell), whether it reads
the ``frontier``, ``mine_frontier``, ``frontier_path`` and ``contact`` keys, whether its training observations carry the
centralised critic's ``critic`` key, and whether it acts with direction vectors
(``agents.envs.heading_vector``). From it come the scenario the env is built with to give that
observation directly (:meth:`LearnerView.env_scenario`: the env builds the coarse images and the
frontier keys itself, ``Scenario.obs_local_cell`` ...), the spaces (:meth:`observation_space`),
the training VecEnv (:meth:`make_vec_env`) and, for an env that gives a finer observation (an
evaluation on the plain scenario), the transform of its batches (:meth:`transform`: block-max
pooling and the frontier keys computed from the 1 m crop, the values the env would give).

It travels whole with the model, as plain JSON in ``policy_kwargs["view"]``
(``agents.learning.ppo.MappoPolicy(view=...)``, :meth:`to_json` / :meth:`from_json`, which accepts exactly
what :meth:`to_json` writes); checkpoints written before it existed carry ``observation_pools``,
``frontier_features`` and ``mine_features`` instead, which :meth:`legacy` reads (their pools are
cells: their envs were all at 1 m); views written before ``frontier_path`` or ``contact`` existed
lack them and read as without them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from agents.envs import heading_vector
from agents.envs.critic_obs import CRITIC_KEY
from mrcov_env.actions import ActionCodec
from mrcov_env.observations import (
    CONTACT_KEY,
    FRONTIER_KEY,
    FRONTIER_PATH_KEY,
    GLOBAL_KEY,
    LOCAL_KEY,
    MINE_KEY,
    STATE_KEY,
    block_max,
    frontier_features,
    frontier_geometry,
    mine_features,
    observed_sizes,
    scenario_encoder,
    state_space,
)
from mrcov_env.scenario import MAX_OBS_SIZE, Scenario
from mrcov_env.untrusted import shorten

__all__ = ["DEFAULT_POOLS", "LearnerView"]

DEFAULT_POOLS: dict[str, int] = {"local": 4, "global": 2}  # training's: 64 m -> 16 x 16, 36 -> 18
VIEW_FORMAT = 1
LATER_FIELDS = ("frontier_path", "contact")  # added to format 1 later: a view without them has False
_MIN_SIDE = 8  # SB3 takes a 7-channel image smaller than this for channel-last


def _fit(side: int, want: int) -> int:
    """The largest pool up to ``want`` that divides ``side`` and leaves at least 8 cells."""
    fits = [p for p in range(1, want + 1) if side % p == 0 and side // p >= _MIN_SIDE]
    return max(fits, default=1)


@dataclasses.dataclass(frozen=True)
class LearnerView:
    """What a learned policy reads (see the module docstring); frozen, hashable, plain JSON.

    :param local_cell: metres per cell of the crop it reads (``Scenario.obs_local_cell``).
    :param global_cell: G x G map blocks per cell of the map image it reads
        (``Scenario.obs_global_cell``).
    :param frontier: it reads the ``frontier`` key (``Scenario.obs_frontier``).
    :param mine_frontier: it reads the ``mine_frontier`` key (``Scenario.obs_mine_frontier``).
    :param critic: its training observations carry the ``critic`` key (the actor never reads it).
    :param heading_vector: it acts with a direction ``(cos, sin)``, turned into the env's heading
        change with the observed heading (``agents.envs.heading_vector``).
    :param frontier_path: it reads the ``frontier_path`` key (``Scenario.obs_frontier_path``),
        which only the env computes (it needs the whole 1 m map).
    :param contact: it reads the ``contact`` key (``Scenario.obs_contact``: the last move was cut
        short), which only the env knows.
    """

    local_cell: int = 1
    global_cell: int = 1
    frontier: bool = False
    mine_frontier: bool = False
    critic: bool = False
    heading_vector: bool = False
    frontier_path: bool = False
    contact: bool = False

    def __post_init__(self) -> None:
        for name in ("local_cell", "global_cell"):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, np.integer))
                or not (1 <= v <= MAX_OBS_SIZE)
            ):
                raise ValueError(
                    f"LearnerView.{name} = {shorten(v)} is invalid: expected an integer in "
                    f"[1, {MAX_OBS_SIZE}]"
                )
            object.__setattr__(self, name, int(v))
        for name in ("frontier", "mine_frontier", "critic", "heading_vector", "frontier_path",
                     "contact"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"LearnerView.{name} = {shorten(v)} is invalid: expected a bool")
            object.__setattr__(self, name, bool(v))

    # ------------------------------------------------------------------ making one
    @classmethod
    def fit(
        cls,
        scenario: Scenario,
        *,
        frontier: bool = False,
        mine_frontier: bool = False,
        critic: bool = False,
        heading_vector: bool = False,
        frontier_path: bool = False,
        contact: bool = False,
        pools: Mapping[str, int] = DEFAULT_POOLS,
    ) -> LearnerView:
        """The view training reads ``scenario`` through: its images pooled by the largest factor
        up to ``pools``' that divides their sides and leaves them at least 8 (on top of the
        scenario's own cells), the keys asked for, and direction vectors only where the
        scenario's actions have that form (``agents.envs.heading_vector.supports``)."""
        size, g = observed_sizes(scenario)
        vector = heading_vector and _supports_vector(scenario)
        return cls(
            local_cell=scenario.obs_local_cell * _fit(size, int(pools.get("local", 1))),
            global_cell=scenario.obs_global_cell * _fit(g, int(pools.get("global", 1))),
            frontier=frontier,
            mine_frontier=mine_frontier,
            critic=critic,
            heading_vector=vector,
            frontier_path=frontier_path,
            contact=contact,
        )

    @classmethod
    def legacy(
        cls,
        pools: Mapping[str, int] | None,
        frontier: bool = False,
        mines: bool = False,
        *,
        critic: bool = False,
        heading_vector: bool = False,
    ) -> LearnerView:
        """The view of a model saved before views existed: ``MappoPolicy``'s
        ``observation_pools`` (pools of the env's 1 m images, so cells), ``frontier_features``
        and ``mine_features``."""
        pools = dict(pools or {})
        unknown = sorted(set(pools) - {"local", "global"})
        if unknown:
            raise ValueError(
                f"observation_pools names {unknown}: expected the image keys 'local', 'global'"
            )
        return cls(pools.get("local", 1), pools.get("global", 1), frontier, mines, critic,
                   heading_vector)  # fmt: skip

    @classmethod
    def of(cls, observation_space: spaces.Space, action_space: spaces.Space,
           scenario: Scenario | None = None) -> LearnerView:  # fmt: skip
        """The view an observation space is, relative to the ``scenario`` whose env it came
        from (None: an env at 1 m): its image cells from their sides, the keys it holds,
        direction vectors where the actions are ``VECTOR_SPACE`` and the env's are turns."""
        keys = observation_space.spaces if isinstance(observation_space, spaces.Dict) else {}
        cells = [1, 1]
        if scenario is not None:
            for j, (key, side) in enumerate(((LOCAL_KEY, scenario.obs_local_size),
                                             (GLOBAL_KEY, scenario.obs_global_size))):  # fmt: skip
                box = keys.get(key)
                if box is not None and len(box.shape) == 3 and side % box.shape[-1] == 0:
                    cells[j] = side // box.shape[-1]
        vector = action_space == heading_vector.VECTOR_SPACE and (
            scenario is None or _supports_vector(scenario)
        )
        return cls(cells[0], cells[1], FRONTIER_KEY in keys, MINE_KEY in keys, CRITIC_KEY in keys,
                   bool(vector), FRONTIER_PATH_KEY in keys, CONTACT_KEY in keys)  # fmt: skip

    # ------------------------------------------------------------------ plain JSON
    def to_json(self) -> dict[str, Any]:
        """The view as plain JSON (``policy_kwargs["view"]`` of a checkpoint)."""
        return {"format": VIEW_FORMAT, **dataclasses.asdict(self)}

    @classmethod
    def from_json(cls, value: Any, where: str = "view") -> LearnerView:
        """The view :meth:`to_json` wrote, checked strictly: exactly its keys (``frontier_path``
        and ``contact`` may be missing: views written before they existed), integers and bools of
        their ranges; a one-line ``ValueError`` naming ``where`` otherwise."""
        names = [f.name for f in dataclasses.fields(cls)]
        if isinstance(value, dict):
            value = {**dict.fromkeys(LATER_FIELDS, False), **value}
        if not isinstance(value, dict) or set(value) != {"format", *names}:
            raise ValueError(
                f"{where} = {shorten(value)}: expected a mapping of exactly {['format', *names]}"
            )
        if value["format"] != VIEW_FORMAT or type(value["format"]) is not int:
            raise ValueError(f"{where}['format'] = {shorten(value['format'])}: expected "
                             f"{VIEW_FORMAT}")  # fmt: skip
        for name in ("local_cell", "global_cell"):
            if type(value[name]) is not int:
                raise ValueError(f"{where}[{name!r}] = {shorten(value[name])}: expected an integer")
        for name in names[2:]:
            if type(value[name]) is not bool:
                raise ValueError(f"{where}[{name!r}] = {shorten(value[name])}: expected a bool")
        try:
            return cls(**{name: value[name] for name in names})
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    @property
    def pools(self) -> dict[str, int]:
        """``{"local": local_cell, "global": global_cell}``: the pools of a 1 m env's images."""
        return {"local": self.local_cell, "global": self.global_cell}

    # ------------------------------------------------------------------ the env that gives it
    def env_scenario(self, scenario: Scenario) -> Scenario:
        """``scenario`` with the observation fields that make its env give this view directly
        (cells and frontier keys; the world is the same). ``ValueError`` naming the field if the
        scenario's sizes do not allow it."""
        return dataclasses.replace(
            scenario,
            obs_local_cell=self.local_cell,
            obs_global_cell=self.global_cell,
            obs_frontier=self.frontier,
            obs_mine_frontier=self.mine_frontier,
            obs_frontier_path=self.frontier_path,
            obs_contact=self.contact,
        )

    def observation_space(self, scenario: Scenario) -> spaces.Dict:
        """The learner's observation space on ``scenario``: the env's at this view, with the
        critic's key where the view has it."""
        space = scenario_encoder(self.env_scenario(scenario)).space
        if not isinstance(space, spaces.Dict):
            raise ValueError(
                f"mrcov's learned policies read obs_mode='dict' observations, the scenario has "
                f"obs_mode={scenario.obs_mode!r}"
            )
        if self.critic:
            n = state_space(scenario).shape[0] + scenario.n_robots
            space = spaces.Dict(
                {**space.spaces, CRITIC_KEY: spaces.Box(-1.0, 1.0, (n,), np.float32)}
            )
        return space

    def actor_space(self, scenario: Scenario) -> spaces.Dict:
        """:meth:`observation_space` without the critic's key: what the actor reads."""
        full = self.observation_space(scenario)
        return spaces.Dict({k: v for k, v in full.spaces.items() if k != CRITIC_KEY})

    def make_vec_env(self, scenario: Scenario, n_envs: int = 1, seed: int | None = None,
                     **kwargs) -> Any:  # fmt: skip
        """Training's VecEnv: ``agents.make_vec_env`` on :meth:`env_scenario` (with the critic's
        key where the view has it), acting with direction vectors where it does (``kwargs``:
        ``make_vec_env``'s)."""
        from agents.envs.vec_env import make_vec_env

        venv = make_vec_env(self.env_scenario(scenario), n_envs, seed, critic=self.critic,
                            **kwargs)  # fmt: skip
        return self.wrap(venv, scenario)

    def wrap(self, venv: Any, scenario: Scenario) -> Any:
        """``venv`` (of :meth:`env_scenario`'s envs) acting as the view does: with direction
        vectors where it does (``agents.envs.heading_vector.HeadingVectorVecEnv``)."""
        if self.heading_vector:
            venv = heading_vector.HeadingVectorVecEnv(venv, scenario.max_turn_rate)
        return venv

    # ------------------------------------------------------------------ reading other envs
    def check_source(self, source: Scenario) -> None:
        """Raise ``ValueError`` if observations of ``source`` cannot be made into this view: its
        cells must divide the view's, and a frontier key it lacks needs its 1 m crop and its
        G x G map image."""
        if source.obs_mode != "dict":
            raise ValueError(
                f"mrcov's learned policies act on obs_mode='dict' observations, the env has "
                f"obs_mode={source.obs_mode!r}"
            )
        for name, mine, theirs in (
            ("obs_local_cell", self.local_cell, source.obs_local_cell),
            ("obs_global_cell", self.global_cell, source.obs_global_cell),
        ):
            if mine % theirs:
                raise ValueError(
                    f"the model reads cells of {mine}, the env's {name} = {theirs} does not "
                    f"divide it"
                )
        for wanted, field in ((self.frontier, "obs_frontier"),
                              (self.mine_frontier, "obs_mine_frontier")):  # fmt: skip
            if (
                wanted
                and not getattr(source, field)
                and (source.obs_local_cell != 1 or source.obs_global_cell != 1)
            ):
                raise ValueError(
                    f"the model reads the {field[4:]} key: the env must observe it ({field}=True) "
                    "or give its 1 m crop and whole map image (obs_local_cell = "
                    "obs_global_cell = 1)"
                )
        if self.frontier_path and not source.obs_frontier_path:
            raise ValueError(
                "the model reads the frontier_path key: the env must observe it "
                "(obs_frontier_path=True; LearnerView.env_scenario sets it)"
            )
        if self.contact and not source.obs_contact:
            raise ValueError(
                "the model reads the contact key: the env must observe it "
                "(obs_contact=True; LearnerView.env_scenario sets it)"
            )

    def transform(self, batch: Mapping[str, np.ndarray], source: Scenario | None = None) -> dict:
        """A batch ``{key: (K, ...)}`` of ``source``'s env (None: one at 1 m without the
        frontier keys) as this view reads it: the actor's keys, images block-max-pooled to the
        view's cells, the frontier keys from the env's batch or, where it lacks them, computed
        from its 1 m crop and map image (the same values). Arrays already at the view pass as
        they are (not copied)."""
        lc = 1 if source is None else source.obs_local_cell
        gc = 1 if source is None else source.obs_global_cell
        out = {STATE_KEY: batch[STATE_KEY]}
        geom = None
        for wanted, key in ((self.frontier, FRONTIER_KEY), (self.mine_frontier, MINE_KEY)):
            if not wanted:
                continue
            if key in batch:
                out[key] = batch[key]
                continue
            if source is None:
                raise ValueError(f"this model reads the {key!r} key: give the env's scenario "
                                 "(LearnedPolicy: call reset(env, seed) first)")  # fmt: skip
            if lc != 1 or gc != 1:
                self.check_source(source)  # names what is missing
            geom = geom or frontier_geometry(source)
            if key == FRONTIER_KEY:
                out[key] = frontier_features(batch[LOCAL_KEY], batch[GLOBAL_KEY], batch[STATE_KEY],
                                             geom)  # fmt: skip
            else:
                out[key] = mine_features(batch[LOCAL_KEY], batch[STATE_KEY], geom)
        if self.frontier_path:
            if FRONTIER_PATH_KEY not in batch:
                raise ValueError("this model reads the 'frontier_path' key, which only the env "
                                 "computes: build the env with obs_frontier_path=True")  # fmt: skip
            out[FRONTIER_PATH_KEY] = batch[FRONTIER_PATH_KEY]
        if self.contact:
            if CONTACT_KEY not in batch:
                raise ValueError("this model reads the 'contact' key, which only the env "
                                 "knows: build the env with obs_contact=True")  # fmt: skip
            out[CONTACT_KEY] = batch[CONTACT_KEY]
        out[LOCAL_KEY] = block_max(batch[LOCAL_KEY], self.local_cell // lc)
        out[GLOBAL_KEY] = block_max(batch[GLOBAL_KEY], self.global_cell // gc)
        return out


def _supports_vector(scenario: Scenario) -> bool:
    return heading_vector.supports(ActionCodec(scenario).space)
