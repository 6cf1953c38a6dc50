"""ftaudit.ingest: round trips through every format with real writers, odd messages, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_typestore

from ftaudit.errors import InputError
from ftaudit.ingest import detect_format, inspect_log, load_log, write_log
from ftaudit.records import JointStream, LogFormat, Severity, WrenchStream

N = 2000
T0 = 1_700_000_000_123_456_789
NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
URDF = '<robot name="panda"><link name="base"/></robot>'

BAG_FORMATS = [
    (LogFormat.ROS1_BAG, "log.bag"),
    (LogFormat.ROS2_SQLITE3, "bag_sqlite3"),
    (LogFormat.ROS2_MCAP, "bag_mcap"),
    (LogFormat.ROS2_MCAP, "log.mcap"),
    (LogFormat.MCAP_ROS1, "ros1.mcap"),
]


def make_streams(seed: int = 0, *, one_clock: bool = False) -> tuple[JointStream, WrenchStream]:
    """7-joint JointStream at 1 kHz and a WrenchStamped stream at 500 Hz, seeded."""
    rng = np.random.default_rng(seed)
    log_ns = T0 + np.arange(N, dtype=np.int64) * 1_000_000 + rng.integers(0, 50_000, N)
    header_ns = log_ns if one_clock else log_ns - 300_000 - rng.integers(0, 100_000, N)
    js = JointStream(
        topic="/joint_states",
        names=NAMES,
        log_ns=log_ns,
        header_ns=header_ns.copy(),
        position=rng.uniform(-np.pi, np.pi, (N, 7)),
        velocity=rng.normal(0.0, 1.0, (N, 7)),
        effort=rng.normal(0.0, 20.0, (N, 7)),
    )
    if one_clock:
        w_log = log_ns.copy()
        w_header = w_log
        topic = "/base_wrench"
        frame = ""
    else:
        w_log = T0 + 123_000 + np.arange(N // 2, dtype=np.int64) * 2_000_000
        w_header = w_log - 1_500_000
        topic = "/ft_sensor/wrench"
        frame = "ft_link"
    ws = WrenchStream(
        topic=topic,
        frame_id=frame,
        log_ns=w_log,
        header_ns=w_header.copy(),
        wrench=rng.normal(0.0, 5.0, (w_log.size, 6)),
    )
    return js, ws


def assert_joint_equal(got: JointStream, want: JointStream) -> None:
    assert got.topic == want.topic
    assert got.names == want.names
    for name in ("log_ns", "header_ns"):
        assert getattr(got, name).dtype == np.int64
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    for name in ("position", "velocity", "effort"):
        assert getattr(got, name).dtype == np.float64
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))


def assert_wrench_equal(got: WrenchStream, want: WrenchStream) -> None:
    assert (got.topic, got.frame_id, got.stamped) == (want.topic, want.frame_id, want.stamped)
    np.testing.assert_array_equal(got.log_ns, want.log_ns)
    np.testing.assert_array_equal(got.header_ns, want.header_ns)
    np.testing.assert_array_equal(got.wrench, want.wrench)


@pytest.mark.parametrize(("fmt", "name"), BAG_FORMATS, ids=[n for _, n in BAG_FORMATS])
def test_round_trip(tmp_path: Path, fmt: LogFormat, name: str) -> None:
    """write_log -> load_log is exact: floats, both clocks, names, frame, URDF; index correct."""
    js, ws = make_streams()
    path = tmp_path / name
    write_log(path, fmt, joints=[js], wrenches=[ws], robot_description=URDF)

    assert detect_format(path) is fmt
    index = inspect_log(path)
    assert index.format is fmt
    assert set(index.topics) == {"/joint_states", "/ft_sensor/wrench", "/robot_description"}
    joints = index.topics["/joint_states"]
    assert (joints.type, joints.count, joints.decodable) == ("sensor_msgs/msg/JointState", N, True)
    span_s = (js.log_ns[-1] - js.log_ns[0]) * 1e-9
    assert joints.rate_hz == pytest.approx((N - 1) / span_s, rel=1e-12)
    wrench = index.topics["/ft_sensor/wrench"]
    assert (wrench.type, wrench.count) == ("geometry_msgs/msg/WrenchStamped", N // 2)
    assert wrench.rate_hz == pytest.approx(500.0, rel=1e-12)
    description = index.topics["/robot_description"]
    assert (description.type, description.count, description.rate_hz) == (
        "std_msgs/msg/String",
        1,
        None,
    )
    assert index.t0_ns == min(js.log_ns[0], ws.log_ns[0])
    assert index.t1_ns == max(js.log_ns[-1], ws.log_ns[-1])
    assert index.message_count == N + N // 2 + 1

    log = load_log(path)
    assert log.index == index
    assert log.findings == ()
    assert set(log.joints) == {"/joint_states"}
    assert set(log.wrenches) == {"/ft_sensor/wrench"}
    assert_joint_equal(log.joints["/joint_states"], js)
    assert_wrench_equal(log.wrenches["/ft_sensor/wrench"], ws)
    assert log.robot_description == URDF


@pytest.mark.parametrize("fmt", [LogFormat.CSV, LogFormat.PARQUET], ids=["csv", "parquet"])
def test_table_round_trip(tmp_path: Path, fmt: LogFormat) -> None:
    """Tables keep one clock per row; values round-trip exactly (CSV with 17 digits)."""
    js, ws = make_streams(one_clock=True)
    js = JointStream(
        js.topic, js.names, js.log_ns, js.header_ns, js.position, js.velocity, js.effort
    )
    path = tmp_path / f"log.{fmt.value}"
    write_log(path, fmt, joints=[js], wrenches=[ws])
    assert detect_format(path) is fmt
    index = inspect_log(path)
    assert {k: v.count for k, v in index.topics.items()} == {"/joint_states": N, "/base_wrench": N}
    log = load_log(path)
    assert_joint_equal(log.joints["/joint_states"], js)
    assert_wrench_equal(log.wrenches["/base_wrench"], ws)
    assert log.robot_description is None


def test_table_float_seconds_and_subsets(tmp_path: Path) -> None:
    """``time`` in seconds, joints with only some of pos/vel/eff, no wrench columns."""
    path = tmp_path / "export.csv"
    path.write_text("time,a_pos,b_pos,a_vel,note\n0.5,1.0,2.0,3.0,x\n0.501,1.5,2.5,,y\n")
    log = load_log(path)
    js = log.joints["/joint_states"]
    assert js.names == ("a", "b")
    np.testing.assert_array_equal(js.log_ns, [500_000_000, 501_000_000])
    np.testing.assert_array_equal(js.position, [[1.0, 2.0], [1.5, 2.5]])
    np.testing.assert_array_equal(js.velocity, [[3.0, np.nan], [np.nan, np.nan]])
    assert np.isnan(js.effort).all()
    assert log.wrenches == {}


def test_table_errors(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("stamp,a_pos\n1,2\n")
    with pytest.raises(InputError, match=r"no time column.*\['stamp', 'a_pos'\]"):
        inspect_log(path)
    path.write_text("t_ns,base_fx,base_fy\n1,2,3\n")
    with pytest.raises(InputError, match="all six or none"):
        load_log(path)
    js, ws = make_streams()
    js2 = JointStream("/other", *[getattr(js, f) for f in ("names", "log_ns", "header_ns",
                      "position", "velocity", "effort")])  # fmt: skip
    with pytest.raises(InputError, match="one joint stream"):
        write_log(tmp_path / "two.csv", LogFormat.CSV, joints=[js, js2])
    with pytest.raises(InputError, match=r"one clock|one time column"):
        write_log(tmp_path / "clocks.csv", LogFormat.CSV, joints=[js], wrenches=[ws])


def test_bare_wrench_and_topic_filter(tmp_path: Path) -> None:
    """Bare ``geometry_msgs/Wrench``: stamped False, header == log time; ``topics`` filters."""
    js, ws = make_streams(1)
    bare = WrenchStream("/wrench_raw", "", ws.log_ns, ws.log_ns, ws.wrench, stamped=False)
    path = tmp_path / "bare"
    write_log(path, LogFormat.ROS2_MCAP, joints=[js], wrenches=[bare])
    assert inspect_log(path).topics["/wrench_raw"].type == "geometry_msgs/msg/Wrench"
    log = load_log(path, topics=["/wrench_raw"])
    assert log.joints == {}
    assert_wrench_equal(log.wrenches["/wrench_raw"], bare)
    with pytest.raises(InputError, match=r"\['/nope'\] not in 'bare'.*'/joint_states'"):
        load_log(path, topics=["/nope"])


def _write_odd_bag(path: Path) -> None:
    """JointStates with empty velocity, a changing name order, a new joint and bad lengths."""
    store = get_typestore(Stores.ROS1_NOETIC)
    joint_state = store.types["sensor_msgs/msg/JointState"]
    header = store.types["std_msgs/msg/Header"]
    time = store.types["builtin_interfaces/msg/Time"]
    wrench_stamped = store.types["geometry_msgs/msg/WrenchStamped"]
    wrench = store.types["geometry_msgs/msg/Wrench"]
    vector = store.types["geometry_msgs/msg/Vector3"]

    def arr(*values: float) -> np.ndarray:
        return np.array(values, dtype=np.float64)

    messages = [
        (["a", "b"], arr(1, 2), arr(), arr(10, 20)),
        (["b", "a"], arr(4, 3), arr(), arr(40, 30)),
        (["a", "b", "c"], arr(5, 6, 7), arr(0.5, 0.6, 0.7), arr(50, 60, 70)),
        (["a", "b"], arr(8), arr(), arr(80, 90)),  # position too short
        (["c", "a"], arr(9, 8), arr(1, 2, 3), arr()),  # velocity too long
    ]
    with Writer1(path) as writer:
        conn = writer.add_connection("/joint_states", joint_state.__msgtype__, typestore=store)
        ft = writer.add_connection("/ft", wrench_stamped.__msgtype__, typestore=store)
        for i, (names, pos, vel, eff) in enumerate(messages):
            stamp = time(sec=100 + i, nanosec=999_999_999)
            msg = joint_state(header(i, stamp, ""), names, pos, vel, eff)
            t = 200 * 10**9 + i * 10**6
            writer.write(conn, t, store.serialize_ros1(msg, joint_state.__msgtype__))
            frame = "ft_a" if i < 3 else "ft_b"
            msg = wrench_stamped(header(i, stamp, frame), wrench(vector(i, 0, 0), vector(0, 0, -i)))
            writer.write(ft, t + 1, store.serialize_ros1(msg, wrench_stamped.__msgtype__))


def test_odd_joint_states(tmp_path: Path) -> None:
    """Map by name (union, first-seen order), NaN for empty/mismatched fields, findings."""
    path = tmp_path / "odd.bag"
    _write_odd_bag(path)
    log = load_log(path)
    js = log.joints["/joint_states"]
    nan = np.nan
    assert js.names == ("a", "b", "c")
    np.testing.assert_array_equal(js.log_ns, 200 * 10**9 + np.arange(5) * 10**6)
    np.testing.assert_array_equal(js.header_ns, (100 + np.arange(5)) * 10**9 + 999_999_999)
    np.testing.assert_array_equal(
        js.position, [[1, 2, nan], [3, 4, nan], [5, 6, 7], [nan, nan, nan], [8, nan, 9]]
    )
    np.testing.assert_array_equal(
        js.velocity, [[nan] * 3, [nan] * 3, [0.5, 0.6, 0.7], [nan] * 3, [nan] * 3]
    )
    np.testing.assert_array_equal(
        js.effort, [[10, 20, nan], [30, 40, nan], [50, 60, 70], [80, 90, nan], [nan] * 3]
    )
    ws = log.wrenches["/ft"]
    assert ws.frame_id == "ft_a"
    np.testing.assert_array_equal(ws.wrench[:, 0], np.arange(5))
    np.testing.assert_array_equal(ws.wrench[:, 5], -np.arange(5))
    by_id = {f.id: f for f in log.findings}
    assert set(by_id) == {"ingest.length_mismatch", "ingest.frame_change"}
    mismatch = by_id["ingest.length_mismatch"]
    assert mismatch.severity is Severity.WARNING
    assert "2 message field(s)" in mismatch.message
    assert "position 1" in mismatch.message and "velocity 1" in mismatch.message
    assert "'ft_b'" in by_id["ingest.frame_change"].message


def test_mcap_mixed_encodings(tmp_path: Path) -> None:
    """A plain MCAP with one ros1 and two cdr channels: format by majority of messages (2000
    ros1 vs 1001 cdr), yet every channel decoded by its own encoding."""
    from mcap.writer import Writer

    js, ws = make_streams(2)
    ros1_path, cdr_path = tmp_path / "r1.mcap", tmp_path / "r2.mcap"
    write_log(ros1_path, LogFormat.MCAP_ROS1, joints=[js])
    write_log(cdr_path, LogFormat.ROS2_MCAP, wrenches=[ws], robot_description=URDF)
    from mcap.reader import make_reader

    mixed = tmp_path / "mixed.mcap"
    with mixed.open("wb") as out:
        writer = Writer(out)
        writer.start(profile="", library="test")
        for src in (ros1_path, cdr_path):
            with src.open("rb") as f:
                reader = make_reader(f)
                ids: dict[int, int] = {}
                for schema, channel, message in reader.iter_messages():
                    if channel.id not in ids:
                        assert schema is not None
                        sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                        ids[channel.id] = writer.register_channel(
                            channel.topic, channel.message_encoding, sid
                        )
                    writer.add_message(
                        ids[channel.id], message.log_time, message.data, message.publish_time
                    )
        writer.finish()
    assert detect_format(mixed) is LogFormat.MCAP_ROS1
    log = load_log(mixed)
    assert_joint_equal(log.joints["/joint_states"], js)
    assert_wrench_equal(log.wrenches["/ft_sensor/wrench"], ws)
    assert log.robot_description == URDF


def test_empty_logs(tmp_path: Path) -> None:
    """A log without messages gives an index with zero counts (the CLI decides it is an error)."""
    for fmt, name in BAG_FORMATS:
        path = tmp_path / name
        write_log(path, fmt)
        index = inspect_log(path)
        assert (index.message_count, index.t0_ns, index.t1_ns) == (0, None, None), name
        log = load_log(path)
        assert (log.joints, log.wrenches, log.robot_description) == ({}, {}, None)


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("missing.bag", None, "no such file or folder"),
        ("empty.bag", b"", "the file is empty"),
        ("empty.mcap", b"", "the file is empty"),
        ("notes.bag", b"hello, this is text\n", "not a ROS 1 bag"),
        ("old.mcap", b"#ROSBAG V1.2\n" + bytes(64), "format version '1.2'; only version 2.0"),
        ("notes.mcap", b"hello, this is text\n", "not an MCAP file"),
        ("notes.txt", b"hello, this is text\n", "not a ROS 1 bag, rosbag2 folder, MCAP or table"),
        ("garbage.parquet", b"not parquet at all", "not a Parquet file"),
        ("empty.csv", b"", "the file is empty"),
    ],
)
def test_unreadable_files(tmp_path: Path, name: str, content: bytes | None, match: str) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    for call in (detect_format, inspect_log, load_log):
        with pytest.raises(InputError, match=match) as info:
            call(path)  # type: ignore[operator]
        message = str(info.value)
        assert message.startswith(f"cannot read {str(path)!r}: ")
        assert "\n" not in message


def test_folder_without_bag(tmp_path: Path) -> None:
    (tmp_path / "readme.txt").write_text("nothing here")
    with pytest.raises(InputError, match=r"neither a metadata\.yaml nor \.db3/\.mcap"):
        inspect_log(tmp_path)


@pytest.mark.parametrize(("fmt", "name"), [BAG_FORMATS[0], BAG_FORMATS[3], BAG_FORMATS[4]])
def test_truncated(tmp_path: Path, fmt: LogFormat, name: str) -> None:
    """A file cut in half is read up to the cut, with one finding that says so (what was read,
    that the rest is lost); the messages read are the first ones of the intact file."""
    js, ws = make_streams(3)
    path = tmp_path / name
    write_log(path, fmt, joints=[js], wrenches=[ws])
    full = load_log(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    log = load_log(path)
    cut = [f for f in log.index.findings if f.id == "ingest.truncated"]
    assert len(cut) == 1 and "cut short" in cut[0].message and "\n" not in cut[0].message
    read = log.joints.get(js.topic)
    n = len(read) if read is not None else 0
    assert n < len(full.joints[js.topic])
    if read is not None:
        np.testing.assert_array_equal(read.log_ns, full.joints[js.topic].log_ns[:n])


def test_unreadable_permissions(tmp_path: Path) -> None:
    import os

    js, _ = make_streams(4)
    path = tmp_path / "locked.mcap"
    write_log(path, LogFormat.ROS2_MCAP, joints=[js])
    path.chmod(0)
    try:
        if os.access(path, os.R_OK):
            pytest.skip("running as a user that ignores file permissions")
        with pytest.raises(InputError, match="permission denied"):
            inspect_log(path)
    finally:
        path.chmod(0o644)


def test_write_refuses_existing(tmp_path: Path) -> None:
    from ftaudit.errors import ReportError

    path = tmp_path / "log.bag"
    path.write_bytes(b"")
    with pytest.raises(ReportError, match="exists already"):
        write_log(path, LogFormat.ROS1_BAG, joints=[make_streams()[0]])


def test_a_definition_that_lacks_a_read_field_is_not_decoded():
    """A log's own JointState definition without ``velocity`` (a damaged or foreign definition)
    gives a Decoder that says which field is missing, not a message the collectors cannot read."""
    from ftaudit.ingest.typestores import TypeResolver

    text = (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocitx\n"
        "float64[] effort\n" + "=" * 80 + "\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\n"
        "string frame_id\n"
    )
    dec = TypeResolver().decoder("sensor_msgs/msg/JointState", "ros1", "msg", text)
    assert not dec.decodable
    assert "lacks velocity" in dec.reason
    ok = TypeResolver().decoder(
        "sensor_msgs/msg/JointState", "ros1", "msg", text.replace("velocitx", "velocity")
    )
    assert ok.decodable


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
def test_the_bulk_types_standard_definitions_are_rosbags_defaults(encoding: str) -> None:
    """The definitions a log's own are compared with, to decode in bulk, are those of rosbags'
    default store of the encoding, for every type decoded in bulk and every type inside them;
    a log's JointState with the ROS 1 Header is standard in a ROS 1 log only."""
    from rosbags.typesys import Stores, get_typestore

    from ftaudit.ingest.bulk import BULK_TYPES, standard_definition
    from ftaudit.ingest.typestores import TypeResolver, standard_types

    full = get_typestore(Stores.ROS1_NOETIC if encoding == "ros1" else Stores.LATEST)
    mine = standard_types(encoding)
    reached, todo = set(), list(BULK_TYPES)
    while todo:
        name = todo.pop()
        reached.add(name)
        assert mine.fielddefs[name] == full.fielddefs[name], name
        todo += [d[1] for _, d in full.fielddefs[name][1] if d[0].name == "NAME"]
    assert reached >= {"std_msgs/msg/Header", "builtin_interfaces/msg/Time"}
    for t in BULK_TYPES:
        assert standard_definition(full, mine, t) and standard_definition(mine, full, t)
    text = (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n" + "=" * 80 + "\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\n"
        "string frame_id\n"
    )
    dec = TypeResolver().decoder("sensor_msgs/msg/JointState", encoding, "msg", text)
    assert dec.decodable and dec.bulk == (encoding == "ros1")


# --- inputs that are not regular files, formats by content, YAML and time limits ----------


def test_not_regular_files_are_refused_unopened(tmp_path: Path) -> None:
    """A FIFO, a symlink to a character device and a socket are refused with one line naming
    what they are, before anything opens them (the FIFO's guard would see a reader)."""
    from tests.corpus_reads import guarded_fifo, socket_file

    fifo = tmp_path / "log.mcap"
    opened = guarded_fifo(fifo, seconds=30.0)
    zero = tmp_path / "log.csv"
    zero.symlink_to("/dev/zero")
    cases = [
        (fifo, r"a FIFO \(named pipe\)"),
        (zero, "a character device"),
        (socket_file(tmp_path), "a socket"),
    ]
    for path, kind in cases:
        for call in (detect_format, inspect_log, load_log):
            with pytest.raises(InputError, match=f"it is {kind}, not a regular file") as info:
                call(path)  # type: ignore[operator]
            assert str(info.value).startswith(f"cannot read {str(path)!r}: ")
    assert not opened.is_set()


def test_safe_read_helpers(tmp_path: Path) -> None:
    """safe_read: the caller's error class, size limits, a digest of the bytes at open, and
    error text clipped to one bounded line."""
    import hashlib

    from ftaudit import safe_read
    from ftaudit.errors import ConfigError, ModelError

    path = tmp_path / "cell.toml"
    path.write_bytes(b"a = 1\n" * 1000)
    assert safe_read.read_bytes(path) == path.read_bytes()
    assert safe_read.sha256_file(path) == hashlib.sha256(path.read_bytes()).hexdigest()
    with pytest.raises(ConfigError, match="6000 bytes, more than the 100 allowed"):
        safe_read.read_bytes(path, "cell file", limit=100, error=ConfigError)
    with pytest.raises(ModelError, match="it is a folder"):
        safe_read.read_text(tmp_path, "URDF", error=ModelError)
    (tmp_path / "latin.urdf").write_bytes(b"<robot name='\xe9'/>")
    with pytest.raises(InputError, match="not UTF-8 text"):
        safe_read.read_text(tmp_path / "latin.urdf")
    assert safe_read.clip("x\n" * 10) == " ".join("x" * 10)
    clipped = safe_read.clip("y" * 10**6)
    assert len(clipped) < 250 and clipped.endswith("(1000000 characters, cut)")


def test_format_by_content(tmp_path: Path) -> None:
    """The magic bytes decide the reader, whatever the suffix: an MCAP named .bag, a bag named
    .mcap and a Parquet file named .csv are read as what they are; a .csv is a CSV only when no
    magic says otherwise (a header that starts with PAR1 is still a CSV)."""
    import shutil

    js, ws = make_streams(one_clock=True)
    for fmt, name, renamed in [
        (LogFormat.ROS2_MCAP, "log.mcap", "mcap.bag"),
        (LogFormat.MCAP_ROS1, "ros1.mcap", "ros1.bag"),
        (LogFormat.ROS1_BAG, "log.bag", "bag.mcap"),
        (LogFormat.PARQUET, "log.parquet", "parquet.csv"),
    ]:
        write_log(tmp_path / name, fmt, joints=[js], wrenches=[ws])
        shutil.copy(tmp_path / name, tmp_path / renamed)
        assert detect_format(tmp_path / renamed) is fmt, renamed
        for fast in (True, False):
            log = load_log(tmp_path / renamed, fast=fast)
            np.testing.assert_array_equal(log.joints["/joint_states"].position, js.position)
    text = tmp_path / "par1.csv"
    text.write_text("PAR1_pos,t_ns\n0.5,1\n")
    assert detect_format(text) is LogFormat.CSV


def _rosbag2(tmp_path: Path) -> Path:
    bag = tmp_path / "bag"
    js, ws = make_streams()
    write_log(bag, LogFormat.ROS2_MCAP, joints=[js], wrenches=[ws])
    return bag


def test_metadata_yaml_limits(tmp_path: Path) -> None:
    """metadata.yaml: an alias bomb is refused before it expands, as are an oversize file and
    nesting past the depth limit; the listed split files are echoed clipped."""
    import time

    from ftaudit.ingest.formats import METADATA_LIMIT

    bag = _rosbag2(tmp_path)
    meta = bag / "metadata.yaml"
    good = meta.read_text()
    bomb = 'a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        bomb += f"{name}: &{name} [{', '.join([f'*{prev}'] * 9)}]\n"
    meta.write_text(bomb + good)
    t = time.perf_counter()
    with pytest.raises(InputError, match="aliases"):
        load_log(bag)
    assert time.perf_counter() - t < 10.0
    meta.write_text(good + "#" * METADATA_LIMIT)
    with pytest.raises(InputError, match=r"more than the 1048576 .* move it aside"):
        inspect_log(bag)
    meta.write_text("[" * 5000 + "]" * 5000)
    with pytest.raises(InputError, match="not a rosbag2 metadata file"):
        inspect_log(bag)
    names = "".join(f"  - {'z' * 200}_{k}.mcap\n" for k in range(2000))
    meta.write_text(good.replace("  relative_file_paths:\n", "  relative_file_paths:\n" + names))
    with pytest.raises(InputError, match="are missing") as info:
        inspect_log(bag)
    assert len(str(info.value)) < 600


@pytest.mark.parametrize("fmt", [LogFormat.CSV, LogFormat.PARQUET], ids=["csv", "parquet"])
def test_table_times_out_of_range(tmp_path: Path, fmt: LogFormat) -> None:
    """Rows whose time is empty, inf, NaN, negative or past 2^63 ns are dropped and counted
    (ingest.time_out_of_range); the others are read; a table without a usable time is one
    error line."""
    import pandas as pd

    js, ws = make_streams(one_clock=True)
    path = tmp_path / f"log.{'csv' if fmt is LogFormat.CSV else 'parquet'}"
    write_log(path, fmt, joints=[js], wrenches=[ws])
    df = pd.read_csv(path) if fmt is LogFormat.CSV else pd.read_parquet(path)
    seconds = df.pop("t_ns").to_numpy() * 1e-9
    bad = [3, 4, 10, 500, N - 1]
    seconds[bad] = [np.inf, np.nan, -1.0, 1e300, -np.inf]
    df.insert(0, "time", seconds)
    if fmt is LogFormat.CSV:
        df.to_csv(path, index=False, float_format="%.17g")
    else:
        df.to_parquet(path, index=False)
    log = load_log(path)
    kept = np.delete(np.arange(N), bad)
    np.testing.assert_array_equal(log.joints["/joint_states"].position, js.position[kept])
    assert len(log.wrenches["/base_wrench"]) == N - 5
    (found,) = [f for f in log.index.findings if f.id == "ingest.time_out_of_range"]
    assert f"5 of {N} row(s)" in found.message and "data row 4: inf" in found.message
    assert inspect_log(path).topics["/joint_states"].count == N - 5
    df["time"] = np.inf
    if fmt is LogFormat.CSV:
        df.to_csv(path, index=False)
    else:
        df.to_parquet(path, index=False)
    with pytest.raises(InputError, match="no row has a usable time"):
        load_log(path)


def test_table_integer_times_out_of_range(tmp_path: Path) -> None:
    """t_ns: negative values, and values past int64 (read as uint64), drop their rows."""
    path = tmp_path / "log.csv"
    for bad in ("-5", "18446744073709551615"):
        path.write_text(f"t_ns,a_pos\n1000,0.1\n{bad},0.2\n2000,0.4\n", encoding="utf-8")
        log = load_log(path)
        stream = log.joints["/joint_states"]
        np.testing.assert_array_equal(stream.log_ns, [1000, 2000])
        np.testing.assert_array_equal(stream.position[:, 0], [0.1, 0.4])
        assert [f.id for f in log.index.findings] == ["ingest.time_out_of_range"]
