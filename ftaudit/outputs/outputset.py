"""The output set: a folder's outputs written all or nothing (staged beside the folder, moved
in on commit, with a manifest of what ftaudit wrote there), atomic single files, and the folder
rules that keep outputs out of the logs' folders."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ftaudit.atomic import temp_beside, umask, write_text
from ftaudit.errors import ConfigError, ReportError

if TYPE_CHECKING:
    pass


MANIFEST = ".ftaudit-outputs.json"  # in each output folder: the files ftaudit wrote there


def confined(folder: Path, name: str) -> Path | None:
    """``folder / name`` when ``name`` is a plain relative path (no absolute path, no ``..``,
    ``.`` or empty component, no NUL) whose resolved place, every symlink followed, is inside
    the resolved folder; else None."""
    if not isinstance(name, str) or not name or "\x00" in name or name.startswith("/"):
        return None
    if any(part in ("", ".", "..") for part in name.split("/")):
        return None
    path = folder / name
    try:
        root, place = folder.resolve(), path.resolve()
    except (OSError, RuntimeError, ValueError):  # a symlink loop, an unreadable component
        return None
    return path if place != root and place.is_relative_to(root) else None


def _log_folder(log: Path) -> Path | None:
    """The folder that is (part of) a log: a folder log itself, or the rosbag2 folder a storage
    file is in; None for a file log in an ordinary folder."""
    if log.is_dir():
        return log.resolve()
    parent = log.resolve().parent
    return parent if (parent / "metadata.yaml").is_file() else None


def refuse_inside_logs(out: Path, logs: Sequence[Path]) -> None:
    """ConfigError (before any work) when the output folder is an input log's folder or lies
    inside one: ftaudit writes nothing into a log."""
    for log in logs:
        try:
            place, folder = out.resolve(), _log_folder(log)
        except (OSError, RuntimeError, ValueError):  # a loop: the reader or writer says so
            continue
        if folder is not None and place.is_relative_to(folder):
            raise ConfigError(
                f"output folder '{out}' is inside the input log '{log}' (its folder "
                f"'{folder}'); ftaudit writes nothing into a log: choose an -o outside it"
            )


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class OutputSet:
    """The files of one run in one folder, written all or nothing.

    Each output is staged to a hidden temporary file beside its place (``stage``); ``commit``
    renames them all into place and records them, with their sha256, in the folder's manifest
    (MANIFEST). Until then the previous outputs stay as they were: an error, an interrupt
    (SIGINT, SIGTERM) or a full disk discards the staged files and changes nothing. A file in
    the way that ftaudit did not write (not in the manifest, or changed since) is refused unless
    ``force``; files of an earlier run that this run does not write again (a report.pdf from an
    earlier ``--pdf``) are removed at commit, so the folder never mixes two runs. Every name
    written, renamed or removed is ``confined`` to the folder: a manifest entry that is not is
    ignored, with a line in ``warnings`` (for the command to show).
    """

    def __init__(self, folder: Path, force: bool = False) -> None:
        self.folder = folder
        self.force = force
        self.warnings: list[str] = []
        self._staged: dict[str, Path] = {}
        self._digests: dict[str, str] = {}  # sha256 that a writer took of what it wrote

    def _manifest(self) -> dict[str, str]:
        """The manifest's names (confined to the folder) and digests; {} when unreadable."""
        path = self.folder / MANIFEST
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}
        files = data.get("files", {}) if isinstance(data, dict) else {}
        ours: dict[str, str] = {}
        for name, digest in files.items() if isinstance(files, dict) else ():
            if name != MANIFEST and confined(self.folder, name) is not None:
                ours[name] = str(digest)
                continue
            warning = (
                f"'{path}' lists {name!r}, which is not a file inside '{self.folder}' "
                "(an absolute path, '..', or through a symlink leading out); ignored it"
            )
            if name != MANIFEST and warning not in self.warnings:
                self.warnings.append(warning)
        return ours

    def _place(self, name: str) -> Path:
        """Where output ``name`` goes; ReportError when that is not inside the folder."""
        path = confined(self.folder, name)
        if path is None:
            raise ReportError(
                f"output {name!r} would not be inside '{self.folder}' (an absolute path, '..', "
                "or a symlink there leading out); not writing it: remove the symlink or "
                "choose another -o"
            )
        return path

    def check(self, names: list[str]) -> None:
        """Refuse (ReportError) before any work when a file in the way is not ftaudit's own, or
        an output's place is not inside the folder."""
        if self.folder.exists() and not self.folder.is_dir():
            raise ReportError(f"output folder '{self.folder}' is a file; choose another -o")
        places = {name: self._place(name) for name in names}
        ours = self._manifest()
        if self.force:
            return
        for name, path in places.items():
            if not path.exists():
                continue
            if path.is_dir() or name not in ours or _sha256(path) != ours[name]:
                raise ReportError(
                    f"'{path}' exists and was not written by ftaudit (or was changed since); "
                    "not overwriting it: pass --force or choose another -o"
                )

    def stage(self, name: str, write: Callable[[Path], str | None]) -> None:
        """Write one output to its temporary file (``write(path)``; a writer may return the
        sha256 hex digest of the bytes it wrote, so that commit need not read them again)."""
        self._place(name)
        tmp = temp_beside(self.folder, name)
        self._staged[name] = tmp
        digest = write(tmp)
        os.chmod(tmp, 0o666 & ~umask())
        if isinstance(digest, str):
            self._digests[name] = digest

    def discard(self) -> None:
        """Remove every staged file; the folder is as it was."""
        for tmp in self._staged.values():
            tmp.unlink(missing_ok=True)
        self._staged.clear()
        self._digests.clear()

    def commit(self) -> list[Path]:
        """Rename the staged files into place, drop stale outputs, record the manifest; under
        the folder's lock, so that two runs committing into one folder at once do not mix."""
        with _folder_lock(self.folder):
            return self._commit()

    def _commit(self) -> list[Path]:
        old = self._manifest()
        files = {
            name: self._digests.get(name) or _sha256(tmp) for name, tmp in self._staged.items()
        }
        manifest = json.dumps({"tool": "ftaudit", "files": files}, indent=2) + "\n"
        self.stage(MANIFEST, lambda p: write_text(p, manifest))
        try:
            places = {name: self._place(name) for name in self._staged}  # before any rename
            for name, tmp in self._staged.items():
                os.replace(tmp, places[name])
        except OSError as err:
            self.discard()
            raise ReportError(f"cannot write into '{self.folder}': {err.strerror}") from err
        except ReportError:
            self.discard()
            raise
        written = [self.folder / n for n in self._staged if n != MANIFEST]
        self._staged.clear()
        self._digests.clear()
        for name, digest in old.items():
            stale = confined(self.folder, name)  # again: the folder may have changed since
            if stale is None or name in files or not stale.is_file():
                continue
            if _sha256(stale) == digest:
                stale.unlink()
        return written

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, kind: object, err: object, tb: object) -> None:
        if kind is not None:
            self.discard()


LOCK = ".ftaudit-outputs.lock"  # held while a run commits into the folder


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive flock on ``folder/LOCK`` (never through a symlink) while the block runs."""
    try:
        fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as err:
        raise ReportError(f"cannot lock '{folder / LOCK}': {err.strerror or err}") from err
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock
