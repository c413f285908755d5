"""The output folder of ``evaluate.py`` and ``train.py``: a fresh ``runs/<name>__<unix time>`` by
default (cleanrl's naming), and an ``--out`` that cannot be written to is refused with one line
before any work starts, instead of a traceback once the work is done.

Only the folder a path names (and the parents it needs) is ever created: a ``..`` that climbs out
of a folder that does not exist yet is resolved on the path's text (:func:`~mrcov_env.untrusted.new_folder_path`), since
``mkdir(parents=True)`` would otherwise create that folder on the way (``X/a/../b`` made ``X/a``).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from mrcov_env.untrusted import new_folder_path, shorten

NAME_MAX = 255  # bytes per path component on Linux, macOS and Windows file systems


def fresh(*parts: str) -> Path:
    """``runs/<part>__<part>__...__<unix time>``."""
    return Path("runs") / "__".join((*parts, str(int(time.time()))))


def check_writable(out: str | Path, flag: str = "--out") -> Path:
    """``out`` (after :func:`~mrcov_env.untrusted.new_folder_path`) as a Path if a folder can be created there (or is one) and
    written to; otherwise a one-line ``ValueError`` naming ``flag``. Nothing is left behind: the
    check writes a temporary file or folder and removes it."""
    text = os.fspath(out)
    if text == "":
        raise ValueError(f"{flag} is empty: expected a folder path")
    if "\x00" in text:
        raise ValueError(f"{flag} {shorten(text)} contains a NUL byte: expected a folder path")
    path = new_folder_path(text)
    shown = shorten(str(path), 200)
    for part in path.parts:
        if len(os.fsencode(part)) > NAME_MAX:
            raise ValueError(
                f"{flag} {shown}: the name {shorten(part, 60)} is longer than {NAME_MAX} bytes"
            )
    # os.path's tests say False where Path's raise (a folder on the way that cannot be searched)
    existing = next(p for p in (path, *path.parents) if os.path.lexists(p))  # ends at "/" or "."
    what = "" if existing == path else f": {str(existing)!r} on the way"
    if not os.path.exists(existing):
        raise ValueError(f"{flag} {shown}{what} is a broken symbolic link")
    if not os.path.isdir(existing):
        raise ValueError(f"{flag} {shown}{what} is a file, not a folder")
    try:
        if existing == path:
            tempfile.TemporaryFile(dir=path).close()
        else:
            tempfile.TemporaryDirectory(dir=existing).cleanup()
    except OSError as exc:
        raise ValueError(
            f"{flag} {shown} cannot be written: {exc.strerror} (in {str(existing)!r})"
        ) from None
    return path


def check_new(out: str | Path, overwrite: bool, flag: str = "--out") -> Path:
    """:func:`check_writable`, and an existing non-empty folder is refused unless ``overwrite``."""
    path = check_writable(out, flag)
    try:
        full = os.path.isdir(path) and any(path.iterdir())
    except OSError as exc:
        raise ValueError(f"{flag} {str(path)!r} cannot be listed: {exc.strerror}") from None
    if not overwrite and full:
        raise ValueError(
            f"{flag} {str(path)!r} is not empty: pass --overwrite to write into it (files of the "
            "same names are replaced, others stay), or choose another folder"
        )
    return path
