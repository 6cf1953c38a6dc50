"""Files written atomically: through a temporary file beside the target, renamed into place,
with ordinary permissions."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from ftaudit.errors import ReportError


def temp_beside(folder: Path, name: str) -> Path:
    """A new hidden temporary file ``.<name>.*.tmp`` in folder (created if need be)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
        os.close(fd)
    except OSError as err:
        raise ReportError(f"cannot write into '{folder}': {err.strerror}") from err
    return Path(tmp)


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write through a temporary file in the same folder, then rename it into place."""
    tmp_path = temp_beside(path.parent, path.name)
    try:
        write(tmp_path)
        os.chmod(tmp_path, 0o666 & ~umask())  # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp_path, path)
    except OSError as err:
        tmp_path.unlink(missing_ok=True)
        raise ReportError(f"cannot write '{path}': {err.strerror or err}") from err
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def umask() -> int:
    """The process's file-mode creation mask (read without changing it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> None:
    """Write UTF-8 text (for atomic_write)."""
    path.write_text(text, encoding="utf-8")
