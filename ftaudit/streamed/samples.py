"""A stream's samples taken apart and put together: rows of it, streams joined, and the
samples at the ends of each block's own (``Ends``)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Generic, TypeVar

import numpy as np

from ftaudit.records import JointStream, WrenchStream

_S = TypeVar("_S", JointStream, WrenchStream)
END_ROWS = 16  # samples kept of each end of a block's own samples (NaN rows among them)


def _sample_fields(stream: JointStream | WrenchStream) -> list[str]:
    return [f.name for f in fields(stream) if isinstance(getattr(stream, f.name), np.ndarray)]


def stream_rows(stream: _S, rows: slice) -> _S:
    """The stream's samples ``rows`` (copies)."""
    arrays: dict[str, Any] = {n: getattr(stream, n)[rows].copy() for n in _sample_fields(stream)}
    return replace(stream, **arrays)


def joined(parts: list[_S]) -> _S:
    """The streams' samples one after the other (the first's topic and names)."""
    if len(parts) == 1:
        return parts[0]
    names = _sample_fields(parts[0])
    arrays: dict[str, Any] = {n: np.concatenate([getattr(p, n) for p in parts]) for n in names}
    return replace(parts[0], **arrays)


@dataclass
class Ends(Generic[_S]):
    """The first and last END_ROWS samples of each block's own samples of a stream (None for a
    block without any), so that a block whose margin falls inside a gap longer than it still
    has the samples either side of the gap, as the whole log's interpolation does."""

    heads: list[_S | None] = field(default_factory=list)
    tails: list[_S | None] = field(default_factory=list)

    def add(self, stream: _S | None) -> None:
        """The next block's own samples (None: it has none)."""
        if stream is None or len(stream) == 0:
            self.heads.append(None)
            self.tails.append(None)
            return
        self.heads.append(stream_rows(stream, slice(0, END_ROWS)))
        self.tails.append(stream_rows(stream, slice(-END_ROWS, None)))

    def around(self, number: int, stream: _S | None) -> _S | None:
        """Block ``number``'s samples (None: it has none) with the last samples before them
        and the first after (from the nearest blocks that have some); copies of samples it
        holds already are dropped as duplicates by ``blockgrid.kept``, the first copy kept (the
        same values). None when no block has any."""
        before = next((t for t in reversed(self.tails[:number]) if t is not None), None)
        after = next((h for h in self.heads[number + 1 :] if h is not None), None)
        parts = [x for x in (before, stream, after) if x is not None]
        return joined(parts) if parts else None
