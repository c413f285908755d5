"""Reading files and values that come from others: bounded, and never blocking on a device.

Every loader of the project (map files, TOML scenarios, checkpoints) reads through
:func:`read_regular`, which refuses anything that is not a regular file (``/dev/zero``, a FIFO, a
socket, a directory) *before* reading, refuses a file above the loader's size cap from its
``stat`` size, and reads at most the cap (a file that grows while read is refused, not followed).
Error messages format the offending value through :func:`shorten`, whose cost and length are
bounded whatever the value (a YAML "billion laughs" expands to more elements than memory holds;
``repr`` of it never returns). ``docs/loaders.md`` lists what each loader reads, refuses and caps.
"""

from __future__ import annotations

import os
import reprlib
import stat
from pathlib import Path
from typing import Any

__all__ = [
    "MAX_SEED",
    "UntrustedInputError",
    "check_path_text",
    "new_folder_path",
    "npy_header",
    "physical_memory",
    "read_regular",
    "shorten",
]

# Seeds a command line or a config accepts: numpy's legacy seed range (SB3's PPO(seed=) calls
# np.random.seed, which refuses more; the env itself takes any integer >= 0), so that a seed
# means the same to train.py, evaluate.py and the env.
MAX_SEED = 2**32 - 1

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = _REPR.maxfrozenset = 6
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlong = 40


class UntrustedInputError(ValueError):
    """A file or value from outside was refused; the message is one line naming it."""


def shorten(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to about ``limit`` characters, at bounded cost for any value (nested
    containers are shown three levels deep, six items each)."""
    if isinstance(value, (str, bytes)):  # sliced first: repr of a long string is long
        cut = value[:limit]
        text = repr(cut) + ("..." if len(value) > limit else "")
        return text if len(text) <= limit + 5 else text[:limit] + "..."
    if isinstance(value, int) and value.bit_length() > 128:  # str() of 5000 digits raises
        return f"<an integer of {value.bit_length()} bits>"
    try:
        text = _REPR.repr(value)
    except Exception:  # a hostile __repr__: name the type only
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())  # one line, whatever the value holds
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_path_text(path: Any, what: str) -> str:
    """``path`` as a string, refusing what the OS would refuse with a message naming no file (a
    NUL byte, which ``open`` reports as "embedded null byte")."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if "\x00" in text:
        raise UntrustedInputError(
            f"{what} {shorten(text)} contains a NUL byte: expected a file path"
        )
    return text


def new_folder_path(out: str | os.PathLike[str]) -> Path:
    """``out`` with every ``..`` that follows a folder that does not exist (yet) removed together
    with that folder: ``X/a/../b`` is ``X/b`` when ``X/a`` does not exist (creating ``X/a/../b``
    would create ``X/a`` too, and an output folder option creates only the folder it names). A
    ``..`` after an existing folder is left to the OS, which resolves it through symbolic links
    as the shell would."""
    parts: list[str] = []
    for part in Path(out).parts:
        if part == ".." and parts and parts[-1] != ".." and not os.path.lexists(Path(*parts)):
            parts.pop()
        else:
            parts.append(part)
    return Path(*parts) if parts else Path(".")


def physical_memory() -> int | None:
    """The machine's memory in bytes (what a run's estimate is compared with), or None where the
    OS does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def read_regular(path: str | os.PathLike[str], what: str, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    ``what`` names the file in every error ("map file", "checkpoint", ...). Opens with
    ``O_NONBLOCK`` so that a FIFO cannot hang the open, then checks on the open descriptor (no
    race with a rename) that it is a regular file no larger than ``max_bytes``.
    """
    text = check_path_text(path, what)
    shown = shorten(str(Path(text)), 200)
    try:
        fd = os.open(text, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {shown} not found") from None
    except IsADirectoryError:
        raise IsADirectoryError(f"{what} {shown} is a directory, expected a file") from None
    except OSError as exc:
        raise UntrustedInputError(f"{what} {shown} cannot be opened: {exc.strerror}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(f"{what} {shown} is a directory, expected a file")
        if not stat.S_ISREG(st.st_mode):
            kind = _kind(st.st_mode)
            raise UntrustedInputError(f"{what} {shown} is {kind}, expected a regular file")
        if st.st_size > max_bytes:
            raise UntrustedInputError(
                f"{what} {shown} is {st.st_size:,} bytes, expected at most {max_bytes:,}"
            )
        os.set_blocking(fd, True)
        chunks, left = [], max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise UntrustedInputError(
            f"{what} {shown} grew while it was read: expected at most {max_bytes:,} bytes"
        )
    return data


def npy_header(stream: Any, what: str) -> tuple[tuple[int, ...], bool, Any]:
    """``(shape, fortran_order, dtype)`` of the ``.npy`` data at ``stream``'s position, read from
    its header alone, so that a header claiming 10**12 elements is refused by its caller before
    anything is allocated (numpy's own ``load`` of a zip member allocates the claimed shape
    first). Leaves ``stream`` at the start of the array's bytes; refuses object dtypes."""
    import numpy as np

    fmt = np.lib.format
    try:
        version = fmt.read_magic(stream)
        read = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
        shape, fortran, dtype = read(stream)  # 3.0 differs from 2.0 only in its text's encoding
    except (ValueError, OSError, SyntaxError, TypeError, MemoryError, EOFError) as exc:
        raise UntrustedInputError(
            f"{what} is not a readable .npy array ({shorten(str(exc), 100)})"
        ) from None
    if dtype.hasobject:
        raise UntrustedInputError(
            f"{what} holds Python objects (dtype {dtype}), which mrcov never unpickles"
        )
    return shape, fortran, dtype


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"
