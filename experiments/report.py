"""The shared report (EXPERIMENTS.md) holds one section per suite; each suite rewrites only its
own, found by its heading."""

from __future__ import annotations

from pathlib import Path


def replace_section(path: Path, heading: str, text: str) -> None:
    """Replace the section of ``path`` that starts with ``heading`` (up to the next ``## ``) by
    ``text``, or append ``text``; the other sections are left as they are."""
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    start = old.find(heading)
    if start < 0:
        new = old.rstrip("\n") + ("\n\n" if old else "") + text
    else:
        end = old.find("\n## ", start + len(heading))
        new = old[:start] + text + ("\n" + old[end + 1 :] if end >= 0 else "")
    path.write_text(new, encoding="utf-8")
