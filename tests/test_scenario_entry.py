"""One scenario entry point (mrcov_env.presets.resolve_source): the same scenario from a preset
name, a TOML file (str or Path, relative or absolute) or a Scenario, with and without overrides,
through every front end that takes one; whose start_jitter wins; what counts as a TOML file; and
that no other module parses scenario files or looks presets up."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import tomli_w

import mrcov_env
from agents import make_vec_env
from agents.learning.training import TrainConfig
from mrcov_cli import evaluate as evaluate_cli
from mrcov_env.presets import (
    DEFAULT_START_JITTER,
    SCENARIOS,
    get_scenario,
    is_scenario_file,
    resolve_scenario,
    resolve_source,
    scenario_label,
)
from mrcov_env.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
PRESET = "thesis-multi5"
FILE = "multi5.toml"  # the preset, written without start_jitter (so no jitter of its own)
TINY = dict(width=40, height=40, n_robots=2, n_mines=5, max_steps=10, obs_local_size=16,
            obs_global_size=8)  # fmt: skip


def _write(path: Path, scenario: Scenario, **drop_or_set) -> Path:
    data = {k: v for k, v in scenario.to_dict().items() if v is not None}
    for key, value in drop_or_set.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """tmp_path as the working directory, holding FILE (the preset, without start_jitter)."""
    _write(tmp_path / FILE, SCENARIOS[PRESET], start_jitter=None)
    monkeypatch.chdir(tmp_path)
    return tmp_path


SOURCES = ["name", "str-relative", "str-absolute", "path-relative", "path-absolute", "scenario"]


def _source(kind: str, folder: Path):
    return {
        "name": PRESET,
        "str-relative": FILE,
        "str-absolute": str(folder / FILE),
        "path-relative": Path(FILE),
        "path-absolute": folder / FILE,
        "scenario": SCENARIOS[PRESET],
    }[kind]


# ---------------------------------------------------------------------- the entry point


@pytest.mark.parametrize("kind", SOURCES)
@pytest.mark.parametrize("overrides", [{}, TINY], ids=["as-is", "overridden"])
def test_every_source_gives_the_same_scenario(folder, kind, overrides):
    source = _source(kind, folder)
    expected = SCENARIOS[PRESET].replace(**overrides)
    assert get_scenario(source, **overrides) == expected
    assert resolve_scenario(source, overrides) == expected
    r = resolve_source(source, overrides)
    assert r.scenario == expected and r.overrides == overrides
    assert r.label == (PRESET if kind in ("name", "scenario") else "multi5")
    assert scenario_label(source) == r.label
    assert is_scenario_file(source) == kind.startswith(("str", "path"))


def test_a_preset_or_scenario_without_overrides_is_returned_as_it_is():
    s = Scenario(n_robots=2)
    assert get_scenario(PRESET) is SCENARIOS[PRESET]
    assert get_scenario(s) is s and resolve_scenario(s, {}) is s
    assert scenario_label(s) == "custom" and scenario_label(SCENARIOS["comm-5"]) == "comm-5"


def test_max_cycles_is_max_steps_and_wins():
    assert get_scenario(PRESET, max_cycles=7).max_steps == 7
    r = resolve_source(PRESET, {"max_cycles": 7, "max_steps": 99})
    assert r.scenario.max_steps == 7 and r.overrides == {"max_steps": 7}


def test_what_counts_as_a_toml_file(folder):
    (folder / PRESET).write_text("n_robots = 2\n", encoding="utf-8")  # a file named like a preset
    assert not is_scenario_file(PRESET) and get_scenario(PRESET) is SCENARIOS[PRESET]
    assert is_scenario_file(Path(PRESET)) and get_scenario(Path(PRESET)).n_robots == 2
    (folder / "plain").write_text("n_robots = 3\n", encoding="utf-8")  # no suffix, not a preset
    assert is_scenario_file("plain") and get_scenario("plain").n_robots == 3
    assert is_scenario_file("missing.toml") and not is_scenario_file("missing")
    assert not is_scenario_file(5) and not is_scenario_file(SCENARIOS[PRESET])
    with pytest.raises(ValueError, match=r"^scenario file 'missing\.toml' not found$"):
        get_scenario("missing.toml")
    with pytest.raises(ValueError, match=r"^unknown scenario 'qqq': expected a \.toml"):
        get_scenario("qqq")
    (folder / "dir.toml").mkdir()
    with pytest.raises(ValueError, match=r"^scenario file 'dir\.toml' is a directory"):
        get_scenario(Path("dir.toml"))
    with pytest.raises(TypeError, match="scenario must be a preset name, a .toml path or a"):
        get_scenario(b"multi5.toml")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="overrides must be a mapping"):
        resolve_scenario(PRESET, [("n_robots", 2)])  # type: ignore[arg-type]


def test_a_relative_map_file_is_relative_to_the_toml_file(folder, monkeypatch):
    s = SCENARIOS["office-5"]
    sub = folder / "sub"
    sub.mkdir()
    s.to_toml(sub / "office.toml")  # map_file written relative to sub/
    monkeypatch.chdir(ROOT)  # elsewhere: the file's folder, not the working directory, counts
    assert get_scenario(sub / "office.toml") == s


# ---------------------------------------------------------------------- start_jitter


def test_start_jitter_precedence(folder):
    """Explicit override > the file's own start_jitter > default_start_jitter > the base's."""
    own = _write(folder / "own.toml", SCENARIOS[PRESET], start_jitter=2.0)
    d = DEFAULT_START_JITTER
    jitter = lambda src, ov=None, default=None: resolve_source(  # noqa: E731
        src, ov, default_start_jitter=default
    )
    # the base's own value: a preset's 0, a Scenario's field, a file's key or the default 0
    assert jitter(PRESET).scenario.start_jitter == 0.0
    assert jitter(Scenario(start_jitter=3.0)).scenario.start_jitter == 3.0
    assert jitter(own).scenario.start_jitter == 2.0 and jitter(FILE).scenario.start_jitter == 0.0
    # default_start_jitter: over a preset, a Scenario and a file without the key, not a file's own
    for src in (PRESET, Scenario(start_jitter=3.0), FILE):
        r = jitter(src, default=d)
        assert r.scenario.start_jitter == d and r.overrides == {"start_jitter": d}
    r = jitter(own, default=d)
    assert r.scenario.start_jitter == 2.0 and r.overrides == {}
    # an explicit override wins over everything
    for src in (PRESET, Scenario(start_jitter=3.0), FILE, own):
        r = jitter(src, {"start_jitter": 1.0}, default=d)
        assert r.scenario.start_jitter == 1.0 and r.overrides == {"start_jitter": 1.0}


def test_train_and_evaluate_defaults_keep_their_jitter(folder):
    """evaluate.py: its default yields to a file's own start_jitter; TrainConfig's start_jitter
    (default DEFAULT_START_JITTER) is explicit and replaces it, as before."""
    own = str(_write(folder / "own.toml", SCENARIOS[PRESET], start_jitter=2.0))
    ((_, s, ov),) = evaluate_cli._load_scenarios([own], {}, None)
    assert s.start_jitter == 2.0 and ov == {}
    ((_, s, ov),) = evaluate_cli._load_scenarios([own], {}, 0.5)
    assert s.start_jitter == 0.5 and ov == {"start_jitter": 0.5}
    ((_, s, ov),) = evaluate_cli._load_scenarios([PRESET], {}, None)
    assert s == SCENARIOS[PRESET].replace(start_jitter=DEFAULT_START_JITTER)
    assert ov == {"start_jitter": DEFAULT_START_JITTER}
    config = TrainConfig(scenario=own)
    assert config.resolve().start_jitter == DEFAULT_START_JITTER
    assert config.label() == f"own[start_jitter={DEFAULT_START_JITTER}]"
    assert TrainConfig(scenario=own, start_jitter=0.0).resolve().start_jitter == 0.0


# ---------------------------------------------------------------------- every front end


def _vec_scenario(source, overrides: dict, **kw) -> Scenario:
    venv = make_vec_env(source, 1, 0, dict(overrides), **kw)
    try:
        return venv.get_attr("scenario")[0]
    finally:
        venv.close()


@pytest.mark.parametrize("kind", SOURCES)
@pytest.mark.parametrize("overrides", [{}, TINY], ids=["as-is", "overridden"])
def test_every_front_end_takes_every_source(folder, kind, overrides):
    source = _source(kind, folder)
    expected = SCENARIOS[PRESET].replace(**overrides)
    assert mrcov_env.parallel_env(source, **overrides).scenario == expected
    env = mrcov_env.batched_env(source, 1, **overrides)
    assert env.scenario == expected
    env.close()
    assert _vec_scenario(source, overrides) == expected
    # the protocol's jitter: the file has no start_jitter of its own, so all agree
    jittered = expected.replace(start_jitter=DEFAULT_START_JITTER)
    ((label, s, _),) = evaluate_cli._load_scenarios([source], overrides, None)
    assert s == jittered and label == scenario_label(source)
    config = TrainConfig(scenario=source, overrides=dict(overrides), progress=False)
    assert [p.scenario for p in config.validate()] == [jittered]
    assert config.scenario_name == label


def test_the_worker_front_end_resolves_a_relative_file(folder):
    """make_vec_env's MultiAgentVecEnv path (comm_range) reads the file in its own env."""
    comm = dict(TINY, comm_range=20.0)
    assert _vec_scenario(FILE, comm) == SCENARIOS[PRESET].replace(**comm)


def test_pettingzoo_max_cycles_through_the_env(folder):
    assert mrcov_env.parallel_env(Path(FILE), max_cycles=5, **TINY).scenario.max_steps == 5


# ---------------------------------------------------------------------- one place


PACKAGES = ("mrcov_env", "agents", "mrcov_cli", "baselines", "experiments", "benchmarks",
            "examples")  # fmt: skip
# what each module may do: scenario.py defines load_toml and from_toml (the parser), presets.py
# is the entry point; every other module goes through it
ALLOWED = {"mrcov_env/scenario.py": {"toml"}, "mrcov_env/presets.py": {"toml", "presets"},
           # mixture files: lists of scenario sources (each resolved by resolve_source)
           "agents/learning/worlds.py": {"toml"}}  # fmt: skip


def _modules():
    for package in PACKAGES:
        yield from sorted((ROOT / package).rglob("*.py"))
    yield from sorted(ROOT.glob("*.py"))


def _binds_presets(tree: ast.Module) -> bool:
    """Whether the module's name SCENARIOS is mrcov_env's (a local dict of its own is not)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mrcov_env"):
            if any(a.name == "SCENARIOS" and a.asname in (None, "SCENARIOS") for a in node.names):
                return True
    return False


def _is_presets(node: ast.AST, bound: bool) -> bool:
    if isinstance(node, ast.Name):
        return bound and node.id == "SCENARIOS"
    return isinstance(node, ast.Attribute) and node.attr == "SCENARIOS"


def _violations(path: Path, root: Path = ROOT) -> list[tuple[str, str]]:
    """(kind, where: what) of each preset lookup ("presets") or scenario-file reading ("toml")."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bound = _binds_presets(tree)
    found = []
    for node in ast.walk(tree):
        where = f"{path.relative_to(root)}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Subscript) and _is_presets(node.value, bound):
            found.append(("presets", f"{where}: SCENARIOS[...]"))
        elif isinstance(node, ast.Compare) and any(
            isinstance(op, (ast.In, ast.NotIn)) for op in node.ops
        ):
            if any(_is_presets(c, bound) for c in node.comparators):
                found.append(("presets", f"{where}: ... in SCENARIOS"))
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            owner = f.value if isinstance(f, ast.Attribute) else None
            if name == "get" and owner is not None and _is_presets(owner, bound):
                found.append(("presets", f"{where}: SCENARIOS.get(...)"))
            elif name in ("load_toml", "from_toml"):
                found.append(("toml", f"{where}: {name}(...)"))
            elif name in ("load", "loads") and isinstance(owner, ast.Name):
                if owner.id in ("tomllib", "tomli", "toml"):
                    found.append(("toml", f"{where}: {owner.id}.{name}(...)"))
            elif name == "endswith" and any(
                isinstance(a, ast.Constant) and a.value == ".toml" for a in node.args
            ):
                found.append(("toml", f"{where}: endswith('.toml')"))
    return found


def test_only_the_entry_point_reads_scenario_files_or_looks_up_presets():
    bad = [
        what
        for path in _modules()
        for kind, what in _violations(path)
        if kind not in ALLOWED.get(path.relative_to(ROOT).as_posix(), set())
    ]
    assert not bad, "resolve scenarios through mrcov_env.presets.resolve_source:\n" + "\n".join(bad)


def test_the_check_finds_what_it_forbids(tmp_path):
    """The checker itself: each forbidden form is found, a module's own SCENARIOS dict is not."""
    sample = tmp_path / "sample.py"
    sample.write_text(
        "from mrcov_env.presets import SCENARIOS\nimport mrcov_env, tomllib\n"
        "SCENARIOS['a']\nmrcov_env.SCENARIOS.get('a')\n'a' in SCENARIOS\n"
        "Scenario.from_toml(p)\nload_toml(p)\ntomllib.loads(t)\np.endswith('.toml')\n",
        encoding="utf-8",
    )
    kinds = sorted(kind for kind, _ in _violations(sample, tmp_path))
    assert kinds == ["presets"] * 3 + ["toml"] * 4
    local = tmp_path / "local.py"
    local.write_text("SCENARIOS = {5: 'x'}\nSCENARIOS[5]\n", encoding="utf-8")
    assert _violations(local, tmp_path) == []
