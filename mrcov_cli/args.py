"""Command-line values shared by ``evaluate.py`` and ``train.py``: ``KEY=VALUE`` scenario
overrides and ``NAME:KEY=VALUE,...`` policy specs."""

from __future__ import annotations

import ast
import re
from typing import Any


def parse_value(text: str) -> Any:
    """A command-line value: true/false/none (any case), a Python literal, else the string."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    try:
        return ast.literal_eval(text.strip())
    except (ValueError, SyntaxError):
        return text.strip()


def _split_top_level(text: str) -> list[str]:
    """Split on commas outside brackets and quotes ("a=1,b=[2,3]" -> ["a=1", "b=[2,3]"])."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return [p for p in (p.strip() for p in parts) if p]


def parse_assignment(text: str) -> tuple[str, Any]:
    """``key=value`` -> (key, parsed value); raises ValueError naming the bad text."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
        raise ValueError(f"{text!r} is not KEY=VALUE (e.g. n_robots=10)")
    return key, parse_value(value)


def parse_policy_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``name`` or ``name:key=value,key=value`` -> (name, params)."""
    name, _, rest = spec.partition(":")
    name = name.strip()
    if not name:
        raise ValueError(f"policy spec {spec!r} has no name (expected NAME or NAME:KEY=VALUE,...)")
    params = dict(parse_assignment(p) for p in _split_top_level(rest))
    return name, params
