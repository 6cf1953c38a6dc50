"""The fast read path (chunks read directly, JointState/Wrench in bulk) equals the reference.

``load_log(path)`` against ``load_log(path, fast=False)`` (the libraries' readers and one rosbags
decode per message), bit for bit: the same streams, names, frames, findings and index. Logs come
from the project's simulator and writers in every format, from rosbags and mcap writers with
messages that vary (names, array lengths, frame ids, endianness, log-time order, chunking and
compression), cut short, and from ../shared/fixtures.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import denormalize_msgtype

from ftaudit import simulate as sim
from ftaudit.errors import InputError
from ftaudit.ingest import bulk, load_log
from ftaudit.records import JointStream, Log, LogFormat, WrenchStream

FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures"
JS = "sensor_msgs/msg/JointState"
WS = "geometry_msgs/msg/WrenchStamped"
W = "geometry_msgs/msg/Wrench"
S = "std_msgs/msg/String"
T0 = 1_700_000_000_000_000_000

# (name, suffix): every container the readers know; the suffix picks a folder or a file
CONTAINERS = ["ros1.bag", "sqlite3", "mcap", "cdr.mcap", "ros1.mcap"]


def assert_same(fast: Log, ref: Log) -> None:
    """Bit-exact equality of two logs: arrays by bytes, dtypes, names, frames, findings, index."""
    assert fast.index == ref.index
    assert fast.robot_description == ref.robot_description
    assert fast.findings == ref.findings
    assert list(fast.joints) == list(ref.joints)
    assert list(fast.wrenches) == list(ref.wrenches)
    for topic, js in ref.joints.items():
        got: JointStream | WrenchStream = fast.joints[topic]
        assert isinstance(got, JointStream)
        assert got.names == js.names
        for name in ("log_ns", "header_ns", "position", "velocity", "effort"):
            _same_array(getattr(got, name), getattr(js, name))
    for topic, ws in ref.wrenches.items():
        got = fast.wrenches[topic]
        assert isinstance(got, WrenchStream)
        assert (got.frame_id, got.stamped) == (ws.frame_id, ws.stamped)
        for name in ("log_ns", "header_ns", "wrench"):
            _same_array(getattr(got, name), getattr(ws, name))


def _same_array(a: np.ndarray, b: np.ndarray) -> None:
    assert (a.dtype, a.shape) == (b.dtype, b.shape)
    assert a.tobytes() == b.tobytes()


@pytest.fixture
def bulk_count(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    """Counts of messages decoded in bulk and of batches left to the reference decoder."""
    counts = {"bulk": 0, "fallback": 0}
    decode = bulk.decode

    def counted(batch: bulk.Batch, *args: Any) -> bulk.Block | None:
        block = decode(batch, *args)
        if block is None:
            counts["fallback"] += 1
        else:
            counts["bulk"] += len(batch)
        return block

    monkeypatch.setattr(bulk, "decode", counted)
    return counts


def both(path: Path) -> tuple[Log, Log]:
    return load_log(path), load_log(path, fast=False)


# --- the simulator's logs, every format -------------------------------------------------------


@pytest.fixture(scope="module")
def short_sim() -> tuple[sim.SimConfig, sim.SimResult]:
    cfg = sim.SimConfig(
        duration_s=1.5,
        seed=11,
        joint_noise=sim.REALISTIC_JOINT_NOISE,
        base_force_noise=sim.REALISTIC_FORCE_NOISE,
        base_moment_noise=sim.REALISTIC_MOMENT_NOISE,
        clock_offset_s=0.002,
    )
    return cfg, sim.simulate(cfg)


_SIM_PATHS = {
    LogFormat.ROS1_BAG: ["log.bag"],
    LogFormat.ROS2_SQLITE3: ["bag_sqlite3"],
    LogFormat.ROS2_MCAP: ["bag_mcap", "log.mcap"],
    LogFormat.MCAP_ROS1: ["ros1.mcap"],
    LogFormat.CSV: ["log.csv"],
    LogFormat.PARQUET: ["log.parquet"],
}


@pytest.mark.parametrize(
    ("fmt", "name"), [(f, n) for f in LogFormat for n in _SIM_PATHS[f]], ids=lambda x: str(x)
)
def test_simulated_log(
    tmp_path: Path,
    short_sim: tuple[sim.SimConfig, sim.SimResult],
    bulk_count: dict[str, int],
    fmt: LogFormat,
    name: str,
) -> None:
    """write_simulation in every format: fast equals reference; bags decode wholly in bulk."""
    cfg, result = short_sim
    path = tmp_path / name
    sim.write_simulation(result, path, fmt, cfg)
    fast, ref = both(path)
    assert_same(fast, ref)
    assert len(fast.joints["/joint_states"]) == len(result.joints)
    if not fmt.is_table:
        messages = len(result.joints) + (len(result.base) if result.base is not None else 0)
        assert bulk_count == {"bulk": messages, "fallback": 0}


# --- logs written message by message ----------------------------------------------------------

Message = tuple[int, Any]  # (log_ns, message object)


def _stores(ros1: bool) -> Any:
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)


def write_messages(
    path: Path,
    topics: Sequence[tuple[str, str, Sequence[Message]]],
    *,
    big_endian: bool = False,
    chunk_size: int = 2048,
    compression: str = "",
    index: str = "all",
) -> None:
    """Write (topic, type, [(log_ns, msg)]) in the container ``path``'s name asks for, messages
    interleaved by list position, in small chunks so that a topic spans many of them."""
    name = path.name
    ros1 = name.startswith("ros1")
    store = _stores(ros1)
    order = sorted(
        ((i, k) for k, (_, _, msgs) in enumerate(topics) for i in range(len(msgs))),
    )

    def payload(msgtype: str, msg: Any) -> bytes:
        if isinstance(msg, bytes):  # bytes made by hand
            return msg
        if ros1:
            return bytes(store.serialize_ros1(msg, msgtype))
        return bytes(store.serialize_cdr(msg, msgtype, little_endian=not big_endian))

    if name.endswith(".bag"):
        writer1 = Writer1(path)
        writer1.chunk_threshold = chunk_size
        if compression:
            writer1.set_compression(getattr(Writer1.CompressionFormat, compression.upper()))
        with writer1:
            conns = [writer1.add_connection(t, m, typestore=store) for t, m, _ in topics]
            for i, k in order:
                t, msg = topics[k][2][i]
                writer1.write(conns[k], t, payload(topics[k][1], msg))
    elif name.endswith(".mcap"):
        with path.open("wb") as f:
            writer = McapWriter(
                f,
                chunk_size=chunk_size,
                compression=CompressionType[compression.upper() or "NONE"],
                index_types=IndexType.CHUNK if index == "chunk" else IndexType.ALL,
                use_chunking=index != "unchunked",
            )
            writer.start(profile="ros1" if ros1 else "ros2", library="test")
            ids = []
            for topic, msgtype, _ in topics:
                text, _ = store.generate_msgdef(msgtype, ros_version=1 if ros1 else 2)
                schema = writer.register_schema(
                    denormalize_msgtype(msgtype) if ros1 else msgtype,
                    "ros1msg" if ros1 else "ros2msg",
                    text.encode(),
                )
                ids.append(writer.register_channel(topic, "ros1" if ros1 else "cdr", schema))
            for i, k in order:
                t, msg = topics[k][2][i]
                writer.add_message(ids[k], t, payload(topics[k][1], msg), t)
            writer.finish()  # type: ignore[no-untyped-call]
    else:
        plugin = StoragePlugin.SQLITE3 if name.startswith("sqlite3") else StoragePlugin.MCAP
        writer2 = Writer2(path, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
        if compression:
            writer2.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
        with writer2:
            conns = [writer2.add_connection(t, m, typestore=store) for t, m, _ in topics]
            for i, k in order:
                t, msg = topics[k][2][i]
                writer2.write(conns[k], t, payload(topics[k][1], msg))


class Make:
    """Message objects of one typestore (ROS 1 headers carry ``seq``)."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = _stores(ros1)
        self.types = self.store.types

    def header(self, i: int, stamp_ns: int, frame: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9
        )
        header_t = self.types["std_msgs/msg/Header"]
        return header_t(seq=i, stamp=stamp, frame_id=frame) if self.ros1 else header_t(stamp, frame)

    def joint(self, i: int, names: Sequence[str], pos: Any, vel: Any, eff: Any) -> Any:
        def arr(x: Any) -> np.ndarray:
            return np.asarray(x, dtype=np.float64).reshape(-1)

        head = self.header(i, T0 + i * 10**6 - 333, "")
        return self.types[JS](head, list(names), arr(pos), arr(vel), arr(eff))

    def wrench(self, i: int, frame: str, values: Sequence[float], stamped: bool = True) -> Any:
        vec = self.types["geometry_msgs/msg/Vector3"]
        w = self.types[W](force=vec(*values[:3]), torque=vec(*values[3:]))
        if not stamped:
            return w
        return self.types[WS](self.header(i, T0 + i * 10**6 - 777, frame), w)


def uniform_topics(make: Make, n: int, seed: int = 0) -> list[tuple[str, str, list[Message]]]:
    rng = np.random.default_rng(seed)
    names = [f"arm_{k}_joint" for k in range(7)]
    joints = [(T0 + i * 10**6, make.joint(i, names, *rng.normal(size=(3, 7)))) for i in range(n)]
    wrenches = [
        (T0 + i * 10**6 + 5, make.wrench(i, "ft_sensor_link", rng.normal(size=6).tolist()))
        for i in range(n)
    ]
    bare = [(T0 + i * 10**6 + 7, make.wrench(i, "", [i, 0, 0, 0, 0, -i], False)) for i in range(n)]
    return [("/joint_states", JS, joints), ("/ft", WS, wrenches), ("/ft_bare", W, bare)]


COMPRESSIONS = {
    "ros1.bag": ["", "lz4", "bz2"],
    "sqlite3": ["", "zstd"],
    "mcap": ["", "zstd"],
    "cdr.mcap": ["", "lz4", "zstd"],
    "ros1.mcap": ["", "lz4", "zstd"],
}


@pytest.mark.parametrize(
    ("name", "compression"), [(n, c) for n in CONTAINERS for c in COMPRESSIONS[n]]
)
def test_uniform_topics_in_bulk(
    tmp_path: Path, bulk_count: dict[str, int], name: str, compression: str
) -> None:
    """Constant names and frames: every message in bulk, across many small chunks (rosbag2
    compresses message by message; the others chunk by chunk)."""
    path = tmp_path / name
    make = Make(name.startswith("ros1"))
    write_messages(path, uniform_topics(make, 300), compression=compression)
    fast, ref = both(path)
    assert_same(fast, ref)
    assert len(fast.joints["/joint_states"]) == 300
    if name == "mcap" and compression:
        assert bulk_count["bulk"] == 0  # per-message zstd in an MCAP storage: rosbags reads it
    else:
        assert bulk_count == {"bulk": 900, "fallback": 0}


def varying_topics(make: Make) -> list[tuple[str, str, list[Message]]]:
    """Names that change (order, count, spelling of equal length), fields that are empty or of
    the wrong length, repeated names, frames that change with and without changing length."""
    a, b, c = "joint_a", "joint_b", "joint_c"
    joint_cases = [
        ([a, b], [1, 2], [3, 4], [5, 6]),
        ([a, b], [1, 2], [], [5, 6]),
        ([b, a], [7, 8], [9, 10], [11, 12]),  # same bytes length, other order
        ([a, b, c], [1, 2, 3], [4, 5, 6], [7, 8, 9]),
        ([a, b], [1], [2, 3, 4], [5, 6]),  # mismatched lengths
        ([a, a], [1, 2], [3, 4], [5, 6]),  # repeated name
        ([c], [np.nan], [np.inf], [-0.0]),
        ([], [], [], []),
        ([], [1.0], [], []),
    ]
    joints = []
    for i in range(60):
        names, pos, vel, eff = joint_cases[(i // 3) % len(joint_cases)]
        joints.append((T0 + i * 10**6, make.joint(i, names, pos, vel, eff)))
    frames = ["ft_a", "ft_a", "ft_b", "ft_long_frame", ""]
    wrenches = [
        (T0 + i * 10**6 + 3, make.wrench(i, frames[(i // 4) % len(frames)], [i, 1, 2, 3, 4, -i]))
        for i in range(60)
    ]
    return [("/joint_states", JS, joints), ("/ft", WS, wrenches)]


@pytest.mark.parametrize("name", CONTAINERS)
def test_varying_messages_fall_back(tmp_path: Path, bulk_count: dict[str, int], name: str) -> None:
    """Varying names, lengths and frames: the batches that mix them take the reference decoder,
    and the result (union of names, NaN fill, findings, first frame) is the reference's."""
    path = tmp_path / name
    write_messages(path, varying_topics(Make(name.startswith("ros1"))), chunk_size=700)
    fast, ref = both(path)
    assert_same(fast, ref)
    assert {f.id for f in ref.findings} >= {"ingest.length_mismatch", "ingest.frame_change"}
    assert bulk_count["fallback"] > 0


@pytest.mark.parametrize("name", CONTAINERS)
def test_undecodable_message_is_skipped(tmp_path: Path, name: str) -> None:
    """A JointState whose name array claims 2^31 elements is skipped and counted
    (ingest.undecodable_message); the topic's other messages are read, fast as the reference."""
    import struct

    make = Make(name.startswith("ros1"))
    topics = uniform_topics(make, 40)
    t, msg = topics[0][2][17]
    ser = make.store.serialize_ros1 if make.ros1 else make.store.serialize_cdr
    raw = bytearray(ser(msg, JS))
    at = 4 + 8 + 4 if make.ros1 else 4 + 8 + 4 + 4  # seq or CDR header, stamp, frame_id ""
    assert struct.unpack_from("<I", raw, at)[0] == 7  # the name array's length
    raw[at : at + 4] = struct.pack("<I", 1 << 31)
    topics[0][2][17] = (t, bytes(raw))
    path = tmp_path / name
    write_messages(path, topics, chunk_size=900)
    fast, ref = both(path)
    assert_same(fast, ref)
    assert len(fast.joints["/joint_states"]) == 39 and len(fast.wrenches["/ft"]) == 40
    found = [f for f in fast.findings if f.id == "ingest.undecodable_message"]
    assert len(found) == 1 and "'/joint_states': 1 message(s)" in found[0].message
    assert f"log time {t} ns" in found[0].message


@pytest.mark.parametrize("name", ["cdr.mcap", "sqlite3", "mcap"])
def test_big_endian_cdr(tmp_path: Path, bulk_count: dict[str, int], name: str) -> None:
    """Big-endian CDR is left to rosbags, which reads it."""
    path = tmp_path / name
    write_messages(path, uniform_topics(Make(False), 50), big_endian=True)
    fast, ref = both(path)
    assert_same(fast, ref)
    assert bulk_count["bulk"] == 0 and len(fast.wrenches["/ft"]) == 50


@pytest.mark.parametrize("name", CONTAINERS)
def test_log_times_out_of_order(tmp_path: Path, name: str) -> None:
    """Log times that go back: the readers' own orders (file order for MCAP, time order for
    bags) are kept, so first-seen names and tie order are the reference's."""
    make = Make(name.startswith("ros1"))
    topics = varying_topics(make)
    rng = np.random.default_rng(5)
    shuffled = []
    for topic, msgtype, msgs in topics:
        times = T0 + rng.integers(0, 20, len(msgs)) * 10**6  # many equal log times
        shuffled.append(
            (topic, msgtype, [(int(t), m) for t, (_, m) in zip(times, msgs, strict=True)])
        )
    path = tmp_path / name
    write_messages(path, shuffled, chunk_size=500)
    assert_same(*both(path))


@pytest.mark.parametrize("name", ["cdr.mcap", "ros1.mcap"])
@pytest.mark.parametrize("index", ["chunk", "unchunked"])
def test_mcap_without_message_index(
    tmp_path: Path, bulk_count: dict[str, int], name: str, index: str
) -> None:
    """Chunks without message indexes are walked record by record, still decoded in bulk; a file
    without chunks is read by the mcap library, message by message."""
    path = tmp_path / name
    write_messages(path, uniform_topics(Make(name.startswith("ros1")), 200), index=index)
    fast, ref = both(path)
    assert_same(fast, ref)
    assert bulk_count == {"bulk": 600 if index == "chunk" else 0, "fallback": 0}


@pytest.mark.parametrize("name", CONTAINERS)
def test_truncated_logs(tmp_path: Path, name: str) -> None:
    """A storage file cut short: both paths raise InputError, or both read the same."""
    path = tmp_path / name
    write_messages(path, uniform_topics(Make(name.startswith("ros1")), 200))
    target = path if path.is_file() else next(p for p in path.iterdir() if p.suffix != ".yaml")
    data = target.read_bytes()
    target.write_bytes(data[: len(data) * 2 // 3])
    outcomes = []
    for fast in (True, False):
        try:
            outcomes.append(load_log(path, fast=fast))
        except InputError as err:
            outcomes.append(err)
    got, want = outcomes
    if isinstance(want, InputError):
        assert isinstance(got, InputError)
    else:
        assert isinstance(got, Log)
        assert_same(got, want)


def test_split_rosbag2_folder_without_metadata(tmp_path: Path) -> None:
    """A folder of bare storage files: both parts feed the same collectors, in order."""
    make = Make(False)
    topics = uniform_topics(make, 100)
    folder = tmp_path / "split"
    folder.mkdir()
    for k, part in enumerate((slice(0, 50), slice(50, 100))):
        piece = [(t, m, msgs[part]) for t, m, msgs in topics]
        write_messages(folder / f"cdr_part{k}.mcap", piece)
    assert_same(*both(folder))


def test_custom_definition_not_in_bulk(tmp_path: Path, bulk_count: dict[str, int]) -> None:
    """A log whose JointState definition differs from the standard one is never bulk-decoded."""
    from rosbags.typesys import get_types_from_msg

    text = "std_msgs/Header header\nstring[] name\nfloat64[] velocity\nfloat64[] position\n"
    text += "float64[] effort\nfloat64 extra\n"
    base = get_typestore(Stores.LATEST)
    store = get_typestore(Stores.EMPTY)
    deps = {k: base.fielddefs[k] for k in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")}
    store.register({**deps, **get_types_from_msg(text, JS)})
    schema_text, _ = store.generate_msgdef(JS, ros_version=2)
    js_t, head, stamp = (store.types[k] for k in (JS, *deps))
    path = tmp_path / "custom.mcap"
    with path.open("wb") as f:
        writer = McapWriter(f, chunk_size=1024)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(JS, "ros2msg", schema_text.encode())
        channel = writer.register_channel("/joint_states", "cdr", schema)
        for i in range(40):
            one = np.array([1.0]), np.array([2.0]), np.array([3.0])
            msg = js_t(head(stamp(i, 0), ""), ["a"], *one, float(i))
            writer.add_message(channel, T0 + i, bytes(store.serialize_cdr(msg, JS)), T0 + i)
        writer.finish()  # type: ignore[no-untyped-call]
    fast, ref = both(path)
    assert_same(fast, ref)
    assert bulk_count["bulk"] == 0
    np.testing.assert_array_equal(fast.joints["/joint_states"].position, 2.0)


# --- logs from other projects -----------------------------------------------------------------


def _fixture_logs() -> Iterator[Path]:
    if not FIXTURES.is_dir():
        return
    yield from sorted(FIXTURES.glob("mcap_conformance/*/*.mcap"))
    rb = FIXTURES / "rosbags_fixtures"
    yield from sorted(rb.glob("ros1/*.bag"))
    yield from sorted(rb.glob("ros2_sqlite3/*"))
    yield from sorted(rb.glob("ros2_mcap/*"))
    yield from sorted(p.parent for p in FIXTURES.glob("rosbag2_resources/**/metadata.yaml"))
    yield from sorted(FIXTURES.glob("rosbag2_resources/**/bags/*.mcap"))


def _outcome(call: Callable[[], Log]) -> Log | str:
    try:
        return call()
    except InputError as err:
        return f"InputError: {err}"


@pytest.mark.fixtures
@pytest.mark.parametrize("path", list(_fixture_logs()), ids=lambda p: str(p.relative_to(FIXTURES)))
def test_fixture_logs(path: Path) -> None:
    """Every fixture: the same log, or an InputError on both paths."""
    got = _outcome(lambda: load_log(path))
    want = _outcome(lambda: load_log(path, fast=False))
    if isinstance(want, str) or isinstance(got, str):
        assert isinstance(got, str) and isinstance(want, str), (got, want)
    else:
        assert_same(got, want)


def test_fixtures_present_or_skipped() -> None:
    if not FIXTURES.is_dir():
        pytest.skip(f"fixtures not found at {FIXTURES}")
    assert any(_fixture_logs())


def test_bag_topic_on_two_connections(tmp_path: Path, bulk_count: dict[str, int]) -> None:
    """Two publishers of one topic in a ROS 1 bag: rosbags merges them by time; that topic is
    read by rosbags, the others in bulk."""
    make = Make(True)
    topics = uniform_topics(make, 120)
    path = tmp_path / "two.bag"
    store = make.store
    with Writer1(path) as writer:
        writer.chunk_threshold = 1024
        first = writer.add_connection("/joint_states", JS, typestore=store, callerid="/a")
        second = writer.add_connection("/joint_states", JS, typestore=store, callerid="/b")
        ft = writer.add_connection("/ft", WS, typestore=store)
        for i, ((t, js), (tw, ws)) in enumerate(zip(topics[0][2], topics[1][2], strict=True)):
            conn = first if i % 3 else second
            writer.write(conn, t, bytes(store.serialize_ros1(js, JS)))
            writer.write(ft, tw, bytes(store.serialize_ros1(ws, WS)))
    fast, ref = both(path)
    assert_same(fast, ref)
    assert bulk_count == {"bulk": 120, "fallback": 0}
    assert len(fast.joints["/joint_states"]) == 120


@pytest.mark.parametrize("name", CONTAINERS)
def test_topics_not_read(tmp_path: Path, name: str) -> None:
    """Topics that are not decoded (another type, filtered out by ``topics``, or without any
    message) are still counted in the index exactly as on the reference path."""
    make = Make(name.startswith("ros1"))
    topics = uniform_topics(make, 80)
    count_t = make.types["std_msgs/msg/UInt32"]
    other = [(T0 + i * 3_000_000 + 1, count_t(data=i)) for i in range(30)]
    extra: list[tuple[str, str, list[Message]]] = [
        ("/count", "std_msgs/msg/UInt32", other),
        ("/idle_joints", JS, []),
    ]
    path = tmp_path / name
    write_messages(path, [*topics, *extra])
    assert_same(*both(path))
    picked = ["/ft", "/count"]
    assert_same(load_log(path, topics=picked), load_log(path, topics=picked, fast=False))
    with pytest.raises(InputError, match="not in"):
        load_log(path, topics=["/nowhere"])


@pytest.mark.parametrize("name", ["cdr.mcap", "ros1.mcap", "mcap", "sqlite3"])
def test_log_times_out_of_range(tmp_path: Path, name: str) -> None:
    """Log times past 2^63 ns (MCAP's are uint64) or negative (sqlite3's are int64) are dropped
    and counted per topic (ingest.time_out_of_range), the same in the fast and the reference
    reader; the rest of the topic is read, and chunks holding them are not called damaged."""
    make = Make(name.startswith("ros1"))
    topics = uniform_topics(make, 60)
    joints = topics[0][2]
    wrenches = topics[1][2]
    for msgs, i in [(joints, 5), (joints, 6), (joints, 30), (joints, 59), (wrenches, 10)]:
        t, msg = msgs[i]
        msgs[i] = (t + 2**63 if "mcap" in name else -t, msg)
    path = tmp_path / name
    write_messages(path, topics, chunk_size=900)
    fast, ref = both(path)
    assert_same(fast, ref)
    assert len(fast.joints["/joint_states"]) == 56 and len(fast.wrenches["/ft"]) == 59
    assert int(fast.joints["/joint_states"].log_ns.min()) == T0
    found = [f for f in fast.findings if f.id == "ingest.time_out_of_range"]
    assert len(found) == 2 and "'/ft': 1 message(s)" in found[0].message
    found = found[1:]
    assert "'/joint_states': 4 message(s)" in found[0].message
    low = T0 + 5 * 10**6 + 2**63 if "mcap" in name else -(T0 + 59 * 10**6)
    assert f"the lowest {low} ns" in found[0].message
    assert not [f for f in fast.findings + fast.index.findings if "damaged" in f.id]
