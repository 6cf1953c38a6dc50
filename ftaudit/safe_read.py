"""Input files read safely: regular files only, never more bytes than their size when opened.

A FIFO would block the reader forever, a character device (``/dev/zero``) never ends and a
socket cannot be read as a file; each is refused with one line before anything opens it.
Symlinks are followed, and it is the file they lead to that is checked. The error class is the
caller's (``InputError`` for logs, ``ConfigError`` for the cell file, ``ModelError`` for URDF
and DH files), so that the exit code says which input was wrong.
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from ftaudit.errors import FtauditError, InputError

ECHO_CHARS = 200  # the most characters of read content an error line repeats
BLOCK = 1 << 20

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def clip(text: str, limit: int = ECHO_CHARS) -> str:
    """``text`` on one line and at most ``limit`` characters (the cut said), for an error line."""
    line = " ".join(str(text).split())
    if len(line) <= limit:
        return line
    return f"{line[:limit]}... ({len(line)} characters, cut)"


def file_kind(mode: int) -> str:
    """What a ``st_mode`` is, in words ("a FIFO (named pipe)", "a socket", ...)."""
    for test, name in _KINDS:
        if test(mode):
            return name
    return "not a regular file"


def _not_regular(kind: str, what: str) -> str:
    return f"it is {kind}, not a regular file; save the {what} as a regular file and give that"


def _fail(error: type[FtauditError], path: Path | str, why: str) -> FtauditError:
    return error(f"cannot read {str(path)!r}: {why}")


def check_regular(
    path: Path | str, what: str = "file", error: type[FtauditError] = InputError
) -> int:
    """The size in bytes of the regular file at ``path`` (symlinks followed); ``error`` when it
    is missing, unreadable, or a folder, FIFO, device or socket. Never opens the file."""
    try:
        st = os.stat(path)
    except FileNotFoundError as err:
        raise _fail(error, path, "no such file") from err
    except PermissionError as err:
        raise _fail(error, path, "permission denied") from err
    except (OSError, ValueError) as err:
        raise _fail(error, path, clip(getattr(err, "strerror", None) or str(err))) from err
    if not stat.S_ISREG(st.st_mode):
        kind = file_kind(st.st_mode)
        raise _fail(error, path, _not_regular(kind, what))
    return st.st_size


@contextmanager
def open_input(
    path: Path | str, what: str = "file", error: type[FtauditError] = InputError
) -> Iterator[tuple[BinaryIO, int]]:
    """The regular file at ``path`` opened for reading, with its size at open.

    Checked with ``check_regular`` first; opened non-blocking and checked again on the open
    descriptor, so that a FIFO swapped in between neither blocks nor is read.
    """
    check_regular(path, what, error)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags | getattr(os, "O_CLOEXEC", 0))
    except PermissionError as err:
        raise _fail(error, path, "permission denied") from err
    except OSError as err:
        raise _fail(error, path, clip(err.strerror or str(err))) from err
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        kind = file_kind(st.st_mode)
        raise _fail(error, path, _not_regular(kind, what))
    with os.fdopen(fd, "rb") as fh:
        yield fh, st.st_size


def read_bytes(
    path: Path | str,
    what: str = "file",
    *,
    limit: int | None = None,
    error: type[FtauditError] = InputError,
) -> bytes:
    """The bytes of a regular file, at most its size at open (a file that grows is not
    followed); ``error`` when it is over ``limit`` bytes."""
    with open_input(path, what, error) as (fh, size):
        if limit is not None and size > limit:
            raise _fail(error, path, f"the {what} is {size} bytes, more than the {limit} allowed")
        try:
            return fh.read(size)
        except OSError as err:
            raise _fail(error, path, clip(err.strerror or str(err))) from err


def read_text(
    path: Path | str,
    what: str = "file",
    *,
    limit: int | None = None,
    error: type[FtauditError] = InputError,
) -> str:
    """``read_bytes`` decoded as UTF-8; ``error`` when the bytes are not UTF-8."""
    data = read_bytes(path, what, limit=limit, error=error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise _fail(error, path, f"the {what} is not UTF-8 text (byte {err.start})") from err


def sha256_file(path: Path | str, error: type[FtauditError] = InputError) -> str:
    """The sha256 hex digest of a regular file's first ``size`` bytes, its size at open."""
    digest = hashlib.sha256()
    with open_input(path, "file", error) as (fh, size):
        left = size
        try:
            while left > 0 and (block := fh.read(min(BLOCK, left))):
                digest.update(block)
                left -= len(block)
        except OSError as err:
            raise _fail(error, path, clip(err.strerror or str(err))) from err
    return digest.hexdigest()


def check_folder(path: Path | str, error: type[FtauditError] = InputError) -> None:
    """``error`` unless ``path`` is a folder (symlinks followed)."""
    try:
        st = os.stat(path)
    except FileNotFoundError as err:
        raise _fail(error, path, "no such file or folder") from err
    except (OSError, ValueError) as err:
        raise _fail(error, path, clip(getattr(err, "strerror", None) or str(err))) from err
    if not stat.S_ISDIR(st.st_mode):
        raise _fail(error, path, f"it is {file_kind(st.st_mode)}, not a folder")


__all__ = [
    "check_folder",
    "check_regular",
    "clip",
    "file_kind",
    "open_input",
    "read_bytes",
    "read_text",
    "sha256_file",
]
