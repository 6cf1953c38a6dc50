"""Bulk decoding of fixed-layout messages: many messages of one topic in one numpy pass.

``sensor_msgs/JointState``, ``geometry_msgs/WrenchStamped`` and ``geometry_msgs/Wrench`` have a
layout fixed by their strings and sequence lengths: when every message of a batch has the same
size and the same bytes in every length prefix and string (joint names, frame_id), the stamps and
float64 arrays of all of them sit at the offsets found by parsing the first one. A batch is then
decoded with ``np.frombuffer``-style views of a (messages, size) byte matrix; anything else (sizes
or names that differ, repeated joint names, big-endian CDR, a definition in the log that is not
the standard one) is left to the per-message reference decoder, so a fast read never misreads.

Layouts, after the 4-byte encapsulation header for CDR (alignment counted from its end; a
float64 sequence aligned to 8 only when it is not empty) or packed little-endian for ROS 1
(``header.seq`` first)::

    Header:      [seq u32 (ROS 1)] sec i32, nanosec u32, frame_id string
    JointState:  Header, name string[], position f64[], velocity f64[], effort f64[]
    Wrench:      force (x, y, z), torque (x, y, z): 6 f64 (aligned to 8 in CDR)
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ftaudit.ingest.columns import JOINT_STATE, WRENCH, WRENCH_STAMPED

BULK_TYPES = frozenset({JOINT_STATE, WRENCH_STAMPED, WRENCH})
_NS = 1_000_000_000
_U32 = struct.Struct("<I")


@dataclass(frozen=True)
class Batch:
    """Raw messages of one topic: message i is ``buf[starts[i] : starts[i] + sizes[i]]``.

    buf: (B,) uint8; starts, sizes, log_ns: (N,) int64 (log time in ns), in reading order.
    dropped: (D,) uint64, the log times past 2^63 ns of messages left out of the batch (an
    int64 cannot hold them); the collectors count them with the negative ones.
    """

    buf: np.ndarray
    starts: np.ndarray
    sizes: np.ndarray
    log_ns: np.ndarray
    dropped: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.uint64))

    def subset(self, keep: np.ndarray) -> Batch:
        """The messages where the (N,) bool ``keep`` is True."""
        return Batch(self.buf, self.starts[keep], self.sizes[keep], self.log_ns[keep], self.dropped)

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def payloads(self) -> list[bytes]:
        """The raw messages as bytes (for the per-message reference decoder)."""
        data = self.buf.data
        return [
            bytes(data[a : a + n])
            for a, n in zip(self.starts.tolist(), self.sizes.tolist(), strict=True)
        ]


@dataclass(frozen=True)
class Block:
    """A batch decoded in bulk: N messages that share names (or frame) and array lengths.

    header_ns: (N,) int64; fields: position/velocity/effort (N, m) float64 for JointState (m is
    the field's length, 0 when the messages leave it empty), or one (N, 6) wrench.
    """

    log_ns: np.ndarray
    header_ns: np.ndarray
    names: tuple[str, ...]
    frame_id: str
    fields: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class _Layout:
    """Where the variable numbers of one message sit, and which bytes must not vary."""

    fixed: tuple[tuple[int, int], ...]
    stamp: int | None
    floats: tuple[tuple[int, int], ...]
    names: tuple[str, ...]
    frame_id: str


class _NoLayout(Exception):
    """The message is not of the layout the parser expects."""


class _Cursor:
    """Walks one serialized message, recording its fixed byte ranges."""

    def __init__(self, raw: bytes, cdr: bool) -> None:
        self.raw = raw
        self.cdr = cdr
        self.base = 4 if cdr else 0
        self.pos = self.base
        self.fixed: list[tuple[int, int]] = [(0, 2)] if cdr else []

    def align(self, n: int) -> None:
        if self.cdr:
            rel = self.pos - self.base
            self.pos = self.base + ((rel + n - 1) & -n)

    def skip(self, size: int) -> int:
        start = self.pos
        self.pos += size
        if self.pos > len(self.raw):
            raise _NoLayout
        return start

    def u32(self) -> int:
        self.align(4)
        start = self.skip(4)
        self.fixed.append((start, start + 4))
        return int(_U32.unpack_from(self.raw, start)[0])

    def string(self) -> str:
        size = self.u32()
        if self.cdr and size < 1:
            raise _NoLayout
        start = self.skip(size)
        end = start + size - 1 if self.cdr else start + size
        if self.cdr and self.raw[end] != 0:
            raise _NoLayout
        self.fixed.append((start, start + size))
        return self.raw[start:end].decode()

    def stamp(self) -> tuple[int, str]:
        if not self.cdr:
            self.skip(4)  # header.seq: a counter, not a layout
        self.align(4)
        stamp = self.skip(8)
        return stamp, self.string()

    def float64s(self, count: int) -> tuple[int, int]:
        if count:
            self.align(8)
        return self.skip(8 * count), count

    def end(self) -> None:
        # rosbags accepts up to 3 bytes of CDR padding after the last field, none in ROS 1.
        rest = len(self.raw) - self.pos
        if rest < 0 or rest > (3 if self.cdr else 0):
            raise _NoLayout


def _parse(msgtype: str, cdr: bool, raw: bytes) -> _Layout:
    cur = _Cursor(raw, cdr)
    if cdr and raw[:2] != b"\x00\x01":
        raise _NoLayout  # big-endian (or not plain) CDR: the reference decoder handles it
    stamp: int | None = None
    frame = ""
    names: tuple[str, ...] = ()
    if msgtype in (JOINT_STATE, WRENCH_STAMPED):
        stamp, frame = cur.stamp()
    if msgtype == JOINT_STATE:
        names = tuple(cur.string() for _ in range(cur.u32()))
        floats = tuple(cur.float64s(cur.u32()) for _ in range(3))
    else:
        floats = (cur.float64s(6),)
    cur.end()
    return _Layout(_merge(cur.fixed), stamp, floats, names, frame)


def _merge(ranges: Sequence[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    out: list[tuple[int, int]] = []
    for a, b in sorted(ranges):
        if b <= a:
            continue
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return tuple(out)


def _agrees(layout: _Layout, msgtype: str, msg: Any, raw: bytes) -> bool:
    """The parsed layout of ``raw`` reads the same values as the reference decoder's ``msg``."""

    def block(offset: int, count: int) -> bytes:
        return raw[offset : offset + 8 * count]

    if msgtype in (JOINT_STATE, WRENCH_STAMPED):
        assert layout.stamp is not None
        sec, nsec = struct.unpack_from("<iI", raw, layout.stamp)
        header = msg.header
        stamp = (header.stamp.sec, header.stamp.nanosec, header.frame_id)
        if (sec, nsec, layout.frame_id) != stamp:
            return False
    if msgtype == JOINT_STATE:
        if list(layout.names) != list(msg.name):
            return False
        values = (msg.position, msg.velocity, msg.effort)
        return all(
            np.asarray(v, dtype="<f8").tobytes() == block(*f)
            for v, f in zip(values, layout.floats, strict=True)
        )
    wrench = msg.wrench if msgtype == WRENCH_STAMPED else msg
    f, t = wrench.force, wrench.torque
    return struct.pack("<6d", f.x, f.y, f.z, t.x, t.y, t.z) == block(*layout.floats[0])


def standard_definition(store: Any, default: Any, msgtype: str) -> bool:
    """True when ``store`` defines ``msgtype`` (and the types inside it) as ``default`` does."""
    todo, seen = [msgtype], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        mine, ref = store.fielddefs.get(name), default.fielddefs.get(name)
        if mine is None or ref is None or list(mine[1]) != list(ref[1]):
            return False
        for _, desc in ref[1]:
            if desc[0].name == "NAME":
                todo.append(desc[1])
    return True


def decode(
    batch: Batch, msgtype: str, cdr: bool, reference: Callable[[bytes], Any]
) -> Block | None:
    """Decode ``batch`` in bulk, or None when its messages do not share one layout.

    ``reference`` (the per-message decoder) reads the first message too: the bulk result is used
    only when both agree on it, and every message's length prefixes and strings equal its.
    """
    n = len(batch)
    if not n or msgtype not in BULK_TYPES:
        return None
    size = int(batch.sizes[0])
    if size <= 0 or bool(np.any(batch.sizes != size)):
        return None
    start = int(batch.starts[0])
    raw = batch.buf[start : start + size].tobytes()
    try:
        layout = _parse(msgtype, cdr, raw)
    except (_NoLayout, struct.error, UnicodeDecodeError, IndexError):
        return None
    if len(set(layout.names)) != len(layout.names):
        return None  # repeated joint names: the reference keeps the last value of each
    try:
        if not _agrees(layout, msgtype, reference(raw), raw):
            return None
    except Exception:  # the reference decoder will raise it again, in its own words
        return None
    rows = np.lib.stride_tricks.sliding_window_view(batch.buf, size)[batch.starts]
    for a, b in layout.fixed:
        if not bool((rows[:, a:b] == rows[0, a:b]).all()):
            return None
    if layout.stamp is not None:
        s = layout.stamp
        sec = np.ascontiguousarray(rows[:, s : s + 4]).view("<i4")[:, 0]
        nsec = np.ascontiguousarray(rows[:, s + 4 : s + 8]).view("<u4")[:, 0]
        header_ns = sec.astype(np.int64) * _NS + nsec.astype(np.int64)
    else:
        header_ns = batch.log_ns
    fields = tuple(
        np.ascontiguousarray(rows[:, o : o + 8 * k]).view("<f8").astype(np.float64, copy=False)
        if k
        else np.empty((n, 0))
        for o, k in layout.floats
    )
    return Block(batch.log_ns, header_ns, layout.names, layout.frame_id, fields)


def _rows(block: Block, keep: np.ndarray) -> Block:
    """The messages of ``block`` where the (N,) bool ``keep`` is True."""
    fields = tuple(f[keep] for f in block.fields)
    return Block(block.log_ns[keep], block.header_ns[keep], block.names, block.frame_id, fields)


class Feeder:
    """Feeds batches of one channel to its collector: in bulk where the layout allows it, else
    message by message through the reference decoder (``add(log_ns, deserialize(raw))``)."""

    def __init__(
        self,
        msgtype: str,
        cdr: bool,
        deserialize: Callable[[bytes], Any],
        add: Callable[[int, Any], None],
        target: Any = None,
    ) -> None:
        self.msgtype = msgtype
        self.cdr = cdr
        self.deserialize = deserialize
        self.add = add
        self.target: Any = target if msgtype in BULK_TYPES else None

    def decode(self, batch: Batch) -> Block | None:
        """Bulk-decode ``batch`` (safe in a worker thread), or None for the per-message path."""
        if self.target is None or not len(batch):
            return None
        return decode(batch, self.msgtype, self.cdr, self.deserialize)

    def feed(self, batch: Batch, block: Block | None) -> None:
        """Hand ``batch`` (decoded as ``block`` when not None) to the collector, in order; a
        message whose log time is out of range goes to ``add`` undecoded, which counts it."""
        for t in batch.dropped.tolist():
            self.add(t, None)
        keep = batch.log_ns >= 0
        if not bool(keep.all()):
            for t in batch.log_ns[~keep].tolist():
                self.add(t, None)
            batch = batch.subset(keep)
            block = None if block is None else _rows(block, keep)
        if block is None:
            for t, raw in zip(batch.log_ns.tolist(), batch.payloads(), strict=True):
                self.add(t, self.deserialize(raw))
        elif self.msgtype == JOINT_STATE:
            self.target.add_block(block.log_ns, block.header_ns, block.names, block.fields)
        else:
            self.target.add_block(block.log_ns, block.header_ns, block.frame_id, block.fields[0])


__all__ = ["BULK_TYPES", "Batch", "Block", "Feeder", "decode", "standard_definition"]
