"""The library's layers: each module imports only its own layer or those below it (the order of
docs/architecture.md), and ``import mrcov_env`` / ``mrcov_env.evaluation`` / ``mrcov_env.wrappers``
load no plotting or learning library (matplotlib, torch, stable-baselines3), which only figures and
``agents`` need."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("matplotlib", "torch", "stable_baselines3")

# Bottom to top; a module may import its own room and the rooms below (longest prefix wins).
LAYERS = {
    "mrcov_env.scenario": 0,
    "mrcov_env.maps": 0,  # scenario.py validates map files with it
    "mrcov_env.untrusted": 0,  # bounded reads and messages for every loader
    "mrcov_env.presets": 1,
    "mrcov_env.core": 2,
    "mrcov_env.actions": 3,
    "mrcov_env.observations": 3,
    "mrcov_env.rewards": 3,
    "mrcov_env.render": 3,
    "mrcov_env.batched": 4,  # the engine's face: K worlds as one batch of robot slots
    "mrcov_env.env": 5,  # one world of it, as PettingZoo's ParallelEnv
    "mrcov_env.mrcov_v0": 5,
    "mrcov_env.registration": 5,
    "mrcov_env.wrappers": 6,
    "mrcov_env.evaluation": 6,
    "mrcov_env": 7,  # the package's __init__: the public face over all of the above
    "baselines": 8,
    "agents.envs": 9,  # env adapters
    "agents.observation": 10,  # the learner's view
    "agents.learning": 11,  # the algorithm
    "agents.integrations": 12,  # other libraries' trainers
    "agents": 13,  # the package's lazy exports and the modules' old paths
    "experiments": 14,
    "mrcov_cli": 15,
}


def _room(module: str) -> str | None:
    rooms = [p for p in LAYERS if module == p or module.startswith(p + ".")]
    return max(rooms, key=len) if rooms else None


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def _modules():
    for package in ("mrcov_env", "baselines", "agents", "experiments", "mrcov_cli"):
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            yield name.removesuffix(".__init__"), path


def test_every_import_goes_down_or_stays_in_its_room():
    upward = []
    for module, path in _modules():
        mine = _room(module)
        for target in _imports(path):
            theirs = _room(target)
            if theirs and LAYERS[theirs] > LAYERS[mine] and not module.startswith(theirs):
                upward.append(f"{module} imports {target}")
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_the_layer_check_sees_an_upward_import():
    assert _room("mrcov_env.core.world") == "mrcov_env.core"
    assert LAYERS[_room("agents.learning.policy")] > LAYERS[_room("mrcov_env.evaluation.rollout")]


@pytest.mark.parametrize("module", ["mrcov_env", "mrcov_env.evaluation", "mrcov_env.wrappers"])
def test_import_loads_no_plotting_or_learning_library(module):
    code = (
        f"import sys, {module}\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]", f"import {module} loaded {out.strip()}"


def test_every_old_agents_path_imports_as_the_module_it_moved_to():
    import importlib

    import agents

    for old, new in agents.MOVED.items():
        assert (ROOT / (new.replace(".", "/") + ".py")).is_file(), new
        assert not (ROOT / (old.replace(".", "/") + ".py")).exists(), old
        assert importlib.import_module(old) is importlib.import_module(new)
    from agents.ppo import MappoPolicy

    from agents import training  # the `from package import module` form too

    assert training is importlib.import_module("agents.learning.training")
    assert MappoPolicy.__module__ == "agents.learning.ppo"
