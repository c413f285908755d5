"""The README's code: every ``python`` block of "Use with other libraries" (and the env's own
example) runs as written. Blocks fenced ``python skip-ci`` (RLlib: ray is not in the ``all`` extra)
are checked to parse only."""

import pathlib
import re
import warnings

import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
FENCE = re.compile(r"^```(python[^\n]*)\n(.*?)^```", re.S | re.M)


def _blocks(section: str) -> list[tuple[str, str, str]]:
    """(id, info string, code) of the python blocks under the ``## section`` heading."""
    text = README.read_text(encoding="utf-8")
    start = text.index(f"\n## {section}\n")
    end = text.find("\n## ", start + 1)
    body = text[start : end if end > 0 else len(text)]
    out, heading = [], section
    pos = 0
    for m in FENCE.finditer(body):
        headings = re.findall(r"^### (.+)$", body[pos : m.start()], re.M)
        heading = headings[-1] if headings else heading
        pos = m.end()
        line = text[: start + m.start()].count("\n") + 1
        out.append((f"{heading} (README.md:{line})", m.group(1).strip(), m.group(2)))
    return out


SNIPPETS = _blocks("Use with other libraries")


def test_the_section_has_its_snippets():
    infos = [info for _, info, _ in SNIPPETS]
    assert infos.count("python skip-ci") == 1  # RLlib's
    assert len(infos) == 9
    for name in ("SuperSuit", "TorchRL", "Tianshou", "RLlib"):
        assert any(name in ident for ident, _, _ in SNIPPETS), name


def _run(ident: str, code: str) -> dict:
    namespace = {"__name__": "__readme__"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the libraries' own deprecation and version notes
        exec(compile(code, ident, "exec"), namespace)
    return namespace


@pytest.mark.parametrize(
    "ident, info, code", SNIPPETS, ids=[ident.split(" (")[0] for ident, _, _ in SNIPPETS]
)
def test_snippet_runs(ident, info, code):
    if info == "python skip-ci":
        compile(code, ident, "exec")  # not run: its library is not installed in CI
        return
    _run(ident, code)


def test_the_env_example_prints_every_robots_last_infos():
    [(ident, _, code)] = _blocks("Using the environment")
    ns = _run(ident, code)
    assert ns["env"].agents == []
    assert set(ns["infos"]) == set(ns["env"].possible_agents)
    assert set(ns["infos"]["robot_0"]) == {"coverage", "mines_found", "distance", "collisions"}
