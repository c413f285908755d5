"""The output folder of ``evaluate.py`` and ``train.py``: a fresh ``runs/<name>__<unix time>`` by
default (cleanrl's naming), and an ``--out`` that cannot be written to is refused with one line
before any work starts, instead of a traceback once the work is done."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


def fresh(*parts: str) -> Path:
    """``runs/<part>__<part>__...__<unix time>``."""
    return Path("runs") / "__".join((*parts, str(int(time.time()))))


def check_writable(out: str | Path, flag: str = "--out") -> Path:
    """``out`` as a Path if a folder can be created there (or is one) and written to; otherwise a
    one-line ``ValueError`` naming ``flag``. Nothing is left behind: the check writes a temporary
    file or folder and removes it."""
    if str(out) == "":
        raise ValueError(f"{flag} is empty: expected a folder path")
    path = Path(out)
    existing = next(p for p in (path, *path.parents) if p.exists())  # ends at "/" or "."
    if not existing.is_dir():
        what = "" if existing == path else f": {str(existing)!r} on the way"
        raise ValueError(f"{flag} {str(path)!r}{what} is a file, not a folder")
    try:
        if existing == path:
            tempfile.TemporaryFile(dir=path).close()
        else:
            tempfile.TemporaryDirectory(dir=existing).cleanup()
    except OSError as exc:
        raise ValueError(
            f"{flag} {str(path)!r} cannot be written: {exc.strerror} (in {str(existing)!r})"
        ) from None
    return path


def check_new(out: str | Path, overwrite: bool, flag: str = "--out") -> Path:
    """:func:`check_writable`, and an existing non-empty folder is refused unless ``overwrite``."""
    path = check_writable(out, flag)
    if not overwrite and path.is_dir() and any(path.iterdir()):
        raise ValueError(
            f"{flag} {str(path)!r} is not empty: pass --overwrite to write into it (files of the "
            "same names are replaced, others stay), or choose another folder"
        )
    return path
