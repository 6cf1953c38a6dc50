"""Write streams as real logs: rosbags writers for bags, the mcap writer for plain MCAP files.

Every message is written with its stream's ``log_ns`` as the log time and ``header_ns`` as the
header stamp, so both round-trip exactly. Messages of all topics are interleaved in log-time
order. A field (position, velocity, effort) that is NaN for every sample of a stream is written
as an empty array, as a driver that does not publish it would.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys.msg import denormalize_msgtype
from rosbags.typesys.store import Typestore

from ftaudit.errors import InputError, ReportError
from ftaudit.ingest.columns import JOINT_STATE, STRING, WRENCH, WRENCH_STAMPED
from ftaudit.ingest.formats import LIBRARY_ERRORS, describe
from ftaudit.ingest.table import write_table
from ftaudit.ingest.typestores import ros1_store, ros2_store
from ftaudit.records import JointStream, LogFormat, WrenchStream

_NS = 1_000_000_000


@dataclass(frozen=True)
class _Series:
    """One topic to write: its type, log times and a generator of message objects."""

    topic: str
    msgtype: str
    log_ns: np.ndarray
    messages: Callable[[Typestore, bool], Iterator[Any]]


@dataclass(frozen=True)
class Encoded:
    """One topic of serialized messages: its type, log times (N,) int64 ns, and the N payloads in
    that order (an iterable, consumed once while writing)."""

    topic: str
    msgtype: str
    log_ns: np.ndarray
    payloads: Iterable[bytes]


def split_stamps(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``builtin_interfaces/Time`` (sec, nanosec) of int64 ns, as int64 arrays (floor division)."""
    ns = np.asarray(t_ns, dtype=np.int64)
    return ns // _NS, ns % _NS


def _stamps(header_ns: np.ndarray) -> tuple[list[int], list[int]]:
    sec, nsec = split_stamps(header_ns)
    return sec.tolist(), nsec.tolist()


def _joint_series(js: JointStream) -> _Series:
    n = len(js)

    def messages(store: Typestore, ros1: bool) -> Iterator[Any]:
        js_t = store.types[JOINT_STATE]
        header_t = store.types["std_msgs/msg/Header"]
        time_t = store.types["builtin_interfaces/msg/Time"]
        names = list(js.names)
        empty = np.empty(0, dtype=np.float64)
        fields = []
        for arr in (js.position, js.velocity, js.effort):
            arr = np.ascontiguousarray(arr, dtype=np.float64)
            fields.append(None if np.isnan(arr).all() else arr)
        sec, nsec = _stamps(js.header_ns)
        for i in range(n):
            stamp = time_t(sec=sec[i], nanosec=nsec[i])
            header = header_t(seq=i, stamp=stamp, frame_id="") if ros1 else header_t(stamp, "")
            yield js_t(
                header=header,
                name=names,
                position=empty if fields[0] is None else fields[0][i],
                velocity=empty if fields[1] is None else fields[1][i],
                effort=empty if fields[2] is None else fields[2][i],
            )

    return _Series(js.topic, JOINT_STATE, np.asarray(js.log_ns, dtype=np.int64), messages)


def _wrench_series(ws: WrenchStream) -> _Series:
    def messages(store: Typestore, ros1: bool) -> Iterator[Any]:
        vec_t = store.types["geometry_msgs/msg/Vector3"]
        wrench_t = store.types[WRENCH]
        values = np.asarray(ws.wrench, dtype=np.float64).tolist()
        if not ws.stamped:
            for row in values:
                yield wrench_t(force=vec_t(*row[:3]), torque=vec_t(*row[3:]))
            return
        stamped_t = store.types[WRENCH_STAMPED]
        header_t = store.types["std_msgs/msg/Header"]
        time_t = store.types["builtin_interfaces/msg/Time"]
        sec, nsec = _stamps(ws.header_ns)
        frame = ws.frame_id
        for i, row in enumerate(values):
            stamp = time_t(sec=sec[i], nanosec=nsec[i])
            header = (
                header_t(seq=i, stamp=stamp, frame_id=frame) if ros1 else header_t(stamp, frame)
            )
            yield stamped_t(
                header=header,
                wrench=wrench_t(force=vec_t(*row[:3]), torque=vec_t(*row[3:])),
            )

    msgtype = WRENCH_STAMPED if ws.stamped else WRENCH
    return _Series(ws.topic, msgtype, np.asarray(ws.log_ns, dtype=np.int64), messages)


def _string_series(topic: str, text: str, t_ns: int) -> _Series:
    def messages(store: Typestore, ros1: bool) -> Iterator[Any]:
        yield store.types[STRING](data=text)

    return _Series(topic, STRING, np.array([t_ns], dtype=np.int64), messages)


def _check(path: Path, joints: Sequence[JointStream], wrenches: Sequence[WrenchStream]) -> None:
    streams: list[JointStream | WrenchStream] = [*joints, *wrenches]
    topics = [s.topic for s in streams]
    if dupes := sorted({t for t in topics if topics.count(t) > 1}):
        raise InputError(f"cannot write {str(path)!r}: topics given more than once: {dupes}")
    for js in joints:
        shape = (len(js), len(js.names))
        for name in ("header_ns",):
            if getattr(js, name).shape != js.log_ns.shape:
                raise InputError(f"cannot write {str(path)!r}: {js.topic!r} {name} shape mismatch")
        for name in ("position", "velocity", "effort"):
            if getattr(js, name).shape != shape:
                raise InputError(
                    f"cannot write {str(path)!r}: {js.topic!r} {name} has shape "
                    f"{getattr(js, name).shape}, expected {shape}"
                )
    for ws in wrenches:
        if ws.wrench.shape != (len(ws), 6) or ws.header_ns.shape != ws.log_ns.shape:
            raise InputError(
                f"cannot write {str(path)!r}: {ws.topic!r} wrench has shape {ws.wrench.shape}, "
                f"expected ({len(ws)}, 6)"
            )


def interleave(log_ns: Sequence[np.ndarray], block: int = 1 << 16) -> Iterator[tuple[int, int]]:
    """(series index, log_ns) in log-time order; each series keeps its own message order."""
    if not log_ns:
        return
    lengths = np.array([t.size for t in log_ns], dtype=np.int64)
    sid = np.repeat(np.arange(lengths.size), lengths)
    times = np.concatenate([np.asarray(t, dtype=np.int64) for t in log_ns])
    ks = sid[np.argsort(times, kind="stable")]
    # the i-th slot of series k carries that series' i-th message, with its own log time
    rank = np.empty_like(ks)
    for k in range(lengths.size):
        rank[ks == k] = np.arange(lengths[k])
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    t = times[starts[ks] + rank]
    for b in range(0, ks.size, block):
        yield from zip(ks[b : b + block].tolist(), t[b : b + block].tolist(), strict=True)


def _write_bag1(path: Path, series: Sequence[_Series]) -> None:
    store = ros1_store()
    with Writer1(path) as writer:
        conns = [writer.add_connection(s.topic, s.msgtype, typestore=store) for s in series]
        gens = [s.messages(store, True) for s in series]
        serialize = store.serialize_ros1
        for k, t in interleave([s.log_ns for s in series]):
            writer.write(conns[k], t, serialize(next(gens[k]), series[k].msgtype))


def _write_bag2(path: Path, series: Sequence[_Series], plugin: StoragePlugin) -> None:
    store = ros2_store()
    with Writer2(path, version=Writer2.VERSION_LATEST, storage_plugin=plugin) as writer:
        conns = [writer.add_connection(s.topic, s.msgtype, typestore=store) for s in series]
        gens = [s.messages(store, False) for s in series]
        serialize = store.serialize_cdr
        for k, t in interleave([s.log_ns for s in series]):
            writer.write(conns[k], t, serialize(next(gens[k]), series[k].msgtype))


def _write_split(
    path: Path, series: Sequence[_Series], plugin: StoragePlugin, split_ns: int
) -> None:
    """A rosbag2 folder of storage files holding ``split_ns`` of log time each."""
    from ftaudit.ingest.splitbag import SplitWriter

    store = ros2_store()
    payloads = [
        [bytes(store.serialize_cdr(m, s.msgtype)) for m in s.messages(store, False)] for s in series
    ]
    t0 = min((int(s.log_ns.min()) for s in series if s.log_ns.size), default=0)
    which = [(s.log_ns - t0) // split_ns for s in series]
    count = max((int(k.max()) + 1 for k in which if k.size), default=1)
    with SplitWriter(path, plugin, store) as writer:
        for i in range(count):
            parts = []
            for s, blobs, k in zip(series, payloads, which, strict=True):
                rows = np.flatnonzero(k == i)
                parts.append(Encoded(s.topic, s.msgtype, s.log_ns[rows], [blobs[j] for j in rows]))
            writer.write_split(parts)


def write_mcap(
    path: Path,
    series: Sequence[Encoded],
    store: Typestore,
    *,
    ros1: bool = False,
    metadata: Mapping[str, Mapping[str, str]] | None = None,
) -> None:
    """Write serialized messages to a plain MCAP file (LZ4 chunks of 4 MiB), interleaved in
    log-time order; publish time = log time; schemas are ``store``'s definitions (ros2msg, or
    ros1msg when ``ros1``); ``metadata`` as MCAP metadata records. Overwrites ``path``."""
    with path.open("wb") as f:
        writer = McapWriter(f, chunk_size=4 * 1024 * 1024, compression=CompressionType.LZ4)
        writer.start(profile="ros1" if ros1 else "ros2", library="ftaudit")
        schema_ids: dict[str, int] = {}
        channels = []
        for s in series:
            if s.msgtype not in schema_ids:
                if ros1:
                    text, _ = store.generate_msgdef(s.msgtype, ros_version=1)
                    name, encoding = denormalize_msgtype(s.msgtype), "ros1msg"
                else:
                    text, _ = store.generate_msgdef(s.msgtype, ros_version=2)
                    name, encoding = s.msgtype, "ros2msg"
                schema_ids[s.msgtype] = writer.register_schema(name, encoding, text.encode())
            channels.append(
                writer.register_channel(
                    topic=s.topic,
                    message_encoding="ros1" if ros1 else "cdr",
                    schema_id=schema_ids[s.msgtype],
                )
            )
        for name, data in (metadata or {}).items():
            writer.add_metadata(name, dict(data))
        payloads = [iter(s.payloads) for s in series]
        sequence = [0] * len(series)
        add = writer.add_message
        for k, t in interleave([s.log_ns for s in series]):
            add(channels[k], t, next(payloads[k]), t, sequence[k])
            sequence[k] += 1
        writer.finish()  # type: ignore[no-untyped-call]  # mcap's Writer is untyped


def _serialized(
    messages: Iterator[Any], serialize: Callable[..., Any], msgtype: str
) -> Iterator[bytes]:
    for msg in messages:
        yield bytes(serialize(msg, msgtype))


def _write_mcap(path: Path, series: Sequence[_Series], ros1: bool) -> None:
    store = ros1_store() if ros1 else ros2_store()
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    encoded = [
        Encoded(
            s.topic, s.msgtype, s.log_ns, _serialized(s.messages(store, ros1), serialize, s.msgtype)
        )
        for s in series
    ]
    write_mcap(path, encoded, store, ros1=ros1)


def write_log(
    path: Path,
    fmt: LogFormat,
    *,
    joints: Sequence[JointStream] = (),
    wrenches: Sequence[WrenchStream] = (),
    robot_description: str | None = None,
    description_topic: str = "/robot_description",
    description_ns: int | None = None,
    split_ns: int | None = None,
) -> None:
    """Write streams (and a URDF as one ``std_msgs/String``) to ``path`` in format ``fmt``.

    ROS1_BAG: a ``.bag`` file. ROS2_SQLITE3: a rosbag2 folder. ROS2_MCAP: a rosbag2 folder when
    ``path`` has no suffix, else a bare ``.mcap`` with cdr messages. MCAP_ROS1: a ``.mcap`` with
    ros1 messages. CSV/PARQUET: a table (see ``ftaudit.ingest.table``; no robot description).
    ``split_ns``: a rosbag2 folder is split into storage files of that much log time (ns) each,
    from the first message (``ftaudit.ingest.splitbag``); ignored for other formats.
    Raises InputError for streams the format cannot hold, ReportError when the file cannot be
    written (for example because it exists already).
    """
    path = Path(path)
    _check(path, joints, wrenches)
    if fmt.is_table:
        write_table(path, fmt, joints, wrenches)
        return
    series = [*map(_joint_series, joints), *map(_wrench_series, wrenches)]
    if robot_description is not None:
        if description_ns is None:
            starts = [int(s.log_ns.min()) for s in series if s.log_ns.size]
            description_ns = min(starts) if starts else 0
        series.insert(0, _string_series(description_topic, robot_description, description_ns))
    if path.exists():
        raise ReportError(f"cannot write {str(path)!r}: it exists already, not overwriting")
    try:
        if fmt is LogFormat.ROS1_BAG:
            _write_bag1(path, series)
        elif fmt is LogFormat.ROS2_SQLITE3 and split_ns:
            _write_split(path, series, StoragePlugin.SQLITE3, split_ns)
        elif fmt is LogFormat.ROS2_SQLITE3:
            _write_bag2(path, series, StoragePlugin.SQLITE3)
        elif fmt is LogFormat.ROS2_MCAP and not path.suffix and split_ns:
            _write_split(path, series, StoragePlugin.MCAP, split_ns)
        elif fmt is LogFormat.ROS2_MCAP and not path.suffix:
            _write_bag2(path, series, StoragePlugin.MCAP)
        else:
            _write_mcap(path, series, ros1=fmt is LogFormat.MCAP_ROS1)
    except LIBRARY_ERRORS as err:
        raise ReportError(f"cannot write {str(path)!r}: {describe(err)}") from err
