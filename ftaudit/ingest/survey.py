"""A log's first look: per topic its log-time span, a rate robust to bursts, and what the first
few messages of each decoded topic hold (joint names and filled fields, wrench frames, the URDF),
without reading the rest of the log.

Stamps come from the container's index where it has one (MCAP message indexes, the ROS 1 bag
index, rosbag2 sqlite3 timestamps); payloads are decoded only for the first ``SAMPLE`` messages
of the JointState, Wrench(Stamped) and ``*robot_description`` topics.
"""

from __future__ import annotations

import enum
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ftaudit.errors import InputError
from ftaudit.ingest.columns import Collectors, wanted
from ftaudit.ingest.formats import LIBRARY_ERRORS, is_mcap, parts, storage_files
from ftaudit.ingest.readers import detect_format
from ftaudit.records import Finding, Log, LogFormat, LogIndex, Severity, TopicInfo

SAMPLE = 20  # messages decoded per topic for its fields
STAMPS = 20_000  # stamps a rosbag2 sqlite3 storage gives per topic for its period (all others:
# every stamp, from the index)
BURST_RATIO = 10.0  # a median period this many times below the mean period: bursts


class RateBasis(enum.Enum):
    """How a topic's rate was found."""

    PERIOD = "median period"  # 1 / the mean of the periods within 1.5x of their median
    LOG_MEAN = "mean over the log"  # bursts: the count over the log's duration
    SPAN_MEAN = "mean over the topic's span"  # no stamps: (count - 1) over the topic's span


@dataclass(frozen=True)
class Rate:
    """A topic's rate [Hz] and how it was found (None: fewer than two messages). The period is
    the mean of the differences of the sorted log-time stamps within a factor 1.5 of their
    median, so that gaps, doubled messages and bursts do not count."""

    hz: float | None
    basis: RateBasis | None


def topic_rate(stamps: np.ndarray | None, info: TopicInfo, span_ns: int) -> Rate:
    """The rate of one topic from its stamps (log time, ns; all of them, or a run of the
    first; None: only the index's count and span are known, so the mean over the topic's span).

    A topic is bursty when its median period is BURST_RATIO times below its mean period (the
    index's span over count - 1) or its messages span less than 1 % of the log (``span_ns``):
    then the rate is its count over the log's duration, never a burst's."""
    if info.count < 2 or stamps is None or stamps.size < 2:
        if info.rate_hz is None:
            return Rate(None, None)
        return Rate(info.rate_hz, RateBasis.SPAN_MEAN)
    t = np.sort(stamps.astype(np.int64))
    d = np.diff(t)
    d = d[d > 0]
    first, last = info.first_ns, info.last_ns
    own = last - first if first is not None and last is not None else int(t[-1] - t[0])
    if d.size:
        median = float(np.median(d))
        if median * BURST_RATIO >= own / (info.count - 1) and own >= 0.01 * span_ns:
            # the mean of the periods near the median: the median's robustness (gaps and
            # duplicates left out) without its jitter (a period's jitter cancels its neighbour's)
            near = d[(d >= 0.5 * median) & (d <= 1.5 * median)]
            period = float(near.mean()) if near.size else median  # [1, 100]: none near 50.5
            return Rate(1e9 / period, RateBasis.PERIOD)
    if span_ns <= 0:
        return Rate(None, None)
    return Rate(info.count / (span_ns * 1e-9), RateBasis.LOG_MEAN)


def _mcap_stamps(path: Path) -> dict[str, np.ndarray]:
    from mcap.reader import SeekingReader

    from ftaudit.ingest.mcapindex import message_index_times

    out: dict[str, list[np.ndarray]] = {}
    with path.open("rb") as stream:
        summary = SeekingReader(stream).get_summary()
        if summary is None:
            return {}
        for chunk in summary.chunk_indexes:
            for cid, times in message_index_times(stream, chunk) or ():
                if cid in summary.channels:
                    out.setdefault(summary.channels[cid].topic, []).append(times)
    return {k: np.concatenate(v) for k, v in out.items()}


def _bag1_stamps(path: Path) -> dict[str, np.ndarray]:
    from ftaudit.ingest.bag1 import IndexedBag

    out: dict[str, list[np.ndarray]] = {}
    with IndexedBag(path) as bag:
        for conn in bag.connections:
            if conn.id in bag.entries:
                out.setdefault(conn.topic, []).append(bag.entries[conn.id].all_times())
    return {k: np.concatenate(v) for k, v in out.items()}


def _bag1_first(path: Path, topics: set[str], resolver: Any) -> Iterator[tuple[str, str, int, Any]]:
    """The first messages of a ROS 1 bag's topics from the first chunk that holds each, found
    with the bag index (``IndexedBag``: numpy, not rosbags' per-message index objects)."""
    from ftaudit.ingest.bag1 import IndexedBag, _walk
    from ftaudit.ingest.chunks import pread
    from ftaudit.ingest.rosbag import _decoder

    with IndexedBag(path) as bag:
        assert bag.bio is not None
        for conn in sorted(bag.connections, key=lambda c: (c.topic, c.id)):
            entries = bag.entries.get(conn.id)
            dec = _decoder(resolver, conn)
            if conn.topic not in topics or dec.deserialize is None or not entries:
                continue
            if not entries.chunks:
                continue
            chunk = bag.chunks[entries.chunks[0]]
            raw = bytes(chunk.decompressor(pread(bag.bio.fileno(), chunk.datasize, chunk.datapos)))
            times, offsets = entries.times[0][:SAMPLE], entries.offsets[0][:SAMPLE]
            batch = _walk(raw, conn.id, times, offsets)
            for t, a, n in zip(batch.log_ns.tolist(), batch.starts.tolist(), batch.sizes.tolist(),
                               strict=True):  # fmt: skip
                yield conn.topic, dec.msgtype, t, dec.deserialize(raw[a : a + n])


def _sqlite_stamps(path: Path) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
        for tid, name in db.execute("SELECT id, name FROM topics").fetchall():
            rows = db.execute(
                "SELECT timestamp FROM messages WHERE topic_id=? ORDER BY id LIMIT ?",
                (tid, STAMPS),
            )
            t = np.array(rows.fetchall(), dtype=np.int64).reshape(-1)
            out[str(name)] = np.concatenate([out[str(name)], t]) if str(name) in out else t
    return out


def _stamp_files(path: Path, fmt: LogFormat) -> Iterator[Path]:
    for part in parts(path):
        yield from (storage_files(part) if part.is_dir() else [part])


def stamps(path: Path, fmt: LogFormat) -> dict[str, np.ndarray]:
    """Log times (ns) of every message per topic from the log's index, without payloads; {}
    for a file whose index cannot be read (its rates are then the index's mean rates)."""
    if fmt.is_table:
        return {}
    out: dict[str, list[np.ndarray]] = {}
    for f in _stamp_files(path, fmt):
        try:
            if is_mcap(f):
                found = _mcap_stamps(f)
            elif fmt is LogFormat.ROS1_BAG:
                found = _bag1_stamps(f)
            elif f.suffix == ".db3":
                found = _sqlite_stamps(f)
            else:
                found = {}
        except (*LIBRARY_ERRORS, sqlite3.Error):  # type: ignore[misc]  # a runtime-built tuple
            return {}
        for k, v in found.items():
            out.setdefault(k, []).append(v)
    return {k: np.concatenate(v) for k, v in out.items()}


def _first_messages(
    path: Path, fmt: LogFormat, topics: set[str]
) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, type, log ns, message) of up to SAMPLE first messages (file order) per topic."""
    from ftaudit.ingest.typestores import TypeResolver

    resolver = TypeResolver()
    for part in parts(path):
        if is_mcap(part):
            yield from _mcap_first(part, topics, resolver)
        elif fmt is LogFormat.ROS1_BAG:
            yield from _bag1_first(part, topics, resolver)
        else:
            yield from _bag_first(part, fmt, topics, resolver)


def _mcap_first(path: Path, topics: set[str], resolver: Any) -> Iterator[tuple[str, str, int, Any]]:
    from mcap.reader import make_reader

    from ftaudit.ingest.mcapfile import _decoder

    with path.open("rb") as stream:
        reader = make_reader(stream)
        for topic in sorted(topics):
            messages = reader.iter_messages(topics=[topic])
            for n, (schema, channel, message) in enumerate(messages):
                dec = _decoder(resolver, channel, schema)
                if dec.deserialize is None:
                    break
                yield topic, dec.msgtype, message.log_time, dec.deserialize(message.data)
                if n + 1 >= SAMPLE:
                    break


def _bag_first(
    path: Path, fmt: LogFormat, topics: set[str], resolver: Any
) -> Iterator[tuple[str, str, int, Any]]:
    from ftaudit.ingest.rosbag import _decoder, _key, _raw, _reader

    with _reader(path, fmt) as reader:
        decoders = {_key(c): _decoder(resolver, c) for c in reader.connections}
        for key, dec in sorted(decoders.items()):
            if key[0] not in topics or dec.deserialize is None:
                continue
            for n, (_, t, data) in enumerate(_raw(reader, [key])):
                yield key[0], dec.msgtype, t, dec.deserialize(data)
                if n + 1 >= SAMPLE:
                    break


@dataclass(frozen=True)
class Survey:
    """``inspect``'s view of a log: the index, each topic's stamps-based rate, and ``sample``,
    a Log of the first SAMPLE messages of each decoded topic (the real index, so that the
    pipeline's topic and model rules run on it as on the whole log)."""

    index: LogIndex
    rates: dict[str, Rate]
    sample: Log


def survey_log(path: Path) -> Survey:
    """The index, robust rates and the first messages of a log (``inspect``)."""
    from ftaudit import ingest

    path = Path(path)
    fmt = detect_format(path)
    index = ingest.inspect_log(path)
    span = (index.t1_ns - index.t0_ns) if index.t0_ns is not None and index.t1_ns is not None else 0
    if fmt.is_table:
        log = ingest.load_log(path)
        times: dict[str, np.ndarray] = {k: s.log_ns for k, s in log.joints.items()}
        times |= {k: s.log_ns for k, s in log.wrenches.items()}
        rates = {n: topic_rate(times.get(n), t, span) for n, t in index.topics.items()}
        return Survey(index, rates, log)
    found = stamps(path, fmt)
    rates = {n: topic_rate(found.get(n), t, span) for n, t in index.topics.items()}
    topics = {n for n, t in index.topics.items() if t.decodable and t.count and wanted(n, t.type)}
    collectors = Collectors()
    findings: list[Finding] = []
    try:
        for topic, msgtype, t, msg in _first_messages(path, fmt, topics):
            collectors.sink(topic, msgtype)(t, msg)
    except (InputError, *LIBRARY_ERRORS) as err:  # type: ignore[misc]  # a runtime-built tuple
        findings.append(
            Finding(
                "inspect.sample_unread",
                Severity.WARNING,
                f"{path.name}: the first messages could not all be read ({err}); the fields "
                "shown are those read before",
            )
        )
    joints, wrenches, descriptions, found_notes = collectors.finish()
    sample = Log(index, joints, wrenches, descriptions, (*findings, *found_notes))
    return Survey(index, rates, sample)
