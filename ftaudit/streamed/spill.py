"""Per-sample arrays of a log too long to hold, written block after block to files of a scratch
folder and read back by rows: a later pass over the log reads its blocks instead of making them
again. A column is one raw file of fixed-width rows (the array's dtype and row shape, set by its
first block); reads go through ``np.fromfile`` into arrays of the rows asked for, so that memory
holds what is read, not the file (a memory map's pages would count as the process's). A dropped
column's file is written over by the next new column: where new pages are dear (a virtual
machine that reports free memory to its host), writing over cached pages costs a fraction of
writing new ones.
"""

from __future__ import annotations

import itertools
import shutil
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np

from ftaudit.errors import AnalysisError


@dataclass
class _Column:
    path: Path
    dtype: np.dtype
    shape: tuple[int, ...]  # a row's
    rows: int = 0

    @property
    def row_bytes(self) -> int:
        return int(self.dtype.itemsize * int(np.prod(self.shape, dtype=np.int64)))


class Spill:
    """Columns of per-sample arrays in a scratch folder (made under ``parent``, or the system's
    temporary folder), removed on :meth:`close`. :meth:`append` adds a block's rows to a
    column; :meth:`rows` reads rows back. Columns may be appended to from several threads,
    each column from one."""

    def __init__(self, parent: Path | None = None) -> None:
        self.folder = Path(tempfile.mkdtemp(prefix="ftaudit-spill-", dir=parent))
        self.columns: dict[str, _Column] = {}
        self._free: list[Path] = []  # dropped columns' files, to be written over
        self._lock = threading.Lock()
        self._numbers = itertools.count()  # the files' names

    def __enter__(self) -> Spill:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Remove the folder and its files."""
        shutil.rmtree(self.folder, ignore_errors=True)
        self.columns = {}
        self._free = []

    def append(self, name: str, x: np.ndarray) -> None:
        """The next rows of column ``name`` (its first block sets the dtype and row shape)."""
        x = np.ascontiguousarray(x)
        col = self.columns.get(name)
        if col is None:
            col = self._new_column(name, x)
        elif x.dtype != col.dtype or x.shape[1:] != col.shape:
            raise AnalysisError(
                f"spilled column {name!r} holds rows of {col.dtype} {col.shape}; a block of "
                f"{x.dtype} {x.shape[1:]} cannot follow"
            )
        with open(col.path, "r+b" if col.path.exists() else "wb") as f:
            f.seek(col.rows * col.row_bytes)  # over a dropped column's bytes, if any
            x.tofile(f)
        col.rows += x.shape[0]

    def _new_column(self, name: str, x: np.ndarray) -> _Column:
        """A column for ``name`` with ``x``'s dtype and row shape, in the largest dropped
        column's file (renamed) when there is one, else in a new file."""
        safe = "".join(ch if ch.isalnum() else "_" for ch in name)
        with self._lock:
            path = self.folder / f"{next(self._numbers):03d}_{safe}.bin"
            if self._free:
                self._free.sort(key=lambda p: p.stat().st_size)
                self._free.pop().rename(path)
            col = _Column(path, x.dtype, x.shape[1:])
            self.columns[name] = col
        return col

    def drop(self, names: list[str]) -> None:
        """Drop columns: their files are kept for the next new columns to write over."""
        with self._lock:
            for name in names:
                col = self.columns.pop(name, None)
                if col is not None and col.path.exists():
                    self._free.append(col.path)

    def length(self, name: str) -> int:
        return self.columns[name].rows

    def rows(self, name: str, lo: int, hi: int) -> np.ndarray:
        """Rows lo..hi-1 of column ``name`` (clipped to the rows written), a new array."""
        col = self.columns[name]
        lo, hi = max(lo, 0), min(hi, col.rows)
        n = max(hi - lo, 0)
        with open(col.path, "rb") as f:
            f.seek(lo * col.row_bytes)
            flat = np.fromfile(
                f, dtype=col.dtype, count=n * int(np.prod(col.shape, dtype=np.int64))
            )
        return flat.reshape((n, *col.shape))

    @property
    def bytes(self) -> int:
        """The bytes written."""
        return sum(c.rows * c.row_bytes for c in self.columns.values())


class SpilledRows:
    """A spilled column read as if it were the array: ``rows[k]``, ``rows[a:b]`` and
    ``rows[index_array]`` read the rows asked for (an index array's span between its smallest
    and largest index), so that code written for arrays (change points, partitions) reads only
    the rows it looks at."""

    def __init__(self, spill: Spill, name: str) -> None:
        self.spill, self.name = spill, name

    def __len__(self) -> int:
        return self.spill.length(self.name)

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self), *self.spill.columns[self.name].shape)

    def __getitem__(self, idx: int | slice | np.ndarray) -> np.ndarray:
        n = len(self)
        if isinstance(idx, slice):
            a, b, step = idx.indices(n)
            return self.spill.rows(self.name, a, max(a, b))[::step]
        if isinstance(idx, (int, np.integer)):
            k = int(idx) + (n if idx < 0 else 0)
            if not 0 <= k < n:
                raise IndexError(f"row {idx} of {n}")
            row: np.ndarray = self.spill.rows(self.name, k, k + 1)[0]
            return row
        ix = np.asarray(idx, dtype=np.int64)
        if ix.size == 0:
            return self.spill.rows(self.name, 0, 0)
        ix = np.where(ix < 0, ix + n, ix)
        lo, hi = int(ix.min()), int(ix.max()) + 1
        if lo < 0 or hi > n:
            raise IndexError(f"rows {lo}..{hi - 1} of {n}")
        return self.spill.rows(self.name, lo, hi)[ix - lo]
