"""Command-line values shared by ``evaluate.py`` and ``train.py``: ``KEY=VALUE`` scenario
overrides and ``NAME:KEY=VALUE,...`` policy specs, the seed bounds, and refusals on one line."""

from __future__ import annotations

import argparse
import ast
import re
from collections.abc import Sequence
from typing import Any

from mrcov_env.untrusted import MAX_SEED, shorten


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
    except (MemoryError, RecursionError):  # the parser's stack: "-" * 100_000 + "1"
        raise ValueError(f"the value {shorten(text)} nests too deeply to parse") from None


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


# ---------------------------------------------------------------------- refusals and bounds

# Seeds of either command line: integers in [0, MAX_SEED] (mrcov_env.untrusted.MAX_SEED).
# Episodes per policy and scenario (--seeds N, the length of --seed-list): 1000 times the
# protocol's 10, far more than a day's work, and every episode's curves stay in memory until the
# tables are written.
MAX_SEEDS = 10_000


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose refusals are one line, ``prog: error: ...`` (exit status 2),
    like the command lines' own checks; the usage is in ``--help``."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {error_line(message)} (see --help)\n")


def error_line(exc: BaseException | str) -> str:
    """The message of a refusal on one line (a KeyError's without its quotes)."""
    if isinstance(exc, KeyError) and exc.args:
        exc = str(exc.args[0])
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def check_count(flag: str, n: Any, limit: int = MAX_SEEDS) -> int:
    """``n`` if it is an integer in [1, limit]; else a one-line ``ValueError`` naming ``flag``."""
    if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= limit:
        raise ValueError(f"{flag} {shorten(n)} is invalid: expected an integer in [1, {limit:_}]")
    return n


def check_seeds(flag: str, seeds: Sequence[Any]) -> list[int]:
    """``seeds`` as a list if there are 1..MAX_SEEDS of them, each an integer in [0, MAX_SEED]."""
    check_count(f"{flag} (its length)", len(seeds))
    for s in seeds:
        if not isinstance(s, int) or isinstance(s, bool) or not 0 <= s <= MAX_SEED:
            raise ValueError(
                f"{flag} {shorten(s)} is invalid: seeds are integers in [0, 2**32 - 1]"
            )
    return list(seeds)


def check_number(flag: str, x: Any, lo: float, hi: float) -> float:
    """``x`` if it is a finite number in (lo, hi]; else a one-line ``ValueError``."""
    if not isinstance(x, (int, float)) or isinstance(x, bool) or not lo < x <= hi:
        raise ValueError(f"{flag} {shorten(x)} is invalid: expected a number in ({lo:g}, {hi:g}]")
    return float(x)
