"""ftaudit.ingest.blocks: a log read in time blocks is ``load_log``'s log, cut.

Every container (ROS 1 bag, rosbag2 sqlite3 and mcap split into three storage files, the same
storage files in a folder without metadata.yaml, plain MCAP with cdr and with ros1 messages) is
written with the real writers, 12 s at 1 kHz (several chunks per file), and read in blocks
whose edges fall inside chunks, exactly on message stamps (one of them two messages with the
same log time), within a margin of a storage file's boundary, blocks shorter than a chunk,
one block longer than the log, and blocks where a topic has no messages. Each block's log
(margins included) must be ``load_log``'s samples of its range, field for field; the blocks'
own samples, put together, ``load_log``'s arrays; each chunk read once (the one holding the
URDF once more), each sqlite3 row once.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_typestore

from ftaudit.errors import ConfigError, InputError
from ftaudit.ingest import (
    LogBlock,
    LogBlocks,
    bag1,
    chunks,
    load_log,
    plans,
    read_blocks,
    rolling,
    write_log,
)
from ftaudit.ingest.bag1lazy import LazyBag
from ftaudit.ingest.timerange import between
from ftaudit.records import JointStream, Log, LogFormat, WrenchStream

from .franka_logs import FrankaLog, write_franka
from .test_ingest import _write_odd_bag

T0 = 1_700_000_000_000_000_000 + 123_456_789
N = 12_000  # joint states at 1 kHz: 12 s
SPLIT_NS = 4_000_000_000  # three storage files
URDF = '<robot name="blocks"><link name="base"/></robot>'
TIE = 5000  # joint messages TIE and TIE + 1 share a log time
GAP = (3.0, 8.0)  # s from T0: /ft_tool/wrench has no messages then
NAMES = tuple(f"joint_{i}" for i in range(1, 8))
JOINT_FIELDS = ("log_ns", "header_ns", "position", "velocity", "effort")
WRENCH_FIELDS = ("log_ns", "header_ns", "wrench")
JS, WS = "sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"

CONTAINERS = {
    "ros1.bag": (LogFormat.ROS1_BAG, None),
    "sqlite3": (LogFormat.ROS2_SQLITE3, SPLIT_NS),
    "mcap": (LogFormat.ROS2_MCAP, SPLIT_NS),
    "plain.mcap": (LogFormat.ROS2_MCAP, None),
    "ros1.mcap": (LogFormat.MCAP_ROS1, None),
}
BARE = {"bare-mcap": "mcap", "bare-sqlite3": "sqlite3"}  # the split files, no metadata.yaml
ALL = [*CONTAINERS, *BARE]


def _streams() -> tuple[JointStream, WrenchStream, WrenchStream]:
    rng = np.random.default_rng(11)
    log_ns = T0 + np.arange(N, dtype=np.int64) * 1_000_000 + rng.integers(0, 400_000, N)
    log_ns[TIE + 1] = log_ns[TIE]
    js = JointStream(
        "/joint_states", NAMES, log_ns, log_ns - rng.integers(100_000, 300_000, N),
        rng.uniform(-3, 3, (N, 7)), rng.normal(0, 1, (N, 7)), rng.normal(0, 20, (N, 7)),
    )  # fmt: skip
    base_ns = T0 + 600_000 + np.arange(N // 2, dtype=np.int64) * 2_000_000
    base = WrenchStream(
        "/ft_base/wrench", "ft_base", base_ns, base_ns - 1_000_000, rng.normal(0, 5, (N // 2, 6))
    )
    tool_ns = T0 + 250_000 + np.arange(N // 10, dtype=np.int64) * 10_000_000
    s = (tool_ns - T0) * 1e-9
    tool_ns = tool_ns[(s < GAP[0]) | (s >= GAP[1])]
    tool = WrenchStream(
        "/ft_tool/wrench", "tool0", tool_ns, tool_ns, rng.normal(0, 2, (tool_ns.size, 6))
    )
    return js, base, tool


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Log]]:
    """Each container's path and its ``load_log``."""
    root = tmp_path_factory.mktemp("blocks")
    js, base, tool = _streams()
    out = {}
    for name, (fmt, split) in CONTAINERS.items():
        path = root / name
        write_log(path, fmt, joints=[js], wrenches=[base, tool], robot_description=URDF,
                  split_ns=split)  # fmt: skip
        out[name] = path
    for name, source in BARE.items():
        (root / name).mkdir()
        for f in out[source].iterdir():
            if f.suffix != ".yaml":
                shutil.copy(f, root / name / f.name)
        out[name] = root / name
    return {name: (path, load_log(path)) for name, path in out.items()}


def test_the_logs_are_what_the_cases_need(logs: dict[str, tuple[Path, Log]]) -> None:
    """Three storage files per split bag, several chunks in every MCAP file and the bag."""
    path, _ = logs["mcap"]
    files = sorted(path.glob("*.mcap"))
    assert len(files) == 3 and len(sorted(logs["sqlite3"][0].glob("*.db3"))) == 3
    for f in [*files, logs["plain.mcap"][0], logs["ros1.mcap"][0]]:
        with f.open("rb") as stream:
            summary = make_reader(stream).get_summary()
            assert summary is not None and len(summary.chunk_indexes) >= 2, f
    bag = bag1.IndexedBag(logs["ros1.bag"][0])
    with bag:
        assert len(bag.chunk_infos) >= 4


CASES = [
    "inside-chunks", "on-a-stamp", "near-a-file-boundary", "shorter-than-a-chunk",
    "longer-than-the-log", "a-topic-missing",
]  # fmt: skip


def _cases(ref: Log) -> dict[str, tuple[float, float]]:
    """(block s, margin s) of each awkward case, from the log's own stamps."""
    t0 = ref.index.t0_ns
    assert t0 is not None
    js = ref.joints["/joint_states"].log_ns
    on_stamp = int(js[TIE] - t0)  # edges at a stamp; the first at the tie
    assert round((on_stamp / 1e9) * 1e9) == on_stamp
    margin = int(js[TIE + 10] - js[TIE])  # the first block's margin ends on a stamp
    return {
        "inside-chunks": (0.37, 0.02),
        "on-a-stamp": (on_stamp / 1e9, margin / 1e9),
        "near-a-file-boundary": ((SPLIT_NS - 3_000_000) / 1e9, 0.01),
        "shorter-than-a-chunk": (0.05, 0.005),
        "longer-than-the-log": (100.0, 5.0),
        "a-topic-missing": (1.0, 0.1),
    }


def _assert_same(got: Log, want: Log) -> None:
    """Every stream, every field, exactly; int64 stamps, float64 values."""
    assert set(got.joints) == set(want.joints) and set(got.wrenches) == set(want.wrenches)
    for topic, js in want.joints.items():
        g = got.joints[topic]
        assert g.names == js.names
        for f in JOINT_FIELDS:
            a, b = getattr(g, f), getattr(js, f)
            assert a.dtype == b.dtype == (np.int64 if f.endswith("ns") else np.float64)
            np.testing.assert_array_equal(a, b, err_msg=f"{topic} {f}")
    for topic, ws in want.wrenches.items():
        g = got.wrenches[topic]
        assert (g.frame_id, g.stamped) == (ws.frame_id, ws.stamped)
        for f in WRENCH_FIELDS:
            a, b = getattr(g, f), getattr(ws, f)
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b, err_msg=f"{topic} {f}")


def _joined(blocks: list[LogBlock], ref: Log) -> Log:
    """The blocks' own samples put together."""
    owns = [b.own() for b in blocks]
    joints = {}
    for t, s in ref.joints.items():
        parts = [o.joints[t] for o in owns]
        fields = [np.concatenate([getattr(p, f) for p in parts]) for f in JOINT_FIELDS]
        joints[t] = JointStream(t, s.names, *fields)
    wrenches = {}
    for t, w in ref.wrenches.items():
        pieces = [o.wrenches[t] for o in owns]
        fields = [np.concatenate([getattr(p, f) for p in pieces]) for f in WRENCH_FIELDS]
        wrenches[t] = WrenchStream(t, w.frame_id, *fields, w.stamped)
    return Log(ref.index, joints, wrenches)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", ALL)
def test_blocks_are_the_log_cut(logs: dict[str, tuple[Path, Log]], name: str, case: str) -> None:
    """Each block holds load_log's samples of [start - margin, end + margin), its own samples
    are [start, end), the blocks tile the log from its first message, and together they are
    load_log's log; the index is the scan's, the URDF in every block, the findings in the last."""
    path, ref = logs[name]
    block_s, margin_s = _cases(ref)[case]
    with LogBlocks(path, block_s=block_s, margin_s=margin_s) as reader:
        assert reader.index == ref.index
        assert reader.robot_descriptions == ref.robot_descriptions == {"/robot_description": URDF}
        blocks = list(reader)
    t0, t1 = ref.index.t0_ns, ref.index.t1_ns
    assert t0 is not None and t1 is not None
    length, margin = round(block_s * 1e9), round(margin_s * 1e9)
    assert len(blocks) == reader.count == (t1 - t0) // length + 1
    for k, b in enumerate(blocks):
        assert (b.number, b.start_ns, b.end_ns, b.margin_ns) == (
            k,
            t0 + k * length,
            t0 + (k + 1) * length,
            margin,
        )
        assert b.last == (k == len(blocks) - 1)
        assert b.log.index is blocks[0].log.index
        assert b.log.robot_descriptions == ref.robot_descriptions
        assert b.log.findings == (ref.findings if b.last else ())
        _assert_same(b.log, between(ref, b.start_ns - margin, b.end_ns + margin))
    assert blocks[-1].end_ns > t1
    _assert_same(_joined(blocks, ref), ref)
    if case == "a-topic-missing":
        empty = [b for b in blocks if not len(b.log.wrenches["/ft_tool/wrench"])]
        assert len(empty) >= 3 and all(len(b.log.joints["/joint_states"]) for b in empty)
    if case == "on-a-stamp":  # the tie opens block 1, the first margin ends on a stamp
        js = ref.joints["/joint_states"].log_ns
        assert blocks[1].start_ns == js[TIE] == js[TIE + 1]
        assert blocks[1].own().joints["/joint_states"].log_ns[:2].tolist() == [js[TIE]] * 2
        assert blocks[0].log.joints["/joint_states"].log_ns[-1] == js[TIE + 9]


def _counting(monkeypatch: pytest.MonkeyPatch) -> dict[Any, int]:
    """Count the reads of each MCAP chunk (file, offset), ROS 1 bag chunk (offset), and the
    sqlite3 rows read per (file, topic id)."""
    reads: dict[Any, int] = {}

    def count(key: Any, n: int = 1) -> None:
        reads[key] = reads.get(key, 0) + n

    def mcap_chunk(orig: Callable[..., bytes]) -> Callable[..., bytes]:
        def read(fd: int, index: Any) -> bytes:
            count(("mcap", os.fstat(fd).st_ino, index.chunk_start_offset))
            return orig(fd, index)

        return read

    def bag_pread(orig: Callable[..., bytes]) -> Callable[..., bytes]:
        def read(fd: int, length: int, offset: int) -> bytes:
            count(("bag", offset))
            return orig(fd, length, offset)

        return read

    def sqlite(orig: Callable[..., Any]) -> Callable[..., Any]:
        def read(dbconn: Any, *args: Any, **kwargs: Any) -> Any:
            stats = orig(dbconn, *args, **kwargs)
            for cid, (n, _, _) in stats.items():
                count(("sqlite", id(dbconn), cid), n)
            return stats

        return read

    monkeypatch.setattr(chunks, "_chunk_records", mcap_chunk(chunks._chunk_records))
    monkeypatch.setattr(bag1, "pread", bag_pread(bag1.pread))
    monkeypatch.setattr(plans, "read_sqlite", sqlite(plans.read_sqlite))
    return reads


def _buffered(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The rows the collectors hold each time a block is cut from them."""
    sizes: list[int] = []
    window = rolling.window

    def counted(collectors: Any, lo: int, hi: int) -> Any:
        sizes.append(sum(rolling.sizes(collectors).values()))
        return window(collectors, lo, hi)

    monkeypatch.setattr(rolling, "window", counted)
    return sizes


@pytest.mark.parametrize("name", ALL)
def test_each_chunk_and_row_is_read_once(
    logs: dict[str, tuple[Path, Log]], name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Blocks much shorter than a chunk: every chunk read once, the one holding the URDF twice
    (it is read first, alone); every sqlite3 row once; and the collectors hold a few seconds
    of the log at a time where the container has more than a few chunks."""
    path, ref = logs[name]
    reads = _counting(monkeypatch)
    sizes = _buffered(monkeypatch)
    blocks = list(read_blocks(path, 0.05, 0.005))
    t0, t1 = ref.index.t0_ns, ref.index.t1_ns
    assert t0 is not None and t1 is not None and len(blocks) == (t1 - t0) // 50_000_000 + 1
    messages = sum(t.count for t in ref.index.topics.values())
    if "sqlite3" in name:
        assert sum(reads.values()) == messages
        assert all(k[0] == "sqlite" for k in reads)
    else:
        assert sorted(reads.values())[-2:] in ([1, 2], [1, 1]) and max(reads.values()) <= 2
        assert sum(reads.values()) - 1 == len(reads)
    if name in ("ros1.bag", "sqlite3", "mcap", "bare-mcap", "bare-sqlite3"):
        assert max(sizes) < (N + N // 2) / 3


def test_reading_stops_with_the_consumer(
    logs: dict[str, tuple[Path, Log]], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first block of a split bag is cut after the units it needs: the later storage files
    are not read yet."""
    path, _ = logs["mcap"]
    reads = _counting(monkeypatch)
    gen = read_blocks(path, 1.0, 0.1)
    first = next(gen)
    assert first.number == 0 and len({k[1] for k in reads}) == 1
    gen.close()


def test_topics_and_errors(logs: dict[str, tuple[Path, Log]]) -> None:
    path, _ = logs["mcap"]
    ref = load_log(path, topics=["/ft_base/wrench"])
    blocks = list(read_blocks(path, 2.5, 0.1, topics=["/ft_base/wrench"]))
    assert all(not b.log.joints and set(b.log.wrenches) == {"/ft_base/wrench"} for b in blocks)
    assert blocks[0].log.robot_descriptions == {}
    _assert_same(_joined(blocks, ref), ref)
    with pytest.raises(InputError, match=r"'/nope'\] not in"):
        LogBlocks(path, block_s=1.0, topics=["/nope"])
    for block_s, margin_s in ((0.0, 0.0), (1.0, -0.5)):
        with pytest.raises(ConfigError, match="block length must be positive"):
            LogBlocks(path, block_s=block_s, margin_s=margin_s)


def test_reading_findings_come_once_in_the_last_block(tmp_path: Path) -> None:
    """Length mismatches, a new joint and a frame change (an odd ROS 1 bag), read 1 ms at a
    time: the last block has load_log's findings, the samples are load_log's."""
    path = tmp_path / "odd.bag"
    _write_odd_bag(path)
    ref = load_log(path)
    assert {f.id for f in ref.findings} == {"ingest.length_mismatch", "ingest.frame_change"}
    blocks = list(read_blocks(path, 0.001, 0.0))
    assert [b.log.findings for b in blocks[:-1]] == [()] * (len(blocks) - 1)
    assert blocks[-1].log.findings == ref.findings
    _assert_same(_joined(blocks, ref), ref)


def test_a_damaged_chunk_is_skipped_and_reported_once(
    logs: dict[str, tuple[Path, Log]], tmp_path: Path
) -> None:
    """A plain MCAP file with its second chunk corrupt: its messages are skipped, as load_log
    skips them, and the damage is among the last block's findings."""
    source, _ = logs["plain.mcap"]
    path = tmp_path / "damaged.mcap"
    shutil.copy(source, path)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[1]
    with path.open("r+b") as f:
        f.seek(chunk.chunk_start_offset + chunk.chunk_length // 2)
        f.write(b"\xff" * 64)
    ref = load_log(path)
    assert [f.id for f in ref.findings] == ["ingest.damaged_chunk"]
    blocks = list(read_blocks(path, 0.5, 0.05))
    assert blocks[-1].log.findings == ref.findings
    assert all(not b.log.findings for b in blocks[:-1])
    _assert_same(_joined(blocks, ref), ref)


def test_vendor_estimates_are_cut_too(tmp_path: Path) -> None:
    """Franka state messages (joint stream and the robot's estimate) in a ROS 1 bag."""
    js, _, _ = _streams()
    n = 3000
    joints = JointStream("/joint_states", js.names[:7], js.log_ns[:n], js.header_ns[:n],
                         js.position[:n], js.velocity[:n], js.effort[:n])  # fmt: skip
    rng = np.random.default_rng(3)
    log = FrankaLog(joints, rng.normal(0, 1, (n, 7)), rng.normal(0, 1, (n, 6)))
    path = write_franka(tmp_path / "franka.bag", LogFormat.ROS1_BAG, log)
    ref = load_log(path)
    (topic,) = ref.estimates
    blocks = list(read_blocks(path, 0.3, 0.02))
    for b in blocks:
        want = between(ref, b.start_ns - b.margin_ns, b.end_ns + b.margin_ns).estimates[topic]
        got = b.log.estimates[topic]
        assert (got.vendor, got.names, got.names_from) == (want.vendor, want.names, want.names_from)
        for f in ("log_ns", "header_ns", "tau_ext", "wrench"):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f))
    _assert_same(_joined(blocks, ref), ref)


def test_a_lazy_bag_index_is_the_indexed_bags(logs: dict[str, tuple[Path, Log]]) -> None:
    """LazyBag keeps spans instead of entries, and reads a chunk's entries again: the same
    counts, spans, order test and entries as IndexedBag's."""
    path, _ = logs["ros1.bag"]
    with bag1.IndexedBag(path) as full, LazyBag(path) as lazy:
        ids = [c.id for c in full.connections]
        assert [c.msgcount for c in lazy.connections] == [c.msgcount for c in full.connections]
        assert [lazy.span(c) for c in ids] == [full.span(c) for c in ids]
        assert [lazy.in_time_order(c) for c in ids] == [full.in_time_order(c) for c in ids]
        assert lazy.time_span() == full.time_span()
        np.testing.assert_array_equal(np.sort(lazy.message_times()), np.sort(full.message_times()))
        chunks, parts = full.chunk_parts(ids)
        lazy_chunks, lazy_parts = lazy.chunk_parts(ids)
        assert lazy_chunks == chunks
        for pos in chunks:
            got = sorted(lazy_parts[pos], key=lambda p: p[0])
            want = sorted(parts[pos], key=lambda p: p[0])
            assert [p[0] for p in got] == [p[0] for p in want]
            for (_, t, o), (_, t2, o2) in zip(got, want, strict=True):
                np.testing.assert_array_equal(t, t2)
                np.testing.assert_array_equal(o, o2)


def _unordered_bag(path: Path) -> None:
    """A ROS 1 bag whose joint states are written out of log-time order (rosbags' Reader reads
    them, in time slices) beside an ordered wrench topic (read by chunk)."""
    js, base, _ = _streams()
    n = 4000
    order = np.arange(n)
    order[1000:1010] = order[1000:1010][::-1]  # ten messages written backwards
    store = get_typestore(Stores.ROS1_NOETIC)
    types = store.types
    header, stamp = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    vec, wrench = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Wrench"]
    with Writer1(path) as writer:
        jc = writer.add_connection(js.topic, JS, typestore=store)
        wc = writer.add_connection(base.topic, WS, typestore=store)
        for k, i in enumerate(order.tolist()):
            t = int(js.log_ns[i])
            h = header(i, stamp(t // 10**9, t % 10**9), "")
            msg = types[JS](h, list(NAMES), js.position[i], js.velocity[i], js.effort[i])
            writer.write(jc, t, store.serialize_ros1(msg, JS))
            if k % 2 == 0:  # in time order
                w, t = base.wrench[k // 2], int(js.log_ns[k]) + 1
                h = header(k, stamp(t // 10**9, t % 10**9), base.frame_id)
                msg = types[WS](h, wrench(vec(*w[:3]), vec(*w[3:])))
                writer.write(wc, t, store.serialize_ros1(msg, WS))


def test_a_topic_out_of_time_order_is_read_in_slices(tmp_path: Path) -> None:
    path = tmp_path / "unordered.bag"
    _unordered_bag(path)
    with bag1.IndexedBag(path) as bag:
        by_topic = {c.topic: bag.in_time_order(c.id) for c in bag.connections}
    assert by_topic == {"/joint_states": False, "/ft_base/wrench": True}
    ref = load_log(path)
    blocks = list(read_blocks(path, 0.3, 0.02))
    for b in blocks:
        _assert_same(b.log, between(ref, b.start_ns - b.margin_ns, b.end_ns + b.margin_ns))
    _assert_same(_joined(blocks, ref), ref)


def test_a_bag_chunk_damaged_while_reading_is_reported_once(
    logs: dict[str, tuple[Path, Log]], tmp_path: Path
) -> None:
    """A ROS 1 bag chunk whose message record headers disagree with the index: skipped, as
    load_log skips it; load_log's index reports it (it reads before it scans), the blocks' last
    block does (the index was read before)."""
    source, _ = logs["ros1.bag"]
    path = tmp_path / "damaged.bag"
    shutil.copy(source, path)
    with bag1.IndexedBag(path) as bag:
        pos = bag.chunk_infos[2].pos
        chunk = bag.chunks[pos]
        (conn,) = [c.id for c in bag.connections if c.topic == "/joint_states"]
        _, parts = bag.chunk_parts([conn])
        offset = int(parts[pos][0][2][5])
    with path.open("r+b") as f:  # the sixth joint state's header length
        f.seek(chunk.datapos + offset)
        f.write(b"\xff\xff\xff\x7f")
    ref = load_log(path)
    damaged = [f for f in ref.index.findings if f.id == "ingest.damaged_chunk"]
    assert len(damaged) == 1
    blocks = list(read_blocks(path, 0.5, 0.05))
    assert blocks[-1].log.findings == (*damaged, *ref.findings)
    assert all(not b.log.findings for b in blocks[:-1])
    _assert_same(_joined(blocks, ref), ref)
