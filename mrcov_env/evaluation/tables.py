"""Tables of the evaluation's rows: :func:`to_markdown` / :func:`to_csv` for the
:func:`~mrcov_env.evaluation.metrics.summarise` rows (mean ± sd), :func:`paired_markdown` for the
:func:`~mrcov_env.evaluation.metrics.paired_differences` rows (mean ± standard error). Only
formatting lives here; what is measured is in :mod:`mrcov_env.evaluation.metrics`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

from mrcov_env.evaluation.metrics import COVERAGE_AT, MINES_AT, PAIRED_METRICS, SEPARATION_STEPS

__all__ = ["MARKDOWN_COLUMNS", "format_mean_sd", "paired_markdown", "to_csv", "to_markdown"]

#: Columns of :func:`to_markdown` by default: (row key, header).
MARKDOWN_COLUMNS: tuple[tuple[str, str], ...] = (
    ("policy", "policy"), ("scenario", "scenario"), ("seeds", "seeds"),
    ("T50", "T50"), ("T90", "T90"), ("T99", "T99"), ("T100", "T100"),
    ("coverage_200", f"coverage@{COVERAGE_AT} (%)"), ("mines_100", f"mines@{MINES_AT}"),
    ("mines_found", "mines found"),
    ("distance", "total distance (m)"),
    ("min_spacing_after", f"min spacing after step {SEPARATION_STEPS} (m)"),
    ("collisions", "collisions (robot-steps)"),
)  # fmt: skip


def paired_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The rows of :func:`paired_differences` as a markdown table (mean ± standard error)."""
    head = ["difference", "scenario", "pairs"] + [h for _, h, _, _ in PAIRED_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 3 + "---:|" * len(PAIRED_METRICS)]
    for row in rows:
        cells = [f"{row['policy']} − {row['against']}", row["scenario"], str(row["pairs"])]
        for key, _, _, _ in PAIRED_METRICS:
            diff, se = row[f"{key}_diff"], row[f"{key}_se"]
            cells.append("–" if diff is None else f"{diff:+.1f} ± {se or 0.0:.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def format_mean_sd(mean, sd, digits: int = 1, scale: float = 1.0) -> str:
    """``mean ± sd`` (scaled, rounded); "–" for no value, no "± sd" for a single one."""
    if mean is None:
        return "–"
    text = f"{mean * scale:.{digits}f}"
    if sd is not None and not math.isnan(sd):
        text += f" ± {sd * scale:.{digits}f}"
    return text


def _cell(row: Mapping[str, Any], key: str) -> str:
    if key in ("policy", "scenario", "seeds"):
        return str(row[key])
    mean, sd, n = row[f"{key}_mean"], row[f"{key}_sd"], row[f"{key}_n"]
    if key.startswith("T"):
        return f"{format_mean_sd(mean, sd, 1)} ({n}/{row['seeds']})"
    text = _value(key, mean, sd, row)
    return text if n == row["seeds"] or mean is None else f"{text} ({n}/{row['seeds']})"


def _value(key: str, mean, sd, row: Mapping[str, Any]) -> str:
    if key in ("coverage_200", "final_coverage"):
        return format_mean_sd(mean, sd, 1, 100.0)
    if key == "mines_found":
        total = row.get("mines_total_mean")
        return format_mean_sd(mean, sd, 1) + (f" / {total:g}" if total is not None else "")
    if key in ("distance", "steps"):
        return format_mean_sd(mean, sd, 0)
    if key == "idle_mean":
        return format_mean_sd(mean, sd, 2)
    return format_mean_sd(mean, sd, 1)


def to_markdown(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[tuple[str, str]] = MARKDOWN_COLUMNS
) -> str:
    """A GitHub-markdown table of :func:`summarise` rows: mean ± sd; "(k/n)": the seeds that
    reached each coverage level (always shown for T50..T100) or, for other metrics, where it is
    defined (shown only when not all); "–" where undefined. ``columns``: (row key, header)."""
    head = [h for _, h in columns]
    lines = [
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---" if k in ("policy", "scenario") else "---:" for k, _ in columns) + "|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row, k) for k, _ in columns) + " |")
    return "\n".join(lines) + "\n"


def to_csv(rows: Sequence[Mapping[str, Any]], path: str | PathLike[str]) -> Path:
    """Write :func:`summarise` rows to ``path`` (every key a column; None and NaN empty)."""
    path = Path(path)
    keys: list[str] = []
    for row in rows:
        keys.extend(k for k in row if k not in keys)
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in keys})
    return path


def _csv_value(v: Any) -> Any:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return v
