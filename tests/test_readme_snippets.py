"""The docs' code and links: every ``python`` block of README.md and of every ``docs/*.md`` page runs
as written (blocks fenced ``python skip-ci``, BenchMARL's and RLlib's, which are not in the ``all`` extra, are checked
to parse only), every relative link points to a file (and heading) inside the repository, and the
README stays a five-minute read."""

import pathlib
import re
import warnings

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```[ \t]*$", re.S | re.M)
HEADING = re.compile(r"^(#{1,6}) +(.+?) *#*$", re.M)
LINK = re.compile(r"(?<!\\)\[[^\]]*\]\(([^)\s]+)(?: \"[^\"]*\")?\)")
QUICKSTART = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 -e "
    '".[all]" && python train.py\nbash .ci/run\n'
)


def _name(page: pathlib.Path) -> str:
    return page.relative_to(ROOT).as_posix()


def _unfenced(text: str) -> str:
    """The text without its fenced blocks (a ``# comment`` in them is no heading), lines kept."""
    return FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)


def _prose(text: str) -> str:
    """The text without fenced blocks and inline code, where a link is no link."""
    return re.sub(r"`[^`\n]*`", "", _unfenced(text))


def _blocks(page: pathlib.Path, section: str | None = None) -> list[tuple[str, str, str]]:
    """(id, info string, code) of the page's python blocks (those under ``## section`` only, if
    given); the id names the page, the nearest heading above the block and the block's line."""
    text = page.read_text(encoding="utf-8")
    out = []
    for m in FENCE.finditer(text):
        info = m.group(1).strip()
        if not info.startswith("python"):
            continue
        above = _unfenced(text[: m.start()])
        headings = HEADING.findall(above)
        sections = [title for hashes, title in headings if len(hashes) == 2]
        if section is not None and (not sections or sections[-1] != section):
            continue
        heading = headings[-1][1] if headings else _name(page)
        line = text[: m.start()].count("\n") + 1
        out.append((f"{_name(page)}:{line} {heading}", info, m.group(2)))
    return out


SNIPPETS = [block for page in PAGES for block in _blocks(page)]


def _ids(blocks) -> list[str]:
    """Stable test ids, page and heading (not the line), numbered where a heading has several."""
    ids, seen = [], {}
    for ident, _, _ in blocks:
        page, heading = ident.split(" ", 1)
        base = f"{page.split(':')[0]}::{heading}"
        seen[base] = seen.get(base, 0) + 1
        ids.append(base if seen[base] == 1 else f"{base} #{seen[base]}")
    return ids


def _run(ident: str, code: str) -> dict:
    namespace = {"__name__": "__readme__"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the libraries' own deprecation and version notes
        exec(compile(code, ident, "exec"), namespace)
    return namespace


@pytest.mark.parametrize("ident, info, code", SNIPPETS, ids=_ids(SNIPPETS))
def test_snippet_runs(ident, info, code, tmp_path, monkeypatch):
    if info == "python skip-ci":
        compile(code, ident, "exec")  # not run: its library is not installed in CI
        return
    assert info == "python", f"{ident}: unknown fence {info!r} (python or python skip-ci)"
    # in a folder of its own, as a reader runs it: what a library writes to its working directory
    # by default (skrl's runs/<time>_MAPPO checkpoints) stays out of the checkout
    monkeypatch.chdir(tmp_path)
    _run(ident, code)


def test_the_integrations_page_has_its_snippets():
    blocks = _blocks(ROOT / "docs" / "integrations.md")
    infos = [info for _, info, _ in blocks]
    assert infos.count("python skip-ci") == 3  # BenchMARL's and RLlib's two: CI's second venv
    assert len(infos) == 12
    for name in ("SuperSuit", "TorchRL", "Tianshou", "skrl", "BenchMARL", "RLlib", "Many worlds"):
        assert any(name in ident for ident, _, _ in blocks), name


def test_every_page_with_code_is_collected():
    pages = {ident.split(":")[0] for ident, _, _ in SNIPPETS}
    for page in ("README.md", "integrations", "scenarios", "training", "evaluation"):
        assert (page if page.endswith(".md") else f"docs/{page}.md") in pages, page


def test_the_env_example_prints_every_robots_last_infos():
    [(ident, _, code)] = _blocks(README, "The environment in ten lines")
    ns = _run(ident, code)
    assert ns["env"].agents == []
    assert set(ns["infos"]) == set(ns["env"].possible_agents)
    assert set(ns["infos"]["robot_0"]) == {"coverage", "mines_found", "distance", "collisions"}


def test_the_readme_is_short_and_starts_as_ci_does():
    text = README.read_text(encoding="utf-8")
    assert text.count("\n") <= 200
    assert f"```bash\n{QUICKSTART}```" in text  # the quickstart, exactly
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "pip install -q torch==2.13.0" in ci and 'pip install -q -e ".[all]"' in ci


@pytest.mark.parametrize("page", PAGES[1:], ids=_name)
def test_every_docs_page_opens_with_what_it_is_for(page):
    """A title, then a paragraph of prose before any list, table, code or subheading."""
    text = page.read_text(encoding="utf-8")
    assert text.startswith("# "), _name(page)
    first = text.split("\n\n", 2)[1].strip()
    assert first and first[0] not in "#|-*`>0123456789", f"{_name(page)} opens with {first[:40]!r}"
    assert len(first.split()) >= 20, f"{_name(page)}: the opening paragraph is too short"


def _slug(title: str) -> str:
    """GitHub's anchor for a heading."""
    title = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", title)  # a link's text
    title = re.sub(r"[^\w\- ]", "", title.replace("`", "").strip().lower())
    return title.replace(" ", "-")


def _anchors(page: pathlib.Path) -> set[str]:
    out, seen = set(), {}
    for _, title in HEADING.findall(_unfenced(page.read_text(encoding="utf-8"))):
        slug = _slug(title)
        out.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return out


def _links(page: pathlib.Path):
    text = page.read_text(encoding="utf-8")
    prose = _prose(text)
    for m in LINK.finditer(prose):
        target = m.group(1)
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ...
            continue
        yield prose[: m.start()].count("\n") + 1, target


def test_the_link_check_sees_links_and_anchors():
    links = {target: line for line, target in _links(README)}
    assert "docs/training.md" in links and "BENCHMARKS.md" in links
    assert "#what-python-trainpy-does" in links
    assert "what-python-trainpy-does" in _anchors(README)
    assert _slug("Many worlds in one call: SB3, Gymnasium and TorchRL") == (
        "many-worlds-in-one-call-sb3-gymnasium-and-torchrl"
    )


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_every_relative_link_points_into_the_repository(page):
    """A relative link names an existing file inside the repository (nothing beside or above
    it), and a ``#heading`` a heading of that markdown file."""
    broken = []
    for line, target in _links(page):
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        where = f"{_name(page)}:{line}: {target}"
        if not resolved.is_relative_to(ROOT):
            broken.append(f"{where} (outside the repository)")
        elif not resolved.exists():
            broken.append(f"{where} (no such file)")
        elif anchor and resolved.suffix == ".md" and anchor not in _anchors(resolved):
            broken.append(f"{where} (no such heading)")
    assert not broken, "broken links:\n" + "\n".join(broken)


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_no_page_cites_files_outside_the_repository(page):
    """Every path in the text that climbs with ``..`` stays inside the repository, and no page
    names the folder the repository sits in: the repository stands alone."""
    text = page.read_text(encoding="utf-8")
    outside = [m for m in re.findall(r"(?:\.\./)+[\w.-]+", text)
               if not (page.parent / m).resolve().is_relative_to(ROOT)]  # fmt: skip
    assert not outside, f"{_name(page)} cites {outside}"
    assert str(ROOT.parent) + "/" not in text, _name(page)
