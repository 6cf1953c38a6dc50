"""Which container a path holds, judged from its magic bytes and layout, plus shared helpers."""

from __future__ import annotations

import lzma
import os
import sqlite3
import struct
import zlib
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from ftaudit.errors import InputError
from ftaudit.records import (
    STORAGE_SUFFIXES,
    SUFFIX_FORMATS,
    Finding,
    LogFormat,
    LogIndex,
    TopicInfo,
)
from ftaudit.safe_read import check_regular, clip, open_input, read_text

BAG_MAGIC = b"#ROSBAG V"
BAG2_MAGIC = b"#ROSBAG V2.0\n"
METADATA_LIMIT = 1 << 20  # bytes of metadata.yaml; one of a thousand topics and splits is 0.5 MiB
METADATA_DEPTH = 64
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
PARQUET_MAGIC = b"PAR1"
EXPECTED = "expected .bag, .mcap, .db3, .csv, .parquet or a folder with metadata.yaml"


def _library_errors() -> tuple[type[BaseException], ...]:
    """Exceptions the readers' libraries raise on bad input; wrapped into InputError."""
    from mcap.exceptions import McapError
    from rosbags.highlevel.anyreader import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag1 import WriterError as Writer1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.rosbag2 import WriterError as Writer2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    errors: list[type[BaseException]] = [
        McapError, AnyReaderError, Reader1Error, Writer1Error, Reader2Error, Writer2Error,
        SerdeError, TypesysError, OSError, EOFError, struct.error, ValueError, KeyError,
        IndexError, AssertionError, sqlite3.Error, zlib.error, lzma.LZMAError,
    ]  # fmt: skip
    try:
        import apsw

        errors.append(apsw.Error)
    except ImportError:  # pragma: no cover - rosbags depends on apsw
        pass
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover
        pass
    try:
        from backports import zstd

        errors.append(zstd.ZstdError)
    except ImportError:  # pragma: no cover
        pass
    return tuple(errors)


LIBRARY_ERRORS = _library_errors()


def describe(err: BaseException) -> str:
    """First line of a library exception, for a one-line InputError."""
    text = " ".join(str(x) for x in err.args) if err.args else ""
    text = text.strip().splitlines()[0] if text.strip() else type(err).__name__
    return clip(text)


def cannot_read(path: Path, why: str) -> InputError:
    """InputError with the one-line shape ``cannot read 'x': why``."""
    return InputError(f"cannot read {str(path)!r}: {why}")


def rate_hz(count: int, t_first: int | None, t_last: int | None) -> float | None:
    """Mean rate (count - 1) / (t_last - t_first) in Hz; None for fewer than two samples."""
    if count < 2 or t_first is None or t_last is None or t_last <= t_first:
        return None
    return (count - 1) / ((t_last - t_first) * 1e-9)


@dataclass
class Span:
    """What an index says of one topic: type, count, first and last log time (ns)."""

    type: str
    count: int = 0
    first: int | None = None
    last: int | None = None
    reason: str = ""

    def add(self, count: int, first: int | None, last: int | None) -> None:
        """Add ``count`` messages spanning ``first``..``last``."""
        if not count or first is None or last is None:
            return
        self.count += count
        self.first = first if self.first is None else min(self.first, first)
        self.last = last if self.last is None else max(self.last, last)

    def merge(self, other: Span) -> None:
        """Fold in the same topic from another file of a split log."""
        self.add(other.count, other.first, other.last)
        if other.type != self.type:
            self.type = "|".join(dict.fromkeys([*self.type.split("|"), other.type]))
        if other.reason and other.reason not in self.reason:
            self.reason = "; ".join(x for x in (self.reason, other.reason) if x)


def make_index(
    path: Path, fmt: LogFormat, spans: dict[str, Span], findings: Sequence[Finding] = ()
) -> LogIndex:
    """LogIndex from per-topic spans; t0/t1 over all topics."""
    topics = {
        name: TopicInfo(
            name=name,
            type=s.type,
            count=s.count,
            rate_hz=rate_hz(s.count, s.first, s.last),
            decodable=not s.reason,
            reason=s.reason,
            first_ns=s.first,
            last_ns=s.last,
        )
        for name, s in spans.items()
    }
    # t0/t1 are int64 log times: a span outside int64 (its messages are dropped) has none
    firsts = [s.first for s in spans.values() if s.first is not None and 0 <= s.first < 2**63]
    lasts = [s.last for s in spans.values() if s.last is not None and 0 <= s.last < 2**63]
    return LogIndex(
        path=path,
        format=fmt,
        topics=topics,
        t0_ns=min(firsts) if firsts else None,
        t1_ns=max(lasts) if lasts else None,
        findings=tuple(findings),
    )


def check_part(path: Path, fmt: LogFormat) -> None:
    """rosbags picks the storage by suffix; a bare sqlite file must be named ``.db3``."""
    if fmt is LogFormat.ROS2_SQLITE3 and path.is_file() and path.suffix != ".db3":
        raise InputError(
            f"cannot read {str(path)!r}: a bare rosbag2 sqlite3 storage file must end in .db3"
        )


def check_topics(path: Path, index: LogIndex, wanted: Collection[str]) -> None:
    """InputError when a topic of ``wanted`` is not in the log."""
    if missing := sorted(set(wanted) - set(index.topics)):
        raise InputError(
            f"topic(s) {clip(str(missing))} not in {path.name!r}; "
            f"topics there: {clip(str(sorted(index.topics)), 2000)}"
        )


def _ends(path: Path, size: int = 16) -> tuple[bytes, bytes]:
    """The first and the last ``size`` bytes of a regular file (InputError for anything else)."""
    with open_input(path, "log") as (f, length):
        try:
            head = f.read(min(size, length))
            f.seek(max(0, length - size))
            return head, f.read(min(size, length))
        except OSError as err:
            raise cannot_read(path, err.strerror or describe(err)) from err


def storage_files(folder: Path) -> list[Path]:
    """rosbag2 storage files directly inside ``folder``; InputError when one is not a regular
    file (a FIFO or a device named ``.mcap``)."""
    try:
        found = sorted(
            p for p in folder.iterdir() if p.suffix in STORAGE_SUFFIXES and not p.is_dir()
        )
    except PermissionError as err:
        raise cannot_read(folder, "permission denied") from err
    for p in found:
        check_regular(p, "storage file")
    return found


class _NoAlias(YAMLError):
    """A YAML alias, which no rosbag2 metadata file uses (an alias bomb is made of them)."""


def _yaml() -> YAML:
    """ruamel's safe loader that refuses aliases and nesting deeper than METADATA_DEPTH."""
    from ruamel.yaml.composer import Composer

    class NoAliasComposer(Composer):
        def return_alias(self, a: object) -> object:
            raise _NoAlias("YAML aliases (*name) are not allowed in a rosbag2 metadata file")

    yaml = YAML(typ="safe", pure=True)
    yaml.Composer = NoAliasComposer
    yaml.max_depth = METADATA_DEPTH
    return yaml


def read_metadata(meta: Path) -> tuple[str, list[str]]:
    """The storage identifier (lower case) and the split files that a rosbag2 metadata.yaml
    names; InputError when it is not a regular file, is over METADATA_LIMIT bytes, uses YAML
    aliases, or is not a rosbag2 metadata file."""
    if (size := check_regular(meta, "rosbag2 metadata file")) > METADATA_LIMIT:
        raise cannot_read(
            meta,
            f"{size} bytes, more than the {METADATA_LIMIT} a rosbag2 metadata file may have; "
            "move it aside to read the storage files of the folder without it",
        )
    text = read_text(meta, "rosbag2 metadata file", limit=METADATA_LIMIT)
    try:
        data = _yaml().load(text)
        info = data["rosbag2_bagfile_information"]
        storage = str(info.get("storage_identifier", "")).lower()
        files = [str(x) for x in info.get("relative_file_paths", [])]
    except (YAMLError, KeyError, TypeError, AttributeError, RecursionError) as err:
        raise cannot_read(meta, f"not a rosbag2 metadata file ({describe(err)})") from err
    return clip(storage, 40), files


def _cut_mcap(path: Path) -> bool:
    """True when an MCAP file does not end with the MCAP magic (cut short, no footer)."""
    try:
        with path.open("rb") as f:
            f.seek(0, 2)
            if f.tell() < 16:
                return True
            f.seek(-8, 2)
            return f.read(8) != MCAP_MAGIC
    except OSError:
        return False


def parts(path: Path) -> list[Path]:
    """The files to read for ``path``: itself, or a folder's storage files without metadata.yaml.

    A rosbag2 folder whose MCAP storage files are cut short is read as its bare storage files
    (rosbags' reader needs their summary; ftaudit's MCAP reader reads what is intact)."""
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        return storage_files(path)
    if path.is_dir():
        found = storage_files(path)
        if found and all(p.suffix == ".mcap" for p in found) and any(map(_cut_mcap, found)):
            return found
    return [path]


def _folder_format(path: Path, mcap_encoding: Callable[[Path], LogFormat]) -> LogFormat:
    meta = path / "metadata.yaml"
    if not os.path.lexists(meta):
        found = storage_files(path)
        if not found:
            raise cannot_read(
                path,
                "folder has neither a metadata.yaml nor .db3/.mcap storage files (not a "
                "rosbag2 bag)",
            )
        if len({p.suffix for p in found}) > 1:
            raise cannot_read(
                path,
                "folder has no metadata.yaml and mixes storage kinds: "
                + clip(str([p.name for p in found])),
            )
        return detect_format(found[0], mcap_encoding)
    storage, files = read_metadata(meta)
    if missing := [f for f in files if not os.path.lexists(path / f)]:
        raise cannot_read(
            path,
            f"the split file(s) {clip(str(missing))} listed in metadata.yaml are missing; "
            "restore them, "
            "or move metadata.yaml aside to read the storage files that are there",
        )
    for f in files:
        check_regular(path / f, "split file")
    if storage == "sqlite3" or (not storage and any(".db3" in f for f in files)):
        return LogFormat.ROS2_SQLITE3
    if storage == "mcap" or (not storage and any(".mcap" in f for f in files)):
        return LogFormat.ROS2_MCAP
    raise cannot_read(
        path, f"rosbag2 storage {storage!r} is not supported (expected sqlite3 or mcap)"
    )


def content_format(path: Path, mcap_encoding: Callable[[Path], LogFormat]) -> LogFormat | None:
    """The container format that a regular file's bytes say (MCAP, ROS 1 bag, sqlite3, Parquet
    magic), or None when they say none; InputError when it is empty or not a regular file."""
    head, tail = _ends(path)
    if not head:
        raise cannot_read(path, f"the file is empty ({EXPECTED})")
    if head.startswith(BAG_MAGIC):
        if not head.startswith(BAG2_MAGIC):
            version = clip(head[len(BAG_MAGIC) :].split(b"\n")[0].decode("ascii", "replace"), 8)
            raise cannot_read(
                path,
                f"a ROS 1 bag of format version {version!r}; only version 2.0 is read "
                "(convert it with the ROS 1 rosbag tools first)",
            )
        return LogFormat.ROS1_BAG
    if head.startswith(MCAP_MAGIC):
        return mcap_encoding(path)
    if head.startswith(SQLITE_MAGIC):
        return LogFormat.ROS2_SQLITE3
    if head.startswith(PARQUET_MAGIC) and tail.endswith(PARQUET_MAGIC):
        return LogFormat.PARQUET
    return None


def is_mcap(path: Path) -> bool:
    """True when ``path`` is a regular file that starts with the MCAP magic, whatever its name."""
    if path.is_dir():
        return False
    return _ends(path, len(MCAP_MAGIC))[0] == MCAP_MAGIC


def detect_format(path: Path, mcap_encoding: Callable[[Path], LogFormat]) -> LogFormat:
    """The container format of ``path``, by its content (magic bytes, a folder's metadata.yaml
    or storage files); the suffix decides only for CSV, which has no magic. InputError when it
    is none ftaudit reads, or not a regular file or folder (a FIFO, a device, a socket).
    ``mcap_encoding`` tells an MCAP file's message encoding (``ingest.readers`` gives the MCAP
    reader's)."""
    path = Path(path)
    try:
        exists = os.path.lexists(path)
    except (OSError, ValueError) as err:  # pragma: no cover - e.g. name too long
        raise cannot_read(path, describe(err)) from err
    if not exists:
        raise cannot_read(path, "no such file or folder")
    if path.is_dir():
        return _folder_format(path, mcap_encoding)
    suffix = path.suffix.lower()
    found = content_format(path, mcap_encoding)
    if found is not None:
        return found
    if SUFFIX_FORMATS.get(suffix) is LogFormat.CSV:
        return LogFormat.CSV
    kinds = {
        ".bag": "not a ROS 1 bag (it does not start with '#ROSBAG V2.0')",
        ".mcap": "not an MCAP file (bad magic bytes)",
        ".db3": "not a sqlite3 database",
        ".parquet": "not a Parquet file (bad magic bytes)",
    }
    raise cannot_read(
        path,
        kinds.get(suffix, "not a ROS 1 bag, rosbag2 folder, MCAP or table") + f" ({EXPECTED})",
    )
